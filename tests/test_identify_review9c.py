"""Hostile review 9c: regression tests from /tmp/rev9c's findings.

References are exact discretisations (closed forms), not idkit's simulator: the fast lag
``x' = a (k u - x)`` under a zero-order-hold input has ``x[i+1] = e x[i] + k (1 - e) u[i]``,
``e = exp(-a h)``.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from idkit import api
from idkit.errors import DataError
from idkit.jsonio import to_jsonable
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.logs import Log
from idkit.model import ModelBuilder

A, K, H, N = 200.0, 2.0, 0.01, 1200  # a h = 2: RK4 at one substep is far from exact


def _plant():
    b = ModelBuilder("fast_lag_review9c")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 150.0, lower=1.0, upper=1000.0, scale="log")
    k = b.parameter("k", 1.0, lower=0.1, upper=10.0)
    b.ode("x", a * (k * u - x))
    b.output("y", x)
    return b.build()


def _exact(a, k, u):
    e = np.exp(-a * H)
    x = np.zeros(u.size)
    for i in range(u.size - 1):
        x[i + 1] = e * x[i] + k * (1.0 - e) * u[i]
    return x


def _log(name, seed, sigma):
    r = np.random.default_rng(seed)
    u = np.repeat(r.uniform(-1.0, 1.0, N // 10 + 1), 10)[:N]
    y = _exact(A, K, u) + sigma * r.standard_normal(N)
    return Log(name, np.arange(N) * H, {"u": u, "y": y})


def test_predict_uses_the_substeps_identify_needed(tmp_path):
    """``predict`` on a result fitted with 32 substeps simulates with as many (or more).

    Found: ``api.predict`` / ``idkit predict`` re-chose the substeps by the output-size rule
    (4 here) and ignored ``info.discretization.substeps`` of the result: on /tmp/rev9c's
    stiff low-noise log (identify refined 4 -> 32 substeps) the prediction RMSE was 1.1e-4,
    1100 times the noise 1e-7 (pred_low.json ``substeps: 4``), although the exact
    discretisation at the estimate fits at the noise level.
    """
    sigma = 1e-7
    m = _plant()
    fit = identify(m, make_dataset(m, _log("fit.csv", 1, sigma), hold="zoh"), x0={"x": 0.0}, fit_x0=False,
                   substeps=32, starts=1)
    path = tmp_path / "result.json"
    path.write_text(json.dumps(to_jsonable(fit.to_json()), allow_nan=False))
    val = _log("val.csv", 2, sigma)
    a, k = (fit.value("a"), fit.value("k"))
    ref = float(np.sqrt(np.mean((val.columns["y"] - _exact(a, k, val.columns["u"])) ** 2)))
    assert ref < 3 * sigma, f"reference: the exact discretisation at the estimate misses by {ref:.3g}"
    pred = api.predict(m, str(path), val, hold="zoh", fit_x0=False)
    assert pred.rmse["y"] < 3 * max(ref, sigma), (
        f"predict RMSE {pred.rmse['y']:.3g} against {ref:.3g} of the exact discretisation at the same "
        f"parameters: predict integrates more coarsely than the fit needed")


def test_same_samples_with_shifted_time_stamps_are_one_experiment():
    """The same samples exported with a time offset (absolute vs relative time) are one experiment.

    Found: ``--data osc.csv --data osc_shift.csv`` (t + 100 s, every other byte identical) was
    fitted as two experiments, every std exactly sqrt(2) narrower (k: 0.000806 -> 0.00057),
    the case the duplicate check exists for.  The plant here does not depend on ``t``
    (``ModelBuilder.t``), so the offset cannot make the two logs different experiments.
    """
    m = _plant()
    one = _log("run.csv", 3, 1e-2)
    shifted = Log("run_abs_time.csv", one.time + 100.0, dict(one.columns))
    dss = [make_dataset(m, lg, hold="zoh") for lg in (one, shifted)]
    with pytest.raises(DataError):
        identify(m, dss, x0={"x": 0.0}, fit_x0=False, substeps=8, starts=1)


def test_auto_substeps_refine_the_log_that_needs_it():
    """With default substeps, a log still coarse when another log is at the cap is refined too.

    Found: logs picked ``[32, 4]`` substeps (a coarsely sampled log and a finely sampled
    low-noise one, /tmp/rev9c/multi2.json); doubling the second moves ``a`` by 4.3 sd, but the
    refinement loop stops once the *largest* count reaches 32, and the warning advises
    ``--substeps 64`` from log 1's count.  The estimate was 126 (true) sd from the truth
    (a = 200.003 against 200; ``--substeps 64``: 2.3 sd).
    """
    m = _plant()

    def log(name, seed, h, n, sigma):
        r = np.random.default_rng(seed)
        u = np.repeat(r.uniform(-1.0, 1.0, n // 10 + 1), 10)[:n]
        e = np.exp(-A * h)
        x = np.zeros(n)
        for i in range(n - 1):
            x[i + 1] = e * x[i] + K * (1.0 - e) * u[i]
        return make_dataset(m, Log(name, np.arange(n) * h, {"u": u, "y": x + sigma * r.standard_normal(n)}),
                            hold="zoh")

    dss = [log("coarse.csv", 5, 0.3, 300, 1e-2), log("fine.csv", 6, H, 2000, 1e-6)]
    fit = identify(m, dss, x0={"x": 0.0}, fit_x0=False, start={"a": A}, starts=1)
    disc = fit.info["discretization"]
    assert disc["max_shift_sd"] <= 0.2 or min(disc["substeps"]) >= 32, (
        f"substeps {disc['substeps']}: doubling them moves {disc['worst']} by {disc['max_shift_sd']:.3g} sd, "
        f"but the log below the cap was not refined")
