"""The closed-loop runner against independent references."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.polynomial import polynomial as npoly
from scipy.integrate import solve_ivp

from idkit.simulation.closedloop import assemble
from idkit.controller import ControllerBuilder
from idkit.design import read_toml
from idkit.errors import DesignError, ModelError
from idkit.model import ModelBuilder
from idkit.references import ReferenceSpec
from idkit.scenario import Run, design_from_data
from idkit.scenarios import sun2018
from idkit.simulation.runner import simulate_run, simulate_samples


def _delay_plant(tau, a=-1.0, tau_min=None, tau_max=None):
    b = ModelBuilder("dde")
    x = b.state("x", initial=1.0)
    b.input("u")
    xd = b.delayed("x", tau, name="xd", tau_min=tau_min, tau_max=tau_max)
    b.ode("x", a * xd + b._inputs[0][1])
    b.output("y", x)
    return b.build()


def _zero_controller(plant):
    cb = ControllerBuilder("zero", plant)
    cb.law("u", ca.SX(0))
    return cb.build()


def _exact_dde(a: float, tau: float, t: np.ndarray) -> np.ndarray:
    """Method of steps for x' = a x(t - tau), x = 1 for t <= 0, with exact polynomial pieces."""
    pieces = [np.array([1.0])]  # piece m: polynomial in s = t - m tau on [0, tau]
    m_max = int(np.max(t) // tau) + 1
    for m in range(m_max):
        prev = pieces[-1] if m > 0 else np.array([1.0])
        # x_m(s) = x_{m-1}(tau) + a * int_0^s prev(r) dr   (piece -1 is the constant history)
        start = npoly.polyval(tau, pieces[-1]) if m > 0 else 1.0
        integ = npoly.polyint(prev if m > 0 else np.array([1.0]))
        pieces.append(npoly.polyadd([start], a * integ))
    pieces = pieces[1:]
    out = np.empty_like(t)
    for i, ti in enumerate(t):
        m = min(int(ti // tau), len(pieces) - 1)
        out[i] = npoly.polyval(ti - m * tau, pieces[m])
    return out


@pytest.mark.parametrize("compile", [False, None])
@pytest.mark.parametrize("steps", [1, 3, 20])
def test_constant_delay_matches_method_of_steps(steps, compile):
    h = 0.01
    tau = steps * h
    plant = _delay_plant(tau)
    run = Run("dde", plant, _zero_controller(plant), {}, t_final=6 * tau, dt=h)
    res = simulate_run(run, compile=compile)
    exact = _exact_dde(-1.0, tau, res.time)
    # RK4 with Hermite history is exact for cubic pieces; later pieces are degree > 3
    err = np.max(np.abs(res.state("x") - exact))
    assert err < 1e-7 * max(1, steps), err
    # the first pieces are polynomials of degree <= 3: exact to rounding
    k = min(len(res.time), 3 * steps)
    assert np.max(np.abs(res.state("x")[:k] - exact[:k])) < 1e-12


@pytest.mark.parametrize("compile", [False, None])
def test_time_varying_delay_against_quadrature(compile):
    # x' = x(t - tau(t)), history 1; while t - tau(t) <= tau_min, x(s) = 1 + s for s in [0, tau_min]
    h = 1e-3
    tau = lambda t: 0.5 + 0.1 * ca.sin(3 * t)  # noqa: E731
    plant = _delay_plant(tau, a=1.0, tau_min=0.4, tau_max=0.6)
    run = Run("tv", plant, _zero_controller(plant), {}, t_final=0.8, dt=h)
    res = simulate_run(run, compile=compile)
    tt = res.time

    def xdot(t):
        s = t - (0.5 + 0.1 * np.sin(3 * t))
        return np.where(s <= 0, 1.0, 1.0 + s)

    ref = solve_ivp(lambda t, y: [xdot(t)], (0, tt[-1]), [1.0], t_eval=tt, rtol=1e-12, atol=1e-12,
                    method="DOP853").y[0]
    # s(t) crosses 0 once (a kink): away from it RK4 is 4th order; allow O(h^2) at the kink
    assert np.max(np.abs(res.state("x") - ref)) < 5e-7


def _sun_run(t_final=20.0, dt=1e-3):
    data = read_toml("design/sun2018_blf.toml")
    data["simulation"]["t_final"] = t_final
    data["simulation"]["dt"] = dt
    data["simulation"]["transient"] = min(float(data["simulation"]["transient"]), 0.5 * t_final)
    _, d = design_from_data(data, file="design/sun2018_blf.toml")  # the scenario's tables, [tune] set aside
    return sun2018.runs(d)[0]


def _method_of_steps(run, t_eval):
    """Independent reference: DOP853 on [m, m+1] intervals with dense output as history."""
    cl = assemble(run)
    from idkit.simulation.runner import initial_state, parameter_vector

    f = ca.Function("f", [cl.t, cl.z, cl.P, cl.dval, cl.drate], [cl.zdot])
    P = parameter_vector(run)
    z0 = initial_state(run)
    names = [d.name for d in cl.delays]
    taus = [float(d.tau) for d in cl.delays]
    idx = [cl.state_names.index(n.split("_")[0]) for n in names]
    sols = []

    def past(s, i):
        if s <= 0:
            return z0[i]
        for a, b, sol in sols:
            if a - 1e-14 <= s <= b + 1e-14:
                return sol.sol(s)[i]
        raise RuntimeError("history not available")

    def rhs(t, z):
        dv = [past(t - tau, i) for tau, i in zip(taus, idx)]
        return np.array(f(t, z, P, dv, np.zeros(len(dv)))).ravel()

    T = t_eval[-1]
    a, z = 0.0, z0
    while a < T - 1e-12:
        b = min(a + 1.0, T)
        sol = solve_ivp(rhs, (a, b), z, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        sols.append((a, b, sol))
        z = sol.y[:, -1]
        a = b
    return np.array([past(t, 0) if t > 0 else z0[0] for t in t_eval])


@pytest.mark.parametrize("t_final", [20.0])
def test_sun2018_against_dop853_method_of_steps(t_final):
    run = _sun_run(t_final)
    res = simulate_run(run)
    t_check = res.time[::500]
    ref = _method_of_steps(run, t_check)
    err = np.max(np.abs(res.state("x1")[::500] - ref))
    assert err < 1e-6, err


def test_sun2018_step_halving_converges_at_fourth_order():
    t_check = 4.0
    errs = []
    fine = simulate_run(_sun_run(t_check, 2.5e-4), compile=False)
    ref = fine.metrics["final_state"]["x1"]
    for dt in (4e-3, 2e-3):
        r = simulate_run(_sun_run(t_check, dt), compile=False)
        errs.append(abs(r.metrics["final_state"]["x1"] - ref))
    ratio = errs[0] / errs[1]
    assert 8 < ratio < 32, (errs, ratio)


def test_compiled_and_interpreted_agree_and_samples_match_single_runs():
    run = _sun_run(2.0)
    a = simulate_run(run, compile=False)
    b = simulate_run(run, compile=True)
    assert np.max(np.abs(a.states - b.states)) < 1e-12
    ks = np.array([1.5, 2.0, 2.5])
    mc = simulate_samples(run, gains={"k1": ks})
    for i, k in enumerate(ks):
        single = simulate_run(Run(**{**run.__dict__, "gains": {**run.gains, "k1": float(k)}}), compile=False)
        assert abs(mc["tracking_rmse"]["e"][i] - single.metrics["tracking_rmse"]["e"]) < 1e-12
        assert abs(mc["state_max_abs"]["x2"][i] - single.metrics["state_max_abs"]["x2"]) < 1e-12


def test_metrics_match_trajectory():
    run = _sun_run(3.0)
    r = simulate_run(run, compile=False)
    e = r.signals["e"]
    assert abs(r.metrics["tracking_rmse"]["e"] - math.sqrt(np.mean(e**2))) < 1e-12
    after = r.time >= run.transient - 1e-12
    if after.any():
        assert abs(r.metrics["tracking_max_after_transient"]["e"] - np.max(np.abs(e[after]))) < 1e-12
    assert abs(r.metrics["control_energy"]["u"] - run.dt * np.sum(r.inputs[:, 0] ** 2)) < 1e-9
    x2max = np.max(np.abs(r.state("x2")))
    cons = {c["name"]: c for c in r.metrics["constraints"]}
    assert abs(cons["x2"]["max"] - x2max) < 1e-12
    assert cons["x2"]["violated"] == (x2max > 1.5)


def test_delay_shorter_than_step_is_rejected():
    plant = _delay_plant(0.005)
    run = Run("bad", plant, _zero_controller(plant), {}, t_final=0.1, dt=0.01)
    with pytest.raises(ModelError):
        simulate_run(run)


def test_input_rate_is_the_exact_derivative_of_the_law():
    # plant: w' = ud (integrates the input rate) so w(t) - w(0) == u(t) - u(0) exactly
    b = ModelBuilder("rate")
    w = b.state("w")
    b.input("u")
    b.ode("w", b.input_rate("u"))
    b.output("y", w)
    plant = b.build()
    cb = ControllerBuilder("sine", plant)
    r = cb.reference("r", derivatives=0)[0]
    cb.law("u", ca.sin(3 * r) + r**2)
    ctrl = cb.build()
    run = Run("rate", plant, ctrl, {"r": ReferenceSpec(kind="sine", amplitude=1.0, frequency=0.7)},
              t_final=2.0, dt=1e-3)
    res = simulate_run(run, compile=False)
    uu = res.inputs[:, 0]
    assert np.max(np.abs((res.state("w") - res.state("w")[0]) - (uu - uu[0]))) < 1e-9


@pytest.mark.parametrize("compile", [False, None])
def test_divergence_is_reported_not_hidden(compile):
    # x' = x^2 from x(0) = 1 blows up at t = 1: maxima must not be reported as finite numbers
    b = ModelBuilder("blowup")
    x = b.state("x", initial=1.0)
    b.input("u")
    b.ode("x", x**2)
    b.output("y", x)
    plant = b.build()
    run = Run("blowup", plant, _zero_controller(plant), {}, t_final=2.0, dt=1e-3, errors={"e": x})
    m = simulate_run(run, compile=compile).metrics
    assert m["finite"] is False
    assert 0.9 < m["diverged_at_s"] < 1.1
    assert m["tracking_max_after_transient"]["e"] is None and m["tracking_rmse"]["e"] is None


def test_model_invariant_flags_unreliable_integration():
    # x' = -50 x on a 0.1 s step is unstable for RK4 (h*lambda = -5 < -2.78); the exact solution
    # satisfies |x| <= |x(0)|, declared as an invariant, so the run must be flagged, and a small
    # step must not be
    def run_with(dt):
        b = ModelBuilder("stiff")
        x = b.state("x", initial=1.0)
        b.input("u")
        b.ode("x", -50 * x)
        b.output("y", x)
        b.invariant("decay", x, 1.0)
        plant = b.build()
        return simulate_run(Run("stiff", plant, _zero_controller(plant), {}, t_final=2.0, dt=dt), compile=False)

    bad = run_with(0.1).metrics
    good = run_with(0.001).metrics
    assert bad["integration_reliable"] is False and bad["invariants"][0]["holds"] is False
    assert good["integration_reliable"] is True and good["invariants"][0]["excess"] <= 1e-6


def test_sun2018_factored_grid_basis_equals_the_25_rule_grid():
    from idkit.controllers.sun2018 import fuzzy_basis_1d, fuzzy_basis_grid

    x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
    c = (-1.5, -0.75, 0.0, 0.75, 1.5)
    grid = fuzzy_basis_grid(x1, x2, c)
    fact = ca.dot(fuzzy_basis_1d(x1, c), fuzzy_basis_1d(x1, c)) * ca.dot(fuzzy_basis_1d(x2, c), fuzzy_basis_1d(x2, c))
    f = ca.Function("f", [x1, x2], [ca.dot(grid, grid) - fact, ca.sum1(grid)])
    rng = np.random.default_rng(1)
    for a, b in rng.uniform(-3, 3, (20, 2)):
        d, s = f(a, b)
        assert abs(float(d)) < 1e-14 and abs(float(s) - 1) < 1e-14


def test_runs_without_a_c_compiler(monkeypatch):
    # no compiler on the machine: the blocks run in CasADi's virtual machine, same numbers
    import idkit.simulation.compile as comp

    run = _sun_run(0.5)
    ref = simulate_run(run, compile=True)
    monkeypatch.setattr(comp, "compiler_available", lambda: None)
    res = simulate_run(run)
    assert res.metrics["compiled"] is False
    assert np.max(np.abs(res.states - ref.states)) < 1e-12
    mc = simulate_samples(run, gains={"k1": np.array([1.5, 2.5])})
    assert mc["finite"].all()


# design file, overrides, run label, horizon [s]: constant long delays (sun2018, delays shortened
# so the history is read within the horizon), time-varying delays and decimated records (teleop),
# an input delay (do2020), a one-sample time-delay estimate and input rates (li2020), and the EHS
# at 1e-5 s
_DRIVER_CASES = [
    ("design/sun2018_blf.toml", ["plant.tau1=0.05", "plant.tau2=0.1"], "blf", 0.3),
    ("design/teleop_bnftsmc.toml", [], "bnftsmc", 0.4),
    ("design/do2020_seat_control1.toml", [], "passive_bump", 0.25),
    ("design/li2020_piezo_sf.toml", [], "proposed", 0.5),
    ("design/ehs_ibs.toml", [], "ibs", 0.02),
]


@pytest.mark.parametrize("path,overrides,label,horizon", _DRIVER_CASES)
def test_compiled_driver_matches_the_block_integrator(path, overrides, label, horizon):
    # the C driver (one call per run) against the block runner in CasADi's virtual machine
    from dataclasses import replace

    from idkit.scenario import load_design
    from idkit.simulation.compile import compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    mod, design = load_design(path, overrides)
    run = next(r for r in mod.runs(design) if r.label == label)
    run = replace(run, t_final=horizon, transient=min(run.transient, horizon / 2))
    a = simulate_run(run)
    b = simulate_run(run, compile=False)
    assert a.metrics["compiled"] is True and b.metrics["compiled"] is False
    assert a.states.shape == b.states.shape and a.states.shape[0] >= 5
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.inputs, b.inputs, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(b.inputs))))
    for n in b.signals:
        np.testing.assert_allclose(a.signals[n], b.signals[n], rtol=1e-12, atol=1e-12)
    for n, v in b.metrics["tracking_rmse"].items():
        assert abs(a.metrics["tracking_rmse"][n] - v) <= 1e-12 * max(1.0, abs(v))
    assert [c["max"] for c in a.metrics["constraints"]] == pytest.approx(
        [c["max"] for c in b.metrics["constraints"]], rel=1e-12, abs=1e-12)
    # the same setup is reused for another Run object of the same closed loop (cached in memory)
    again = simulate_run(replace(run, label="again"))
    assert again.metrics["compile_s"] == 0.0
    assert np.array_equal(again.states, a.states)


def test_delay_leaving_its_declared_range_is_an_error_not_a_wrong_read():
    # tau(t) = 0.5 + 0.3 cos(3t) is declared within [0.4, 0.6] but starts at 0.8: the compiled driver
    # must refuse to read outside the history it keeps
    from idkit.simulation.compile import compiler_available

    if compiler_available() is None:
        pytest.skip("no C compiler")
    plant = _delay_plant(lambda t: 0.5 + 0.3 * ca.cos(3 * t), a=1.0, tau_min=0.4, tau_max=0.6)
    run = Run("tv_bad", plant, _zero_controller(plant), {}, t_final=1.0, dt=1e-2)
    with pytest.raises(ModelError, match="outside the kept history"):
        simulate_run(run)


def test_a_failing_compiler_falls_back_to_the_virtual_machine(monkeypatch, tmp_path):
    # a compiler that rejects everything (CC=false): the run still happens, in CasADi's VM, same states
    import shutil

    false = shutil.which("false")
    if false is None:
        pytest.skip("no 'false' command")
    run = _sun_run(0.2)
    ref = simulate_run(run, compile=False)
    monkeypatch.setenv("CC", false)
    monkeypatch.setenv("IDKIT_CACHE", str(tmp_path))
    res = simulate_run(run)
    assert res.metrics["compiled"] is False
    assert np.array_equal(res.states, ref.states)
    assert not list(tmp_path.glob("idk_driver_*.so"))


def test_plain_python_baseline_matches_idkit():
    # benchmarks/baselines/sun2018_rk4.py is written by hand from the paper (no CasADi, no idkit):
    # the benchmark's Python/idkit ratio is only fair if it integrates the same scheme
    import importlib.util
    from pathlib import Path

    from idkit.scenario import load_design

    base = Path(__file__).resolve().parents[1] / "benchmarks" / "baselines"
    spec = importlib.util.spec_from_file_location("sun2018_rk4_baseline", base / "sun2018_rk4.py")
    plain = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plain)
    spec = importlib.util.spec_from_file_location("cbaseline_consts", base / "cbaseline.py")
    consts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(consts)
    from dataclasses import replace

    mod, design = load_design("design/sun2018_blf.toml")
    run = mod.runs(design)[0]
    run = replace(run, t_final=3.0, transient=1.0)  # past tau2 = 2 s, so delayed reads hit the grid history
    res = simulate_run(run)
    n = res.states.shape[0]
    rows, met = plain.run(n, run.dt, {**consts.SUN2018_PAR, "transient": 1.0}, consts.SUN2018_Z0)
    rows = np.array(rows)
    np.testing.assert_allclose(rows[:, :3], res.states, rtol=0, atol=1e-12)
    assert abs(met["sse"] / n - res.metrics["tracking_rmse"]["e"] ** 2) < 1e-12
    assert abs(met["emax"] - res.metrics["tracking_max_after_transient"]["e"]) < 1e-12


def _blowup_run(**kw):
    # x' = p x^2, x(0) = 1: x(t) = 1 / (1 - p t), which blows up at t = 1/p
    b = ModelBuilder("blowup_p")
    x = b.state("x", initial=1.0)
    b.input("u")
    p = b.parameter("p", 0.2)
    b.ode("x", p * x**2)
    b.output("y", x)
    plant = b.build()
    args = dict(t_final=2.0, dt=1e-3, errors={"e": x}, transient=1.5)
    args.update(kw)
    return Run("blowup", plant, _zero_controller(plant), {}, **args)


@pytest.mark.parametrize("compile", [False, None])
def test_diverged_samples_have_no_metrics(compile):
    # p = 0.2 stays finite (analytic maximum after the transient: x(t_final - dt)); p = 1 diverges at
    # t = 1 before the 1.5 s transient (its maximum after the transient must not read 0, perfect
    # tracking), p = 3 at t = 1/3: every maximum and integral of a diverged sample is NaN, as
    # simulate_run reports None
    run = _blowup_run()
    mc = simulate_samples(run, params={"p": np.array([0.2, 1.0, 3.0])}, compile=compile)
    assert mc["finite"].tolist() == [True, False, False]
    t_last = 2.0 - 1e-3
    assert mc["tracking_max_after_transient"]["e"][0] == pytest.approx(1 / (1 - 0.2 * t_last), rel=1e-10)
    assert mc["state_max_abs"]["x"][0] == pytest.approx(1 / (1 - 0.2 * t_last), rel=1e-10)
    for group in ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs"):
        for v in mc[group].values():
            assert np.all(np.isnan(v[1:])), (group, v)
    single = simulate_run(replace_gain(run, p=1.0), compile=compile).metrics
    assert single["tracking_max_after_transient"]["e"] is None and single["state_max_abs"]["x"] is None
    assert 0.9 < mc["diverged_at_s"][1] < 1.1 and 0.3 < mc["diverged_at_s"][2] < 0.4


def replace_gain(run, **params):
    """``run`` with plant parameters overridden."""
    from dataclasses import replace

    return replace(run, params={**run.params, **params})


def test_diverged_samples_are_blank_in_samples_csv(tmp_path):
    import csv

    from idkit.simulation.montecarlo import Samples, write_samples_csv

    run = _blowup_run()
    p = np.array([0.2, 1.0])
    mc = simulate_samples(run, params={"p": p})
    write_samples_csv(tmp_path / "s.csv", Samples(2, {"p": p}, {}, 0, 0), mc)
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert rows[1]["finite"] == "0" and rows[1]["max_after_transient:e"] == "" and rows[1]["rmse:e"] == ""
    assert rows[0]["finite"] == "1" and float(rows[0]["max_after_transient:e"]) > 1


@pytest.mark.parametrize("kw,match", [
    (dict(t_final=0.0105), "not a multiple of dt"),
    (dict(record_every=0), "record_every must be a positive integer"),
    (dict(record_every=-2), "record_every must be a positive integer"),
    (dict(transient=3.0), r"transient = 3 s leaves no step after it before t_final = 2 s"),
    (dict(transient=2.0), r"transient = 2 s leaves no step"),
])
def test_bad_horizon_stride_or_transient_is_refused(kw, match):
    run = _blowup_run(**kw)
    with pytest.raises(DesignError, match=match):
        simulate_run(run)
    with pytest.raises(DesignError, match=match):
        simulate_samples(run, params={"p": np.array([0.1, 0.2])})


def test_transient_at_the_last_step_is_accepted():
    run = _blowup_run(transient=2.0 - 1e-3)
    m = simulate_run(run).metrics
    assert m["tracking_max_after_transient"]["e"] == pytest.approx(1 / (1 - 0.2 * (2.0 - 1e-3)), rel=1e-10)


@pytest.mark.parametrize("samples", [dict(gains={"k": []}), dict(params={"p": np.array([])})])
def test_zero_samples_is_a_design_error(samples):
    with pytest.raises(DesignError, match="zero samples"):
        simulate_samples(_blowup_run(), **samples)


def test_simulate_command_messages(tmp_path, capsys):
    # --no-plots says no plots were written; the step printed is the one integrated, with the grid it is
    # recorded on (refinement keeps the half-step run, recorded on the design's 1 ms grid)
    import json

    from idkit.cli.main import main

    out = tmp_path / "sim"
    assert main(["simulate", "design/sun2018_blf.toml", "--set", "simulation.t_final=0.05", "--no-plots",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "and plots" not in text and not list(out.glob("*.png"))
    m = json.loads((out / "metrics.json").read_text())
    run = next(iter(m["runs"].values()))
    used = run["step_refinement"]["dt_used"]
    assert f"integrated at step {used:g} s (checked against {2 * used:g} s), recorded every 0.001 s" in text
    import csv

    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    assert float(rows[1]["t"]) - float(rows[0]["t"]) == pytest.approx(1e-3)
