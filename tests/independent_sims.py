"""Plain-scipy simulators of the piezo stage (000) and the pump-controlled EHS (004), written from the papers.

They share no code with idkit's dynamics (no idkit import at all): the
right-hand sides are typed again from the papers' equations, the inputs are
analytic functions of time (a multisine and a sum of sinusoids, with exact
derivatives), and the ODEs are solved by ``scipy.integrate.solve_ivp`` (DOP853,
tight tolerances), not by RK4.  The logs start away from the models' default
initial states: the piezo stage runs from rest for a while before the log
starts (so ``x, x', theta`` are not zero at the first sample, and theta obeys
Lemma 1 because it started at rest); the EHS starts at rest at ``x = 0.01 m``
with precharged chambers.

Piezo (000, eqs. 1-3, ``input="u"`` variant)::

    x1' = x2,  M x2' = mu1 u + mu2 theta - D x2 - F x1,
    theta' = u' - beta |u'| |theta|^(n-1) theta - chi u' |theta|^n

EHS (004, eqs. 1-11 with Assumption 1, delta_p = 0, standard tanh friction)::

    M v' = A1 P1 - A2 P2 - b1 x - b23 v - b4 tanh(v)
    P1' = beta_e / (V10 + A1 x) (Qp + v (A1 - A2) s(-v) - A1 v - C_cli (P1 - P2))
    P2' = beta_e / (V20 - A2 x) (-Qp + v (A1 - A2) s(v) + A2 v + C_cli (P1 - P2))
    Qp = D1 K_dr u + C_cpil K_dr u',  s(z) = 1 / (1 + exp(-lam1 z)), lam1 = 1000 s/m
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["PIEZO_TRUE", "EHS_TRUE", "EHS_CONST", "piezo_log", "ehs_log", "ehs_truth"]

PIEZO_TRUE = {"M": 1.0, "D": 0.15, "F": 1.0, "mu1": 1.0, "mu2": 1.0, "beta": 1.0, "chi": 0.5, "n": 2.0}
EHS_CONST = {"A1": 1.9635e-3, "A2": 1.2566e-3, "K_dr": 5.0, "b4": 532.0, "C_cpil": 2.4e-16}
EHS_NOMINAL = {"M": 9.32, "b1": 6.6, "b23": 258.0, "V10": 4.375e-4, "V20": 2.88e-4, "C_cli": 1.51e-10,
               "D1": 5.83e-7, "beta_e": 5.34e8}
EHS_TRUE = dict(EHS_NOMINAL)
#: Table 3 of 004 (the ranges the truth of a seed stays in).
EHS_RANGES = {"M": (0.8, 50.0), "b1": (2.0, 100.0), "b23": (10.0, 3000.0), "V10": (3.1e-4, 4.9e-4),
              "V20": (2.2e-4, 4.2e-4), "C_cli": (5e-11, 1.6e-10), "D1": (1e-7, 5.5e-5),
              "beta_e": (1.0 / 2e-8, 1.0 / 6.67e-10)}


def _multisine(T: float, f_lo: float, f_hi: float, peak: float, rng: np.random.Generator):
    ks = np.arange(max(1, int(math.ceil(f_lo * T))), int(math.floor(f_hi * T)) + 1)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    w = 2 * np.pi * ks / T
    tt = np.linspace(0, T, 20001)
    scale = peak / np.max(np.abs(np.cos(np.outer(tt, w) + ph).sum(axis=1)))

    def u(t):
        return scale * np.cos(np.multiply.outer(t, w) + ph).sum(axis=-1)

    def ud(t):
        return -scale * (w * np.sin(np.multiply.outer(t, w) + ph)).sum(axis=-1)

    return u, ud


def piezo_log(seed: int, *, T: float = 10.0, dt: float = 1e-3, sigma: float = 5e-3, pre: float = 1.3,
              peak: float = 2.5, params: dict | None = None, inputs: tuple | None = None) -> dict[str, np.ndarray]:
    """Position log ``{t, u, x}`` of the piezo stage, recording from ``t = 0`` after ``pre`` s from rest.

    The input is a random-phase multisine (0.1-5 Hz, period ``T``, so the
    recorded window is one whole period), started at ``t = -pre``, or the
    analytic pair ``inputs = (u(t), u'(t))`` (e.g. a designed experiment).
    """
    p = {**PIEZO_TRUE, **(params or {})}
    rng = np.random.default_rng(seed)
    u, ud = _multisine(T, 0.1, 5.0, peak, rng) if inputs is None else inputs

    def rhs(t, s):
        x1, x2, th = s
        du = float(ud(t))
        a = abs(th) ** p["n"]
        dth = du - p["beta"] * abs(du) * math.copysign(a, th) - p["chi"] * du * a
        return [x2, (p["mu1"] * float(u(t)) + p["mu2"] * th - p["D"] * x2 - p["F"] * x1) / p["M"], dth]

    n = int(round(T / dt))
    t = np.arange(n) * dt
    sol = solve_ivp(rhs, (-pre, t[-1]), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=np.concatenate([[-pre], t]) if pre > 0 else t, max_step=2e-3)
    assert sol.success
    X = sol.y[:, 1:] if pre > 0 else sol.y
    noise = np.random.default_rng(10_000 + seed).standard_normal(n)
    return {"t": t, "u": u(t), "x": X[0] + sigma * noise, "x_true": X[0], "state0": X[:, 0]}


def ehs_truth(seed: int) -> dict[str, float]:
    """The EHS parameters of a seed: each free one 10-25 % off Section 4's value, random sign."""
    rng = np.random.default_rng(50_000 + seed)
    out = {}
    for k, v in EHS_NOMINAL.items():
        f = rng.uniform(0.10, 0.25) * rng.choice([-1.0, 1.0])
        lo, hi = EHS_RANGES[k]
        if not lo < v * (1.0 + f) < hi:  # keep the truth inside Table 3's ranges (the declared bounds)
            f = -f
        out[k] = v * (1.0 + f)
    return out


def ehs_log(seed: int, *, T: float = 20.0, dt: float = 2e-3, x0: float = 0.01, p_charge: float = 2e5,
            noise: dict | None = None, params: dict | None = None, inputs: tuple | None = None) -> dict[str, np.ndarray]:
    """EHS log ``{t, u, x, v, P1, P2}`` from rest at ``x = x0`` with both chambers at ``p_charge``.

    Input: a sum of 12 sinusoids, random frequencies in 0.05-2 Hz and
    phases, scaled to 4 V peak (not periodic over the window: the
    estimator's default first-order hold applies), or the analytic pair
    ``inputs = (u(t), u'(t))``.
    """
    c = EHS_CONST
    p = {**(params if params is not None else ehs_truth(seed))}
    sig = {"x": 1e-6, "v": 1e-5, "P1": 1e3, "P2": 1e3, **(noise or {})}
    rng = np.random.default_rng(seed)
    f = rng.uniform(0.05, 2.0, 12)
    ph = rng.uniform(0, 2 * np.pi, 12)
    w = 2 * np.pi * f
    tt = np.arange(0, T, dt)
    amp = 4.0 / np.max(np.abs(np.sin(np.outer(tt, w) + ph).sum(axis=1)))

    def u(t):
        return amp * np.sin(np.multiply.outer(t, w) + ph).sum(axis=-1)

    def ud(t):
        return amp * (w * np.cos(np.multiply.outer(t, w) + ph)).sum(axis=-1)

    if inputs is not None:
        u, ud = inputs

    A1, A2 = c["A1"], c["A2"]

    def s(z):
        return 0.5 * (1.0 + math.tanh(500.0 * z))  # 1/(1+exp(-1000 z)) without overflow

    def rhs(t, y):
        x, v, P1, P2 = y
        Qp = p["D1"] * c["K_dr"] * float(u(t)) + c["C_cpil"] * c["K_dr"] * float(ud(t))
        leak = p["C_cli"] * (P1 - P2)
        dv = (A1 * P1 - A2 * P2 - p["b1"] * x - p["b23"] * v - c["b4"] * math.tanh(v)) / p["M"]
        dP1 = p["beta_e"] / (p["V10"] + A1 * x) * (Qp + v * (A1 - A2) * s(-v) - A1 * v - leak)
        dP2 = p["beta_e"] / (p["V20"] - A2 * x) * (-Qp + v * (A1 - A2) * s(v) + A2 * v + leak)
        return [v, dv, dP1, dP2]

    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    sol = solve_ivp(rhs, (0.0, t[-1]), [x0, 0.0, p_charge, p_charge], method="LSODA", rtol=1e-9,
                    atol=[1e-12, 1e-11, 1e-4, 1e-4], t_eval=t, max_step=dt)
    assert sol.success, sol.message
    nz = np.random.default_rng(20_000 + seed)
    out = {"t": t, "u": u(t)}
    for name, row in (("x", 0), ("v", 1), ("P1", 2), ("P2", 3)):
        out[name] = sol.y[row] + sig[name] * nz.standard_normal(n)
    out["params"] = p
    out["x_true"] = sol.y[0]
    return out
