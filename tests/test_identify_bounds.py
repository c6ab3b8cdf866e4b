"""A parameter that ends on its declared bound, and LM steps that cross a bound.

References are closed forms: the plant ``x' = -a x + k u``, ``x(0) = 0``,
``u = 1`` has ``x(t) = k/a (1 - exp(-a t))``, linear in ``k``, so the
unconstrained least-squares estimate of ``k`` and its standard deviation are
ordinary least squares (no idkit code); a truth on the bound is refused only
when that estimate is more than 4 sd beyond it, and the bounded linear steps are
checked against :func:`scipy.optimize.lsq_linear`.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from idkit.identification.estimator import identify, make_dataset
from idkit.identification.lm import _bounded_step, _svd_parts, colscale
from idkit.identification.logs import Log
from idkit.model import ModelBuilder

A, K_UB, SIGMA, N, DT = 3.0, 1.5, 1e-3, 1500, 0.01
T = np.arange(N) * DT
G = (1.0 - np.exp(-A * T)) / A  # x = k G


def _plant():
    b = ModelBuilder("ramp_to_bound")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", A, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=K_UB)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def _noise(seed):
    return SIGMA * np.random.default_rng(seed).standard_normal(N)


def _ols(y):
    """Unconstrained estimate of k, and its standard deviation with s^2 from the residual at the bound."""
    k_hat = float(G @ y / (G @ G))
    e_bound = y - K_UB * G
    s2 = float(e_bound @ e_bound) / (N - 1)
    return k_hat, math.sqrt(s2 / float(G @ G))


def _fit(y):
    m = _plant()
    ds = make_dataset(m, Log("ramp.csv", T, {"u": np.ones(N), "y": y}), hold="zoh")
    return identify(m, ds, fixed={"a": A}, x0={"x": 0.0}, fit_x0=False, starts=1)


def _seed_with(cond, k_true):
    for seed in range(200):
        k_hat, sd = _ols(k_true * G + _noise(seed))
        if cond(k_hat, sd):
            return seed
    raise AssertionError("no seed found")


def test_estimate_on_its_bound_gets_the_cut_interval_of_the_unconstrained_estimate():
    k_true = K_UB - 2e-5  # just inside the bound (about 0.3 sd)
    seed = _seed_with(lambda kh, sd: K_UB < kh < K_UB + 1.5 * sd, k_true)
    y = k_true * G + _noise(seed)
    k_hat, sd = _ols(y)
    res = _fit(y)
    i = res.names.index("k")
    assert res.accepted, res.verdict["reasons"]
    assert res.value("k") == pytest.approx(K_UB, abs=1e-12)
    assert res.std[i] == pytest.approx(sd, rel=1e-3)
    z = 1.959963984540054
    assert res.ci_low[i] == pytest.approx(K_UB - z * sd, abs=1e-3 * sd)  # the bound - 1.96 sd ...
    assert res.ci_high[i] == pytest.approx(K_UB, abs=1e-12)  # ... cut at the bound
    assert res.ci_low[i] <= k_true <= res.ci_high[i]
    assert any("k is on its upper bound" in n for n in res.verdict["notes"])


def test_data_far_beyond_the_bound_are_a_rejection_naming_the_parameter():
    k_true = K_UB * 1.01  # the plant's k is outside the declared range: about 100 sd beyond the bound
    y = k_true * G + _noise(1)
    k_hat, sd = _ols(y)
    assert k_hat - 4.0 * sd > K_UB
    res = _fit(y)
    assert not res.accepted
    msg = "; ".join(res.verdict["reasons"])
    assert "beyond a declared bound" in msg and "k (on its upper bound 1.5" in msg
    m_ = re.search(r"unconstrained estimate ([-0-9.e+]+) is ([-0-9.e+]+) of its standard deviations", msg)
    assert float(m_.group(1)) == pytest.approx(k_hat, rel=1e-5)  # the unconstrained estimate is quoted
    assert float(m_.group(2)) == pytest.approx((k_hat - K_UB) / sd, rel=1e-2)  # and how far beyond, in sd


def test_truth_a_few_sd_beyond_the_bound_is_accepted_below_four_and_refused_above():
    sd0 = SIGMA / math.sqrt(float(G @ G))
    for k_true, lo_z, hi_z, accepted in ((K_UB, 2.5, 3.5, True), (K_UB + 5.2 * sd0, 4.5, 6.0, False)):
        seed = _seed_with(lambda kh, sd: lo_z < (kh - K_UB) / sd < hi_z, k_true)
        res = _fit(k_true * G + _noise(seed))
        assert res.accepted is accepted, (lo_z, res.verdict["reasons"])
    i = res.names.index("k")
    assert math.isnan(res.ci_low[i]) and math.isnan(res.ci_high[i])


@pytest.mark.parametrize("seed", range(5))
def test_bounded_step_matches_lsq_linear_when_one_variable_crosses(seed):
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((60, 4)) @ np.diag([1.0, 3.0, 0.1, 10.0])
    r = rng.standard_normal(60)
    theta = np.zeros(4)
    full = -np.linalg.lstsq(J, r, rcond=None)[0]
    j = int(np.argmax(np.abs(full)))  # put a bound halfway along the largest component of the free step
    lb, ub = np.full(4, -np.inf), np.full(4, np.inf)
    if full[j] > 0:
        ub[j] = 0.5 * full[j]
    else:
        lb[j] = 0.5 * full[j]
    d = colscale(J)
    fr = np.ones(4, dtype=bool)
    step = _bounded_step(J / d, r, theta, d, fr, 0.0, lb, ub, _svd_parts(J / d, r))
    ref = lsq_linear(J, -r, bounds=(lb, ub), tol=1e-12, method="bvls")
    assert np.all(step >= lb - 1e-12) and np.all(step <= ub + 1e-12)
    if np.all(ref.active_mask[np.arange(4) != j] == 0):  # the reference's active set is {j}: same answer
        np.testing.assert_allclose(step, ref.x, rtol=1e-8, atol=1e-10)
    assert float(np.sum((J @ step + r) ** 2)) <= float(np.sum((J @ np.clip(full, lb, ub) + r) ** 2)) + 1e-12
