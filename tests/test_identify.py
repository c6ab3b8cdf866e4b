"""Estimator: recovery within 95 % intervals on synthetic logs, identifiability, bounds, convergence checks."""
from __future__ import annotations

import math

import numpy as np
import pytest

from idkit.identification.logs import Log
from idkit.errors import DataError, UnidentifiableError
from idkit.identification.estimator import estimate_noise, identifiability, identify, make_dataset
from idkit.model import ModelBuilder
from idkit.models import get_model
from idkit.identification.openloop import simulate

TRUE = {"D": 0.15, "F": 1.0, "mu1": 1.0, "mu2": 1.0, "beta": 1.0, "chi": 0.5}
START = {"D": 0.2, "F": 1.2, "mu1": 0.8, "mu2": 1.2, "beta": 1.3, "chi": 0.4}
FIXED = {"M": 1.0, "n": 2.0}


def _multisine(n, dt, f_hi, peak, rng):
    t = np.arange(n) * dt
    T = n * dt
    ks = np.arange(1, int(f_hi * T) + 1)
    u = np.sum(np.cos(2 * np.pi * np.outer(t, ks) / T + rng.uniform(0, 2 * np.pi, ks.size)), axis=1)
    return t, peak * u / np.max(np.abs(u))


def _piezo_log(seed, n=5000, dt=2e-3, sigma=5e-3):
    """Synthetic piezo log simulated finer (8 substeps) than the fit uses; noise of the given seed."""
    m = get_model("piezo_boucwen", input="u")
    rng = np.random.default_rng(1000 + seed)
    t, u = _multisine(n, dt, 5.0, 2.5, np.random.default_rng(7))
    y, _ = simulate(m, t, u[:, None], hold="bandlimited", substeps=8)
    x = y[:, 0] + sigma * rng.standard_normal(n)
    return m, Log("synthetic.csv", t, {"u": u, "x": x})


def _z_scores(res):
    z = []
    for n, v in TRUE.items():
        k = res.names.index(n)
        lo, hi = res.ci_low[k], res.ci_high[k]
        inside = lo <= v <= hi
        z.append((n, (res.values[k] - v) / res.std[k], inside))
    return z


def test_piezo_recovery_several_seeds():
    """Truth inside the 95 % intervals for 3 seeds x 6 parameters.

    With independent 95 % intervals, P(4 or more misses of 18) is 0.2 %; every
    error must also stay within 4 standard deviations.
    """
    misses = 0
    for seed in range(3):
        m, log = _piezo_log(seed)
        res = identify(m, make_dataset(m, log), fixed=FIXED, start=START)
        assert res.solver["status"] == "converged" and res.solver["success"]
        assert res.solver["gn_decrement"] < 1e-8
        assert res.info["hold"] == "bandlimited"
        for n, z, inside in _z_scores(res):
            assert abs(z) < 4, (seed, n, z)
            misses += not inside
        # the noise level is recovered
        assert abs(math.sqrt(res.info["s2"]) - 1) < 0.1
        assert 0.9 < res.fit["rmse"]["x"] / 5e-3 < 1.1
    assert misses <= 3


def test_piezo_unidentifiable_names_the_combination():
    m, log = _piezo_log(0, n=2000)
    with pytest.raises(UnidentifiableError) as ei:
        identify(m, make_dataset(m, log), fixed={"n": 2.0})
    assert ei.value.exit_code == 3
    assert set(ei.value.combinations[0]) == {"M", "D", "F", "mu1", "mu2"}
    assert "--fix M=" in str(ei.value)
    # the override fits anyway and reports the combination
    res = identify(m, make_dataset(m, log), fixed={"n": 2.0}, allow_unidentifiable=True, max_iter=5)
    assert {"M", "D", "F", "mu1", "mu2"} == set(res.identifiability["unidentifiable"][0])


def test_identifiability_svd_direction():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((50, 1))
    J = np.hstack([a, 2 * a, rng.standard_normal((50, 1)) * 10, rng.standard_normal((50, 1))])
    out = identifiability(J, ["p", "q", "r"], 3)
    assert out["unidentifiable"] == [["p", "q"]]
    d = out["directions"][0]
    assert abs(d["p"] / d["q"] + 2.0) < 1e-8  # J v = 0 for v ~ (2, -1, 0)
    assert out["condition_number"] > 1e7


def _decay_model(a_upper=10.0):
    b = ModelBuilder("decay")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.0, lower=0.1, upper=a_upper, scale="log")
    k = b.parameter("k", 1.0, lower=-10, upper=10)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def test_bounds_respected_and_start_checked():
    m = _decay_model()
    t = np.arange(400) * 0.01
    u = np.sign(np.sin(2 * np.pi * 0.5 * t))
    y, _ = simulate(m, t, u[:, None], hold="zoh", params={"a": 3.0, "k": 1.5}, substeps=4)
    log = Log("decay.csv", t, {"u": u, "y": y[:, 0] + 1e-3 * np.random.default_rng(0).standard_normal(t.size)})
    res = identify(m, make_dataset(m, log, hold="zoh"), fit_x0=False)
    assert abs(res.value("a") - 3.0) < 4 * res.std[0] and abs(res.value("k") - 1.5) < 4 * res.std[1]
    mb = _decay_model(a_upper=2.5)  # truth outside the box: the estimate stops at the bound
    res = identify(mb, make_dataset(mb, log, hold="zoh"), fit_x0=False)
    assert res.value("a") <= 2.5 + 1e-12 and res.value("a") > 2.49
    with pytest.raises(DataError, match="outside its bounds"):
        identify(m, make_dataset(m, log, hold="zoh"), start={"a": 50.0})
    with pytest.raises(DataError, match="unknown parameter"):
        identify(m, make_dataset(m, log, hold="zoh"), fixed={"zz": 1.0})


def test_noise_estimate():
    t = np.linspace(0, 10, 5000)
    y = np.sin(t) + 0.01 * np.random.default_rng(1).standard_normal(t.size)
    assert abs(estimate_noise(y) / 0.01 - 1) < 0.1


@pytest.mark.slow
def test_coverage_study():
    """Interval coverage over 60 noise seeds (prints the figures; expect about 95 %)."""
    inside = {n: 0 for n in TRUE}
    nseed = 60
    for seed in range(nseed):
        m, log = _piezo_log(seed)
        res = identify(m, make_dataset(m, log), fixed=FIXED, start=START)
        assert res.solver["success"]
        for n, _, ok in _z_scores(res):
            inside[n] += ok
    cov = {n: v / nseed for n, v in inside.items()}
    total = sum(inside.values()) / (nseed * len(TRUE))
    print(f"\ncoverage of 95 % intervals over {nseed} seeds: " + ", ".join(f"{n} {c:.0%}" for n, c in cov.items())
          + f"; all {total:.1%}")
    assert 0.89 <= total <= 0.99


def test_covariance_in_physical_units_matches_std():
    m, log = _piezo_log(1)
    res = identify(m, make_dataset(m, log), fixed=FIXED, start=START)
    cov = res.to_json()["covariance"]
    assert cov is not None and cov["names"] == res.free
    C = np.array(cov["matrix"])
    assert np.allclose(C, C.T) and np.all(np.linalg.eigvalsh(C) > 0)
    for i, n in enumerate(cov["names"]):
        sd = res.std[res.names.index(n)]
        assert abs(math.sqrt(C[i, i]) - sd) <= 1e-9 * sd
