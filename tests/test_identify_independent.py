"""Identification on logs idkit did not make (plain-scipy simulators in tests/independent_sims.py).

The logs start away from the models' defaults; the truth of every number is
known from the independent simulator.  Checked: initial states from the log
and their intervals, parameter recovery within the intervals, the verdict
(lack of fit, declared constraints, non-finite steps), several logs in one
fit, the zero-order-hold refusal.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import independent_sims as S
from idkit.errors import DataError
from idkit.identification.estimator import identify, make_dataset
from idkit.identification.initial import measured_states
from idkit.identification.lm import covariance
from idkit.identification.logs import Log
from idkit.model import ModelBuilder
from idkit.models import get_model

FREE6 = ["D", "F", "mu1", "mu2", "beta", "chi"]


@pytest.fixture(scope="module")
def piezo_log():
    return S.piezo_log(3, T=6.0, dt=2e-3)


def _piezo(L, name="piezo.csv"):
    m = get_model("piezo_boucwen", input="u")
    return m, make_dataset(m, Log(name, L["t"], {"u": L["u"], "x": L["x"]}))


def test_measured_states_are_found_from_the_output_expressions():
    assert measured_states(get_model("piezo_boucwen", input="u")) == {"x1": "x"}
    assert measured_states(get_model("ehs_pump", form="physical")) == {"x1": "x", "x2": "v", "p1": "P1", "p2": "P2"}
    assert measured_states(get_model("ehs_pump", form="control")) == {"x1": "x", "x2": "v"}


def test_piezo_independent_log_initial_state_and_parameters(piezo_log):
    L = piezo_log
    m, ds = _piezo(L)
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0}, starts=1)
    assert res.solver["status"] == "converged" and res.accepted, res.verdict["reasons"]
    st = res.initial_states[0]["states"]
    # unmeasured states start from a fit on the log's first samples (not the model default)
    assert st["x1"]["source"] == "log:x" and st["theta"]["source"].startswith("fit on the first")
    # the log starts 1.3 s into the experiment: x0 is far from the default (zeros)
    assert abs(L["state0"][0]) > 20 * 5e-3
    for i, s in enumerate(("x1", "x2", "theta")):
        e = st[s]
        assert e["ci95"] is not None and e["ci95"][0] <= L["state0"][i] <= e["ci95"][1], (s, e, L["state0"][i])
    # theta(0) inside Lemma 1's bound at the estimate, and the bound is the declared one
    bound = (1.0 / (res.value("beta") + res.value("chi"))) ** 0.5
    assert abs(st["theta"]["value"]) <= bound + 1e-12
    assert st["theta"]["bounds"][1] == pytest.approx(bound, rel=1e-9)
    for n in FREE6:
        k = res.names.index(n)
        assert abs(res.values[k] - S.PIEZO_TRUE[n]) < 4 * res.std[k], (n, res.values[k], res.std[k])
    # residual analysis: white residual, no correlation with the input, fit % near 100
    ana = res.residuals["datasets"][0]["outputs"]["x"]
    assert ana["fit_percent"] > 95 and ana["whiteness"]["p_value"] > 1e-3
    assert res.residuals["parameter_correlation"]["names"][:6] == FREE6
    assert math.isfinite(res.residuals["aic"]) and res.residuals["fpe"][0] > 0


def test_wrong_model_is_rejected_for_lack_of_fit(piezo_log):
    m, ds = _piezo(piezo_log)
    # beta held far from the truth: the best fit cannot reach the noise level
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0, "beta": 0.2}, starts=1)
    assert res.solver["status"] == "rejected" and not res.accepted
    assert any("lack of fit in x" in r for r in res.verdict["reasons"])
    lof = res.verdict["checks"]["lack_of_fit"]["piezo.csv"]["x"]
    assert lof["rms_over_noise"] > lof["limit"] and not lof["passed"]
    # the hysteresis parameters partly compensate a wrong beta: the excess is modest, which is why the
    # tolerance is tied to the scatter of the noise estimate (5/sqrt(N)) and not a fixed 20 %


def test_declared_constraint_breaks_the_verdict():
    # a log whose hysteresis has chi > beta (breaks eq. 3's beta > |chi|): the fit finds it and is rejected
    L = S.piezo_log(5, T=6.0, dt=2e-3, params={"beta": 0.5, "chi": 0.8})
    m, ds = _piezo(L)
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0}, start={"beta": 0.6, "chi": 0.7}, starts=1)
    c = res.verdict["checks"]["constraints"]["beta_gt_abs_chi"]
    assert c["margin"] == pytest.approx(res.value("beta") - abs(res.value("chi")))
    assert c["margin"] < 0 and not res.accepted
    assert any("beta_gt_abs_chi" in r for r in res.verdict["reasons"])


def test_user_x0_and_fixed_states(piezo_log):
    L = piezo_log
    m, ds = _piezo(L)
    x0 = {"x1": float(L["state0"][0]), "x2": float(L["state0"][1]), "theta": float(L["state0"][2])}
    res = identify(m, ds, fixed={"M": 1.0, "n": 2.0}, x0=x0, fix_x0=["x2", "theta"], starts=1)
    st = res.initial_states[0]["states"]
    assert st["x2"]["fixed"] and st["x2"]["value"] == x0["x2"] and st["x2"]["source"] == "user"
    assert not st["x1"]["fixed"] and st["x1"]["std"] > 0
    assert res.accepted
    with pytest.raises(DataError, match="no state 'zz'"):
        identify(m, ds, fixed={"M": 1.0, "n": 2.0}, x0={"zz": 1.0})
    with pytest.raises(DataError, match="--x0 x1=VALUE"):
        identify(m, ds, fixed={"M": 1.0, "n": 2.0}, start={"x1": 0.01})


def test_two_logs_with_different_columns_share_parameters():
    A = S.piezo_log(11, T=4.0, dt=2e-3, pre=0.7)
    B = S.piezo_log(12, T=4.0, dt=2e-3, pre=2.1, sigma=3e-3)
    m = get_model("piezo_boucwen", input="u", velocity_output=True)
    # log B also records a velocity column (differentiated position would not be independent: simulate it)
    vB = np.gradient(B["x_true"], B["t"]) + 1e-2 * np.random.default_rng(1).standard_normal(B["t"].size)
    dA = make_dataset(m, Log("a.csv", A["t"], {"u": A["u"], "x": A["x"]}))
    dB = make_dataset(m, Log("b.csv", B["t"], {"u": B["u"], "x": B["x"], "v": vB}))
    res = identify(m, [dA, dB], fixed={"M": 1.0, "n": 2.0}, starts=1)
    assert len(res.initial_states) == 2 and res.info["data_files"] == ["a.csv", "b.csv"]
    for row, L in zip(res.initial_states, (A, B)):
        e = row["states"]["x1"]
        assert e["ci95"][0] <= L["state0"][0] <= e["ci95"][1]
    assert set(res.fit["per_log"][1]["rmse"]) == {"x", "v"} and set(res.fit["per_log"][0]["rmse"]) == {"x"}
    for n in FREE6:
        k = res.names.index(n)
        assert abs(res.values[k] - S.PIEZO_TRUE[n]) < 4.5 * res.std[k], n
    # the joint fit is tighter than either log alone
    alone = identify(m, dA, fixed={"M": 1.0, "n": 2.0}, starts=1)
    assert res.std[res.names.index("beta")] < alone.std[alone.names.index("beta")]


def test_zoh_refused_for_input_rate_driven_model(piezo_log):
    m = get_model("piezo_boucwen", input="u")
    L = piezo_log
    with pytest.raises(DataError, match="input rate"):
        make_dataset(m, Log("p.csv", L["t"], {"u": L["u"], "x": L["x"]}), hold="zoh")


def _ehs_check(E, res):
    assert res.accepted, res.verdict["reasons"]
    st = res.initial_states[0]["states"]
    assert st["x1"]["source"] == "log:x" and abs(st["x1"]["value"] - 0.01) < 5e-6
    assert st["p1"]["ci95"][0] <= 2e5 <= st["p1"]["ci95"][1]
    tr = E["params"]
    for n in res.free:
        k = res.names.index(n)
        assert abs(res.values[k] - tr[n]) < 4 * res.std[k], (n, res.values[k], tr[n], res.std[k])


def test_ehs_independent_log_from_rest_off_default_four_free():
    """6 s from rest at x = 0.01 m, precharged chambers; M, b23, D1, beta_e free (others at the truth)."""
    E = S.ehs_log(2, T=6.0)
    m = get_model("ehs_pump", form="physical")
    ds = make_dataset(m, Log("ehs.csv", E["t"], {k: E[k] for k in ("u", "x", "v", "P1", "P2")}))
    free = ["M", "b23", "D1", "beta_e"]
    fixed = {k: v for k, v in E["params"].items() if k not in free}
    res = identify(m, ds, free=free, fixed=fixed, starts=1)
    _ehs_check(E, res)


@pytest.mark.slow
def test_ehs_independent_log_from_rest_off_default():
    E = S.ehs_log(2, T=12.0)
    m = get_model("ehs_pump", form="physical")
    ds = make_dataset(m, Log("ehs.csv", E["t"], {k: E[k] for k in ("u", "x", "v", "P1", "P2")}))
    res = identify(m, ds, starts=1)
    _ehs_check(E, res)


def _nan_model():
    """dx/dt = -a x + k u + 0 * sqrt(a - 2): not finite for a < 2; output clipped by fmin/fmax."""
    b = ModelBuilder("nan_decay")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 2.05, lower=0.1, upper=10.0)
    k = b.parameter("k", 1.0, lower=0.1, upper=10.0)
    b.ode("x", -a * x + k * u + 0.0 * ca.sqrt(a - 2.0))
    b.output("y", ca.fmin(ca.fmax(x, -10.0), 10.0))
    return b.build()


def test_non_finite_steps_are_rejected_never_accepted():
    m = _nan_model()
    t = np.arange(600) * 0.01
    u = np.sin(2 * np.pi * 0.3 * t) + np.sign(np.sin(2 * np.pi * 0.11 * t))
    # exact solution of x' = -3 x + 1.5 u with u linear between samples would do; use a fine RK45 instead
    from scipy.integrate import solve_ivp

    uf = lambda s: np.interp(s, t, u)  # noqa: E731
    sol = solve_ivp(lambda s, x: -3.0 * x + 1.5 * uf(s), (0, t[-1]), [0.0], t_eval=t, rtol=1e-10, atol=1e-12,
                    max_step=0.005)
    y = sol.y[0] + 1e-3 * np.random.default_rng(0).standard_normal(t.size)
    ds = make_dataset(m, Log("nan.csv", t, {"u": u, "y": y}), hold="foh")
    res = identify(m, ds, start={"a": 2.05, "k": 1.0}, fit_x0=False, starts=1)
    assert np.all(np.isfinite(res.values)) and np.all(np.isfinite(res.std[:2]))
    assert abs(res.value("a") - 3.0) < 5 * res.std[0] and abs(res.value("k") - 1.5) < 5 * res.std[1]


def test_covariance_of_a_non_finite_jacobian_is_infinite_not_an_exception():
    J = np.ones((10, 3))
    J[4, 1] = np.nan
    cov, und = covariance(J, 1.0, np.zeros(3, dtype=bool))
    assert np.all(und) and np.all(np.isinf(np.diag(cov)))


def test_pipeline_identify_stage_takes_x0_options(tmp_path):
    from pathlib import Path

    from idkit.pipeline import load_pipeline

    src = Path(__file__).resolve().parents[1] / "design" / "pipeline_ehs.toml"
    p = tmp_path / "pipeline.toml"
    p.write_text(src.read_text().replace("max_iter = 50", 'max_iter = 50\nx0 = { x1 = 0.01 }\nfix_x0 = ["x2"]', 1))
    cfg = load_pipeline(p)
    assert cfg.identify.x0 == {"x1": 0.01} and tuple(cfg.identify.fix_x0) == ("x2",)


def test_zoh_allowed_when_the_model_does_not_read_the_input_rate():
    E = S.ehs_log(4, T=1.0)
    cols = {k: E[k] for k in ("u", "x", "v", "P1", "P2")}
    with pytest.raises(DataError, match="input rate"):
        make_dataset(get_model("ehs_pump"), Log("e.csv", E["t"], cols), hold="zoh")
    ds = make_dataset(get_model("ehs_pump", input_rate=False), Log("e.csv", E["t"], cols), hold="zoh")
    assert ds.hold == "zoh"


def test_multistart_in_parallel_is_deterministic(piezo_log):
    m, ds = _piezo(piezo_log)
    kw = dict(fixed={"M": 1.0, "n": 2.0, "beta": 0.2}, starts=3, agree=3, workers=2, max_iter=15)
    a = identify(m, ds, **kw)  # no stop at the noise level (beta wrong): every start runs, two at a time
    b = identify(m, ds, **kw)
    assert a.solver["starts_tried"] == 3 and np.array_equal(a.values, b.values) and np.array_equal(a.x0, b.x0)
    assert [r["cost"] for r in a.verdict["multistart"]["runs"]] == [r["cost"] for r in b.verdict["multistart"]["runs"]]
