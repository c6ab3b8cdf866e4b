"""Open-loop CasADi RK4 simulator against scipy's solve_ivp, and its sensitivities against finite differences."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from idkit.identification.inputs import evaluate
from idkit.models import get_model
from idkit.identification.openloop import OpenLoop, choose_substeps, simulate


def _log(n=801, dt=2.5e-3, seed=3):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    T = n * dt
    ks = np.arange(1, 12)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    u = np.sum(np.cos(2 * np.pi * np.outer(t, ks) / T + ph), axis=1)
    return t, 2.0 * u / np.max(np.abs(u))


@pytest.mark.parametrize("hold, tol", [("foh", 1e-6), ("bandlimited", 3e-5)])
def test_matches_solve_ivp(hold, tol):
    """Reference: DOP853 at rtol 1e-11 restarted at every sample (the FOH rate jumps there).

    The bandlimited tolerance is looser: ``|u'|`` in the Bouc-Wen law has kinks
    inside the sample intervals, where fixed-step RK4 drops to low order.
    """
    m = get_model("piezo_boucwen", input="u")
    t, u = _log(n=201, dt=5e-3)
    p = m.parameters.nominal
    f = m.f
    x = m.x0.copy()
    ref = [x]
    for k in range(t.size - 1):
        slope = (u[k + 1] - u[k]) / (t[k + 1] - t[k])

        def rhs(tt, xx, k=k, slope=slope):
            v, dv = evaluate(t, u, np.array([tt]), hold)
            if hold == "foh":  # the interval's own slope at its end points
                dv = np.array([[slope]])
            return np.array(f(tt, xx, v[0], dv[0], p, ca.DM(0, 1))).ravel()

        x = solve_ivp(rhs, (t[k], t[k + 1]), x, rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
        ref.append(x)
    ref = np.array(ref)
    y, xs = simulate(m, t, u[:, None], hold=hold, substeps=16)
    np.testing.assert_allclose(xs, ref, atol=tol * np.max(np.abs(ref)))
    np.testing.assert_allclose(y[:, 0], ref[:, 0], atol=tol * np.max(np.abs(ref[:, 0])))


def test_sensitivities_vs_finite_differences():
    m = get_model("piezo_boucwen", input="u")
    t, u = _log(n=301)
    ol = OpenLoop(m, t, u[:, None], "bandlimited", 2)
    th = ca.SX.sym("th", 4)
    p = ca.vertcat(th[0], ca.DM(m.parameters.nominal[1:3]), 10**th[1], ca.DM(m.parameters.nominal[4:]))
    x0 = ca.vertcat(th[2], th[3], 0.0)
    fs = ol.sensitivities(th, p, x0)
    th0 = np.array([1.1, 0.05, 0.1, -0.2])
    Y, dY = (np.array(a) for a in fs(th0))
    pf = ca.Function("pf", [th], [p, x0])
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        pp, xx = pf(th0 + e)
        yp = np.array(ol.sim(xx, pp))
        pp, xx = pf(th0 - e)
        ym = np.array(ol.sim(xx, pp))
        fd = (yp - ym) / 2e-6
        np.testing.assert_allclose(dY[j * m.ny:(j + 1) * m.ny], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))
    pp, xx = pf(th0)
    np.testing.assert_allclose(Y, np.array(ol.sim(xx, pp)), rtol=1e-12, atol=1e-14)


def test_choose_substeps_and_accuracy():
    m = get_model("boucwen_oscillator")
    t, u = _log(n=400, dt=1 / 750)
    u = 50 * u
    ns = choose_substeps(m, t, u[:, None], "foh", m.parameters.nominal)
    assert 1 <= ns <= 32
    y1, _ = simulate(m, t, u[:, None], hold="foh", substeps=ns)
    y2, _ = simulate(m, t, u[:, None], hold="foh", substeps=4 * ns)
    assert np.sqrt(np.mean((y1 - y2) ** 2)) < 1e-3 * np.sqrt(np.mean(y2**2))
