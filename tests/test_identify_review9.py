"""Issue 9 review: held initial states and their bounds, identifiability decided at the estimate for a
practical-only finding at the start point, the residual-whiteness warning, a non-finite start point, the
note for a state held at a noisy first sample.

Logs come from closed-form solutions (first-order plant) or the plain-scipy piezo simulator
(tests/independent_sims.py), never from idkit's simulator.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import independent_sims as S
from idkit.errors import DataError, UnidentifiableError
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.model import ModelBuilder
from idkit.models import get_model


def _decay(bound: float | None = None, eps_b: float | None = None):
    """x' = -a x + k u (+ eps_b b x^2: an effect below the noise), y = x; optional x(0) bounds +-bound."""
    b = ModelBuilder("decay9")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.0, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=10.0)
    rhs = -a * x + k * u
    if eps_b is not None:
        bb = b.parameter("b", 1.0, lower=0.1, upper=10.0)
        rhs = rhs + eps_b * bb * x * x
    b.ode("x", rhs)
    b.output("y", x)
    if bound is not None:
        b.initial_bounds("x", -bound, bound)
    return b.build()


def _decay_log(x0: float, a: float = 3.0, k: float = 1.5, n: int = 1500, dt: float = 0.01, sigma: float = 1e-3,
               seed: int = 0, disturbance: float = 0.0):
    """Exact solution of x' = -a x + k u for the step u = 1 (constant, so every hold is exact)."""
    t = np.arange(n) * dt
    u = np.ones(n)
    x = k / a + (x0 - k / a) * np.exp(-a * t)
    e = sigma * np.random.default_rng(seed).standard_normal(n)
    d = disturbance * sigma * np.sin(2 * np.pi * 0.2 * t)  # slow, unmodelled
    return Log("decay.csv", t, {"u": u, "y": x + e + d})


def test_user_held_x0_outside_its_declared_bound_is_refused_naming_state_and_bound():
    L = S.piezo_log(3, T=2.0, dt=2e-3)
    m = get_model("piezo_boucwen", input="u")
    ds = make_dataset(m, Log("p.csv", L["t"], {"u": L["u"], "x": L["x"]}))
    with pytest.raises(DataError) as ei:
        identify(m, ds, fixed={"M": 1.0, "n": 2.0}, x0={"theta": 5.0}, fix_x0=["theta"], starts=1)
    msg = str(ei.value)
    assert ei.value.exit_code == 2 and "theta=5" in msg and "theta(0)" in msg
    # the bound named is Lemma 1's at the nominal parameters (the model's declared expression)
    lo, hi = m.initial_bounds["theta"]
    f = ca.Function("b", [m.p], [hi])
    assert f"{float(f(m.parameters.vector({}))):.4g}" in msg


def test_log_default_held_outside_bound_is_a_rejection_and_held_sample_gets_a_note():
    m = _decay(bound=0.5)
    ds = make_dataset(m, _decay_log(x0=1.0), hold="zoh")
    res = identify(m, ds, fit_x0=False, starts=1)
    assert not res.accepted
    assert any("initial state x" in r and "held at" in r and "log:y" in r for r in res.verdict["reasons"])
    assert res.verdict["checks"]["x0_violations"]
    # the held first sample carries noise that the intervals do not include: said in the notes
    assert any("x(0) is held at the first sample of y" in n for n in res.verdict["notes"])
    # inside the bound: accepted, no violation, the note still there; the estimate is within its interval
    res2 = identify(m, make_dataset(m, _decay_log(x0=0.3), hold="zoh"), fit_x0=False, starts=1)
    assert res2.accepted, res2.verdict["reasons"]
    assert any("first sample of y" in n for n in res2.verdict["notes"])
    i = res2.names.index("a")
    assert abs(res2.value("a") - 3.0) < 4.5 * res2.std[i]
    # a fitted x(0): no note
    res3 = identify(m, make_dataset(m, _decay_log(x0=0.3), hold="zoh"), starts=1)
    assert res3.verdict["notes"] == []


def test_bad_start_practical_only_fits_and_decides_at_the_estimate():
    # the reviewer's start on an independent piezo log: flagged practical at the start point only
    L = S.piezo_log(2, T=6.0, dt=2e-3)
    m = get_model("piezo_boucwen", input="u")
    ds = make_dataset(m, Log("p.csv", L["t"], {"u": L["u"], "x": L["x"]}))
    start = {"beta": 20.0, "chi": -15.0, "mu2": 0.1, "D": 1.0}
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0}, start=start, starts=1)
    ident = res.identifiability
    assert ident["checked_at"] == "estimate" and ident["start_point"]["unidentifiable"]
    assert "practical" in ident["start_point"]["kinds"] and not ident["unidentifiable"]
    assert res.accepted, res.verdict["reasons"]
    for n in ("beta", "chi", "mu2", "D"):
        i = res.names.index(n)
        assert math.isfinite(res.std[i]) and abs(res.value(n) - S.PIEZO_TRUE[n]) < 4.5 * res.std[i], n


def test_practical_problem_that_remains_at_the_estimate_is_exit_3_saying_so():
    m = _decay(eps_b=1e-2)  # singular value of b ~0.1 (< 1: practical, > 1e-7 of the largest: not structural)
    ds = make_dataset(m, _decay_log(x0=0.2), hold="zoh")
    with pytest.raises(UnidentifiableError) as ei:
        identify(m, ds, starts=1)
    assert ei.value.exit_code == 3 and "checked at the estimate" in str(ei.value) and "b" in ei.value.combinations[0]


def test_structural_direction_at_the_start_is_refused_before_fitting():
    m = _decay(eps_b=0.0)  # b does not enter the outputs at all
    ds = make_dataset(m, _decay_log(x0=0.2), hold="zoh")
    with pytest.raises(UnidentifiableError) as ei:
        identify(m, ds, starts=1)
    assert "checked at the start point" in str(ei.value) and "structural" in str(ei.value)


def test_strongly_correlated_residuals_are_warned_not_silent():
    m = _decay()
    ds = make_dataset(m, _decay_log(x0=0.2, disturbance=0.4, n=3000), hold="zoh")
    res = identify(m, ds, starts=1)
    pv = res.residuals["datasets"][0]["outputs"]["y"]["whiteness"]["p_value"]
    lf = res.verdict["checks"]["lack_of_fit"]["decay.csv"]["y"]
    assert pv < 1e-6 and lf["passed"]  # the lack-of-fit test alone lets it through
    assert len(res.verdict["warnings"]) == 1
    w = res.verdict["warnings"][0]
    assert "Ljung-Box p =" in w and "HAC sandwich covariance" in w and "residuals of y" in w  # issue 20
    assert res.info["covariance_method"]["method"].startswith("sandwich")
    assert "warnings" in res.to_json()["verdict"]
    # white noise, correct model: no warning
    ok = identify(m, make_dataset(m, _decay_log(x0=0.2, n=3000), hold="zoh"), starts=1)
    assert ok.accepted and ok.verdict["warnings"] == []


def test_non_finite_start_point_is_bad_input_naming_the_values():
    b = ModelBuilder("nan9")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 1.5, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=10.0)
    b.ode("x", -ca.sqrt(a - 1.0) * x + k * u)
    b.output("y", x)
    m = b.build()
    ds = make_dataset(m, _decay_log(x0=0.2), hold="zoh")
    with pytest.raises(DataError) as ei:
        identify(m, ds, start={"a": 0.5}, starts=1)
    msg = str(ei.value)
    assert ei.value.exit_code == 2 and "a=0.5" in msg and "k=1" in msg and "not finite" in msg
