"""Tests of 001's IT2FNN controls, their conditions and Riccati-like equations, and the scenarios."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sl

from idkit.certification.conditions import check_point
from idkit.controllers.do2020 import (A_CHAIN, B_CHAIN, IT2FNNSpec, compared_control1, conditions_control1,
                                      conditions_control2, control1, control2, it2fnn_firing, it2fnn_output,
                                      it2fnn_regressor, passive, riccati_M_control1, riccati_M_control2,
                                      riccati_problem_control1, riccati_problem_control2)
from idkit.design import parse_design, read_toml
from idkit.models.seat_mr import build
from idkit.scenarios import do2020_control1 as sc1
from idkit.scenarios import do2020_control2 as sc2

P_ADM = np.array([[2.0, 0.5], [0.5, 1.5]])


def _eval(expr_fn, pts):
    h = ca.SX.sym("h", 2)
    f = ca.Function("f", [h], [expr_fn([h[0], h[1]])])
    return [np.array(f(p)).ravel() for p in pts]


def test_it2fnn_firing_and_normalisation():
    spec = IT2FNNSpec()
    assert spec.n_rules == 9 and spec.n_weights == 18
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-3, 3, 50)])
    lows = _eval(lambda h: it2fnn_firing(h, spec)[0], pts)
    ups = _eval(lambda h: it2fnn_firing(h, spec)[1], pts)
    xis = _eval(lambda h: it2fnn_regressor(h, spec), pts)
    for lo, up, xi in zip(lows, ups, xis):
        assert np.all(lo > 0) and np.all(lo <= up + 1e-300) and np.all(up <= 1)
        assert np.all(xi >= 0) and np.all(xi <= 0.5) and xi.sum() == pytest.approx(1.0, rel=1e-12)
        np.testing.assert_allclose(xi[:9] * 2, lo / lo.sum(), rtol=1e-10)  # Phi_l of (2)
        np.testing.assert_allclose(xi[9:] * 2, up / up.sum(), rtol=1e-10)  # Phi_r of (2)
    # at a centre the upper firing of that rule is 1 (centre (0, 0) is rule 4 of the 3x3 grid)
    up0 = _eval(lambda h: it2fnn_firing(h, spec)[1], [[0.0, 0.0]])[0]
    assert up0[4] == pytest.approx(1.0)


def test_it2fnn_output_is_bounded_by_weights():
    spec = IT2FNNSpec()
    w = np.random.default_rng(1).uniform(-2, 5, spec.n_weights)
    outs = _eval(lambda h: it2fnn_output(h, ca.DM(w), spec), [[0.01, 0.2], [-0.2, 2.0], [0.5, -4.0]])
    for o in outs:
        assert w.min() - 1e-12 <= o[0] <= w.max() + 1e-12
    const = _eval(lambda h: it2fnn_output(h, ca.DM(np.full(18, 3.25)), spec), [[0.02, -0.1]])[0]
    assert const[0] == pytest.approx(3.25, rel=1e-12)  # (2) with equal weights returns the weight


def test_riccati_M_hand_values():
    assert riccati_M_control1(0.65, 0.65, 0.1)[1, 1] == pytest.approx(2 / 0.65**2 - 6.5)
    assert riccati_M_control1(0.65, 0.65, 0.1)[1, 1] == pytest.approx(-1.766272189, rel=1e-9)
    assert riccati_M_control2(0.65, 0.65, 0.65, 0.65, 0.1)[1, 1] == pytest.approx(4 / 0.65**2 - 13.0)
    assert riccati_M_control1(0.65, 0.65, 0.1)[0, 0] == 0.0


def test_table1_riccati_has_no_solution_and_a_non_solution_is_refused():
    prob = riccati_problem_control1(0.65, 0.65, 0.1, -2 * np.eye(2), (0.0001, 1.0))
    P, sol, verdict = sc1.solve_checked(prob)
    assert P is None and not sol.exists
    ev = np.asarray(sol.hamiltonian_eigenvalues)
    assert np.min(np.abs(ev.real)) < 1e-9  # an imaginary-axis pair: no stabilising solution
    # a plausible candidate (the admissible problem's stabilising P, Q = +2 I) is not a solution of (20):
    # idkit's own residual sees exactly -4 I (older scipy returned such a P for Table 1 without error;
    # scipy 1.17 raises; the test relies on neither)
    admissible = riccati_problem_control1(0.65, 0.65, 0.1, 2 * np.eye(2), (0.0001, 1.0))
    P_adm, _, _ = sc1.solve_checked(admissible)
    assert P_adm is not None
    res = A_CHAIN.T @ P_adm + P_adm @ A_CHAIN + P_adm @ prob.M @ P_adm + prob.Q
    np.testing.assert_allclose(res, -4 * np.eye(2), atol=1e-9)
    # the independent argument: M22 P12^2 + Q11 = 0 has no real P12 when M22 < 0 < -Q11
    c = prob.M[1, 1]
    assert c < 0 < -prob.Q[0, 0]


def test_admissible_riccati_matches_scipy_lqr():
    for prob in (riccati_problem_control1(0.65, 0.65, 0.1, 2 * np.eye(2), (0.0001, 1.0)),
                 riccati_problem_control2(0.65, 0.65, 0.65, 0.65, 0.1, 2 * np.eye(2), (0.0001, 1.0))):
        P, sol, _ = sc1.solve_checked(prob)
        assert P is not None and sol.exists and sol.stabilizing
        c = prob.M[1, 1]
        X = sl.solve_continuous_are(A_CHAIN, B_CHAIN, prob.Q, np.array([[-1.0 / c]]))  # LQR, independent
        np.testing.assert_allclose(P, X, rtol=1e-9)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert np.all(np.linalg.eigvals(A_CHAIN + prob.M @ P).real < 0)


def test_conditions_against_hand_values():
    pt1 = {"K1": 0.0001, "K2": 1.0, "rho": 0.65, "beta_min": 0.65, "R": 0.1, "Q11": -2.0, "Q12": 0.0, "Q22": -2.0}
    r = {c.id: check_point(c, pt1) for c in conditions_control1()}
    assert r["def.Ai_hurwitz"].holds is True and r["def.Ai_hurwitz"].value == pytest.approx(1e-4)
    assert r["eq20.rho_range"].holds is True and r["eq20.rho_range"].value == pytest.approx(0.35)
    assert r["eq20.Q_posdef"].holds is False and r["eq20.Q_posdef"].value == pytest.approx(-2.0)
    assert r["eq20.M_negsemidef"].value == pytest.approx(6.5 - 2 / 0.4225)
    pt2 = {"K1": 0.0001, "K2": 1.0, "rho": 0.65, "rho1": 0.65, "rho2": 0.65, "beta_min1": 0.65, "beta_min2": 0.65,
           "R": 0.1, "Q11": 2.0, "Q12": 0.0, "Q22": 2.0}
    r2 = {c.id: check_point(c, pt2) for c in conditions_control2()}
    assert r2["eq53.rho_identity"].holds is False  # 1/0.65^2 != 2/0.65^2
    assert r2["eq53.rho_identity"].value == pytest.approx(-1 / 0.4225)
    assert r2["eq53.rho_range"].value == pytest.approx(0.65 / np.sqrt(2))
    assert r2["eq41.Q_posdef"].holds is True
    ok = dict(pt2, rho=0.65 / np.sqrt(2))
    assert check_point([c for c in conditions_control2() if c.id == "eq53.rho_identity"][0],
                       {k: str(v) if k != "rho" else v for k, v in ok.items()}).value == pytest.approx(0, abs=1e-12)


def test_hurwitz_condition_agrees_with_eigenvalues():
    cond = [c for c in conditions_control1() if c.id == "def.Ai_hurwitz"][0]
    rng = np.random.default_rng(5)
    for K1, K2 in rng.uniform(-1, 2, (40, 2)):
        hurwitz = np.all(np.linalg.eigvals(A_CHAIN - B_CHAIN @ np.array([[K1, K2]])).real < 0)
        assert (check_point(cond, {"K1": K1, "K2": K2}).holds is True) == hurwitz


def test_control1_law_at_initial_estimates():
    plant = build()
    c = control1(plant, P_ADM)
    assert c.nxc == 18 + 18 + 1 + 1 and c.measured == ("xs", "vs")
    xs, vs = 0.02, -0.3
    lawf = ca.Function("u", [plant.x, c.xc, c.g], [c.law])
    u = float(lawf([xs, vs, 0, 0], c.xc0, c.gains.nominal))
    bb, g0 = 1 / 0.06**2, 1 / 15
    s = 0.5 * xs + 1.5 * vs
    expect = -(bb / g0) * (0.0001 * xs + 1.0 * vs) - (bb / g0) * s / 0.1 - (0.0048 + 0.07) / 0.65
    assert u == pytest.approx(expect, rel=1e-12)
    c2 = control2(plant, P_ADM)
    assert c2.nxc == c.nxc + 1  # v_hat of (46)
    u2 = float(ca.Function("u", [plant.x, c2.xc, c2.g], [c2.law])([xs, vs, 0, 0], c2.xc0, c2.gains.nominal))
    assert u2 == pytest.approx(expect, rel=1e-12)  # v_hat(0) = 0 so u4 = 0
    rhs = ca.Function("r", [plant.x, c2.xc, c2.g], [c2.rhs])
    xc = c2.xc0.copy()
    xc[c2.state_names.index("v_hat")] = 0.0
    r = np.array(rhs([xs, vs, 0, 0], xc, c2.gains.nominal)).ravel()
    assert r[c2.state_names.index("v_hat")] == pytest.approx(700 / 0.65 * s**2)  # (46)
    assert r[c2.state_names.index("D_hat")] == pytest.approx(700 / 0.06 * s)  # (24)


def test_compared_control_and_passive_build():
    plant = build()
    cc = compared_control1(plant, P_ADM)
    assert cc.nxc == 37 and "bb" not in cc.state_names
    lawf = ca.Function("u", [plant.x, cc.xc, cc.g], [cc.law])
    xs, vs = 0.02, -0.3
    v = -(0.3 * xs + vs) - (0.5 * xs + 1.5 * vs) / 0.1
    u = float(lawf([xs, vs, 0, 0], cc.xc0, cc.gains.nominal))
    assert u == pytest.approx(v / (0.06 / 15) + 0.0 + 0.08 * np.tanh(v / 1e-3), rel=1e-12)
    assert passive(plant).nxc == 0


def test_design_files_parse_and_certification_findings():
    for mod, path in ((sc1, "design/do2020_seat_control1.toml"), (sc2, "design/do2020_seat_control2.toml")):
        raw = read_toml(path)
        assert raw["scenario"] == mod.NAME
        d = parse_design(raw, mod.Design, file=path)
        cert = mod.certification(d)
        text = " ".join(cert.findings)
        assert "no stabilising solution" in text and "closest admissible" in text
        assert cert.extra["run_setting"] == "admissible"
        assert [r.equation for r in cert.riccati][0] in ("eq20", "eq41")
        labels = [r.label for r in mod.runs(d)]
        assert len(labels) == 6 and any(lbl.startswith("passive") for lbl in labels)


def test_short_closed_loop_is_finite_and_force_bounded():
    simulate = pytest.importorskip("idkit.simulation.runner")
    d = sc2.Design(scenario=sc2.NAME, simulation=sc1.Simulation(t_final=0.3, roads=("bump",)))
    for run in sc2.runs(d):
        res = simulate.simulate_run(run, compile=False)
        assert res.metrics["finite"], run.label
        F = res.signals["F_MR"]
        assert np.all(np.isfinite(F)) and np.max(np.abs(F)) <= 1000.0 + 1e-9
        assert res.metrics["tracking_rmse"]["xs"] > 0
        # the input delay: nothing reaches the plant before tau = 0.1 s
        assert np.all(F[res.time < 0.1 - 1e-9] == 0.0)
