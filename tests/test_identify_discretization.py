"""The integration-error check at the estimate (:mod:`idkit.identification.discretization`).

Reference: the plant ``x' = -a x + k u`` under a square-wave input that
switches at the sample instants has the exact discrete solution
``x_{j+1} = e^{-a h} x_j + (1 - e^{-a h}) k u_j / a`` (no idkit code), so the
log has no integration error at all, and the only error in the fit is RK4's.
The check's predicted shift is compared with the shift a refit with twice
the substeps actually gives.
"""
from __future__ import annotations

import numpy as np
import pytest

from idkit.errors import DataError
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.model import ModelBuilder

A, K, H, N, SIGMA = 20.0, 20.0, 0.02, 1000, 1e-3


def _plant():
    b = ModelBuilder("fast_lag")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 15.0, lower=1.0, upper=100.0)
    k = b.parameter("k", 15.0, lower=1.0, upper=100.0)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def _log():
    t = np.arange(N) * H
    u = np.where((np.arange(N) // 10) % 2 == 0, 1.0, -1.0)  # period 20 samples, switches at samples
    x = np.zeros(N)
    e = np.exp(-A * H)
    for j in range(N - 1):
        x[j + 1] = e * x[j] + (1 - e) * K * u[j] / A
    y = x + SIGMA * np.random.default_rng(0).standard_normal(N)
    return Log("lag.csv", t, {"u": u, "y": y})


def _fit(sub):
    m = _plant()
    return identify(m, make_dataset(m, _log(), hold="zoh"), x0={"x": 0.0}, fit_x0=False, starts=1, substeps=sub)


def test_coarse_integration_is_warned_and_the_predicted_shift_matches_a_refit():
    coarse, fine = _fit(1), _fit(2)
    d = coarse.info["discretization"]
    assert d["substeps"] == [1] and d["checked_with"] == [2]
    assert d["max_shift_sd"] > 1.0
    assert any("integration error" in w and "--substeps 2" in w for w in coarse.verdict["warnings"])
    for n in ("a", "k"):
        i = coarse.names.index(n)
        actual = abs(fine.value(n) - coarse.value(n)) / coarse.std[i]
        assert d["shift_sd"][n] == pytest.approx(actual, rel=0.25), n


def test_fine_integration_passes_the_check_and_finds_the_truth():
    res = _fit(8)
    assert res.info["discretization"]["max_shift_sd"] < 0.2
    assert not any("integration error" in w for w in res.verdict["warnings"])
    for n, v in (("a", A), ("k", K)):
        assert abs(res.value(n) - v) < 3.5 * res.std[res.names.index(n)]


def test_bad_substeps_is_a_data_error():
    m = _plant()
    with pytest.raises(DataError, match="--substeps 0"):
        identify(m, make_dataset(m, _log(), hold="zoh"), substeps=0, starts=1)


def test_default_substeps_are_raised_until_the_estimate_stops_moving():
    res = _fit(None)
    d = res.info["discretization"]
    assert [h["substeps"] for h in d["refined_from"]][0] == [1]  # the output-size rule alone picks 1
    assert d["refined_from"][0]["max_shift_sd"] > 1.0
    assert res.info["substeps"] == d["substeps"][0] >= 4 and d["max_shift_sd"] < 0.2
    assert not any("integration error" in w for w in res.verdict["warnings"])
    assert res.accepted
