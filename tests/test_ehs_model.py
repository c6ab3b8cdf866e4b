"""Tests of the 004 EHS model: both forms, their agreement, and the Appendix C split."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from idkit.errors import ModelError
from idkit.models import ehs_pump as E
from idkit.models import get_model
from idkit.references import ReferenceSpec

RNG = np.random.default_rng(4)


def _random_point(rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    x = np.array([rng.uniform(-0.14, 0.14), rng.uniform(-0.2, 0.2), rng.uniform(-1e5, 5e6), rng.uniform(-1e5, 5e6)])
    return x, float(rng.uniform(-60, 60)), float(rng.uniform(-2e3, 2e3))


def _T(p: np.ndarray, names: list[str]) -> np.ndarray:
    A1, A2 = p[names.index("A1")], p[names.index("A2")]
    return np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, A1, -A2], [0, 0, 1, -1]], dtype=float)


def test_shapes_and_shared_parameters() -> None:
    mp, mc = E.build("physical"), get_model("ehs_pump", form="control")
    for m in (mp, mc):
        assert (m.nx, m.nu, m.ny, m.np) == (4, 1, 4, 14)
        assert m.output_names == ["x", "v", "P1", "P2"]
        assert m.uses_input_rate
        assert not [i for i in m.parameters.validate() if i.severity == "error"]
    assert mp.state_names == ["x1", "x2", "p1", "p2"] and mc.state_names == ["x1", "x2", "x3", "dP"]
    assert mp.parameters == mc.parameters
    nom = mp.parameters.as_dict()
    for k, v in E.IDENTIFIED.items():
        assert nom[k] == v
    for k in ("C_cli", "C_cpil", "D1", "beta_e", "M", "b4"):
        assert mp.parameters[k].scale == "log" and mp.parameters[k].unit
    # span of the nominal values, as the issue states (1e-18 .. 1e9 with the bounds)
    assert min(mp.parameters.lower) < 1e-17 and max(mp.parameters.upper) > 1e9
    f = mp.f(0.0, np.zeros(4), 0.0, 0.0, mp.parameters.nominal, [])
    assert np.array(f).shape == (4, 1)


def test_bad_options() -> None:
    with pytest.raises(ModelError):
        E.build("valve")
    with pytest.raises(ModelError):
        E.build(lam3=1.0)
    assert not E.build(input_rate=False).uses_input_rate


def test_rest_and_linear_limit() -> None:
    """At rest with zero pressures and no input nothing moves; at x = v = 0 the chamber rates are linear."""
    m = E.build("physical")
    p = m.parameters.nominal
    assert np.allclose(np.array(m.f(0, np.zeros(4), 0.0, 0.0, p, [])).ravel(), 0.0)
    P1, P2, u = 2e5, 5e4, 3.0
    d = np.array(m.f(0, [0, 0, P1, P2], u, 0.0, p, [])).ravel()
    q = E.IDENTIFIED["D1"] * E.TABLE2["K_dr"] * u
    leak = E.IDENTIFIED["C_cli"] * (P1 - P2)
    beta = E.IDENTIFIED["beta_e"]
    assert d[2] == pytest.approx(beta / E.IDENTIFIED["V10"] * (q - leak), rel=1e-12)
    assert d[3] == pytest.approx(beta / E.IDENTIFIED["V20"] * (-q + leak), rel=1e-12)
    assert d[1] == pytest.approx((E.TABLE2["A1"] * P1 - E.TABLE2["A2"] * P2) / E.IDENTIFIED["M"], rel=1e-12)


@pytest.mark.parametrize("form", ["physical", "control"])
def test_jacobian_against_finite_differences(form: str) -> None:
    m = E.build(form)
    p = m.parameters.nominal
    J = ca.Function("J", [m.x, m.u, m.ud, m.p], [ca.jacobian(m.rhs, m.x), ca.jacobian(m.rhs, m.p)])
    f = m.f
    rng = np.random.default_rng(11)
    for _ in range(3):
        x, u, ud = _random_point(rng)
        if form == "control":
            x = _T(p, m.parameters.names) @ x
        Jx, Jp = (np.array(a) for a in J(x, u, ud, p))
        for i in range(4):
            h = 1e-6 * max(abs(x[i]), 1e-3)
            e = np.zeros(4)
            e[i] = h
            fd = (np.array(f(0, x + e, u, ud, p, [])) - np.array(f(0, x - e, u, ud, p, []))).ravel() / (2 * h)
            assert np.allclose(fd, Jx[:, i], rtol=1e-5, atol=1e-6 * np.abs(Jx).max(axis=1) + 1e-12)
        for j in range(len(p)):
            # relative step 1e-4: sensitivities to relative changes, roundoff ~ eps |f| / 1e-4
            h = 1e-4 * abs(p[j])
            e = np.zeros(len(p))
            e[j] = h
            fd = (np.array(f(0, x, u, ud, p + e, [])) - np.array(f(0, x, u, ud, p - e, []))).ravel() / (2 * h)
            f0 = np.abs(np.array(f(0, x, u, ud, p, []))).ravel()
            err = np.abs(fd - Jp[:, j]) * abs(p[j])
            assert np.all(err <= 1e-6 * np.abs(Jp[:, j]) * abs(p[j]) + 1e-10 * f0 + 1e-300)


@pytest.mark.parametrize("with_load", [False, True])
def test_forms_agree_at_random_points(with_load: bool) -> None:
    """Control-form derivative == T * physical derivative at the mapped state (T linear)."""
    load = ReferenceSpec(kind="smooth_steps", times=(0.5,), levels=(800.0,), rise=0.2) if with_load else None
    mp, mc = E.build("physical", load=load), E.build("control", load=load)
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = np.array([rng.uniform(par.lower, par.upper) if par.name not in E.TABLE2 else par.nominal
                      for par in mp.parameters])
        T = _T(p, mp.parameters.names)
        x, u, ud = _random_point(rng)
        t = float(rng.uniform(0, 1))
        dp = T @ np.array(mp.f(t, x, u, ud, p, [])).ravel()
        dc = np.array(mc.f(t, T @ x, u, ud, p, [])).ravel()
        assert np.allclose(dp, dc, rtol=1e-10, atol=1e-12 * np.abs(dp).max())
        yp = np.array(mp.h(t, x, u, p)).ravel()
        yc = np.array(mc.h(t, T @ x, u, p)).ravel()
        assert np.allclose(yp, yc, rtol=1e-10, atol=1e-6)


def test_forms_agree_along_trajectory() -> None:
    """Integrate both forms with scipy from mapped initial states: the outputs coincide."""
    from scipy.integrate import solve_ivp

    mp, mc = E.build("physical", input_rate=False), E.build("control", input_rate=False)
    p = mp.parameters.nominal
    T = _T(p, mp.parameters.names)

    def u_of(t: float) -> float:
        return 20 * np.sin(2 * np.pi * 2 * t) + 5

    def rhs(m):
        return lambda t, x: np.array(m.f(t, x, u_of(t), 0.0, p, [])).ravel()

    x0 = np.array([0.01, 0.0, 2e5, 1e5])
    kw = dict(method="LSODA", rtol=1e-9, atol=1e-12, t_eval=np.linspace(0, 0.3, 31))
    sp = solve_ivp(rhs(mp), (0, 0.3), x0, **kw)
    sc = solve_ivp(rhs(mc), (0, 0.3), T @ x0, **kw)
    assert sp.success and sc.success
    mapped = T @ sp.y
    assert np.allclose(mapped[0], sc.y[0], atol=1e-7)
    assert np.allclose(mapped[2], sc.y[2], rtol=1e-5, atol=1e-3 * np.abs(mapped[2]).max())
    assert np.all(np.isfinite(sp.y))


def test_control_functions_against_physical() -> None:
    """f4 x3' = f2 + f3 u with x3' from the physical model (independent of the control-form build)."""
    mp = E.build("physical")
    p = mp.parameters.nominal
    pd = mp.parameters.as_dict()
    rng = np.random.default_rng(8)
    for _ in range(10):
        x, u, ud = _random_point(rng)
        d = np.array(mp.f(0, x, u, ud, p, [])).ravel()
        x3dot = pd["A1"] * d[2] - pd["A2"] * d[3]
        fs = E.control_functions(x[0], x[1], x[2] - x[3], pd["K_dr"] * ud, pd, 1000.0, 2.0)
        rhs = float(ca.evalf(fs["f2"] + fs["f3"] * u))
        assert float(ca.evalf(fs["f4"])) * x3dot == pytest.approx(rhs, rel=1e-9, abs=1e-9 * abs(rhs) + 1e-25)
        # mechanical part: f0 v' = x3 + f1
        x3 = pd["A1"] * x[2] - pd["A2"] * x[3]
        assert pd["M"] * d[1] == pytest.approx(x3 + float(ca.evalf(fs["f1"])), rel=1e-10)


@pytest.mark.parametrize("form", ["physical", "control"])
def test_linear_split_is_exact(form: str) -> None:
    """Appendix C: Xi^T Y + nu == f for every f_i, at random states and parameters; nu2 vanishes."""
    m = E.build(form)
    terms = E.linear_split(m)
    assert set(terms) == {"f0", "f1", "f2", "f3", "f4"}
    outs = []
    for k in sorted(terms):
        t = terms[k]
        assert t.Y.shape == t.Xi.shape and t.Y.shape[0] == len(t.xi_names)
        outs += [ca.dot(t.Xi, t.Y) + t.nu - t.f, t.f, t.nu]
    F = ca.Function("F", [m.x, m.ud, m.p], outs)
    rng = np.random.default_rng(9)
    for _ in range(20):
        p = np.array([rng.uniform(par.lower, par.upper) for par in m.parameters])
        x, _, ud = _random_point(rng)
        if form == "control":
            x = _T(p, m.parameters.names) @ x
        vals = [float(v) for v in F(x, ud, p)]
        for i in range(5):
            res, f, nu = vals[3 * i: 3 * i + 3]
            assert abs(res) <= 1e-12 * abs(f) + 1e-30
        assert abs(vals[3 * 2 + 2]) <= 1e-12 * abs(vals[3 * 2 + 1]) + 1e-30  # nu2 == 0 for the logistic sm
    # parameter vectors are the model parameters of Appendix C
    assert terms["f2"].xi_names == ("V10", "V20", "C_cli", "C_cpil")
    assert terms["f1"].xi_names == ("b1", "b23", "b4")


def test_open_loop_log_generation() -> None:
    """The identification developer's use: a short open-loop random-input record at 2 ms is finite."""
    from idkit.identification.openloop import simulate

    m = E.build("physical")
    t = np.arange(0, 0.4, 0.002)
    u = np.repeat(np.random.default_rng(0).uniform(-20, 20, len(t) // 20), 20)[: len(t)].reshape(-1, 1)
    y, x = simulate(m, t, u, hold="foh", substeps=4)
    assert y.shape == (len(t), 4) and np.all(np.isfinite(y))
    assert np.abs(y[:, 0]).max() < 0.15
