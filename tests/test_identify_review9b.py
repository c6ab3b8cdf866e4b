"""Hostile review of issue 9 (second pass, 9b): regression tests from /tmp/rev9b's findings.

References are closed forms, not idkit's simulator: the plant ``x' = -a x + k u``,
``x(0) = 0``, ``u = 1`` has ``x(t) = k/a (1 - exp(-a t))``.
"""
from __future__ import annotations

import numpy as np
import pytest

from idkit.errors import DataError
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.model import ModelBuilder

A, K, SIGMA, N, DT = 3.0, 1.2, 1e-3, 1500, 0.01
T = np.arange(N) * DT


def _plant():
    b = ModelBuilder("first_order_review9b")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.5, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=10.0)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def test_same_log_twice_is_not_two_experiments():
    """The same file given twice (``--data log.csv --data log.csv``) is one experiment, not two.

    Found: accepted silently, every interval sqrt(2) narrower (std ratio 1.414 on the DC-motor
    example, /tmp/rev9b/bad/dup.json): the same noise counted as independent.  Acceptable
    outcomes: refused (DataError), a warning/note naming it, or intervals not narrowed.
    """
    y = K / A * (1.0 - np.exp(-A * T)) + SIGMA * np.random.default_rng(3).standard_normal(N)
    m = _plant()
    ds = make_dataset(m, Log("same.csv", T, {"u": np.ones(N), "y": y}), hold="zoh")
    one = identify(m, ds, x0={"x": 0.0}, fit_x0=False, starts=1)
    try:
        two = identify(m, [ds, ds], x0={"x": 0.0}, fit_x0=False, starts=1)
    except DataError:
        return
    said = [w for w in two.verdict.get("warnings", []) + two.verdict.get("notes", [])
            if "same" in w.lower() or "duplicate" in w.lower() or "identical" in w.lower()]
    k = one.names.index("k")
    ratio = one.std[k] / two.std[k]
    assert said or ratio < 1.1, f"same log twice: k std {ratio:.3f}x narrower and nothing said"


# the same closed-form bounded plant and log as tests/test_identify_bounds.py (k <= 1.5, x = k G)
from test_identify_bounds import G, K_UB  # noqa: E402
from test_identify_bounds import _plant as _bounded_plant  # noqa: E402


def _bounded_fit(y):
    m = _bounded_plant()
    ds = make_dataset(m, Log("ramp.csv", T, {"u": np.ones(N), "y": y}), hold="zoh")
    return identify(m, ds, fixed={"a": A}, x0={"x": 0.0}, fit_x0=False, starts=1)


def _ols_z(y):
    """Unconstrained least-squares k (no idkit code) and its distance beyond K_UB in standard deviations."""
    k_hat = float(G @ y / (G @ G))
    e = y - K_UB * G
    sd = float(np.sqrt(float(e @ e) / (N - 1) / float(G @ G)))
    return (k_hat - K_UB) / sd


def test_truth_on_its_bound_is_not_rejected_at_two_sigma():
    """A truth exactly on its declared bound must not be called wrong (exit 5) by ordinary noise.

    Found: the rule rejects whenever the unconstrained estimate is more than 1.96 sd beyond the
    bound, i.e. 2.5 % of correct fits per parameter whose truth is on its bound (two such
    parameters: about 5 %).  DC motor, b = Tc = 0 (physical: no friction), lower bounds 0,
    noise seed 11 (/tmp/rev9b/motor/bt11.*): exit 5, "Tc ... unconstrained estimate -6.09e-05 +-
    4.92e-05 lies outside the bounds" (2.4 sd).  The lack-of-fit rejection sits at about 4.6
    standard deviations of its statistic; a bound refuted at 2.4 sd is not a "clear margin".
    """
    seed = next(s for s in range(400)
                if 2.3 < _ols_z(K_UB * G + SIGMA * np.random.default_rng(s).standard_normal(N)) < 3.0)
    y = K_UB * G + SIGMA * np.random.default_rng(seed).standard_normal(N)
    res = _bounded_fit(y)
    assert res.accepted, (f"truth on its bound, estimate {_ols_z(y):.2f} sd beyond it (seed {seed}): rejected: "
                          f"{res.verdict['reasons']}")


def test_truth_clearly_beyond_its_bound_is_rejected_naming_it():
    """The other side: a truth 5 % (about 800 sd) beyond the bound is rejected, naming k."""
    y = 1.05 * K_UB * G + SIGMA * np.random.default_rng(1).standard_normal(N)
    res = _bounded_fit(y)
    assert not res.accepted
    assert any("k (on its upper bound" in r for r in res.verdict["reasons"]), res.verdict["reasons"]


def _piezo_log(seed: int):
    """Independent scipy log of 000 eqs. 1-3 (input = applied voltage u), from rest 0.7 s before the log.

    Same generator as /tmp/rev9b/gen_piezo.py: truth 15-30 % off Section IV's values, M = 1, n = 2,
    25 random sines 0.05-8 Hz (1.2 V rms) after a 0.3 s raised-cosine ramp, DOP853 rtol 1e-10,
    10 s at 1 kHz, position with 5e-3 white noise.
    """
    from scipy.integrate import solve_ivp

    r = np.random.default_rng(1000 + seed)
    nom = dict(D=0.15, F=1.0, mu1=1.0, mu2=1.0, beta=1.0, chi=0.5)
    p = {k: v * (1 + r.uniform(0.15, 0.3) * r.choice([-1, 1])) for k, v in nom.items()}
    if not p["beta"] > abs(p["chi"]):
        p["chi"] = 0.5 * p["beta"]
    r = np.random.default_rng(seed)
    f = r.uniform(0.05, 8.0, 25)
    a = r.normal(size=25)
    a *= 1.2 / np.sqrt(np.sum(a**2) / 2)
    ph = r.uniform(0, 2 * np.pi, 25)
    t0, tr = 0.7, 0.3

    def uu(t):
        s = min(max((t + t0) / tr, 0.0), 1.0)
        e, de = 0.5 - 0.5 * np.cos(np.pi * s), (0.5 * np.pi / tr * np.sin(np.pi * s) if 0 < s < 1 else 0.0)
        w = 2 * np.pi * f * t + ph
        return e * np.sum(a * np.sin(w)), de * np.sum(a * np.sin(w)) + e * np.sum(a * 2 * np.pi * f * np.cos(w))

    def rhs(t, s):
        u, du = uu(t)
        th = s[2]
        return [s[1], p["mu1"] * u + p["mu2"] * th - p["D"] * s[1] - p["F"] * s[0],
                du - p["beta"] * abs(du) * abs(th) * th - p["chi"] * du * th**2]

    tt = np.arange(10001) / 1000.0
    sol = solve_ivp(rhs, (-t0, 10.0), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12,
                    t_eval=np.concatenate([[-t0], tt]), max_step=0.01)
    x = sol.y[0, 1:] + 5e-3 * np.random.default_rng(50000 + seed).normal(size=tt.size)
    return tt, np.array([uu(t)[0] for t in tt]), x, p, sol.y[:, 1]


@pytest.mark.slow
def test_piezo_true_minimum_when_the_log_starts_moving():
    """Piezo, position only, M and n fixed, defaults: the true minimum on a log that starts at speed.

    Found (seed 7 of /tmp/rev9b/gen_piezo.py, x2(0) = -0.33 m/s, theta(0) = -0.64 V): all 8 starts
    end at chi = 65 > beta = 7.9, rejected after 1110 iterations, 155 s. x2(0) starts at the model
    default 0 in every start although the log's slope gives about -0.4; with --x0 x2=-0.33 one
    start reaches the truth in 8 iterations (all |z| < 1.3). 24 other seeds: accepted, true minimum.
    """
    from idkit.models.piezo_boucwen import build

    tt, u, x, p, _ = _piezo_log(7)
    m = build(input="u")
    ds = make_dataset(m, Log("piezo_seed7.csv", tt, {"u": u, "x": x}))
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0})
    z = {n: (res.value(n) - p[n]) / res.std[res.names.index(n)] for n in p}
    assert res.accepted, res.verdict["reasons"]
    assert max(abs(v) for v in z.values()) < 5, z
