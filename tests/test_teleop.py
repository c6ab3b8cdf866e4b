"""Tests of the 003 BNFTSMC-RBFNN controller, its conditions and its scenario."""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from idkit.certification.conditions import FLOAT, check_point
from idkit.controllers import teleop as T
from idkit.design import parse_design, read_toml
from idkit.errors import DesignError
from idkit.models.teleop_2dof import build as build_plant
from idkit.models.teleop_2dof import communication_delay
from idkit.scenarios import teleop as S

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def design():
    return parse_design(read_toml(ROOT / "design" / "teleop_bnftsmc.toml"), S.Design,
                        file="design/teleop_bnftsmc.toml")


@pytest.fixture(scope="module")
def plant():
    return build_plant()


@pytest.fixture(scope="module")
def ctrl(plant):
    return T.build(plant)


def test_controller_shapes(ctrl):
    # per side: 2 x 2 reference states, 5 x 2 weights, 3 x 2 adaptive bounds
    assert ctrl.nxc == 2 * (4 + 10 + 6)
    assert ctrl.law.numel() == 4
    assert [d.name for d in ctrl.delays] == ["q_m1_delayed", "q_m2_delayed", "tau_e1_delayed", "tau_e2_delayed"]
    for d in ctrl.delays:
        assert (d.tau_min, d.tau_max) == (0.13, 0.27) and not d.constant


def test_design_file_and_schema(design):
    assert design.rbf.nodes == len(design.rbf.c) == 5
    assert design.gains.K_m == (22.0, 23.0)
    assert (ROOT / "design" / "teleop_bnftsmc.toml").read_text().splitlines()[0] == 'scenario = "teleop_bnftsmc"'
    with pytest.raises(DesignError, match="rbf"):
        parse_design({"scenario": "teleop_bnftsmc", "rbf": {"nodes": 5, "c": [-4, -2, 0, 1]}}, S.Design)
    with pytest.raises(DesignError, match="gains.K_s"):
        parse_design({"scenario": "teleop_bnftsmc", "gains": {"K_s": [1.0]}}, S.Design)


def _beta(e, sg=0.5, om=1.5, ep=0.01):
    rho, eta = T.nftsmc_coefficients(sg, om, ep)
    es = ca.SX.sym("e")
    b = T.switching_function(es, sg, om, ep, rho, eta)
    return ca.Function("b", [es], [b, ca.jacobian(b, es)]), rho, eta


@pytest.mark.parametrize("sg,om,ep", [(0.5, 1.5, 0.01), (0.3, 1.8, 0.05), (0.9, 1.1, 0.2)])
def test_switching_function_is_c1_at_epsilon(sg, om, ep):
    f, rho, eta = _beta(0.0, sg, om, ep)
    for sgn in (1, -1):
        for h in (1e-7, 1e-9):
            vin, sin_ = (float(a) for a in f(sgn * (ep - h)))
            vout, sout = (float(a) for a in f(sgn * (ep + h)))
            assert abs(vin - vout) < 5 * h * sg * ep ** (sg - 1) + 1e-14
            assert sout == pytest.approx(sg * ep ** (sg - 1), rel=1e-5)
            assert sin_ == pytest.approx(sout, rel=1e-4)
    # a wrong rho breaks continuity (the check can fail)
    es = ca.SX.sym("e")
    bad = ca.Function("b", [es], [T.switching_function(es, sg, om, ep, 1.1 * rho, eta)])
    assert abs(float(bad(ep - 1e-9)) - float(bad(ep + 1e-9))) > 1e-3 * ep**sg


def test_switching_function_odd_and_e_beta_nonnegative():
    f, rho, eta = _beta(0.0)
    grid = np.linspace(-0.05, 0.05, 2001)
    vals = np.array([float(f(e)[0]) for e in grid])
    np.testing.assert_allclose(vals, -vals[::-1], atol=1e-15)
    assert np.all(grid * vals >= -1e-18)
    assert float(f(0.0)[1]) == pytest.approx(rho)  # finite slope at 0 (nonsingular)
    # derivative helper matches AD of beta
    e, de = ca.SX.sym("e"), ca.SX.sym("de")
    bd = ca.Function("bd", [e, de], [T.switching_derivative(e, de, 0.5, 1.5, 0.01, rho, eta)])
    for ev in (-0.3, -0.004, 0.002, 0.5):
        assert float(bd(ev, 2.0)) == pytest.approx(2.0 * float(f(ev)[1]), rel=1e-12)


def test_rbf_basis_hand_computed():
    x = ca.DM([0.5, -1.0, 0.0, 2.0])
    psi = np.array(ca.Function("p", [], [T.rbf_basis(x, (-4.0, 0.0, 2.0), 2.0)])()["o0"]).ravel()
    xn = np.array([0.5, -1.0, 0.0, 2.0])
    expect = [math.exp(-np.sum((xn - c) ** 2) / 4.0) for c in (-4.0, 0.0, 2.0)]
    np.testing.assert_allclose(psi, expect, rtol=1e-14)


def test_law_matches_independent_formula(plant, ctrl, design):
    """Slave and master laws (19)/(44) against a numpy re-implementation at a random point."""
    rng = np.random.default_rng(5)
    g = S.gain_values(design)
    gv = ctrl.gains.vector(g)
    x = rng.uniform(-0.5, 1.8, 8)
    xc = rng.uniform(-0.5, 0.5, ctrl.nxc)
    dval = rng.uniform(-1, 1, ctrl.d.numel())
    t = 0.37
    fn = ca.Function("law", [plant.t, plant.x, ctrl.xc, ctrl.g, ctrl.d], [ctrl.law])
    u = np.array(fn(t, x, xc, gv, dval)).ravel()
    xcd = dict(zip(ctrl.state_names, xc))
    xd = dict(zip(plant.state_names, x))

    def beta(e, side):
        sg, om, ep = g[f"sigma_{side}"], g[f"omega_{side}"], g[f"epsilon_{side}"]
        if abs(e) > ep:
            return math.copysign(abs(e) ** sg, e)
        return g[f"rho_{side}"] * e + g[f"eta_{side}"] * math.copysign(abs(e) ** om, e)

    expect = []
    for side in ("m", "s"):
        nnx = np.array([xd[f"q_{side}1"], xd[f"q_{side}2"], xd[f"dq_{side}1"], xd[f"dq_{side}2"]])
        psi = np.array([math.exp(-np.sum((nnx - c) ** 2) / g[f"v_{side}"] ** 2) for c in design.rbf.c])
        for j in (1, 2):
            e = xcd[f"q_{side}r{j}"] - xd[f"q_{side}{j}"]
            de = xcd[f"dq_{side}r{j}"] - xd[f"dq_{side}{j}"]
            xi = de + g[f"Lambda_{side}{j}"] * e + g[f"lambda_{side}{j}"] * beta(e, side)
            W = np.array([xcd[f"W_{side}{k}_{j}"] for k in range(5)])
            a = [xcd[f"alpha_{side}{i}_{j}"] for i in range(3)]
            if side == "s":
                qs = xd[f"q_s{j}"]
                ext = -(g["p_e"] * (qs - g["q_e"]) if qs >= g["q_e"] else 0.0)
            else:
                ext = -g["h_amp"] * math.cos(t)
            expect.append(e + W @ psi + ext + g[f"K_{side}{j}"] * xi
                          + (a[0] + a[1] * abs(e) + a[2] * abs(de)) * np.sign(xi))
    np.testing.assert_allclose(u, expect, rtol=1e-12, atol=1e-12)


def test_conditions_hand_values(design):
    point = S.condition_point(design)
    res = {r.id: r for r in (check_point(c, point) for c in T.conditions("s") + T.conditions("m"))}
    assert all(r.holds for r in res.values()), [k for k, r in res.items() if not r.holds]
    # rho = (1.5 - 0.5)/0.5 * 0.01^-0.5 = 20, eta = -0.5/0.5 * 0.01^-1 = -100
    assert point["rho_s"] == pytest.approx(20.0) and point["eta_m"] == pytest.approx(-100.0)
    # min(rho, rho + eta eps^(omega-1)) = min(20, 20 - 100 * 0.1) = 10 = eps^(sigma-1)
    assert res["eq10.e_beta_nonneg"].value == pytest.approx(10.0)
    assert res["eq10.sigma_range"].value == pytest.approx(0.5)
    assert res["eq43.K_pd"].value == 22.0 and res["eq9.Lambda_pd"].value == 90.0
    # inertia bounds: a = 5/12, b = 1/8, c = 1/12 -> (ac - c^2 - b^2)/(a + c + 2b) = 0.0162037
    assert res["prop2.inertia_bounds_s"].value == pytest.approx((5 / 144 - 1 / 144 - 1 / 64) / 0.75)
    # rate: min(180, 38/0.75, 1e-4*0.05, 1e-4*0.01, ...) = 1e-6
    assert res["eq29.b1_positive"].value == pytest.approx(1e-6)
    rb = T.rates_and_bounds(point, "s", FLOAT)
    # b2 = mu/2 * (0 + 2 * 0.5^2) = 2.5e-5, radius = sqrt(2 b2 / b1) = sqrt(50)
    assert rb["b2"] == pytest.approx(2.5e-5) and rb["radius"] == pytest.approx(math.sqrt(50.0))
    assert rb["b1_paper"] == 0.0 and rb["b2_paper"] == pytest.approx(0.25)


def test_conditions_refute_bad_values(design):
    point = dict(S.condition_point(design))
    point.update({"sigma_s": 1.2, "omega_m": 2.5, "rho_s": 25.0, "C_m1": 150.0, "K_s2": -1.0})
    res = {r.id: r.holds for r in (check_point(c, point) for c in T.conditions("s") + T.conditions("m"))}
    assert res["eq10.sigma_range"] is False
    assert res["eq35.omega_range"] is False
    assert res["eq10.c0_continuity"] is False and res["eq10.c1_continuity"] is False
    assert res["eq38.C_le_Lambda"] is False
    assert res["eq18.K_pd"] is False
    assert res["eq9.Lambda_pd"] is True


def test_certification_problem(design):
    prob = S.certification(design)
    ids = [c.id for c in prob.conditions]
    assert len(ids) == len(set(ids))
    assert all(k in prob.point for c in prob.conditions for k in c.variables)
    assert prob.extra["ultimate_radius_e_s"] == pytest.approx(math.sqrt(50.0))
    assert set(prob.box_gains) <= set(prob.point)
    from dataclasses import replace

    d2 = replace(design, bounds=replace(design.bounds, claim_check=True))
    p2 = S.certification(d2)
    claim = [check_point(c, p2.point) for c in p2.conditions if c.id.endswith("radius_below_claim")]
    assert len(claim) == 2 and all(r.holds is False for r in claim)


def _short(design, t_final=0.3):
    from dataclasses import replace

    return replace(design, simulation=replace(design.simulation, t_final=t_final, dt=1e-3, record_every=1,
                                              transient=0.1))


def test_short_closed_loop_and_delay_buffer(design):
    from idkit.simulation.runner import simulate_run

    run = S.runs(_short(design))[0]
    res = simulate_run(run, compile=False)
    assert res.metrics["finite"]
    assert np.all(np.isfinite(res.states)) and np.all(np.isfinite(res.inputs))
    t = res.time
    # the slave reads q_m1(t - d(t)): compare the recorded delayed value with the master's own
    # recorded trajectory interpolated at t - d(t) (history constant at q_m1(0) = 0.1 for t <= 0)
    qm1 = res.state("q_m1")
    qs1 = res.state("q_s1")
    delayed = qs1 - res.signals["q_s1_minus_delayed_q_m1"]
    td = t - np.array([communication_delay(float(s)) for s in t])
    from scipy.interpolate import CubicHermiteSpline

    spline = CubicHermiteSpline(t, qm1, res.state("dq_m1"))
    expect = np.where(td <= 0, 0.1, spline(np.clip(td, 0, None)))
    np.testing.assert_allclose(delayed, expect, atol=1e-8)
    np.testing.assert_allclose(delayed, np.where(td <= 0, 0.1, np.interp(td, t, qm1)), atol=1e-5)
    assert np.all(delayed[td <= 0] == pytest.approx(0.1, abs=1e-14))
    assert np.ptp(delayed) > 0.02  # the master moved and the slave saw it late
    # errors are the paper's e = q_r - q (8)/(33)
    np.testing.assert_allclose(res.signals["e_s1"], res.state("q_sr1") - qs1, atol=1e-14)
