"""Intervals that survive correlated residuals (issue 20): the HAC sandwich covariance and the verdict.

References: the long-run variance of an AR(1) mean (closed form), the known
truth of logs made from the exact sampled response of a first-order plant
with AR(1) measurement noise (not simulated by idkit), and, in the slow case,
piezo logs of the independent scipy simulator (tests/independent_sims.py)
with coloured noise added.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.identification.robust import andrews_bandwidth, hac_middle, sandwich
from test_identify_usability import _exact, _model

DT = 0.01
A, K, X0 = 3.0, 1.5, 0.4


def _ar1(rng: np.random.Generator, n: int, rho: float, sd: float) -> np.ndarray:
    w = sd * rng.standard_normal(n)
    e = np.empty(n)
    e[0] = w[0] / math.sqrt(1 - rho**2)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + w[i]
    return e


def _coloured_log(seed: int, n: int, rho: float):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    u = np.repeat(rng.choice([-1.0, 1.0], n // 20 + 1), 20)[:n]
    y = _exact(A, K, X0, u) + _ar1(rng, n, rho, 2e-3)
    return Log(f"coloured{seed}.csv", t, {"u": u, "y": y})


def _fit(log: Log, **kw):
    m = _model()
    return identify(m, make_dataset(m, log, hold="zoh"), starts=1, substeps=4, **kw)


def test_hac_of_an_ar1_mean_matches_its_long_run_variance():
    """Mean of AR(1) data: var(mean) = sigma_w^2 / ((1 - rho)^2 N); the sandwich of the regression on 1 gives it."""
    rho, n = 0.6, 40000
    e = _ar1(np.random.default_rng(0), n, rho, 1.0)
    J = -np.ones((n, 1))  # residual y - b, its derivative in b
    r = e - e.mean()
    cov, rec = sandwich(J, r, [(1, n)], np.array([[1.0 / n]]), np.array([True]))
    expected = 1.0 / ((1 - rho) ** 2 * n)
    assert cov[0, 0] == pytest.approx(expected, rel=0.15)
    assert "VAR(1)" in rec["prewhitening"] and rec["bandwidth"][0] >= 0
    # without prewhitening the data-chosen bandwidth grows with the correlation, and Newey-West alone is close too
    g = (J * r[:, None])
    L = andrews_bandwidth(g)
    assert L > 5
    assert hac_middle(g, L)[0, 0] / n**2 == pytest.approx(expected, rel=0.25)
    # white scores: a small bandwidth and the plain outer product
    g = np.random.default_rng(1).standard_normal((4000, 2))
    assert andrews_bandwidth(g) <= 4
    np.testing.assert_allclose(hac_middle(g, 0), g.T @ g)


def test_coloured_noise_intervals_cover_and_white_keeps_gauss_newton():
    """AR(1) noise (rho 0.8): the sandwich intervals cover the truth, the Gauss-Newton ones would not."""
    hits = gn_hits = total = 0
    for seed in range(16):
        res = _fit(_coloured_log(seed, 1500, 0.8))
        cm = res.info["covariance_method"]
        assert cm["method"].startswith("sandwich") and "not white" in cm["reason"]
        assert res.covariance["method"] == cm["method"]
        for name, truth in (("a", A), ("k", K)):
            k = res.names.index(name)
            z = abs(res.values[k] - truth) / res.std[k]
            hits += z <= 1.96
            gn_hits += z * cm["sd_ratio_to_gauss_newton"][name] <= 1.96
            total += 1
            # the stored covariance is the one the intervals come from
            j = res.covariance["names"].index(name)
            assert math.sqrt(res.covariance["matrix"][j][j]) == pytest.approx(res.std[k], rel=1e-9)
    assert hits / total >= 0.85, (hits, total)
    assert gn_hits / total <= 0.75, (gn_hits, total)  # what white-noise intervals would have claimed
    white = _fit(Log("white.csv", np.arange(1500) * DT,
                     {"u": (u := np.repeat(np.random.default_rng(3).choice([-1.0, 1.0], 75), 20)),
                      "y": _exact(A, K, X0, u) + 2e-3 * np.random.default_rng(4).standard_normal(1500)}))
    assert white.accepted and white.info["covariance_method"]["method"] == "gauss-newton"


def test_two_halves_of_a_coloured_log_agree():
    """The halves of one log give estimates consistent within their (sandwich) intervals, as white-noise ones do not."""
    agree = gn_agree = 0
    seeds = range(12)
    for seed in seeds:
        log = _coloured_log(100 + seed, 3000, 0.8)
        halves = [Log(log.path, log.time[s], {c: v[s] for c, v in log.columns.items()})
                  for s in (slice(0, 1500), slice(1500, 3000))]
        r1, r2 = (_fit(h) for h in halves)
        ok = gn_ok = True
        for name in ("a", "k"):
            k = r1.names.index(name)
            d = abs(r1.values[k] - r2.values[k])
            ok &= d <= 1.96 * math.hypot(r1.std[k], r2.std[k])
            g1, g2 = (r.std[k] / r.info["covariance_method"]["sd_ratio_to_gauss_newton"][name] for r in (r1, r2))
            gn_ok &= d <= 1.96 * math.hypot(g1, g2)
        agree += ok
        gn_agree += gn_ok
    assert agree >= 8, (agree, gn_agree)  # both parameters agree: about 90 % of pairs for exact intervals
    assert gn_agree < agree


def test_given_noise_with_correlated_residuals_is_rejected_naming_the_test():
    log = _coloured_log(7, 1500, 0.95)
    res = _fit(log, noise={"y": 0.01})  # a level generous enough that the lack-of-fit test passes
    lf = res.verdict["checks"]["lack_of_fit"][log.path]["y"]
    assert lf["passed"]
    assert not res.accepted and res.solver["status"] == "rejected"
    assert any(r.startswith("whiteness test failed for y") and "--noise y=0.01" in r for r in res.verdict["reasons"])
    assert res.verdict["checks"]["whiteness_with_given_noise"]["passed"] is False
    # the same stated level on white residuals passes
    t = np.arange(1500) * DT
    u = np.repeat(np.random.default_rng(8).choice([-1.0, 1.0], 75), 20)
    ok = _fit(Log("w.csv", t, {"u": u, "y": _exact(A, K, X0, u) + 0.01 * np.random.default_rng(9).standard_normal(1500)}),
              noise={"y": 0.01})
    assert ok.accepted, ok.verdict["reasons"]


@pytest.mark.slow
def test_piezo_coloured_noise_coverage_independent_simulator():
    """Piezo logs from the scipy simulator with AR(1) noise: the sandwich intervals cover about 95 %."""
    from independent_sims import PIEZO_TRUE, piezo_log

    from idkit.models import get_model

    m = get_model("piezo_boucwen", input="u")
    fixed = {"M": 1.0, "n": 2.0}
    hits = total = 0
    for seed in range(10):
        d = piezo_log(seed, T=5.0, dt=1e-3, sigma=0.0)
        x = d["x_true"] + _ar1(np.random.default_rng(500 + seed), d["t"].size, 0.8, 3e-3)
        res = identify(m, make_dataset(m, Log("p.csv", d["t"], {"u": d["u"], "x": x})), fixed=fixed, workers=1)
        for n in res.free:
            k = res.names.index(n)
            hits += abs(res.values[k] - PIEZO_TRUE[n]) <= 1.96 * res.std[k]
            total += 1
    assert hits / total >= 0.85, (hits, total)
