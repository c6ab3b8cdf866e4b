"""Input intersample error in the verdict (issue 20): the check, the better-fitting hold, no flip near the threshold.

Reference: a first-order plant ``x' = -a x + k u`` driven by a trigonometric
polynomial ``u(t) = sum_i A_i cos(2 pi k_i t / T + phi_i)`` (so the band-limited
reconstruction is exact), whose response is known in closed form: the
periodic steady state ``sum_i A_i |G| cos(... + arg G)`` with
``G = k / (a + j w_i)``, plus the transient ``(x0 - x_ss(0)) e^{-a t}``.
The share of the input's energy above 0.75 Nyquist is set exactly by the
amplitude of one harmonic near Nyquist.
"""
from __future__ import annotations

import numpy as np
import pytest

from idkit.identification.estimator import identify, make_dataset
from idkit.identification.inputs import NYQUIST_TOLERANCE, choose_hold, near_nyquist_fraction
from idkit.identification.logs import Log
from idkit.model import ModelBuilder

A_TRUE, K_TRUE, X0_TRUE = 20.0, 1.5, 0.05
N, DT = 1000, 0.01


def _model():
    b = ModelBuilder("fast_decay")
    x = b.state("x")
    u = b.input("u")
    a = b.parameter("a", 15.0, lower=0.1, upper=500.0, scale="log")
    k = b.parameter("k", 1.0, lower=-10, upper=10)
    b.ode("x", -a * x + k * u)
    b.output("y", x)
    return b.build()


def _log(share: float, seed: int = 0, sigma: float = 1e-4) -> Log:
    """``share``: the exact fraction of the input energy in one harmonic at 0.9 Nyquist."""
    rng = np.random.default_rng(seed)
    T = N * DT
    ks = np.sort(rng.choice(np.arange(1, 300), 20, replace=False))  # up to 0.6 Nyquist
    amp = np.ones(ks.size)
    hi_amp = np.sqrt(share / (1 - share) * np.sum(amp**2))
    ks = np.append(ks, 450)  # 0.9 Nyquist
    amp = np.append(amp, hi_amp)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    t = np.arange(N) * DT
    w = 2 * np.pi * ks / T
    G = K_TRUE / (A_TRUE + 1j * w)
    u = np.cos(np.outer(t, w) + ph) @ amp
    xss = np.cos(np.outer(t, w) + ph + np.angle(G)) @ (amp * np.abs(G))
    x = xss + (X0_TRUE - xss[0]) * np.exp(-A_TRUE * t)
    y = x + sigma * np.random.default_rng(100 + seed).standard_normal(N)
    return Log(f"share{share:g}.csv", t, {"u": u, "y": y})


def test_the_constructed_share_is_what_the_rule_measures():
    for share in (2e-8, 5e-9):
        frac = float(near_nyquist_fraction(_log(share).columns["u"])[0])
        assert frac == pytest.approx(share, rel=1e-3)
    assert choose_hold(_log(2e-8).time, _log(2e-8).columns["u"][:, None])[0] == "foh"
    assert choose_hold(_log(5e-9).time, _log(5e-9).columns["u"][:, None])[0] == "bandlimited"


def test_no_flip_on_a_factor_of_four_near_the_threshold():
    """Energy shares 2e-8 and 5e-9 (either side of 1e-8): both fits end with the exact (band-limited) hold."""
    m = _model()
    fits = {}
    for share in (2e-8, 5e-9):
        res = fits[share] = identify(m, make_dataset(m, _log(share)), starts=1, workers=1)
        assert res.info["hold"] == "bandlimited", (share, res.info["intersample"])
        assert res.accepted, res.verdict["reasons"]
        for n, v in (("a", A_TRUE), ("k", K_TRUE)):
            assert abs(res.value(n) - v) < 4 * res.std[res.names.index(n)]
    assert fits[2e-8].info["intersample"]["decision"] == "switched"  # the rule said foh; the fit decided
    assert fits[2e-8].info["intersample"]["switched_from"]["holds"] == ["foh"]
    assert fits[5e-9].info["hold_reason"].startswith("input energy above 0.75 Nyquist")  # the rule, kept


def test_a_users_hold_is_kept_and_the_shift_reported():
    m = _model()
    res = identify(m, make_dataset(m, _log(2e-8), hold="foh"), starts=1, workers=1)
    assert res.info["hold"] == "foh"
    rec = res.info["intersample"]
    assert rec["alternatives"] == ["bandlimited"] and rec["max_shift_sd"] > 0.2
    assert rec["cost_alternative"] < rec["cost"]
    assert any(w.startswith("input intersample error") for w in res.verdict["warnings"])
    assert NYQUIST_TOLERANCE == 1e-8
