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


K_UB = 1.5
G = (1.0 - np.exp(-A * T)) / A  # x = k G for u = 1, x(0) = 0


def _bounded_plant():
    b = ModelBuilder("ramp_to_bound_review9b")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", A, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=K_UB)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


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
