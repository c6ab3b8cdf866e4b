"""Input reconstructions and their derivatives against analytic values and finite differences."""
from __future__ import annotations

import numpy as np
import pytest

from idkit.errors import DataError
from idkit.identification.inputs import choose_hold, evaluate, near_nyquist_fraction, stage_values


def _multisine(n=256, dt=0.01, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    T = n * dt
    ks = np.arange(1, 30)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    tt = lambda s: np.sum(np.cos(2 * np.pi * np.outer(s, ks) / T + ph), axis=1)  # noqa: E731
    dd = lambda s: np.sum(-2 * np.pi * ks / T * np.sin(2 * np.pi * np.outer(s, ks) / T + ph), axis=1)  # noqa: E731
    return t, tt, dd


def test_bandlimited_exact_for_multisine():
    t, f, df = _multisine()
    u = f(t)
    tq = np.linspace(t[0], t[-1], 1001)
    v, dv = evaluate(t, u, tq, "bandlimited")
    np.testing.assert_allclose(v[:, 0], f(tq), atol=1e-10 * np.max(np.abs(u)))
    np.testing.assert_allclose(dv[:, 0], df(tq), atol=1e-9 * np.max(np.abs(df(tq))))
    sv, sdv = stage_values(t, u, "bandlimited", 6)
    tk = t[:-1, None] + np.arange(7)[None, :] * 0.01 / 6
    np.testing.assert_allclose(sv[..., 0].ravel(), f(tk.ravel()), atol=1e-10 * np.max(np.abs(u)))
    np.testing.assert_allclose(sdv[..., 0].ravel(), df(tk.ravel()), atol=1e-9 * np.max(np.abs(df(tq))))


@pytest.mark.parametrize("n", [64, 65])
def test_bandlimited_derivative_vs_finite_difference(n):
    rng = np.random.default_rng(n)
    t = np.arange(n) * 0.1
    u = rng.standard_normal(n)  # includes a Nyquist component when n is even
    tq = np.linspace(0.05, t[-1] - 0.05, 77)
    h = 1e-6
    _, dv = evaluate(t, u, tq, "bandlimited")
    vp, _ = evaluate(t, u, tq + h, "bandlimited")
    vm, _ = evaluate(t, u, tq - h, "bandlimited")
    np.testing.assert_allclose(dv, (vp - vm) / (2 * h), rtol=1e-5, atol=1e-5)
    v0, _ = evaluate(t, u, t, "bandlimited")
    np.testing.assert_allclose(v0[:, 0], u, atol=1e-12)  # interpolates
    sv, sdv = stage_values(t, u, "bandlimited", 4)
    ev, edv = evaluate(t, u, (t[:-1, None] + np.arange(5) * 0.1 / 4).ravel(), "bandlimited")
    np.testing.assert_allclose(sv.reshape(-1, 1), ev, atol=1e-11)
    np.testing.assert_allclose(sdv.reshape(-1, 1), edv, atol=1e-9)


def test_zoh_foh():
    t = np.array([0.0, 0.5, 1.5, 2.0])
    u = np.array([1.0, 2.0, 0.0, 1.0])
    v, dv = evaluate(t, u, np.array([0.25, 1.0, 1.75]), "foh")
    np.testing.assert_allclose(v[:, 0], [1.5, 1.0, 0.5])
    np.testing.assert_allclose(dv[:, 0], [2.0, -2.0, 2.0])
    v, dv = evaluate(t, u, np.array([0.25, 1.0, 1.75]), "zoh")
    np.testing.assert_allclose(v[:, 0], [1.0, 2.0, 0.0])
    assert np.all(dv == 0)
    sv, sdv = stage_values(t, u, "foh", 2)
    np.testing.assert_allclose(sv[1, :, 0], [2.0, 1.0, 0.0])
    np.testing.assert_allclose(sdv[1, :, 0], [-2.0] * 3)
    sv, _ = stage_values(t, u, "zoh", 2)
    np.testing.assert_allclose(sv[1, :, 0], [2.0] * 3)  # left limit at the interval end
    with pytest.raises(DataError):
        stage_values(t, u, "bandlimited", 2)  # non-uniform
    with pytest.raises(DataError):
        evaluate(t, u, t, "cubic")


def test_default_rule():
    t, f, _ = _multisine()
    assert choose_hold(t, f(t))[0] == "bandlimited"
    rng = np.random.default_rng(1)
    assert choose_hold(t, rng.standard_normal(t.size))[0] == "foh"  # white: energy up to Nyquist
    ramp = np.linspace(0, 1, t.size)  # smooth but not periodic: seam jump leaks to Nyquist
    assert choose_hold(t, ramp)[0] == "foh"
    assert near_nyquist_fraction(ramp)[0] > 1e-8
    tn = t.copy()
    tn[5] += 0.003
    assert choose_hold(tn, f(t)) == ("foh", "non-uniform sampling")
