"""Li et al. 2020: controllers (15)-(20), (26)-(38), baselines, Remark 4/5 conditions, scenarios."""
from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from idkit.certification.conditions import Condition, check_point
from idkit.controller import ControllerBuilder
from idkit.controllers import li2020 as L
from idkit.errors import ModelError
from idkit.models.piezo_boucwen import build, theta_bound
from idkit.scenario import load_design

SF_TOML = "design/li2020_piezo_sf.toml"
OF_TOML = "design/li2020_piezo_of.toml"


@pytest.fixture(scope="module")
def plant():
    return build()


def _fun(ctrl, exprs):
    """Function of (x, xc, g, r, d) for the given expressions."""
    return ca.Function("f", [ctrl.plant.x, ctrl.xc, ctrl.g, ctrl.r, ctrl.d], exprs)


# ------------------------------------------------------------------------------------------- structure
def test_structure_of_the_four_controllers(plant):
    x1, x2, th = plant.state("x1"), plant.state("x2"), plant.state("theta")
    sf = L.state_feedback(plant)
    assert sf.measured == ("x1", "x2") and [d.name for d in sf.delays] == ["theta_h"]
    assert sf.delays[0].tau == pytest.approx(1e-3)
    assert ca.depends_on(sf.law, x2) and not ca.depends_on(sf.law, th) and ca.depends_on(sf.law, sf.d)
    assert sf.state_names == ["D_hat", "F_hat", "M_hat", "B_hat", "xi"]
    assert sf.xc0.tolist() == [0.2, 1.2, 0.6, 1.0, 0.1]
    of = L.output_feedback(plant)
    assert of.measured == ("x1",)
    for e in (of.law, of.rhs):
        assert not ca.depends_on(e, x2) and not ca.depends_on(e, th)
    assert ca.depends_on(of.law, x1) and ca.depends_on(of.law, of.d)
    for c in (L.state_feedback(plant, tde=False), L.output_feedback(plant, tde=False)):
        assert c.d.numel() == 0 and not ca.depends_on(c.law, th)
    p = L.pid(plant, kp=1.0, ki=1.0, kd=1.0, tf=0.01)
    assert p.measured == ("x1",) and not ca.depends_on(p.law, x2)


def test_structural_check_rejects_x2_in_an_output_feedback_law(plant):
    cb = ControllerBuilder("bad", plant)
    cb.reference("xd", 1)
    cb.law("v", -plant.state("x2"))
    with pytest.raises(ModelError, match="undeclared"):
        cb.build(measured=["x1"])
    cb2 = ControllerBuilder("bad2", plant)
    cb2.law("v", -plant.state("theta"))
    with pytest.raises(ModelError):
        cb2.build(measured=["x1", "x2"], delay_only=["theta"])  # theta only allowed inside a delay


def test_unknown_gain_or_plant_is_rejected(plant):
    with pytest.raises(ModelError):
        L.state_feedback(plant, gains={"c3": 1.0})
    with pytest.raises(ModelError):
        L.output_feedback(build(input="u"))


# ------------------------------------------------------------------------------------------- laws
def test_state_feedback_law_and_adaptive_laws_by_hand(plant):
    sf = L.state_feedback(plant)
    g = dict(L.SF_GAINS)
    x = np.array([0.3, -0.2, 0.1])
    xc = np.array([0.25, 1.1, 0.7, 0.9, 0.5])  # D_hat, F_hat, M_hat, B_hat, xi
    r = np.array([0.5, 1.2, -0.8])             # xd, xd', xd''
    th_h = 0.05
    f = _fun(sf, [sf.law, sf.rhs])
    v, rhs = (np.array(o, dtype=float).ravel() for o in f(x, xc, sf.gains.nominal, r, [th_h]))
    Dh, Fh, Mh, Bh, xi = xc
    z1 = x[0] - r[0]
    a1 = -g["c1"] * z1
    z2 = x[1] - r[1] - a1
    a1d = -g["c1"] * (x[1] - r[1])
    v0 = (-z1 - g["c2"] * z2 - g["Kv"] * (z2 + xi) - g["mu2"] * th_h + Dh * x[1] + Fh * x[0]
          + Mh * (r[2] + a1d) - Bh * math.tanh(z2 / g["varsigma"]))
    assert v[0] == pytest.approx(v0 / g["mu1"], rel=1e-13)
    u = max(-3.0, min(3.0, v[0]))
    du = u - v[0]
    xi_dot = -g["K"] * xi - (abs(z2 * g["mu1"] * du) + (g["mu1"] / 2) ** 2 * du**2) / xi + g["mu1"] * (v[0] - u)
    np.testing.assert_allclose(rhs, [-g["gamma_D"] * z2 * x[1], -g["gamma_F"] * z2 * x[0],
                                     -g["gamma_M"] * z2 * (r[2] + a1d), g["gamma_B"] * abs(z2), xi_dot], rtol=1e-12)
    # sign variant of (15)
    sg = L.state_feedback(plant, robust="sign")
    vs = float(_fun(sg, [sg.law])(x, xc, sg.gains.nominal, r, [th_h]))
    assert vs == pytest.approx((v0 + Bh * math.tanh(z2 / g["varsigma"]) - Bh * np.sign(z2)) / g["mu1"])


def test_output_feedback_law_observer_and_sigma_modification(plant):
    of = L.output_feedback(plant)
    g = dict(L.OF_GAINS)
    x = np.array([0.3, 5.0, 0.1])  # x2 must not matter
    xc = np.array([0.29, 0.004, 0.25, 1.1, 0.7, 0.9, 0.005])  # omega1, omega2, D, F, M, B, xi1 (inside band)
    r = np.array([0.5, 1.2, -0.8])
    f = _fun(of, [of.law, of.rhs])
    v, rhs = (np.array(o, dtype=float).ravel() for o in f(x, xc, of.gains.nominal, r, [0.05]))
    w1, w2, Dh, Fh, Mh, Bh, xi1 = xc
    eps = g["eps"]
    x2h = w2 / eps
    z1 = x[0] - r[0]
    z2h = x2h - r[1] + g["c1"] * z1
    a1d = -g["c1"] * (x2h - r[1])
    v0 = (-z1 - (g["c21"] + g["d1"]) * z2h - g["Kv1"] * (z2h + xi1) - g["mu2"] * 0.05 + Dh * x2h + Fh * x[0]
          + Mh * (r[2] + a1d) - Bh * math.tanh(z2h / g["varsigma"]))
    assert v[0] == pytest.approx(v0, rel=1e-13)
    np.testing.assert_allclose(rhs, [
        w2 / eps, (-g["lambda1"] * w2 - w1 + x[0]) / eps,
        -g["gamma_D1"] * (z2h * x2h + g["sigma_D"] * Dh), -g["gamma_F1"] * (z2h * x[0] + g["sigma_F"] * Fh),
        -g["gamma_M1"] * (z2h * (r[2] + a1d) + g["sigma_M"] * Mh), g["gamma_B1"] * (abs(z2h) - g["sigma_B"] * Bh),
        0.0], rtol=1e-12, atol=1e-15)
    # the observer (28)-(29) is linear with characteristic polynomial eps^2 s^2 + lambda1 eps s + 1
    jac = ca.Function("A", [of.plant.x, of.xc, of.g, of.r, of.d], [ca.jacobian(of.rhs[:2], of.xc[:2])])
    A = np.array(jac(x, xc, of.gains.nominal, r, [0.05]), dtype=float)
    roots = np.roots([eps**2, g["lambda1"] * eps, 1.0])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(roots), rtol=1e-10)


@pytest.mark.parametrize("quad_extra", [False, True])
def test_auxiliary_system_satisfies_14_outside_the_dead_band(quad_extra):
    rng = np.random.default_rng(1)
    xi, z2, v, K, mu1, sigma = (ca.SX.sym(n) for n in ("xi", "z2", "v", "K", "mu1", "sigma"))
    u = ca.fmin(ca.fmax(v, -3), 3)
    quad = (mu1 / 2) ** 2 + (0.5 if quad_extra else 0.0)
    f = ca.Function("f", [xi, z2, v, K, mu1, sigma], [L._aux_rate(xi, z2, v, u, mu1, K, sigma, quad)])
    for _ in range(20):
        xv, zv, vv = rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-8, 8)
        Kv_, m1 = rng.uniform(1, 20), rng.uniform(0.5, 2)
        uv = max(-3, min(3, vv))
        du = uv - vv
        rate = float(f(xv, zv, vv, Kv_, m1, 0.1))
        if abs(xv) >= 0.1:
            # (14): xi xi' = -K xi^2 - quad du^2 - |z2 mu1 du| - mu1 du xi
            q = (m1 / 2) ** 2 + (0.5 if quad_extra else 0.0)
            assert xv * rate == pytest.approx(-Kv_ * xv**2 - q * du**2 - abs(zv * m1 * du) - m1 * du * xv, rel=1e-12)
        else:
            assert rate == 0.0
    assert float(f(0.05, 1.0, 10.0, 10.0, 1.0, 0.1)) == 0.0


def test_pid_pole_placement_places_a_triple_pole():
    M, D, F, mu1, p = 1.3, 0.2, 2.0, 0.7, 4.0
    g = L.pid_pole_placement(M, D, F, mu1, p)
    roots = np.roots([M, D + mu1 * g["kd"], F + mu1 * g["kp"], mu1 * g["ki"]])
    np.testing.assert_allclose(roots, [-p, -p, -p], atol=1e-4)
    assert L.pid_pole_placement(1.0, 0.15, 1.0, 1.0, 4.0) == pytest.approx({"kp": 47.0, "ki": 64.0, "kd": 11.85})


def test_pid_law_and_anti_windup(plant):
    c = L.pid(plant, kp=47.0, ki=64.0, kd=11.85, tf=0.005, u_max=3.0)
    f = _fun(c, [c.law, c.rhs])
    # e = xd - x1 = 0.01, x1' estimate = (x1 - q)/tf = 0.4; v = 0.47 + 0.2 + 11.85 (0.5 - 0.4)
    v, rhs = (np.array(o, dtype=float).ravel() for o in f([0.49, 0, 0], [0.488, 0.2], c.gains.nominal, [0.5, 0.5], []))
    assert v[0] == pytest.approx(0.47 + 0.2 + 11.85 * 0.1)
    np.testing.assert_allclose(rhs, [0.4, 64.0 * 0.01])
    # saturated with e of the sign of v: the integral stops
    v, rhs = (np.array(o, dtype=float).ravel() for o in f([0.0, 0, 0], [0.0, 0.0], c.gains.nominal, [0.5, 0.0], []))
    assert v[0] > 3 and rhs[1] == 0.0


# ------------------------------------------------------------------------------------------- conditions
def _by_id(conds):
    return {c.id: c for c in conds}


def test_remark4_at_the_paper_point_and_failures():
    c = _by_id(L.remark4_conditions())
    pt = {k: v for k, v in L.SF_GAINS.items()}
    assert check_point(c["remark4.a"], pt).value == pytest.approx(0.5)
    assert check_point(c["remark4.b"], pt).value == pytest.approx(10 - 1 - 0.5)
    assert all(check_point(x, pt).holds for x in c.values())
    r = check_point(c["remark4.a"], {**pt, "Kv": "0.5"})  # exactly on the boundary: strict fails
    assert r.holds is False
    r = check_point(c["remark4.b"], {**pt, "K": 2.0, "Kv": 1.5})  # 2 - 1 - 1.125 < 0
    assert r.holds is False and r.value == pytest.approx(-0.125)
    assert check_point(c["remark4.positive.gamma_D"], {**pt, "gamma_D": 0.0}).holds is False


def _of_point(beta=0.01):
    return {**L.OF_GAINS, "beta": beta}


def test_remark5_margins_by_hand():
    c = _by_id(L.remark5_conditions())
    pt = _of_point(0.01)
    hand = {
        "remark5.a": 10 - 0.005 - 100 * 0.01 / 2 - 10 * 0.01 / 2,      # proof's c1^2 beta / 2
        "remark5.b": 0.2 - 10 * 0.01 / 2 + 0.5 - 1 - 0.005 + 0.5,
        "remark5.c": 10 - 1 - 0.5,
        "remark5.d": 17.5 - 1 - 5 - 0.01,
        "remark5.e": 1.05 - 1,
        "remark5.f": 72.5 - 0.5 - 5 - 50,
        "remark5.g": 1.0,
    }
    for k, val in hand.items():
        r = check_point(c[k], pt)
        assert r.value == pytest.approx(val, rel=1e-12) and r.holds is True
    assert check_point(c["remark5.b"], _of_point(0.04)).holds is False
    assert check_point(c["remark5.e"], {**pt, "sigma_F": "2"}).holds is False  # sigma_F/2 - 1 = 0 exactly


def test_largest_admissible_beta():
    # decimal strings are exact inputs: the ball must contain the exact 2/55
    out = L.largest_admissible(L.remark5_conditions(), {k: repr(v) for k, v in L.OF_GAINS.items()}, "beta")
    # remark5.b: 0.2 - 5.5 beta > 0 -> beta < 2/55; remark5.a: beta < 10/55.5; remark5.d: beta < 11.5
    assert out["admissible"] and out["binding"] == "remark5.b"
    exact = float(Fraction(2, 55))
    assert out["lower"] <= exact <= out["upper"] and out["upper"] - out["lower"] < 1e-15
    assert out["limits"]["remark5.a"] == pytest.approx(10 / 55.5)
    assert out["limits"]["remark5.d"] == pytest.approx(11.5)
    # c21 = 0.1: b at beta = 0 is 0.05 -> beta < 0.05/5.5
    out = L.largest_admissible(L.remark5_conditions(), {**L.OF_GAINS, "c21": 0.1}, "beta")
    assert out["sup"] == pytest.approx(0.05 / 5.5)
    # a beta-free condition failing: nothing admissible
    out = L.largest_admissible(L.remark5_conditions(), {**L.OF_GAINS, "sigma_F": 1.9}, "beta")
    assert not out["admissible"] and out["failing"] == ["remark5.e"]
    bad = Condition("sq", "1 - beta^2 > 0", lambda v, ops: 1 - v["beta"] ** 2, True, "", ("beta",))
    with pytest.raises(ValueError, match="affine"):
        L.largest_admissible([bad], {}, "beta")


def test_kappa1_c1_and_omega_by_hand():
    xdd = 2 * (math.pi / 2) ** 2
    v = {**_of_point(0.01), "M": 1.0, "D": 0.15, "F": 1.0, "B": 0.01, "xd_sup": 2.0, "xdd_sup": xdd}
    # entries of (53): the gamma_F1 one, 2e-5 * 0.05 = 1e-6, is the smallest
    assert L.kappa1(v) == pytest.approx(1e-6, rel=1e-9)
    # with gamma_F1 = 1 the smallest is 2 gamma_B1 (sigma_B - 1) = 0.02 (the printed 2 gamma_M1 (...) = 0.002)
    assert L.kappa1({**v, "gamma_F1": 1.0}) == pytest.approx(0.02)
    c1 = (0.2 * 0.01 + 0.005 * 4 + 1.05 * 1 + 0.005 * xdd**2 + 72.5 * 1 + (35.01 / 2) * 0.0225 + 0.005 * 4
          + 0.005 + 0.005 + 0.005 + 0.1 * 0.01 + 0.005 + 0.0)
    assert L.c1_bound(v) == pytest.approx(c1, rel=1e-12)
    ini = {"z1_0": 0.2, "z2_0": -1.0, "xi1_0": 0.02, "D_hat0": 0.2, "F_hat0": 1.3, "M_hat0": 0.6, "B_hat0": 0.8}
    v.update(ini)
    v20 = 0.02 + 0.5 + 0.0002 + 0.0025 / 0.002 + 0.09 / 2e-5 + 0.16 / 0.002 + 0.79**2 / 0.02
    om = L.omega_radius(v)
    assert om["V2_0"] == pytest.approx(v20, rel=1e-12)
    assert om["radius"] == pytest.approx(math.sqrt(2 * (v20 + c1 / 1e-6)), rel=1e-9)
    # the same formulas in ball arithmetic
    from idkit.certification.conditions import ARB, exact_arb
    ball = L.omega_radius({k: exact_arb(x) for k, x in v.items()}, ARB)["radius"]
    assert float(ball.lower()) <= om["radius"] * (1 + 1e-12) and float(ball.upper()) >= om["radius"] * (1 - 1e-12)


# ------------------------------------------------------------------------------------------- scenarios
def test_design_files_parse_and_runs_are_labelled():
    mod, d = load_design(SF_TOML)
    assert mod.NAME == "li2020_piezo_sf" and d.gains.c2 == 17.2 and d.plant.u_max == 3.0
    labels = [r.label for r in mod.runs(d)]
    assert labels == ["proposed", "proposed_h0.01", "bounded_disturbance", "pid"]
    for r in mod.runs(d):
        assert r.t_final == 20.0 and r.dt == 1e-3 and r.transient == 5.0
        assert r.constraints[0].signal == "u" and r.constraints[0].limit == 3.0
    mod2, d2 = load_design(OF_TOML)
    assert mod2.NAME == "li2020_piezo_of" and d2.observer.eps == 0.0197 and d2.gains.sigma_M == 145.0
    assert [r.label for r in mod2.runs(d2)] == labels
    assert mod2.runs(d2)[0].controller.measured == ("x1",)


def test_design_errors_name_the_key(tmp_path):
    from idkit.errors import DesignError

    p = tmp_path / "bad.toml"
    p.write_text('scenario = "li2020_piezo_sf"\n[gains]\nc1 = -1.0\n')
    with pytest.raises(DesignError, match="gains.c1"):
        load_design(str(p))
    p.write_text('scenario = "li2020_piezo_of"\n[plant]\nbeta = 0.4\nchi = 0.5\n')
    with pytest.raises(DesignError, match="beta > |chi|"):
        load_design(str(p))


def test_certification_problems():
    mod, d = load_design(SF_TOML)
    cp = mod.certification(d)
    assert {c.id for c in cp.conditions} >= {"remark4.a", "remark4.b"}
    assert cp.point["K"] == 10.0 and cp.box_gains == ("c1", "c2", "K", "Kv")
    assert all(check_point(c, cp.point).holds for c in cp.conditions)
    assert cp.extra["theta_bound_lemma1"] == pytest.approx(theta_bound(1.0, 0.5, 2.0))
    mod2, d2 = load_design(OF_TOML, ["certification.measure=false"])
    cp2 = mod2.certification(d2)
    assert cp2.extra["beta_max"] == pytest.approx(2 / 55) and cp2.extra["beta_binding"] == "remark5.b"
    assert cp2.extra["eps_l2_max"] == pytest.approx(math.sqrt(2 / 55))
    assert cp2.point["z2_0"] == pytest.approx(0.0 - 2 * math.pi / 2 + 10 * 0.2)
    assert cp2.extra["omega55"]["kappa1"] == pytest.approx(1e-6)
    assert all(check_point(c, cp2.point).holds for c in cp2.conditions)
    # identified plant values enter kappa_1 (through M) and C_1
    cp3 = mod2.certification(d2, identified={"M": 2.0})
    assert cp3.point["M"] == 2.0 and cp3.extra["omega55"]["C1"] > cp2.extra["omega55"]["C1"]


# ------------------------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("toml", [SF_TOML, OF_TOML])
def test_short_closed_loop_is_finite_and_respects_saturation(toml):
    from idkit.simulation.runner import simulate_run

    mod, d = load_design(toml, ["simulation.t_final=0.5", "simulation.transient=0.25"])
    bound = theta_bound(d.plant.beta, d.plant.chi, d.plant.n)
    for run in mod.runs(d):
        res = simulate_run(run)
        m = res.metrics
        assert m["finite"], run.label
        assert not m["constraints"][0]["violated"]
        u = res.signals["u"]
        assert np.all(np.isfinite(res.states)) and np.max(np.abs(u)) <= d.plant.u_max + 1e-12
        assert np.max(np.abs(res.state("theta"))) <= bound + 1e-6
        # the command is clipped, the applied voltage is sat(v)
        np.testing.assert_allclose(u, np.clip(res.inputs[:, 0], -d.plant.u_max, d.plant.u_max), atol=1e-12)
        if run.label == "proposed":
            # TDE (16) with h = dt: Gamma_hat(t_k) = mu2 theta(t_{k-1}) exactly (history constant for t <= 0)
            th = res.state("theta")
            np.testing.assert_allclose(res.signals["Gamma_hat"][1:], d.plant.mu2 * th[:-1], atol=1e-12)
            assert res.signals["Gamma_hat"][0] == d.plant.mu2 * d.initial.theta


@pytest.mark.slow
@pytest.mark.parametrize("toml", [SF_TOML, OF_TOML])
def test_full_horizon_runs_are_finite(toml):
    from idkit.simulation.runner import simulate_run

    mod, d = load_design(toml)
    for run in mod.runs(d):
        m = simulate_run(run).metrics
        assert m["finite"] and not m["constraints"][0]["violated"], run.label
