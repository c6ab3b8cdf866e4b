"""Multiple-shooting estimator on logs from an independent scipy simulator (tests/shooting_sim.py).

The logs start away from rest and the truth is 15-40 % away from the model
defaults (the start of every fit here); idkit did not make them.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from idkit.identification.estimator import identify, make_dataset
from idkit.identification.initial import resolve_initial_state
from idkit.identification.logs import Log
from idkit.identification.shooting import identify_multiple_shooting
from idkit.models import get_model

from shooting_sim import TRUE_OFF, X0_OFF, piezo_log

FREE = ["D", "F", "mu1", "mu2", "beta", "chi"]
FIXED = {"M": 1.0, "n": 2.0}
X0_B = (-0.4, 0.3, -0.35)


@pytest.fixture(scope="module")
def model():
    return get_model("piezo_boucwen", input="u")


@pytest.fixture(scope="module")
def logs(model):
    a = piezo_log(n=1500, input_seed=1, noise_seed=0, x0=X0_OFF)
    b = piezo_log(n=1500, input_seed=2, noise_seed=1, x0=X0_B)
    return [(make_dataset(model, Log(f"indep_{k}.csv", L["t"], {"u": L["u"], "x": L["x"]})), L)
            for k, L in zip("ab", (a, b))]


def test_recovers_independent_logs_jointly(logs):
    """Two logs, shared parameters, own initial states, different columns: truth inside the intervals.

    Log a has the position only, log b also a velocity column (noise 2e-2 m/s,
    another level than the position's). With independent 95 % intervals P(2
    or more of 6 parameters outside) is 3 %; every parameter and initial-state
    error must also stay within 4 standard deviations.
    """
    mv = get_model("piezo_boucwen", input="u", velocity_output=True)
    (_, La), (_, Lb) = logs
    vb = Lb["states"][:, 1] + 2e-2 * np.random.default_rng(5).standard_normal(Lb["t"].size)
    da = make_dataset(mv, Log("indep_a.csv", La["t"], {"u": La["u"], "x": La["x"]}))
    db = make_dataset(mv, Log("indep_b.csv", Lb["t"], {"u": Lb["u"], "x": Lb["x"], "v": vb}))
    res = identify_multiple_shooting(mv, [da, db], fixed=FIXED, compile=False)
    assert res.solver["status"] == "converged" and res.solver["success"], res.solver["reasons"]
    assert res.solver["max_defect"] < 1e-6 and res.solver["gn_decrement"] < 1e-8
    misses = 0
    for n in FREE:
        k = res.names.index(n)
        assert math.isfinite(res.std[k]) and res.std[k] > 0
        assert abs(res.values[k] - TRUE_OFF[n]) < 4 * res.std[k], (n, res.values[k], res.std[k])
        misses += not (res.ci_low[k] <= TRUE_OFF[n] <= res.ci_high[k])
    assert misses <= 1
    for row, (_, L) in zip(res.initial_states, logs):
        for s, truth in zip(mv.state_names, L["states"][0]):
            e = row["states"][s]
            assert e["std"] is not None and abs(e["value"] - truth) < 4 * e["std"], (s, e, truth)
    # noise level recovered (the residual is white noise of sigma 5e-3 when the fit is right)
    for f in res.fit["per_log"]:
        assert 0.9 < f["rmse"]["x"] / 5e-3 < 1.1
    assert 0.9 < res.fit["per_log"][1]["rmse"]["v"] / 2e-2 < 1.1
    assert "v" not in res.fit["per_log"][0]["rmse"]


def test_far_start_reaches_the_truth(model, logs):
    """From a start 3-10x off (chi of the wrong sign), the shooting fit still ends at the truth."""
    far = {"D": 0.5, "F": 3.0, "mu1": 0.3, "mu2": 3.0, "beta": 5.0, "chi": -1.0}
    res = identify_multiple_shooting(model, logs[0][0], fixed=FIXED, start=far, compile=False)
    assert res.solver["success"], res.solver["reasons"]
    for n in FREE:
        k = res.names.index(n)
        assert abs(res.values[k] - TRUE_OFF[n]) < 4 * res.std[k], n


def test_agrees_with_levenberg_marquardt(model, logs):
    """Same discrete model, same minimum: values within 1 % of a standard deviation, same intervals."""
    ds = logs[0][0]
    ms = identify_multiple_shooting(model, ds, fixed=FIXED, compile=False,
                                    initial_states=[resolve_initial_state(model, ds.outputs)])
    lm = identify(model, ds, fixed=FIXED, starts=1)
    assert ms.initial_states[0]["states"]["x1"]["source"] == "log:x"
    assert ms.solver["success"] and lm.solver["success"]
    for n in FREE:
        k = ms.names.index(n)
        assert abs(ms.values[k] - lm.values[k]) < 1e-2 * lm.std[k], n
        assert ms.std[k] == pytest.approx(lm.std[k], rel=1e-3), n
    np.testing.assert_allclose(ms.x0, lm.x0, atol=1e-2 * lm.initial_states[0]["states"]["theta"]["std"])


def test_early_stop_is_not_converged(model, logs):
    """An NLP stopped early, or one IPOPT calls solved at a loose tolerance, is not reported converged."""
    ds = logs[0][0]
    res = identify_multiple_shooting(model, ds, fixed=FIXED, max_iter=2, compile=False)
    assert res.solver["ipopt_status"] == "Maximum_Iterations_Exceeded"
    assert res.solver["status"] != "converged" and not res.solver["success"] and not res.accepted
    text = " ".join(res.solver["reasons"])
    assert "defects not closed" in text and "not stationary" in text
    loose = identify_multiple_shooting(model, ds, fixed=FIXED, tol=1e-2, compile=False)
    assert loose.solver["ipopt_success"]  # IPOPT's own flag says solved ...
    assert not loose.solver["success"]     # ... the independent checks do not
    assert any("defects" in r or "stationary" in r for r in loose.solver["reasons"])


@pytest.mark.slow
def test_compiled_nlp_matches_virtual_machine(model, logs):
    """The compiled (cached) NLP derivatives give the same fit as CasADi's virtual machine."""
    ds = logs[0][0]
    vm = identify_multiple_shooting(model, ds, fixed=FIXED, compile=False)
    cc = identify_multiple_shooting(model, ds, fixed=FIXED)
    if not cc.info["compile_nlp"]["compiled"]:
        pytest.skip("no C compiler")
    assert cc.solver["success"] and vm.solver["success"]
    for n in FREE:
        k = cc.names.index(n)
        assert abs(cc.values[k] - vm.values[k]) < 1e-3 * vm.std[k], n


@pytest.mark.slow
def test_coverage_on_independent_logs(model):
    """60 noise realisations of an independent-simulator log: pooled 95 % coverage, no wrong minimum.

    Every fit starts at the model defaults (15-40 % off the truth) with the
    initial state fitted.  360 parameter intervals: under correct intervals
    the pooled coverage is 95 % with a standard deviation of about 1.2 %
    (more with the correlation inside a fit), so the band 92-97.5 % of the
    issue is 2 standard deviations wide on each side.
    """
    clean = piezo_log(n=1500, input_seed=11, noise_seed=0, sigma=0.0)
    inside = total = 0
    for seed in range(60):
        x = clean["x"] + 5e-3 * np.random.default_rng(100 + seed).standard_normal(clean["x"].size)
        ds = make_dataset(model, Log(f"cov_{seed}.csv", clean["t"], {"u": clean["u"], "x": x}))
        res = identify_multiple_shooting(model, ds, fixed=FIXED)
        assert res.solver["success"], (seed, res.solver["reasons"])
        for n in FREE:
            k = res.names.index(n)
            z = (res.values[k] - TRUE_OFF[n]) / res.std[k]
            assert abs(z) < 5, (seed, n, z)  # a wrong minimum reported as converged would show here
            inside += bool(res.ci_low[k] <= TRUE_OFF[n] <= res.ci_high[k])
            total += 1
    cover = inside / total
    print(f"pooled 95 % coverage {cover:.3f} ({inside}/{total})")
    assert 0.92 <= cover <= 0.975
