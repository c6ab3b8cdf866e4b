"""Integrated model-based backstepping (IBS) control of the pump-controlled EHS (paper 004).

Contents

* :func:`ibs_controller` -- the nonlinear controller (18)-(25) with the
  identification observer (28)-(31) and the integrated update laws (35);
* :func:`pid_controller` -- the tuned PID baseline (Section 4);
* :func:`dbs_controller` -- a direct adaptive backstepping baseline in the
  spirit of 004's ref. [19] (form documented in its docstring);
* :func:`conditions` -- the paper's gain conditions (k3 and l3 bounds of (23)
  and Theorem 1, ``v_i`` of (25)) as :class:`~idkit.certification.conditions.Condition`
  margins, bounded rigorously over a parameter box;
* :func:`run_observer_on_log` -- the observer (28)-(31) alone, run on a
  logged ``x, v, P1, P2, u`` record (the baseline printed beside the batch
  identification result).

All laws are written in SI units with the plant symbols of
:mod:`idkit.models.ehs_pump` (physical form: ``x1, x2, p1, p2``); the controllers
read ``x3 = A1 P1 - A2 P2`` from the measured pressures.  Table 2 values
(``A1, A2, K_dr, d_f``) are known constants.

Choices where 004 is garbled or silent (see also the model's docstring):

* (22) prints ``(f2 + f3 + f3 u)/f4``: it is ``(f2 + f3 u + zeta3)/f4 - x3d'``;
  (23) prints ``1/f3``: the law can only use ``1/f3_hat`` (the proof of (39)
  needs it).
* ``x3d'`` (needed in (23) and (35)) is the exact total derivative of the
  expression (20) along the reference's third derivative, the measured
  velocity, the estimates' update laws (35) and the integral state, with the
  unmeasured acceleration taken as the observer's ``x2hat'`` of (28).
* ``w' = K_dr u'`` in ``f2_hat`` (Y24) is read from a second-order filter of
  the control input (``omega_f``, damping 0.7): the law cannot read its own
  derivative.  Its contribution is below 1e-6 of ``f3 u`` at the identified
  values.
* ``k3s``: taken literally, the integral term ``k3s int(e3)`` inside (23) is
  compared with ``f3 u`` (about 1e-11 in SI); with ``k3s = 2.1e-2`` the loop
  ``f4 e3'' + k3 f3 e3' + k3s e3 = 0`` has a natural frequency
  ``sqrt(k3s/f4) ~ 1e7 rad/s``, impossible at a 2 ms sample.  Like ``k3l`` in
  (25), which carries ``f3min``, we read the term as ``k3s f3_hat int(e3)``
  (option ``k3s_times_f3``, default True): natural frequency
  ``sqrt(k3s f3/f4) ~ 17 rad/s``.
* (31): the boundary-guaranty factor multiplies each component of the raw
  update ``c``; ``epsilon_ik`` is not given (gain ``eps_gamma``, default 1e-3).
  The factor vanishes at ``(b - bmin)(b - bmax) = eps (bmax - bmin)^2``, i.e.
  about ``eps (bmax - bmin)`` outside the range; positive quantities stay
  positive when ``eps < bmin / (bmax - bmin)`` for every estimate, which Table 3
  requires ``eps < 1.8e-3`` (``D1``).  With 0.1, ``Xi4 = 1/beta_e`` crosses zero.
* (28): the correction is ``-l2 x2tilde`` and ``-l3 x3tilde`` as printed
  (``x_tilde = x_hat - x``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.certification.conditions import Condition, Ops
from idkit.controller import Controller, ControllerBuilder
from idkit.blocks import log_sigmoid
from idkit.errors import DataError, ModelError
from idkit.model import Model
from idkit.models.ehs_pump import IDENTIFIED, TABLE2, TABLE3_RANGES, friction_tanh, lip_terms

__all__ = [
    "ESTIMATES", "IBS_GAINS", "OBSERVER_GAINS", "PID_GAINS", "DBS_GAINS", "gamma_bound", "observer_equations",
    "ibs_controller", "pid_controller", "dbs_controller", "conditions", "bound_terms", "ObserverResult",
    "run_observer_on_log", "read_log", "PROJECTED", "projection_point",
]

#: Estimated quantities Xi_0..Xi_4 (Appendix C) with their model-parameter names
#: (``Xi4`` = 1/beta_e), in observer-state order.
ESTIMATES: tuple[str, ...] = ("M", "b1", "b23", "b4", "V10", "V20", "C_cli", "C_cpil", "D1", "Xi4")

#: Section 4 controller gains (18)-(25).  ``k2l``/``k3l`` are the printed ``k_2t, k_3t``.
IBS_GAINS: dict[str, float] = {"k1": 352.0, "k2": 490.0, "k2s": 15.0, "k2l": 0.12, "beta2": 2.2e-4,
                               "k3": 0.21, "k3s": 2.1e-2, "k3l": 0.5e-23, "beta3": 2.1e5}

#: Section 4 estimation rates and error gains (30).
OBSERVER_GAINS: dict[str, float] = {
    "alpha2": 2.5e-4, "alpha3": 2.05e6, "l2": 261.0, "l3": 140.0,
    "R0inv": 650.0, "R1inv_1": 225e4, "R1inv_2": 2.57e8, "R1inv_3": 3.02e9,
    "R2inv_1": 49e-6, "R2inv_2": 53e-6, "R2inv_3": 3.9e-16, "R2inv_4": 4.03e-18,
    "R3inv": 4.6e-10, "R4inv": 2.48e-10, "eps_gamma": 1e-3,
}

#: Section 4 PID gains (V/m, V/(m s), V s/m when ``error_scale = 1``).
PID_GAINS: dict[str, float] = {"Kp": 551.12, "Ki": 6.15, "Kd": 0.203}

#: DBS baseline gains (our choice, see :func:`dbs_controller`).
DBS_GAINS: dict[str, float] = {"c1": 50.0, "c2": 50.0, "c3": 500.0, "gamma": 1e-9, "gamma_d": 1e4}


def _ranges() -> dict[str, tuple[float, float]]:
    r = {k: TABLE3_RANGES[k] for k in ESTIMATES if k != "Xi4"}
    r["Xi4"] = (6.67e-10, 2e-8)
    return r


def gamma_bound(b: Any, bmin: float, bmax: float, c: Any, eps: Any) -> ca.SX:
    """Boundary-guaranty function Gamma of (31) for estimate ``b`` in ``[bmin, bmax]``, raw rate ``c``, ``eps``.

    ``1 - (b - bmin)(b - bmax) / (eps (bmax - bmin)^2)`` when ``b`` lies
    outside ``[bmin, bmax]`` and the raw update ``c`` pushes it further out
    (``(2b - bmin - bmax) c > 0``), else 1.
    """
    cond = ca.logic_and(ca.logic_or(b < bmin, b > bmax), (2 * b - bmin - bmax) * c > 0)
    return ca.if_else(cond, 1 - (b - bmin) * (b - bmax) / (eps * (bmax - bmin) ** 2), 1.0)


def _const(name: str) -> float:
    return float(TABLE2[name])


def observer_equations(x1: Any, x2: Any, x3: Any, dP: Any, wdot: Any, u: Any, xh2: Any, xh3: Any,
                       est: Mapping[str, Any], g: Mapping[str, Any], lam1: float, lam2: float,
                       excitation: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Right-hand sides of the estimator (28) and the update laws (30) or (35).

    Parameters
    ----------
    x1, x2, x3, dP, wdot, u : SX
        Measured position, velocity, force ``A1 P1 - A2 P2``, ``P1 - P2``,
        pump acceleration and input.
    xh2, xh3 : SX
        Estimator states of (28).
    est : mapping
        Current estimates by :data:`ESTIMATES` name.
    g : mapping
        Gains of :data:`OBSERVER_GAINS` (symbols or numbers).
    excitation : mapping, optional
        For the integrated laws (35): ``beta2``, ``beta3``, ``s``, ``e3``,
        ``a_ref = xd'' - k1 e'`` and ``x3d_dot``.  ``None`` gives (30).

    Returns
    -------
    dict
        ``xh2_dot, xh3_dot``, ``rates`` (dict by estimate name) and ``fhat``
        (the estimated ``f0..f4``).
    """
    p = {"A1": _const("A1"), "A2": _const("A2"), "K_dr": _const("K_dr")}
    p.update({k: est[k] for k in ESTIMATES if k != "Xi4"})
    p["beta_e"] = 1.0 / est["Xi4"]
    T = lip_terms(x1, x2, dP, wdot, p, lam1, lam2)
    fh = {k: ca.dot(t.Xi, t.Y) for k, t in T.items()}                      # (29): f_hat = Xi_hat^T Y
    # f4 through Xi4 directly (exact, avoids 1/(1/Xi4))
    fh["f4"] = T["f4"].Y * est["Xi4"]
    xh2_dot = (x3 + fh["f1"]) / fh["f0"] - g["l2"] * (xh2 - x2)             # (28)
    xh3_dot = (fh["f2"] + fh["f3"] * u) / fh["f4"] - g["l3"] * (xh3 - x3)   # (28)
    ee2, ee3 = x2 - xh2, x3 - xh3                                           # e_e = -x_tilde
    if excitation is None:
        w2, w2a, w3, w3u, w34 = g["alpha2"] * ee2, g["alpha2"] * ee2 * xh2_dot, g["alpha3"] * ee3, \
            g["alpha3"] * ee3 * u, g["alpha3"] * ee3 * xh3_dot                # (30)
    else:
        ex = excitation
        w2 = g["alpha2"] * ee2 + ex["beta2"] * ex["s"]                                     # (35)
        w2a = g["alpha2"] * ee2 * xh2_dot + ex["beta2"] * ex["s"] * ex["a_ref"]
        w3 = g["alpha3"] * ee3 + ex["beta3"] * ex["e3"]
        w3u = w3 * u
        w34 = g["alpha3"] * ee3 * xh3_dot + ex["beta3"] * ex["e3"] * ex["x3d_dot"]
    raw = {
        "M": -g["R0inv"] * T["f0"].Y * w2a,
        "b1": g["R1inv_1"] * T["f1"].Y[0] * w2, "b23": g["R1inv_2"] * T["f1"].Y[1] * w2,
        "b4": g["R1inv_3"] * T["f1"].Y[2] * w2,
        "V10": g["R2inv_1"] * T["f2"].Y[0] * w3, "V20": g["R2inv_2"] * T["f2"].Y[1] * w3,
        "C_cli": g["R2inv_3"] * T["f2"].Y[2] * w3, "C_cpil": g["R2inv_4"] * T["f2"].Y[3] * w3,
        "D1": g["R3inv"] * T["f3"].Y * w3u,
        "Xi4": -g["R4inv"] * T["f4"].Y * w34,
    }
    rng = _ranges()
    rates = {k: gamma_bound(est[k], rng[k][0], rng[k][1], raw[k], g["eps_gamma"]) * raw[k] for k in ESTIMATES}
    return {"xh2_dot": xh2_dot, "xh3_dot": xh3_dot, "rates": rates, "fhat": fh}


def _measured(plant: Model) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    if plant.state_names != ["x1", "x2", "p1", "p2"]:
        raise ModelError("EHS controllers need the physical ehs_pump model (states x1, x2, p1, p2)")
    x1, x2, P1, P2 = (plant.state(n) for n in plant.state_names)
    return x1, x2, _const("A1") * P1 - _const("A2") * P2, P1 - P2


def ibs_controller(plant: Model, *, gains: Mapping[str, float] | None = None,
                   observer_gains: Mapping[str, float] | None = None,
                   initial: Mapping[str, float] | None = None, lam1: float = 1000.0, lam2: float = 2.0,
                   omega_f: float = 300.0, k3s_times_f3: bool = True) -> Controller:
    """The integrated backstepping controller of 004, eqs. (18)-(25), (28)-(31), (35).

    Parameters
    ----------
    plant : Model
        Physical ``ehs_pump`` model.
    gains, observer_gains : mapping, optional
        Overrides of :data:`IBS_GAINS` and :data:`OBSERVER_GAINS` nominal values.
    initial : mapping, optional
        Initial estimates by :data:`ESTIMATES` name (default: Section 4's
        identified values, "used as the initial values of the control
        parameters").
    lam1, lam2 : float
        ``sm`` and ``tanh`` slopes used in the regressors (the plant's).
    omega_f : float
        Bandwidth [rad/s] of the input-derivative filter for ``w'``.
    k3s_times_f3 : bool
        Read the integral part of ``e3s`` as ``k3s f3_hat int(e3)`` (see the
        module docstring).

    Returns
    -------
    Controller
        States: ``xh2, xh3`` (28), the ten estimates ``*_hat`` (30)/(35), the
        integrals of ``s`` and ``e3`` (24) and two input-filter states.
    """
    gv = dict(IBS_GAINS, **(gains or {}))
    ov = dict(OBSERVER_GAINS, **(observer_gains or {}))
    init = {k: IDENTIFIED[k] for k in ESTIMATES if k != "Xi4"}
    init["Xi4"] = 1.0 / IDENTIFIED["beta_e"]
    init.update(initial or {})
    b = ControllerBuilder("ibs", plant, description=__doc__ or "")
    G = {k: b.gain(k, v, lower=0.0, description="004 Section 4, eqs. (18)-(25)") for k, v in gv.items()}
    O = {k: b.gain(k, v, lower=0.0, description="004 Section 4, eqs. (28)-(31)") for k, v in ov.items()}
    xd, xd1, xd2, xd3 = b.reference("xd", derivatives=3)
    x1, x2, x3, dP = _measured(plant)
    xh2 = b.state("xh2", initial=0.0, unit="m/s", description="velocity estimate (28)")
    xh3 = b.state("xh3", initial=0.0, unit="N", description="force estimate (28)")
    est = {k: b.state(f"{k}_hat", initial=float(init[k]), description=f"estimate of {k} (35)") for k in ESTIMATES}
    Is = b.state("int_s", unit="m", description="integral of s (24)")
    Ie3 = b.state("int_e3", unit="N s", description="integral of e3 (24)")
    uf1 = b.state("uf1", unit="V", description="input filter (for w')")
    uf2 = b.state("uf2", unit="V/s", description="input filter rate (for w')")
    wdot = _const("K_dr") * uf2

    # (18)-(20)
    e = x1 - xd
    ed = x2 - xd1
    s = G["k1"] * e + ed                                                         # (18)
    a_ref = xd2 - G["k1"] * ed
    f1_hat = -(est["b1"] * x1 + est["b23"] * x2 + est["b4"] * friction_tanh(x2, lam2))
    s_s = G["k2l"] * ca.fabs(s) * s + G["k2s"] * Is                               # (24)
    x3d = est["M"] * a_ref - f1_hat - G["k2"] * s - s_s                          # (20)
    e3 = x3 - x3d                                                                # (21)
    # observer part of (35) that does not depend on u or x3d'
    base = observer_equations(x1, x2, x3, dP, wdot, 0.0, xh2, xh3, est, O, lam1, lam2,
                              excitation={"beta2": G["beta2"], "beta3": G["beta3"], "s": s, "e3": e3,
                                          "a_ref": a_ref, "x3d_dot": 0.0})
    acc = base["xh2_dot"]                                                        # unmeasured x2' -> (28)
    # exact total derivative of (20)
    vars_ = ca.vertcat(xd, xd1, xd2, x1, x2, Is, est["M"], est["b1"], est["b23"], est["b4"])
    rates_ = ca.vertcat(xd1, xd2, xd3, x2, acc, s, base["rates"]["M"], base["rates"]["b1"],
                        base["rates"]["b23"], base["rates"]["b4"])
    x3d_dot = ca.mtimes(ca.jacobian(x3d, vars_), rates_)
    fh = base["fhat"]
    int_term = G["k3s"] * (fh["f3"] if k3s_times_f3 else 1.0) * Ie3
    e3s = G["k3l"] * ca.fabs(e3) * e3 + int_term                                 # (24)
    u = -(fh["f2"] - fh["f4"] * x3d_dot + G["beta2"] / G["beta3"] * s + G["k3"] * fh["f3"] * e3 + e3s) / fh["f3"]  # (23)
    full = observer_equations(x1, x2, x3, dP, wdot, u, xh2, xh3, est, O, lam1, lam2,
                              excitation={"beta2": G["beta2"], "beta3": G["beta3"], "s": s, "e3": e3,
                                          "a_ref": a_ref, "x3d_dot": x3d_dot})
    b.law("u", u)
    b.ode("xh2", full["xh2_dot"])
    b.ode("xh3", full["xh3_dot"])
    for k in ESTIMATES:
        b.ode(f"{k}_hat", full["rates"][k])
    b.ode("int_s", s)
    b.ode("int_e3", e3)
    b.ode("uf1", uf2)
    b.ode("uf2", omega_f**2 * (u - uf1) - 1.4 * omega_f * uf2)
    for nm, ex in (("s", s), ("e3", e3), ("x3d", x3d), ("x3d_dot", x3d_dot), ("ee2", x2 - xh2),
                   ("ee3", x3 - xh3), ("beta_e_hat", 1.0 / est["Xi4"])):
        b.signal(nm, ex)
    return b.build(measured=["x1", "x2", "p1", "p2"])


def pid_controller(plant: Model, *, gains: Mapping[str, float] | None = None, error_scale: float = 1.0
                   ) -> Controller:
    """Tuned PID baseline of 004 Section 4: ``u = s (Kp e + Ki int e + Kd e')``, ``e = xd - x``.

    Parameters
    ----------
    plant : Model
        Physical ``ehs_pump`` model.
    gains : mapping, optional
        Overrides of :data:`PID_GAINS`.
    error_scale : float
        ``s``: converts the error to the unit the gains were tuned in (1:
        metres; 1000: millimetres).  The derivative uses the measured velocity.
    """
    gv = dict(PID_GAINS, **(gains or {}))
    b = ControllerBuilder("pid", plant, description="004 Section 4 PID (Kp=551.12, Ki=6.15, Kd=0.203)")
    G = {k: b.gain(k, v, lower=0.0, description="004 Section 4") for k, v in gv.items()}
    xd, xd1 = b.reference("xd", derivatives=1)
    x1, x2, _, _ = _measured(plant)
    Ie = b.state("int_e", unit="m s", description="integral of the tracking error")
    e = xd - x1
    b.ode("int_e", e)
    b.law("u", error_scale * (G["Kp"] * e + G["Ki"] * Ie + G["Kd"] * (xd1 - x2)))
    b.signal("e", -e)
    return b.build(measured=["x1", "x2", "p1", "p2"])


def dbs_controller(plant: Model, *, gains: Mapping[str, float] | None = None,
                   nominal: Mapping[str, float] | None = None, lam1: float = 1000.0, lam2: float = 2.0,
                   theta_bounds: tuple[float, float] = (0.2, 5.0)) -> Controller:
    """Direct adaptive backstepping (DBS) baseline in the spirit of 004's ref. [19].

    Ref. [19] (Ahn, Nam, Jin 2014) is not available here; 004 describes it as
    adaptive backstepping with adaptation "only applied to the last state",
    treating the supplement (check-valve) flows as uncertain parameters.  Our
    form (certainty-equivalence backstepping, Krstic et al.)::

        z1 = x1 - xd,  a1 = xd' - c1 z1,  z2 = x2 - a1
        a2 = M (a1' - c2 z2 - z1) + b1 x1 + b23 x2 + b4 tanh(x2) + d_hat   (nominal M, b, fixed)
        d_hat' = -gamma_d z2 / M                                       (unknown constant load force)
        z3 = x3 - a2
        x3' = theta^T phi(x, u),  phi = [g u, -h v, -g dP, q]
          g = A1/V1 + A2/V2,  h = A1^2/V1 + A2^2/V2,
          q = (A1 - A2) v (A1 sm(-v)/V1 - A2 sm(v)/V2)      (V1, V2 with nominal V10, V20)
          theta = [beta D1 K_dr, beta, beta C_cli, beta]    (unknown constants)
        u = (a2' - c3 z3 - z2/M - theta2..4_hat^T phi2..4) / (theta1_hat g)
        theta_hat' = Gamma phi z3,  Gamma_i = gamma theta_nom_i^2,
                     projected onto [0.2, 5] theta_nom_i.

    ``V = z1^2/2 + z2^2/2 + z3^2/2 + theta_tilde^T Gamma^-1 theta_tilde/2
    + d_tilde^2/(2 gamma_d)`` gives
    ``V' = -c1 z1^2 - c2 z2^2 - c3 z3^2``.  ``a2'`` is differentiated exactly
    with the model acceleration ``(x3 - F - d_hat)/M``.

    Parameters
    ----------
    plant : Model
        Physical ``ehs_pump`` model.
    gains : mapping, optional
        Overrides of :data:`DBS_GAINS`.
    nominal : mapping, optional
        Nominal plant values the DBS uses (default: identified values).
    lam1, lam2 : float
        ``sm`` and ``tanh`` slopes.
    theta_bounds : tuple of float
        Projection bounds relative to the nominal ``theta``.

    Notes
    -----
    The load estimate ``d_hat`` stands for the "robust gains" 004 credits the
    DBS with under load (without it a 2.5 kN load leaves a 0.1 m steady
    error).  Nominal values (default: Section 4's identified values) are also
    the initial ``theta_hat``.  The gains are ours: the paper gives none.
    """
    gv = dict(DBS_GAINS, **(gains or {}))
    nom = dict(IDENTIFIED, **(nominal or {}))
    A1, A2, Kdr = _const("A1"), _const("A2"), _const("K_dr")
    th_nom = [nom["beta_e"] * nom["D1"] * Kdr, nom["beta_e"], nom["beta_e"] * nom["C_cli"], nom["beta_e"]]
    b = ControllerBuilder("dbs", plant, description=dbs_controller.__doc__ or "")
    G = {k: b.gain(k, v, lower=0.0, description="DBS baseline (our choice)") for k, v in gv.items()}
    xd, xd1, xd2, xd3 = b.reference("xd", derivatives=3)
    x1, x2, x3, dP = _measured(plant)
    th = [b.state(f"theta{i + 1}_hat", initial=th_nom[i], description="DBS estimate") for i in range(4)]
    d_hat = b.state("d_hat", unit="N", description="DBS load-force estimate")
    M, b1, b23, b4 = nom["M"], nom["b1"], nom["b23"], nom["b4"]
    F = b1 * x1 + b23 * x2 + b4 * friction_tanh(x2, lam2) + d_hat
    z1 = x1 - xd
    a1 = xd1 - G["c1"] * z1
    z2 = x2 - a1
    a1d = xd2 - G["c1"] * (x2 - xd1)
    a2 = M * (a1d - G["c2"] * z2 - z1) + F
    z3 = x3 - a2
    acc = (x3 - F) / M
    d_dot = -G["gamma_d"] * z2 / M
    a2_dot = ca.mtimes(ca.jacobian(a2, ca.vertcat(xd, xd1, xd2, x1, x2, d_hat)),
                       ca.vertcat(xd1, xd2, xd3, x2, acc, d_dot))
    b.ode("d_hat", d_dot)
    V1 = nom["V10"] + A1 * x1
    V2 = nom["V20"] - A2 * x1
    g_ = A1 / V1 + A2 / V2
    h_ = A1**2 / V1 + A2**2 / V2
    q_ = (A1 - A2) * x2 * (A1 * log_sigmoid(-x2, lam1) / V1 - A2 * log_sigmoid(x2, lam1) / V2)
    phi_rest = [-h_ * x2, -g_ * dP, q_]
    u = (a2_dot - G["c3"] * z3 - z2 / M - sum(th[i + 1] * phi_rest[i] for i in range(3))) / (th[0] * g_)
    phi = [g_ * u] + phi_rest
    lo, hi = theta_bounds
    for i in range(4):
        raw = G["gamma"] * th_nom[i] ** 2 * phi[i] * z3
        out = ca.logic_or(ca.logic_and(th[i] <= lo * th_nom[i], raw < 0), ca.logic_and(th[i] >= hi * th_nom[i], raw > 0))
        b.ode(f"theta{i + 1}_hat", ca.if_else(out, 0.0, raw))
    b.law("u", u)
    b.signal("z3", z3)
    return b.build(measured=["x1", "x2", "p1", "p2"])


# ---------------------------------------------------------------------------- conditions
def bound_terms(v: Mapping[str, Any], ops: Ops) -> dict[str, Any]:
    """Rigorous ``f3min``, ``f4min`` and ``Delta_f4dot`` over the working range and a parameter box.

    ``v`` holds ``A1, A2, d_f, K_dr, v_max`` and, for each of ``V10, V20, D1,
    beta_e``, ``<name>_lo`` and ``<name>_hi``.  Derivation (all factors are
    positive on the box when ``V10_lo > A1 d_f/2`` and ``V20_lo > A2 d_f/2``,
    which is checked by the condition ``working_range.volumes``):

    * ``f3 = D1 K_dr (A2 V10 + A1 V20)`` is increasing in ``D1, V10, V20``:
      ``f3min = D1_lo K_dr (A2 V10_lo + A1 V20_lo)``.
    * ``f4 = (V10 + A1 x)(V20 - A2 x)/beta_e`` is a concave quadratic in ``x``,
      so its minimum over ``|x| <= d_f/2`` is at an end; at each end it is
      increasing in ``V10, V20`` and decreasing in ``beta_e``:
      ``f4min = min_{x = +-d_f/2} (V10_lo + A1 x)(V20_lo - A2 x)/beta_hi``.
    * ``f4' = (A1 V2 - A2 V1) v / beta_e`` with ``A1 V2 - A2 V1 =
      A1 V20 - A2 V10 - 2 A1 A2 x`` affine in ``(V10, V20, x)``: ``|.|`` is
      maximal at a vertex, so ``Delta_f4dot = v_max / beta_lo *
      max_vertices |A1 V20 - A2 V10 - 2 A1 A2 x|``.

    Evaluated with ``ops`` = ARB from exact decimal inputs, the results are
    balls containing the exact extrema (rigorous bounds).
    """
    A1, A2, half, Kdr, vmax = v["A1"], v["A2"], v["d_f"] / 2, v["K_dr"], v["v_max"]
    f3min = v["D1_lo"] * Kdr * (A2 * v["V10_lo"] + A1 * v["V20_lo"])
    f4min = ops.min((v["V10_lo"] - A1 * half) * (v["V20_lo"] + A2 * half),
                    (v["V10_lo"] + A1 * half) * (v["V20_lo"] - A2 * half)) / v["beta_e_hi"]
    verts = [ops.abs(A1 * V20 - A2 * V10 - 2 * A1 * A2 * xx)
             for V10 in (v["V10_lo"], v["V10_hi"]) for V20 in (v["V20_lo"], v["V20_hi"]) for xx in (-half, half)]
    dmax = ops.max(*verts)
    return {"f3min": f3min, "f4min": f4min, "Delta_f4dot": vmax * dmax / v["beta_e_lo"]}


_BOX = ("V10", "V20", "D1", "beta_e")


def conditions() -> list[Condition]:
    """004's gain conditions as margins (positive when the condition holds).

    * ``eq23.k3``: ``k3 > Delta_f4dot / (2 f3min)`` ((23), Theorem 2's ``k3_bar > 0``).
    * ``thm1.l3``: ``l3 > Delta_f4dot / (2 f4min)`` (Theorem 1).
    * ``eq25.v2``, ``eq25.v3``: ``v2 = k2l |s|_inf / k2`` and
      ``v3 = k3l |e3|_inf / (k3 f3min)`` lie in ``[0, 1e-2]`` ((25), with the
      assumed bounds ``s_inf``, ``e3_inf``); margin ``min(v, 1e-2 - v)``.
    * ``working_range.volumes``: ``V10_lo - A1 d_f/2 > 0`` and
      ``V20_lo - A2 d_f/2 > 0`` (Assumption 1.e / eq. 10: chambers never
      empty; the bounds of :func:`bound_terms` rely on it).
    * ``assumption.projection``: every plant parameter the adaptive laws (30)-(31) estimate lies in
      the projection range of (31) (Table 3; ``Xi4 = 1/beta_e`` in ``[6.67e-10, 2e-8]``), the
      paper's premise that the true parameters lie in the known set; margin
      ``min_p min(p_lo - lo, hi - p_hi) / (hi - lo)`` over the plant's values or identified ranges
      ``[plant_<p>_lo, plant_<p>_hi]``.
    """
    common = ("A1", "A2", "d_f", "K_dr", "v_max") + tuple(f"{n}_{e}" for n in _BOX for e in ("lo", "hi"))

    def k3(v: Mapping[str, Any], ops: Ops) -> Any:
        t = bound_terms(v, ops)
        return v["k3"] - t["Delta_f4dot"] / (2 * t["f3min"])

    def l3(v: Mapping[str, Any], ops: Ops) -> Any:
        t = bound_terms(v, ops)
        return v["l3"] - t["Delta_f4dot"] / (2 * t["f4min"])

    def v2(v: Mapping[str, Any], ops: Ops) -> Any:
        val = v["k2l"] * v["s_inf"] / v["k2"]
        return ops.min(val, ops.const("0.01") - val)

    def v3(v: Mapping[str, Any], ops: Ops) -> Any:
        t = bound_terms(v, ops)
        val = v["k3l"] * v["e3_inf"] / (v["k3"] * t["f3min"])
        return ops.min(val, ops.const("0.01") - val)

    def vol(v: Mapping[str, Any], ops: Ops) -> Any:
        return ops.min(v["V10_lo"] - v["A1"] * v["d_f"] / 2, v["V20_lo"] - v["A2"] * v["d_f"] / 2)

    def projection(v: Mapping[str, Any], ops: Ops) -> Any:
        return ops.min(*[ops.min(v[f"plant_{p}_lo"] - v[f"{p}_t3_lo"], v[f"{p}_t3_hi"] - v[f"plant_{p}_hi"])
                         / (v[f"{p}_t3_hi"] - v[f"{p}_t3_lo"]) for p in PROJECTED])

    return [
        Condition("eq23.k3", "k3 > Delta_f4dot / (2 f3min)", k3, True,
                  "004 eq. (23) and Theorem 2 (k3_bar = k3 f3min - Delta_f4dot/2 > 0); bounds: bound_terms",
                  ("k3",) + common),
        Condition("thm1.l3", "l3 > Delta_f4dot / (2 f4min)", l3, True,
                  "004 Theorem 1 (l3 f4 - f4'/2 > 0 in (34)); bounds: bound_terms", ("l3",) + common),
        Condition("eq25.v2", "v2 = k2l |s|_inf / k2 in [0, 1e-2]", v2, False, "004 eq. (25)",
                  ("k2l", "k2", "s_inf")),
        Condition("eq25.v3", "v3 = k3l |e3|_inf / (k3 f3min) in [0, 1e-2]", v3, False, "004 eq. (25)",
                  ("k3l", "k3", "e3_inf") + common),
        Condition("working_range.volumes", "V10 - A1 d_f/2 > 0 and V20 - A2 d_f/2 > 0", vol, True,
                  "004 eq. (10), Assumption 1.e (f4 > 0)", ("V10_lo", "V20_lo", "A1", "A2", "d_f")),
        Condition("assumption.projection", "each estimated plant parameter within its projection range of (31) "
                  "(Table 3)", projection, False,
                  "004 eqs. (30)-(31): the projection keeps each estimate in Table 3's range, and the proof of "
                  "Theorem 2 needs the true value there too",
                  tuple(f"{q}_{e}" for p in PROJECTED for q in (f"plant_{p}", f"{p}_t3") for e in ("lo", "hi"))),
    ]


#: Plant parameters the adaptive laws estimate (``beta_e`` through ``Xi4 = 1/beta_e``), in :data:`ESTIMATES` order.
PROJECTED: tuple[str, ...] = tuple("beta_e" if k == "Xi4" else k for k in ESTIMATES)


def projection_point(plant: Mapping[str, float], ranges: Mapping[str, tuple[float, float]] | None = None
                     ) -> dict[str, float]:
    """The variables of ``assumption.projection``: ``plant_<p>_lo/hi`` and Table 3's ``<p>_t3_lo/hi``.

    Parameters
    ----------
    plant : mapping
        The plant's parameter values (every name of :data:`PROJECTED`).
    ranges : mapping, optional
        Identified ranges ``{p: (lo, hi)}`` that replace the plant's value of ``p``.
    """
    out: dict[str, float] = {}
    for p in PROJECTED:
        lo, hi = TABLE3_RANGES[p]
        plo, phi = (ranges or {}).get(p, (float(plant[p]), float(plant[p])))
        out[f"plant_{p}_lo"], out[f"plant_{p}_hi"], out[f"{p}_t3_lo"], out[f"{p}_t3_hi"] = plo, phi, lo, hi
    return out


# ---------------------------------------------------------------------------- observer on a log
@dataclass
class ObserverResult:
    """Outcome of :func:`run_observer_on_log`.

    Attributes
    ----------
    estimates : dict
        Final estimates by model-parameter name (``beta_e`` from ``Xi4``).
    initial : dict
        Initial estimates.
    rmse : dict
        RMS of the estimation errors ``v - xh2`` [m/s] and ``x3 - xh3`` [N]
        over the last ``tail`` fraction of the log.
    max_abs : dict
        Maximum absolute estimation errors over the same window.
    time : ndarray
        Sample times.
    history : ndarray
        Estimates at every sample, shape ``(N, 10)`` (order :data:`ESTIMATES`).
    diverged_at : float or None
        Time at which the observer state became non-finite (or above 1e30);
        the other fields then describe the samples before it.
    """

    estimates: dict[str, float]
    initial: dict[str, float]
    rmse: dict[str, float]
    max_abs: dict[str, float]
    time: np.ndarray
    history: np.ndarray = field(repr=False)
    diverged_at: float | None = None


def run_observer_on_log(t: Sequence[float], signals: Mapping[str, Sequence[float]], *,
                        initial: Mapping[str, float] | None = None, gains: Mapping[str, float] | None = None,
                        lam1: float = 1000.0, lam2: float = 2.0, substeps: int = 4, tail: float = 0.25,
                        input_name: str = "u") -> ObserverResult:
    """Run the identification observer (28)-(31) alone on a logged record.

    Parameters
    ----------
    t : sequence of float
        Sample times (strictly increasing).
    signals : mapping
        ``x, v, P1, P2`` and the input (``input_name``) sampled at ``t``.
        ``w' = K_dr u'`` is the backward difference of the logged input.
    initial : mapping, optional
        Initial estimates (default: the centres of Table 3's ranges, as the
        paper sets them "randomly within their possible ranges").
    gains : mapping, optional
        Overrides of :data:`OBSERVER_GAINS`.
    substeps : int
        RK4 steps per sample (measurements interpolated linearly between samples;
        holding them constant instead leaves errors of about 40 N in ``x3`` on a
        2 ms log because of the 144 Hz hydraulic mode).
    tail : float
        Fraction of the log at the end over which the errors are measured.

    Returns
    -------
    ObserverResult

    Raises
    ------
    DataError
        Missing signal, non-finite value, or non-increasing time.  Divergence
        of the observer is a result (``diverged_at``), not an error.
    """
    tt = np.asarray(t, dtype=float)
    if tt.ndim != 1 or len(tt) < 3:
        raise DataError("need at least 3 samples", column="t")
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0):
        bad = int(np.argmax(~np.isfinite(tt) | np.r_[False, np.diff(tt) <= 0]))
        raise DataError("time must be finite and strictly increasing", column="t", row=bad)
    cols = {}
    for name in ("x", "v", "P1", "P2", input_name):
        if name not in signals:
            raise DataError("missing signal", column=name)
        arr = np.asarray(signals[name], dtype=float)
        if arr.shape != tt.shape:
            raise DataError(f"length {arr.shape} differs from time {tt.shape}", column=name)
        if not np.all(np.isfinite(arr)):
            raise DataError("non-finite value", column=name, row=int(np.argmax(~np.isfinite(arr))))
        cols[name] = arr
    gv = dict(OBSERVER_GAINS, **(gains or {}))
    rng = _ranges()
    init = {k: 0.5 * (lo + hi) for k, (lo, hi) in rng.items()}
    for k, val in (initial or {}).items():
        if k == "beta_e":
            init["Xi4"] = 1.0 / float(val)
        elif k in init:
            init[k] = float(val)
        else:
            raise DataError(f"unknown estimate {k!r}")
    A1, A2, Kdr = _const("A1"), _const("A2"), _const("K_dr")
    z = ca.SX.sym("z", 12)
    m = ca.SX.sym("m", 6)       # x, v, x3, dP, wdot, u
    est = {k: z[2 + i] for i, k in enumerate(ESTIMATES)}
    eq = observer_equations(m[0], m[1], m[2], m[3], m[4], m[5], z[0], z[1], est, gv, lam1, lam2)
    zdot = ca.vertcat(eq["xh2_dot"], eq["xh3_dot"], *[eq["rates"][k] for k in ESTIMATES])
    f = ca.Function("obs", [z, m], [zdot])
    n = len(tt)
    x3 = A1 * cols["P1"] - A2 * cols["P2"]
    dP = cols["P1"] - cols["P2"]
    uu = cols[input_name]
    wdot = Kdr * np.r_[0.0, np.diff(uu) / np.diff(tt)]
    M = np.vstack([cols["x"], cols["v"], x3, dP, wdot, uu])
    H = np.diff(tt) / substeps
    # measurements interpolated linearly inside each sample interval (first-order hold);
    # RK4 substeps chained in CasADi and mapped over the log in one call
    zs = ca.SX.sym("zs", 12)
    ma = ca.SX.sym("ma", 6)
    mb = ca.SX.sym("mb", 6)
    hs = ca.SX.sym("hs")
    zz = zs
    for j in range(substeps):
        def meas(frac: float) -> ca.SX:
            return ma + (j + frac) / substeps * (mb - ma)
        k1 = f(zz, meas(0.0))
        k2 = f(zz + hs / 2 * k1, meas(0.5))
        k3 = f(zz + hs / 2 * k2, meas(0.5))
        k4 = f(zz + hs * k3, meas(1.0))
        zz = zz + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    sample = ca.Function("sample", [zs, ma, mb, hs], [zz])
    acc = sample.mapaccum("acc", n - 1)
    z0 = np.r_[cols["v"][0], x3[0], [init[k] for k in ESTIMATES]]
    Z = np.array(acc(z0, M[:, :-1], M[:, 1:], H.reshape(1, -1)))
    Z = np.hstack([z0.reshape(-1, 1), Z]).T
    diverged_at = None
    ok = np.all(np.isfinite(Z), axis=1) & np.all(np.abs(Z) < 1e30, axis=1)
    if not np.all(ok):
        bad = int(np.argmax(~ok))
        diverged_at = float(tt[bad])
        Z, tt, n = Z[:bad], tt[:bad], bad
        cols = {k: v[:bad] for k, v in cols.items()}
        x3 = x3[:bad]
        if n < 2:
            raise DataError(f"observer diverged at the first sample (t = {diverged_at:g})", row=0)
    i0 = min(int((1 - tail) * n), n - 1)
    e2 = cols["v"][i0:] - Z[i0:, 0]
    e3 = x3[i0:] - Z[i0:, 1]
    fin = {k: float(Z[-1, 2 + i]) for i, k in enumerate(ESTIMATES)}
    fin["beta_e"] = 1.0 / fin.pop("Xi4")
    ini = dict(init)
    ini["beta_e"] = 1.0 / ini.pop("Xi4")
    return ObserverResult(
        estimates=fin, initial=ini,
        rmse={"v": float(np.sqrt(np.mean(e2**2))), "x3": float(np.sqrt(np.mean(e3**2)))},
        max_abs={"v": float(np.max(np.abs(e2))), "x3": float(np.max(np.abs(e3)))},
        time=tt, history=Z[:, 2:], diverged_at=diverged_at,
    )


def read_log(path: str | Path, *, time_column: str = "t") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a CSV log (header row, numeric cells) into ``(t, {column: array})``.

    The one log reader of idkit (:func:`idkit.identification.logs.read_log`: pandas' C parser,
    idkit's validation), with at least two samples.

    Raises
    ------
    DataError
        Missing file or time column, a non-numeric or non-finite cell (names column and data row),
        a ragged row, time not increasing.
    """
    from idkit.identification.logs import read_log as read_csv_log

    log = read_csv_log(path, time_column=time_column, min_samples=2)
    return log.time, dict(log.columns)

