"""Adaptive fuzzy tan-type barrier Lyapunov controller of 002 (Sun et al. 2018), Section 4.

Laws, as written in Section 4 for ``n = 2`` and ``g_1 = g_2 = 1``:

* ``z1 = x1 - y_r``, ``z2 = x2 - alpha1`` (eq. 3);
* ``alpha1 = -(k1 sin(a1) cos(a1) / z1 + Theta_hat P1'P1 / (2 a1^2) v_z1 + 3 v_z1 / 2)``
  (Section 4; eq. (10) prints ``2 v_z1 / 2`` for the last term, Section 4 uses 3/2: we follow Section 4);
* ``u = -(k2 sin(a2) cos(a2) / z2 + Theta_hat P2'P2 / (2 a2^2) v_z2 + 3 v_z2 / 2)`` (eq. 32);
* ``Theta_hat' = sum_i P_i'P_i / (2 a_i^2) v_zi^2 - gamma Theta_hat`` (eq. 32);

with ``a_i = pi z_i^2 / (2 k_bi^2)`` and ``v_zi = z_i / cos^2(a_i)``.  At ``z_i = 0`` the term
``k sin(a) cos(a) / z`` is replaced by its limit, written as ``k (pi z / (2 k_b^2)) sinc(2a)``,
which equals it everywhere and is smooth at 0.  The controller uses no derivative of
``alpha1``: the fuzzy systems absorb it (the paper's design).

The fuzzy basis is left open by the paper.  Default (documented in design/sun2018_blf.toml):
Gaussian memberships ``exp(-(x - c)^2 / width^2)`` with centres -1.5, -0.75, 0, 0.75, 1.5;
``P1`` normalised over ``x1`` (5 rules); ``P2`` normalised over the 25-rule product grid of
``(x1, x2)``.

The conditions of Theorem 1 live here too (:func:`conditions`).
"""
from __future__ import annotations

from typing import Sequence

import casadi as ca

from idkit.blocks import safe_sinc
from idkit.certification.conditions import Condition
from idkit.controller import Controller, ControllerBuilder
from idkit.model import Model

__all__ = ["fuzzy_basis_1d", "fuzzy_basis_grid", "build_controller", "conditions", "ultimate_bound"]


def _memberships(x: ca.SX, centres: Sequence[float], width: float) -> list[ca.SX]:
    return [ca.exp(-((x - c) ** 2) / width**2) for c in centres]


def fuzzy_basis_1d(x: ca.SX, centres: Sequence[float], width: float = 1.0) -> ca.SX:
    """Normalised fuzzy basis vector over one variable (one rule per centre).

    Parameters
    ----------
    x : SX
        The variable.
    centres : sequence of float
        Centres of the Gaussian memberships ``exp(-(x - c)^2 / width^2)``.
    width : float
        Common width of the memberships.

    Returns
    -------
    SX
        Column of ``len(centres)`` memberships divided by their sum.
    """
    mu = _memberships(x, centres, width)
    s = sum(mu[1:], mu[0])
    return ca.vertcat(*[m / s for m in mu])


def fuzzy_basis_grid(x1: ca.SX, x2: ca.SX, centres: Sequence[float], width: float = 1.0) -> ca.SX:
    """Normalised fuzzy basis over the product grid of two variables (len(centres)^2 rules).

    Parameters
    ----------
    x1, x2 : SX
        The two variables.
    centres : sequence of float
        Centres of the Gaussian memberships, the same on both variables.
    width : float
        Common width of the memberships.

    Returns
    -------
    SX
        Column of the products ``mu_i(x1) mu_j(x2)`` (``x2``'s index fastest)
        divided by their sum.
    """
    m1 = _memberships(x1, centres, width)
    m2 = _memberships(x2, centres, width)
    prods = [a * b for a in m1 for b in m2]
    s = sum(prods[1:], prods[0])
    return ca.vertcat(*[p / s for p in prods])


def _blf_terms(z: ca.SX, kb: ca.SX, k: ca.SX) -> tuple[ca.SX, ca.SX]:
    a = ca.pi * z**2 / (2 * kb**2)
    ksc_over_z = k * (ca.pi * z / (2 * kb**2)) * safe_sinc(2 * a)  # k sin(a) cos(a) / z
    vz = z / ca.cos(a) ** 2
    return ksc_over_z, vz


def build_controller(plant: Model, centres: Sequence[float] = (-1.5, -0.75, 0.0, 0.75, 1.5),
                     width: float = 1.0) -> Controller:
    """The Section 4 controller for the ``strict_feedback`` plant.

    Gains: k1, k2, kb1, kb2, a1, a2, gamma (Section 4: 2, 2, 1, 1, 1, 1, 1); controller state
    ``theta_hat`` (Theta_hat(0) = 0.1).

    Parameters
    ----------
    plant : Model
        The ``strict_feedback`` plant (states ``x1, x2`` measured).
    centres, width : sequence of float, float
        Fuzzy sets of :func:`fuzzy_basis_1d` (on ``x1``) and :func:`fuzzy_basis_grid` (on ``x1, x2``).

    Returns
    -------
    Controller
        Law ``u``, reference ``yr``, signals ``z1, z2, alpha1``.
    """
    cb = ControllerBuilder("sun2018_blf", plant, description=__doc__ or "")
    x1, x2 = plant.state("x1"), plant.state("x2")
    k1 = cb.gain("k1", 2.0, lower=0.0, description="Section 4 (printed 'k_3 = k_2 = 2')")
    k2 = cb.gain("k2", 2.0, lower=0.0, description="Section 4")
    kb1 = cb.gain("kb1", 1.0, lower=0.0, description="barrier of z1, Section 4")
    kb2 = cb.gain("kb2", 1.0, lower=0.0, description="barrier of z2, Section 4")
    a1 = cb.gain("a1", 1.0, lower=0.0, description="Young constant of (9), Section 4")
    a2 = cb.gain("a2", 1.0, lower=0.0, description="Young constant of (19), Section 4")
    gam = cb.gain("gamma", 1.0, lower=0.0, description="leakage of the adaptive law (32)")
    th = cb.state("theta_hat", initial=0.1, description="Theta_hat, eq. (32)")
    yr = cb.reference("yr", derivatives=0)[0]
    P1 = fuzzy_basis_1d(x1, centres, width)
    # P2 over the product grid: p_ij = mu_i(x1) mu_j(x2) / (sum mu)(sum mu), so
    # P2'P2 = (P1(x1)'P1(x1)) (P1(x2)'P1(x2)) exactly; the factored form saves ~100 operations
    # per evaluation (tests check it against fuzzy_basis_grid)
    P1x2 = fuzzy_basis_1d(x2, centres, width)
    P2sq = ca.dot(P1, P1) * ca.dot(P1x2, P1x2)
    z1 = x1 - yr
    s1, v1 = _blf_terms(z1, kb1, k1)
    alpha1 = -(s1 + th * ca.dot(P1, P1) / (2 * a1**2) * v1 + 1.5 * v1)
    z2 = x2 - alpha1
    s2, v2 = _blf_terms(z2, kb2, k2)
    u = -(s2 + th * P2sq / (2 * a2**2) * v2 + 1.5 * v2)
    cb.law("u", u)
    cb.ode("theta_hat", ca.dot(P1, P1) / (2 * a1**2) * v1**2 + P2sq / (2 * a2**2) * v2**2 - gam * th)
    cb.signal("z1", z1)
    cb.signal("z2", z2)
    cb.signal("alpha1", alpha1)
    return cb.build(measured=["x1", "x2"])


def ultimate_bound(v: dict, ops) -> object:  # noqa: ANN001 - ops is idkit.certification.conditions.Ops
    """Theorem 1's bound ``sqrt(2 c / b)`` on ``|z1|`` with b, c of eq. (33).

    ``b = min(k1 pi / kb1^2, k2 pi / kb2^2, gamma / 2)``;
    ``c = c1 + c2 + gamma Theta^2 / 2`` with ``c1 = a1^2/2 + a1^2/2 + eps1^2/2`` (eq. 11) and
    ``c2 = a21^2/2 + a22^2/2 + a2^2/2 + eps2^2/2`` (eq. 21).  Eq. (33) prints ``gamma/2 Theta_hat^2``;
    the proof's Young step gives the unknown ``Theta^2`` (a constant), which we use.
    """
    b = ops.min(v["k1"] * ops.pi / v["kb1"] ** 2, v["k2"] * ops.pi / v["kb2"] ** 2, v["gamma"] / 2)
    c1 = v["a1"] ** 2 / 2 + v["a1"] ** 2 / 2 + v["eps1"] ** 2 / 2
    c2 = v["a21"] ** 2 / 2 + v["a22"] ** 2 / 2 + v["a2"] ** 2 / 2 + v["eps2"] ** 2 / 2
    c = c1 + c2 + v["gamma"] * v["Theta"] ** 2 / 2
    return ops.sqrt(2 * c / b)


def conditions() -> list[Condition]:
    """Theorem 1's conditions for the Section 4 example (n = 2).

    ``eq33.ultimate_bound``: ``sqrt(2c/b) < kb1`` (the guaranteed neighbourhood lies inside the
    barrier, otherwise the theorem says nothing about the tracking error beyond |z1| < kb1);
    ``blf.z1_0`` and ``blf.z2_0``: ``|z_i(0)| < kb_i`` (definition of the tan-type BLFs);
    ``blf.kb1``: ``kb1 = kc1 - y0 > 0`` (Section 2), ``blf.kb2``: ``kb2 <= kc2 - x*_10`` with
    ``x*_10`` the bound of ``|alpha1|``, measured on a simulation; gains positive.
    """
    return [
        Condition("eq33.ultimate_bound", "sqrt(2 c / b) < k_b1", lambda v, o: v["kb1"] - ultimate_bound(v, o),
                  source="Theorem 1 proof, b and c of (33)",
                  variables=("k1", "k2", "kb1", "kb2", "gamma", "a1", "a2", "a21", "a22", "eps1", "eps2", "Theta")),
        Condition("blf.z1_0", "|z1(0)| < k_b1", lambda v, o: v["kb1"] - o.abs(v["z1_0"]),
                  source="tan-type BLF definition", variables=("kb1", "z1_0")),
        Condition("blf.z2_0", "|z2(0)| < k_b2", lambda v, o: v["kb2"] - o.abs(v["z2_0"]),
                  source="tan-type BLF definition", variables=("kb2", "z2_0")),
        Condition("blf.kb1", "k_b1 = k_c1 - y_0 > 0 (and k_b1 <= k_c1 - y_0)", lambda v, o: v["kc1"] - v["y0"] - v["kb1"],
                  strict=False, source="Section 2, below the BLF definition", variables=("kc1", "y0", "kb1")),
        Condition("blf.kb2", "k_b2 <= k_c2 - x*_10 (x*_10 = max|alpha1| measured)",
                  lambda v, o: v["kc2"] - v["alpha1_max"] - v["kb2"], strict=False,
                  source="Section 2 and Theorem 1 proof", variables=("kc2", "alpha1_max", "kb2")),
        Condition("gains.positive", "k1, k2, gamma, a1, a2 > 0",
                  lambda v, o: o.min(v["k1"], v["k2"], v["gamma"], v["a1"], v["a2"]),
                  source="Section 3", variables=("k1", "k2", "gamma", "a1", "a2")),
    ]
