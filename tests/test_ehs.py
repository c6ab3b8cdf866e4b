"""Tests of the 004 controllers, conditions, observer-on-log and scenario."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from idkit.certification.conditions import ARB, FLOAT, check_box, check_point, exact_arb
from idkit.controllers import ehs as C
from idkit.design import parse_design, read_toml
from idkit.errors import DataError, DesignError, ModelError
from idkit.models import ehs_pump as E
from idkit.scenarios import ehs_ibs as S

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ["design/ehs_ibs.toml", "design/ehs_ibs_sine.toml", "design/ehs_ibs_steps.toml"]


def _design(name: str) -> S.Design:
    return parse_design(read_toml(ROOT / name), S.Design, file=name)


# ---------------------------------------------------------------------------- controllers
def test_controllers_build_with_measured_states_only() -> None:
    plant = E.build("physical", input_rate=False)
    ibs = C.ibs_controller(plant)
    assert ibs.measured == ("x1", "x2", "p1", "p2")
    assert ibs.nxc == 2 + 10 + 2 + 2
    assert [n for n, _ in ibs.reference_names] == ["xd"]
    assert ibs.xc.numel() == ibs.rhs.numel()
    for k in ("k1", "k3", "l3", "R4inv", "alpha3"):
        assert ibs.gains[k].nominal == {**C.IBS_GAINS, **C.OBSERVER_GAINS}[k]
    pid = C.pid_controller(plant)
    dbs = C.dbs_controller(plant)
    assert pid.gains["Kp"].nominal == 551.12 and pid.gains["Kd"].nominal == 0.203
    assert dbs.nxc == 5
    with pytest.raises(ModelError):
        C.ibs_controller(E.build("control"))


def test_gamma_bound_hand_values() -> None:
    """(31): 1 inside or moving inwards; 1 - (b-bmin)(b-bmax)/(eps (bmax-bmin)^2) outside and moving out."""
    f = ca.Function("g", [s := ca.SX.sym("s", 2)], [C.gamma_bound(s[0], 1.0, 3.0, s[1], 0.5)])
    assert float(f([2.0, 5.0])) == 1.0
    assert float(f([3.5, -1.0])) == 1.0                     # outside, moving back in
    assert float(f([3.5, 1.0])) == pytest.approx(1 - 2.5 * 0.5 / (0.5 * 4))
    assert float(f([0.5, -1.0])) == pytest.approx(1 - (-0.5) * (-2.5) / (0.5 * 4))


def test_pid_law_hand_value() -> None:
    plant = E.build("physical", input_rate=False)
    pid = C.pid_controller(plant, error_scale=1000.0)
    F = ca.Function("u", [plant.x, pid.xc, pid.g, pid.r], [pid.law])
    u = float(F([0.01, 0.02, 0, 0], [0.5], pid.gains.nominal, [0.012, 0.05]))
    assert u == pytest.approx(1000 * (551.12 * 0.002 + 6.15 * 0.5 + 0.203 * 0.03))


def test_ibs_law_cancels_the_model() -> None:
    """With true estimates and no ud term, f4 e3' = -(beta2/beta3) s - k3 f3 e3 - e3s (derivation of (23))."""
    plant = E.build("physical", input_rate=False)
    ibs = C.ibs_controller(plant)
    p = plant.parameters.nominal
    g = ibs.gains.vector()
    xc = ibs.xc0.copy()
    names = ibs.state_names
    xc[names.index("int_s")] = 1e-4
    xc[names.index("int_e3")] = 0.3
    x = np.array([0.02, 0.03, 4e5, 1.5e5])
    r = np.array([0.021, 0.025, 0.1, -0.4])
    xc[names.index("xh2")] = x[1]
    xc[names.index("xh3")] = E.TABLE2["A1"] * x[2] - E.TABLE2["A2"] * x[3]
    sig = ca.Function("s", [plant.x, ibs.xc, ibs.g, ibs.r],
                      [ibs.law, ibs.signals["e3"], ibs.signals["s"], ibs.signals["x3d_dot"]])
    u, e3, s, x3d_dot = (float(v) for v in sig(x, xc, g, r))
    xdot = np.array(plant.f(0, x, u, 0.0, p, [])).ravel()
    x3dot = E.TABLE2["A1"] * xdot[2] - E.TABLE2["A2"] * xdot[3]
    pd = plant.parameters.as_dict()
    f3 = pd["D1"] * pd["K_dr"] * (pd["A2"] * pd["V10"] + pd["A1"] * pd["V20"])
    f4 = (pd["V10"] + pd["A1"] * x[0]) * (pd["V20"] - pd["A2"] * x[0]) / pd["beta_e"]
    G = C.IBS_GAINS
    e3s = G["k3l"] * abs(e3) * e3 + G["k3s"] * f3 * 0.3
    # u includes C_cpil * K_dr * uf2 with uf2 = 0 here
    expected = -(G["beta2"] / G["beta3"]) * s - G["k3"] * f3 * e3 - e3s
    assert f4 * (x3dot - x3d_dot) == pytest.approx(expected, rel=1e-6, abs=1e-9 * abs(expected))


# ---------------------------------------------------------------------------- conditions
def _table3_point(**over: float) -> dict[str, float]:
    d = _design(DESIGNS[0])
    return {**S.certification(d).point, **over}


def test_bound_terms_hand_values() -> None:
    v = _table3_point()
    t = C.bound_terms(v, FLOAT)
    A1, A2, h = 1.9635e-3, 1.2566e-3, 0.15
    assert t["f3min"] == pytest.approx(1e-7 * 5 * (A2 * 3.1e-4 + A1 * 2.2e-4), rel=1e-12)
    f4a = (3.1e-4 - A1 * h) * (2.2e-4 + A2 * h)
    f4b = (3.1e-4 + A1 * h) * (2.2e-4 - A2 * h)
    assert t["f4min"] == pytest.approx(min(f4a, f4b) * 6.67e-10, rel=1e-12)
    dmax = max(abs(A1 * a - A2 * b - 2 * A1 * A2 * x) for a in (2.2e-4, 4.2e-4) for b in (3.1e-4, 4.9e-4)
               for x in (-h, h))
    assert t["Delta_f4dot"] == pytest.approx(0.2122 * dmax * 2e-8, rel=1e-12)


def test_bound_contains_sampled_float_evaluations() -> None:
    """The arb bounds enclose f3, f4 and |f4'| sampled over the parameter box and working range."""
    v = _table3_point()
    ball = C.bound_terms({k: exact_arb(x) for k, x in v.items()}, ARB)
    f3lo, f4lo, dhi = float(ball["f3min"].lower()), float(ball["f4min"].lower()), float(ball["Delta_f4dot"].upper())
    rng = np.random.default_rng(0)
    n = 20000
    V10 = rng.uniform(v["V10_lo"], v["V10_hi"], n)
    V20 = rng.uniform(v["V20_lo"], v["V20_hi"], n)
    D1 = rng.uniform(v["D1_lo"], v["D1_hi"], n)
    beta = rng.uniform(v["beta_e_lo"], v["beta_e_hi"], n)
    x = rng.uniform(-0.15, 0.15, n)
    x[:4] = [-0.15, 0.15, -0.15, 0.15]
    vel = rng.uniform(-v["v_max"], v["v_max"], n)
    A1, A2 = v["A1"], v["A2"]
    f3 = D1 * 5 * (A2 * V10 + A1 * V20)
    f4 = (V10 + A1 * x) * (V20 - A2 * x) / beta
    f4dot = (A1 * (V20 - A2 * x) - A2 * (V10 + A1 * x)) * vel / beta
    assert np.all(f3 >= f3lo) and np.all(f4 >= f4lo) and np.all(np.abs(f4dot) <= dhi)
    # and the bounds are tight: the extremes are approached at the box corners
    assert f3.min() < 1.2 * f3lo and np.abs(f4dot).max() > 0.5 * dhi


def test_conditions_at_paper_numbers() -> None:
    d = _design(DESIGNS[0])
    cp = S.certification(d)
    res = {c.id: check_point(c, cp.point) for c in cp.conditions}
    # hand values with Table 3's box
    t = C.bound_terms(cp.point, FLOAT)
    assert res["eq23.k3"].value == pytest.approx(0.21 - t["Delta_f4dot"] / (2 * t["f3min"]))
    assert res["eq23.k3"].holds is True
    assert res["thm1.l3"].value == pytest.approx(140.0 - t["Delta_f4dot"] / (2 * t["f4min"]))
    assert res["thm1.l3"].holds is False                        # Table 3's box: l3 = 140 < 591.5
    assert res["eq25.v2"].value == pytest.approx(0.12 * 1.0 / 490)
    assert res["eq25.v2"].holds is True and res["working_range.volumes"].holds is True
    assert any("thm1.l3 fails" in f for f in cp.findings)
    # identified ranges (here +-10 % around Section 4's values) certify l3
    ident = {k: (0.9 * E.IDENTIFIED[k], 1.1 * E.IDENTIFIED[k]) for k in ("V10", "V20", "D1", "beta_e")}
    cpi = S.certification(d, identified=ident)
    r = check_point(next(c for c in cpi.conditions if c.id == "thm1.l3"), cpi.point)
    assert r.holds is True and cpi.extra["l3_min"] < 140
    # result.json-style entries are accepted
    cpj = S.certification(d, identified={"V10": {"ci95": [4.3e-4, 4.4e-4]}})
    assert cpj.point["V10_lo"] == 4.3e-4 and cpj.point["V20_lo"] == 2.2e-4
    with pytest.raises(DesignError):
        S.certification(d, identified={"D1": (-1.0, 1.0)})


def test_condition_on_a_gain_box() -> None:
    cp = S.certification(_design(DESIGNS[0]))
    k3 = next(c for c in cp.conditions if c.id == "eq23.k3")
    assert check_box(k3, cp.point, {"k3": (0.1, 0.3)}).holds is True
    assert check_box(k3, cp.point, {"k3": (0.0, 1e-3)}).holds is False


# ---------------------------------------------------------------------------- observer on a log
def _log(T: float = 1.0, dt: float = 0.002) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    from idkit.identification.openloop import simulate

    m = E.build("physical")
    t = np.arange(0, T, dt)
    k = int(round(0.1 / dt))
    u = np.repeat(np.random.default_rng(0).uniform(-30, 30, len(t) // k + 1), k)[: len(t)]
    y, _ = simulate(m, t, u.reshape(-1, 1), hold="foh", substeps=max(1, int(round(dt / 5e-4))))
    return t, {"x": y[:, 0], "v": y[:, 1], "P1": y[:, 2], "P2": y[:, 3], "u": u}


def test_observer_on_log_exact_parameters_frozen() -> None:
    """With the true parameters and zero rates, (28) tracks v and x3 up to the 2 ms sampling error."""
    t, sig = _log()
    zero = {k: 0.0 for k in C.OBSERVER_GAINS if k.startswith("R")}
    r = C.run_observer_on_log(t, sig, initial=E.IDENTIFIED, gains=zero)
    assert r.diverged_at is None
    for k, v in E.IDENTIFIED.items():
        assert r.estimates[k] == pytest.approx(v, rel=1e-12)
    # finer substeps do not change the answer much (the error is the sampling, not the integrator)
    r2 = C.run_observer_on_log(t, sig, initial=E.IDENTIFIED, gains=zero, substeps=8)
    assert r2.rmse["x3"] == pytest.approx(r.rmse["x3"], rel=0.1)
    # a log sampled 8x faster: the error shrinks (first-order-hold error of the 144 Hz mode)
    tf, sf = _log(dt=0.00025)
    rf = C.run_observer_on_log(tf, sf, initial=E.IDENTIFIED, gains=zero)
    x3 = E.TABLE2["A1"] * sf["P1"] - E.TABLE2["A2"] * sf["P2"]
    assert rf.rmse["x3"] < 0.2 * r.rmse["x3"]
    assert rf.rmse["x3"] < 0.05 * np.sqrt(np.mean(x3[len(x3) * 3 // 4:] ** 2))


def test_observer_on_log_paper_rates_reports_outcome() -> None:
    t, sig = _log(0.6)
    r = C.run_observer_on_log(t, sig)
    assert set(r.estimates) == set(E.IDENTIFIED)
    assert r.history.shape[1] == 10 and len(r.time) == r.history.shape[0]
    assert r.diverged_at is None or 0 < r.diverged_at < 0.6


def test_observer_on_log_bad_input(tmp_path: Path) -> None:
    t, sig = _log(0.1)
    with pytest.raises(DataError, match="P2"):
        C.run_observer_on_log(t, {k: v for k, v in sig.items() if k != "P2"})
    tb = t.copy()
    tb[5] = tb[4]
    with pytest.raises(DataError) as ei:
        C.run_observer_on_log(tb, sig)
    assert ei.value.row == 5
    bad = dict(sig, v=sig["v"].copy())
    bad["v"][3] = np.nan
    with pytest.raises(DataError):
        C.run_observer_on_log(t, bad)
    p = tmp_path / "log.csv"
    p.write_text("t,x,v,P1,P2,u\n0,0,0,0,0,1\n0.002,0,0,0,0,oops\n")
    with pytest.raises(DataError) as ei:
        C.read_log(p)
    assert ei.value.column == "u" and "file line 3" in str(ei.value)  # the one log reader names data row and line
    p.write_text("t,x,v,P1,P2,u\n" + "\n".join(f"{ti},{a},{b},{c},{d},{e}" for ti, a, b, c, d, e in
                                                zip(t, sig["x"], sig["v"], sig["P1"], sig["P2"], sig["u"])))
    tt, cols = C.read_log(p)
    assert np.allclose(tt, t) and np.allclose(cols["P1"], sig["P1"])


# ---------------------------------------------------------------------------- scenario
@pytest.mark.parametrize("name", DESIGNS)
def test_design_files_parse(name: str) -> None:
    assert (ROOT / name).read_text().splitlines()[0] == 'scenario = "ehs_ibs"'
    d = _design(name)
    rs = S.runs(d)
    assert [r.label for r in rs] == ["ibs", "pid", "dbs"]
    assert d.gains.k1 == 352.0 and d.gains.l3 == 140.0 and d.pid.Kp == 551.12


def test_design_errors() -> None:
    data = read_toml(ROOT / DESIGNS[0])
    data["gains"]["k9"] = 1.0
    with pytest.raises(DesignError, match="k9"):
        parse_design(data, S.Design, file="x.toml")
    data = read_toml(ROOT / DESIGNS[0])
    data["rates"]["R1inv"] = [1.0, 2.0]
    with pytest.raises(DesignError):
        parse_design(data, S.Design, file="x.toml")
    data = read_toml(ROOT / DESIGNS[0])
    data["plant"] = {"Q": 1.0}
    with pytest.raises(DesignError):
        parse_design(data, S.Design, file="x.toml")


@pytest.mark.parametrize("name", DESIGNS)
def test_short_closed_loop(name: str) -> None:
    """Short horizon, all three controllers: finite signals, physical pressures, stroke respected."""
    from idkit.simulation.runner import simulate_run

    d = _design(name)
    d = replace(d, simulation=replace(d.simulation, t_final=0.4, transient=0.1))
    for run in S.runs(d):
        res = simulate_run(run)
        assert np.all(np.isfinite(res.states)), run.label
        names = res.state_names
        P = res.states[:, [names.index("p1"), names.index("p2")]]
        assert P.min() > -2e6 and P.max() < 3.5e7, run.label          # gauge pressures within a few MPa
        assert np.abs(res.states[:, names.index("x1")]).max() < 0.15
        if run.label == "ibs":
            e3 = res.signals["e3"]
            assert np.all(np.isfinite(e3))


def test_x3d_dot_is_the_derivative_of_x3d() -> None:
    """Along a closed-loop trajectory (observer at the truth), x3d_dot matches d/dt x3d numerically."""
    from idkit.simulation.runner import simulate_run

    d = _design(DESIGNS[1])
    d = replace(d, simulation=replace(d.simulation, t_final=0.5, transient=0.25, record_every=1,
                                                     controllers=("ibs",)))
    res = simulate_run(S.runs(d)[0])
    t, x3d, x3d_dot = res.time, res.signals["x3d"], res.signals["x3d_dot"]
    num = np.gradient(x3d, t)
    sl = slice(10, -10)
    err = np.abs(num[sl] - x3d_dot[sl])
    assert err.max() < 1e-3 * np.abs(x3d_dot[sl]).max() + 1e-6


def test_design_step_is_converged_for_the_mismatched_sine():
    # the IBS loop under plant mismatch is stiff once its estimates move: at the design step the
    # error must agree with a run at half the step (at the former 2e-4 s RK4 diverged at 0.045 s)
    import numpy as np

    from idkit.scenario import load_design
    from idkit.simulation.runner import simulate_run

    mismatch = ["plant.M=11.0", "plant.b23=350", "plant.b4=400", "plant.V10=4.1e-4", "plant.C_cli=1.2e-10",
                "plant.beta_e=4e8", "plant.D1=6.2e-7", "simulation.t_final=0.1", "simulation.record_every=1",
                "simulation.controllers=['ibs']"]
    mod, d = load_design("design/ehs_ibs_sine.toml", mismatch)
    _, d2 = load_design("design/ehs_ibs_sine.toml", mismatch + [f"simulation.dt={d.simulation.dt / 2}"])
    a, b = simulate_run(mod.runs(d)[0]), simulate_run(mod.runs(d2)[0])
    assert a.metrics["finite"] and b.metrics["finite"]
    ea, eb = a.signals["e"], b.signals["e"][::2]
    assert np.max(np.abs(ea - eb)) <= 1e-3 * np.max(np.abs(eb)) + 1e-12
