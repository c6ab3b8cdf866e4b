"""IT2FNN adaptive controls 1 and 2 of Do & Van (2020) (paper 001), with their conditions.

Error and structure
-------------------
The seat channel of (59) is the SISO system (4) with ``n = 2``:
``e = [xs - xd, vs - xd']``, ``A = [[0, 1], [0, 0]]``, ``B = [0, 1]^T``,
``f = f11``, ``g = g11 = 1/m_s`` and ``phi_u = beta u + varphi(u) + delta(u')``
(5).  The vibration-control target is ``xd = 0`` (so ``e = [xs, vs]`` and ``xd'' = 0``).  Write ``s = B^T P e = P12 e1 + P22 e2``.

IT2FNN (1)-(2)
--------------
Inputs ``h = (e1, e2)``; for each input, interval type-2 Gaussian sets with a
fixed centre and an uncertain width, upper ``exp(-(h-c)^2/(2 sig_u^2))`` and
lower ``exp(-(h-c)^2/(2 sig_l^2))`` with ``sig_l < sig_u`` (so lower <= upper).
The rule base is the full grid of the per-input sets (product t-norm); the
paper's centres come from its ref. [13] (not available), so the defaults are
three sets per input, centres ``{-0.05, 0, 0.05} m`` and ``{-0.5, 0, 0.5} m/s``,
``sig_u`` = centre spacing, ``sig_l = 0.6 sig_u`` (9 rules).  Eq. (2)
``g_f = (Xi_l^T Phi_l + Xi_r^T Phi_r)/2`` with normalised lower and upper
firing strengths; the TSK consequents of (1) reduce to the adapted weights
(the paper's (2) has no ``h`` in it).  The paper's sums in Phi run over
"n"; they run over the ``m`` rules.  So ``f_hat = xi(h)^T theta_f`` with the
regressor ``xi = [Phi_l; Phi_r]/2`` (entries in [0, 1/2], summing to 1) and
``theta_f = [w_l; w_r]``; the same for ``g_hat``.  (In (11) and (22) the
paper's ``Xi`` is the regressor and ``Phi`` the adapted vector.)

Control 1, eqs. (16)-(25)
-------------------------
``u = u1 + u2 + u3`` with, by Remark 1, the constant ``1/beta^2`` replaced by
the adapted ``bb = hat beta_beta`` (initial value ``1/beta^2``, as in the
definitions under (25))::

    u1 = -(bb/g_hat) (f_hat - xd'' + K^T e)                                   (17)
    u2 = -(bb/g_hat) R^-1 s                                                   (18)
    u3 = -(Delta_phi + Delta_delta)/beta_min sign(g_hat) - (bb/g_hat) D_hat   (19)
    theta_f' = gamma_f xi s                                                   (22)
    theta_g' = gamma_g xi s (beta u + Delta_phi + Delta_delta)                (23)
    D_hat'   = (gamma_D / beta) s                                             (24)
    bb'      = gamma_beta s (f_hat - xd'' + K^T e)                            (25)

The adaptation laws are printed for the errors ``tilde = star - hat``; the
estimates move with the opposite sign (``theta' = -tilde'``).  (23) prints
``(u + Delta_phi + Delta_delta)`` while the proof, (28), uses
``(beta u + Delta_phi + Delta_delta)``; we follow the proof (the regressor of
``g`` is the dead-zone output).  The ``D`` of (19) is unknown; its estimate
``D_hat`` from (24) is used.  The "projection algorithm [38]" mentioned after
(35) is implemented as a hard projection keeping each ``theta_g`` weight in
``[g_min, inf)`` (hence ``g_hat >= g_min > 0``, since the regressor sums to
1) and ``bb`` in ``[bb_min, inf)``; because a fixed integration step can
overshoot the floor when the adaptation rate is huge, the laws read
``max(g_hat, g_min)`` and ``max(bb, bb_min)``.  ``Delta_phi = beta max(theta+, -theta-)``
bounds (6).

Control 2, eqs. (36)-(46)
-------------------------
Control 1 with ``beta_min -> beta_min1`` in (39) plus::

    u4 = -(v_hat / (beta_min2 g_hat)) s                                       (40)
    v_hat' = (gamma_v / beta_min2) s^2                                        (46)

Compared control 1 (ref. [23], Table 2)
---------------------------------------
The text gives only Table 2 and Remarks 1, 2 and 8: the same adaptive fuzzy
H-infinity structure with the Riccati-like equation, but a classical
dead-zone model and no adaptation of beta.  We implement exactly that reading:
``v = -(f_hat - xd'' + K^T e) - R^-1 s - D_hat``, the classical dead-zone
inverse ``u = v / (beta g_hat) + theta_c(v)`` with ``theta_c`` the smoothed
break-point ``theta+`` (v > 0) / ``theta-`` (v < 0), and the laws (22)-(24).
Its IT2FNN is the same as the proposed one.

Riccati-like equations (20) and (41)
------------------------------------
As :class:`idkit.certification.problem.RiccatiProblem` ``A^T P + P A + P M P + Q = 0``
with ``A`` the integrator chain above (the proof, (28), differentiates
``e^T P e`` with ``A``, the ``K^T e`` part being cancelled by ``u1``) and

* (20): ``M = B (2/rho^2 - beta_min/R) B^T``;
* (41): ``M = B (2/rho1^2 - beta_min1/R + 2/rho2^2 - beta_min2/R) B^T``
  ``= B (2/rho^2 - (beta_min1 + beta_min2)/R) B^T`` with
  ``1/rho^2 = 1/rho1^2 + 1/rho2^2`` (53).

The paper's ``I`` (n x n) inside ``B (...) B^T`` is the scalar 1 (B has one
column).  With Table 1's ``Q = -2 I`` no positive-definite solution exists
(see :func:`idkit.scenarios.do2020_control1.riccati_findings` and docs/reproductions/do2020.md).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.certification.problem import RiccatiProblem
from idkit.certification.conditions import Condition, Ops
from idkit.controller import Controller, ControllerBuilder
from idkit.errors import ModelError
from idkit.model import Model

__all__ = [
    "IT2FNNSpec", "it2fnn_firing", "it2fnn_regressor", "it2fnn_output",
    "A_CHAIN", "B_CHAIN", "riccati_M_control1", "riccati_M_control2",
    "riccati_problem_control1", "riccati_problem_control2",
    "conditions_control1", "conditions_control2", "projection_condition",
    "control1", "control2", "compared_control1", "passive",
]

#: Integrator chain of (4) for n = 2.
A_CHAIN = np.array([[0.0, 1.0], [0.0, 0.0]])
#: Input matrix of (4) for n = 2.
B_CHAIN = np.array([[0.0], [1.0]])


@dataclass(frozen=True)
class IT2FNNSpec:
    """Interval type-2 fuzzy sets on each input, full-grid rule base (001 eqs. 1-2).

    Attributes
    ----------
    centres : tuple of tuple of float
        Per input, the centres of its fuzzy sets.
    sigma_upper : tuple of float
        Per input, width of the upper membership functions.
    sigma_lower : tuple of float
        Per input, width of the lower membership functions (``<= sigma_upper``).
    """

    centres: tuple[tuple[float, ...], ...] = ((-0.05, 0.0, 0.05), (-0.5, 0.0, 0.5))
    sigma_upper: tuple[float, ...] = (0.05, 0.5)
    sigma_lower: tuple[float, ...] = (0.03, 0.3)

    def __post_init__(self) -> None:
        k = len(self.centres)
        if not (len(self.sigma_upper) == k and len(self.sigma_lower) == k) or k == 0:
            raise ModelError("IT2FNN: need one sigma_upper and sigma_lower per input")
        for su, sl in zip(self.sigma_upper, self.sigma_lower):
            if not 0 < sl <= su:
                raise ModelError("IT2FNN: need 0 < sigma_lower <= sigma_upper")
        if any(len(c) == 0 for c in self.centres):
            raise ModelError("IT2FNN: every input needs at least one fuzzy set")

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``h_i``."""
        return len(self.centres)

    @property
    def n_rules(self) -> int:
        """Number of rules ``m`` (full grid)."""
        return int(np.prod([len(c) for c in self.centres]))

    @property
    def n_weights(self) -> int:
        """Length of the adapted vector ``[w_l; w_r]`` (``2 m``)."""
        return 2 * self.n_rules


def it2fnn_firing(h: Sequence[Any], spec: IT2FNNSpec) -> tuple[ca.SX, ca.SX]:
    """Lower and upper rule firing strengths ``(f_lower, f_upper)`` (product t-norm).

    Parameters
    ----------
    h : sequence
        The inputs ``h_1..h_k`` (SX or numbers).
    spec : IT2FNNSpec
        Fuzzy sets and rule base.

    Returns
    -------
    f_lower, f_upper : casadi.SX
        Column vectors of length ``m`` with ``0 < f_lower <= f_upper <= 1``.
    """
    if len(h) != spec.n_inputs:
        raise ModelError(f"IT2FNN: expected {spec.n_inputs} inputs, got {len(h)}")
    lows, ups = [], []
    for idx in itertools.product(*[range(len(c)) for c in spec.centres]):
        lo = ca.SX(1.0)
        up = ca.SX(1.0)
        for i, j in enumerate(idx):
            d2 = (h[i] - spec.centres[i][j]) ** 2
            lo = lo * ca.exp(-d2 / (2 * spec.sigma_lower[i] ** 2))
            up = up * ca.exp(-d2 / (2 * spec.sigma_upper[i] ** 2))
        lows.append(lo)
        ups.append(up)
    return ca.vertcat(*lows), ca.vertcat(*ups)


def it2fnn_regressor(h: Sequence[Any], spec: IT2FNNSpec, floor: float = 1e-300) -> ca.SX:
    """Regressor ``xi = [Phi_l; Phi_r] / 2`` of eq. (2).

    ``Phi_l = f_lower / sum(f_lower)`` and ``Phi_r = f_upper / sum(f_upper)``;
    ``floor`` guards the normalisation far from every centre.

    Parameters
    ----------
    h : sequence
        The inputs ``h_1..h_k`` (SX or numbers).
    spec : IT2FNNSpec
        Fuzzy sets and rule base.
    floor : float
        Lower bound of the firing-strength sums in the normalisation.

    Returns
    -------
    casadi.SX
        Column of length ``2 m``; entries in ``[0, 1/2]`` summing to 1.
    """
    lo, up = it2fnn_firing(h, spec)
    phi_l = lo / ca.fmax(ca.sum1(lo), floor)
    phi_r = up / ca.fmax(ca.sum1(up), floor)
    return 0.5 * ca.vertcat(phi_l, phi_r)


def it2fnn_output(h: Sequence[Any], weights: Any, spec: IT2FNNSpec) -> ca.SX:
    """Defuzzified output ``g_f = (Xi_l^T Phi_l + Xi_r^T Phi_r) / 2`` (eq. 2).

    Parameters
    ----------
    h : sequence
        The inputs ``h_1..h_k`` (SX or numbers).
    weights : SX or array_like
        The adapted vector ``[w_l; w_r]`` (length ``2 m``).
    spec : IT2FNNSpec
        Fuzzy sets and rule base.

    Returns
    -------
    casadi.SX
        The scalar ``xi(h)^T [w_l; w_r]`` with ``xi`` of :func:`it2fnn_regressor`.
    """
    xi = it2fnn_regressor(h, spec)
    w = ca.SX(weights) if not isinstance(weights, ca.SX) else weights
    return ca.dot(xi, ca.vec(w))


# --------------------------------------------------------------------- Riccati (20), (41)
def riccati_M_control1(rho: float, beta_min: float, R: float) -> np.ndarray:
    """``M`` of eq. (20): ``B (2/rho^2 - beta_min/R) B^T``."""
    return (2.0 / rho**2 - beta_min / R) * (B_CHAIN @ B_CHAIN.T)


def riccati_M_control2(rho1: float, rho2: float, beta_min1: float, beta_min2: float, R: float) -> np.ndarray:
    """``M`` of eq. (41): ``B (2/rho1^2 - beta_min1/R + 2/rho2^2 - beta_min2/R) B^T``."""
    return (2.0 / rho1**2 - beta_min1 / R + 2.0 / rho2**2 - beta_min2 / R) * (B_CHAIN @ B_CHAIN.T)


def riccati_problem_control1(rho: float, beta_min: float, R: float, Q: np.ndarray, K: Sequence[float],
                             equation: str = "eq20") -> RiccatiProblem:
    """Eq. (20) as a :class:`RiccatiProblem` (with the ``A - B K^T`` Hurwitz check).

    Parameters
    ----------
    rho : float
        Attenuation level ``rho`` of (20).
    beta_min : float
        Lower bound of the dead-zone slope in (19)-(20).
    R : float
        H-infinity weight ``R``.
    Q : ndarray
        2 x 2 symmetric ``Q``.
    K : sequence of float
        ``K_i = (K1, K2)``, whose closed-loop matrix ``A - B K^T`` is checked to be Hurwitz.
    equation : str
        Name of the problem in certificates and findings.

    Returns
    -------
    RiccatiProblem
        ``A`` the integrator chain, ``M`` of :func:`riccati_M_control1`.
    """
    M = riccati_M_control1(rho, beta_min, R)
    desc = (f"001 eq. (20): P A + A^T P + Q + P B (2/rho^2 - beta_min/R) B^T P = 0 with A = [[0,1],[0,0]], "
            f"B = [0;1], rho = {rho:g}, beta_min = {beta_min:g}, R = {R:g}, Q = {np.asarray(Q).tolist()}; "
            f"M = {M[1, 1]:.6g} B B^T")
    return RiccatiProblem(equation, A_CHAIN.copy(), M, np.asarray(Q, float), desc, B_CHAIN.copy(),
                          np.asarray(K, float).reshape(-1, 1))


def riccati_problem_control2(rho1: float, rho2: float, beta_min1: float, beta_min2: float, R: float,
                             Q: np.ndarray, K: Sequence[float], equation: str = "eq41") -> RiccatiProblem:
    """Eq. (41) as a :class:`RiccatiProblem` (with the ``A - B K^T`` Hurwitz check).

    Parameters
    ----------
    rho1, rho2 : float
        Attenuation levels of (41).
    beta_min1, beta_min2 : float
        Lower bounds of (39) and (40).
    R : float
        H-infinity weight ``R``.
    Q : ndarray
        2 x 2 symmetric ``Q``.
    K : sequence of float
        ``K_i = (K1, K2)``, whose closed-loop matrix ``A - B K^T`` is checked to be Hurwitz.
    equation : str
        Name of the problem in certificates and findings.

    Returns
    -------
    RiccatiProblem
        ``A`` the integrator chain, ``M`` of :func:`riccati_M_control2`.
    """
    M = riccati_M_control2(rho1, rho2, beta_min1, beta_min2, R)
    desc = (f"001 eq. (41): P A + A^T P + Q + P B (2/rho1^2 - beta_min1/R) B^T P + P B (2/rho2^2 - beta_min2/R) "
            f"B^T P = 0 with A = [[0,1],[0,0]], B = [0;1], rho1 = {rho1:g}, rho2 = {rho2:g}, beta_min1 = "
            f"{beta_min1:g}, beta_min2 = {beta_min2:g}, R = {R:g}, Q = {np.asarray(Q).tolist()}; "
            f"M = {M[1, 1]:.6g} B B^T")
    return RiccatiProblem(equation, A_CHAIN.copy(), M, np.asarray(Q, float), desc, B_CHAIN.copy(),
                          np.asarray(K, float).reshape(-1, 1))


# --------------------------------------------------------------------- scalar conditions
def _lam_min_q(v: Mapping[str, Any], ops: Ops) -> Any:
    a, b, c = v["Q11"], v["Q12"], v["Q22"]
    return (a + c) / 2 - ops.sqrt(((a - c) / 2) ** 2 + b * b)


def _common_conditions(eq: str) -> list[Condition]:
    return [
        Condition("def.Ai_hurwitz", "A_i = A - B K_i^T Hurwitz (roots of s^2 + K_i2 s + K_i1 in Re < 0)",
                  lambda v, ops: ops.min(v["K1"], v["K2"]), True,
                  "001 Nomenclature/after (9); Routh-Hurwitz for n = 2: K_i1 > 0 and K_i2 > 0", ("K1", "K2")),
        Condition(f"{eq}.Q_posdef", "Q > 0 (lambda_min(Q) > 0)", _lam_min_q, True,
                  "derived (docs/reproductions/do2020.md): with Q < 0 and A = integrator chain no P > 0 solves "
                  "(20)/(41) (eigenvector identity 2 Re(lam) v*Pv = -v*(Q + PMP)v at lam = 0); Q > 0 with "
                  "M <= 0 is the LQR case, where the stabilising P > 0 exists. The proof's bound -e^T Q e also "
                  "needs Q > 0 to mean anything", ("Q11", "Q12", "Q22")),
    ]


def conditions_control1() -> list[Condition]:
    """Conditions of control 1: ``A_i`` Hurwitz, ``0 < rho < 1``, and the derived admissibility of (20).

    Variables: ``K1, K2, rho, beta_min, R, Q11, Q12, Q22``.
    """
    return _common_conditions("eq20") + [
        Condition("eq20.rho_range", "0 < rho < 1", lambda v, ops: ops.min(v["rho"], 1 - v["rho"]), True,
                  "001 text under (20)", ("rho",)),
        Condition("eq20.M_negsemidef", "beta_min / R - 2 / rho^2 > 0 (M = B(2/rho^2 - beta_min/R)B^T < 0)",
                  lambda v, ops: v["beta_min"] / v["R"] - 2 / v["rho"] ** 2, True,
                  "derived: with M >= 0 and A not Hurwitz no P > 0 solves (20) with Q > 0 "
                  "(A^T P + P A = -Q - PMP < 0 would force A Hurwitz)", ("beta_min", "R", "rho")),
    ]


def conditions_control2() -> list[Condition]:
    """Conditions of control 2: ``A_i`` Hurwitz, ``0 < rho, rho1, rho2 < 1``, (53)'s identity, admissibility of (41).

    ``eq53.rho_identity`` reads the table's ``rho``; ``eq53.rho_range`` the
    ``rho`` that (53) defines from ``rho1, rho2``.
    Variables: ``K1, K2, rho, rho1, rho2, beta_min1, beta_min2, R, Q11, Q12, Q22``.
    """
    return _common_conditions("eq41") + [
        Condition("eq41.rho1_range", "0 < rho1 < 1", lambda v, ops: ops.min(v["rho1"], 1 - v["rho1"]), True,
                  "001 text under (41)", ("rho1",)),
        Condition("eq41.rho2_range", "0 < rho2 < 1", lambda v, ops: ops.min(v["rho2"], 1 - v["rho2"]), True,
                  "001 text under (41)", ("rho2",)),
        Condition("eq53.rho_range", "0 < rho < 1 with rho = (1/rho1^2 + 1/rho2^2)^(-1/2)",
                  lambda v, ops: ops.min(1 / ops.sqrt(1 / v["rho1"] ** 2 + 1 / v["rho2"] ** 2),
                                         1 - 1 / ops.sqrt(1 / v["rho1"] ** 2 + 1 / v["rho2"] ** 2)), True,
                  "001 text under (53), rho derived from rho1, rho2", ("rho1", "rho2")),
        Condition("eq53.rho_identity", "1/rho^2 = 1/rho1^2 + 1/rho2^2",
                  lambda v, ops: -abs(1 / v["rho"] ** 2 - 1 / v["rho1"] ** 2 - 1 / v["rho2"] ** 2), False,
                  "001 text under (53) (an equality: margin = -|1/rho^2 - 1/rho1^2 - 1/rho2^2| >= 0)",
                  ("rho", "rho1", "rho2")),
        Condition("eq41.M_negsemidef", "(beta_min1 + beta_min2)/R - 2/rho1^2 - 2/rho2^2 > 0",
                  lambda v, ops: (v["beta_min1"] + v["beta_min2"]) / v["R"] - 2 / v["rho1"] ** 2
                  - 2 / v["rho2"] ** 2, True,
                  "derived as for eq20.M_negsemidef", ("beta_min1", "beta_min2", "R", "rho1", "rho2")),
    ]


def projection_condition() -> Condition:
    """The premise of the projection after (35) on the plant: ``g_min <= g = 1/m_s`` (the seat of (59)).

    The projection keeps every ``theta_g`` weight in ``[g_min, inf)``; the proof compares ``g_hat`` with
    the ideal weights, which approximate the plant's input gain ``g11 = 1/m_s`` (the regressor sums to 1,
    so a constant ``g`` has every ideal weight equal to it).  When ``1/m_s < g_min`` the ideal weights lie
    outside the projected set and the argument fails.  Variables: ``g_min, m_s`` (the design's ``[plant]``).
    """
    return Condition("assumption.projection_g", "g_min <= g = 1/m_s (projection floor below the plant's input gain)",
                     lambda v, ops: 1 / v["m_s"] - v["g_min"], False,
                     "001 after (35), projection algorithm [38]; g11 = 1/m_s of (59) from [plant]", ("g_min", "m_s"))


# --------------------------------------------------------------------- controllers
def _project_lower(value: ca.SX, rate: ca.SX, lower: Any) -> ca.SX:
    """Projection: freeze ``rate`` when ``value`` is at or below ``lower`` and the rate pushes it down."""
    return ca.if_else(ca.logic_and(value <= lower, rate < 0), 0.0, rate)


def _common(cb: ControllerBuilder, plant: Model, P: np.ndarray, spec: IT2FNNSpec, K: Sequence[float], R: float,
            beta: float, gamma: Mapping[str, float], g_hat0: float, g_min: float, Delta_phi: float,
            Delta_delta: float) -> dict[str, Any]:
    xs, vs = plant.state("xs"), plant.state("vs")
    # x_d = 0 (vibration control): e = x (eq. 8 with x_d = 0); no reference symbols are declared
    xd2 = ca.SX(0.0)
    e1, e2 = xs, vs
    g = {
        "K1": cb.gain("K1", K[0], unit="1/s^2", description="K_i1 (Table 1)"),
        "K2": cb.gain("K2", K[1], unit="1/s", description="K_i2 (Table 1)"),
        "P11": cb.gain("P11", float(P[0, 0]), description="P of the Riccati-like equation"),
        "P12": cb.gain("P12", float(P[0, 1]), description="P of the Riccati-like equation"),
        "P22": cb.gain("P22", float(P[1, 1]), description="P of the Riccati-like equation"),
        "R": cb.gain("R", R, lower=0.0, description="H-infinity weight R (Table 1)"),
        "beta": cb.gain("beta", beta, lower=0.0, description="dead-zone slope beta (Table 1)"),
        "gamma_f": cb.gain("gamma_f", gamma["gamma_f"], lower=0.0, description="adaptation rate (Table 1)"),
        "gamma_g": cb.gain("gamma_g", gamma["gamma_g"], lower=0.0, description="adaptation rate (Table 1)"),
        "gamma_D": cb.gain("gamma_D", gamma["gamma_D"], lower=0.0, description="adaptation rate (Table 1)"),
        "g_min": cb.gain("g_min", g_min, lower=0.0, description="projection floor of the g_hat weights"),
        "Delta_phi": cb.gain("Delta_phi", Delta_phi, lower=0.0, description="bound of |varphi(u)| (6)"),
        "Delta_delta": cb.gain("Delta_delta", Delta_delta, lower=0.0, description="bound of |delta(u')| (7)"),
    }
    nw = spec.n_weights
    th_f = ca.vertcat(*[cb.state(f"theta_f{i}", initial=0.0, description="f_hat weights (11)") for i in range(nw)])
    th_g = ca.vertcat(*[cb.state(f"theta_g{i}", initial=g_hat0, description="g_hat weights (11)")
                        for i in range(nw)])
    D_hat = cb.state("D_hat", initial=0.0, description="estimate of D (24)")
    xi = it2fnn_regressor([e1, e2], spec)
    f_hat = ca.dot(xi, th_f)
    # projection [38]: the weights are kept >= g_min by _project_lower; a fixed RK4 step can still overshoot
    # when the rate is huge, so the law also reads g_hat through max(., g_min)
    g_hat = ca.fmax(ca.dot(xi, th_g), g["g_min"])
    s = g["P12"] * e1 + g["P22"] * e2  # B^T P e
    Ke = g["K1"] * e1 + g["K2"] * e2
    cb.signal("e1", e1)
    cb.signal("e2", e2)
    cb.signal("f_hat", f_hat)
    cb.signal("g_hat", g_hat)
    cb.signal("BtPe", s)
    return {"e1": e1, "e2": e2, "xd2": xd2, "g": g, "th_f": th_f, "th_g": th_g, "D_hat": D_hat, "xi": xi,
            "f_hat": f_hat, "g_hat": g_hat, "s": s, "Ke": Ke}


def _adapt_fg(cb: ControllerBuilder, c: Mapping[str, Any], u: ca.SX, spec: IT2FNNSpec) -> None:
    g = c["g"]
    nw = spec.n_weights
    for i in range(nw):
        cb.ode(f"theta_f{i}", g["gamma_f"] * c["xi"][i] * c["s"])  # (22)
        rate = g["gamma_g"] * c["xi"][i] * c["s"] * (g["beta"] * u + g["Delta_phi"] + g["Delta_delta"])  # (23)
        cb.ode(f"theta_g{i}", _project_lower(c["th_g"][i], rate, g["g_min"]))
    cb.ode("D_hat", g["gamma_D"] / g["beta"] * c["s"])  # (24)


def _proposed(name: str, plant: Model, P: np.ndarray, *, spec: IT2FNNSpec, K: Sequence[float], R: float,
              beta: float, beta_min1: float, gamma: Mapping[str, float], g_hat0: float, g_min: float,
              Delta_phi: float, Delta_delta: float, bb_min: float, adapt_beta: bool,
              beta_min2: float | None, description: str) -> Controller:
    cb = ControllerBuilder(name, plant, description=description)
    c = _common(cb, plant, P, spec, K, R, beta, gamma, g_hat0, g_min, Delta_phi, Delta_delta)
    g = c["g"]
    g["beta_min1"] = cb.gain("beta_min" if beta_min2 is None else "beta_min1", beta_min1, lower=0.0,
                             description="beta_min of (19)/(39) (Table 1)")
    g["gamma_beta"] = cb.gain("gamma_beta", gamma["gamma_beta"], lower=0.0, description="adaptation rate (25)")
    g["bb_min"] = cb.gain("bb_min", bb_min, lower=0.0, description="projection floor of hat beta_beta")
    bb_state = cb.state("bb", initial=1.0 / beta**2, description="hat beta_beta of (25), replaces 1/beta^2 (Remark 1)")
    bb = ca.fmax(bb_state, g["bb_min"])  # projection, as for g_hat
    f_hat, g_hat, s, Ke, xd2 = c["f_hat"], c["g_hat"], c["s"], c["Ke"], c["xd2"]
    u1 = -(bb / g_hat) * (f_hat - xd2 + Ke)  # (17)/(37)
    u2 = -(bb / g_hat) * s / g["R"]  # (18)/(38)
    u3 = -(g["Delta_phi"] + g["Delta_delta"]) / g["beta_min1"] * ca.sign(g_hat) - (bb / g_hat) * c["D_hat"]  # (19)
    u = u1 + u2 + u3
    if beta_min2 is not None:
        g["beta_min2"] = cb.gain("beta_min2", beta_min2, lower=0.0, description="beta_min2 of (40) (Table 1)")
        g["gamma_v"] = cb.gain("gamma_v", gamma["gamma_v"], lower=0.0, description="adaptation rate (46)")
        v_hat = cb.state("v_hat", initial=0.0, description="hat v of (46)")
        u4 = -v_hat / (g["beta_min2"] * g_hat) * s  # (40)
        u = u + u4
        cb.ode("v_hat", g["gamma_v"] / g["beta_min2"] * s * s)  # (46)
        cb.signal("u4", u4)
    _adapt_fg(cb, c, u, spec)
    rate_bb = g["gamma_beta"] * s * (f_hat - xd2 + Ke) if adapt_beta else 0 * s  # (25)/(45)
    cb.ode("bb", _project_lower(bb_state, rate_bb, g["bb_min"]))
    cb.signal("u1", u1)
    cb.signal("u2", u2)
    cb.signal("u3", u3)
    cb.law("u", u)
    return cb.build(measured=["xs", "vs"])


def control1(plant: Model, P: np.ndarray, *, spec: IT2FNNSpec | None = None, K: Sequence[float] = (0.0001, 1.0),
             R: float = 0.1, beta: float = 0.06, beta_min: float = 0.65, gamma: Mapping[str, float] | None = None,
             g_hat0: float = 1 / 15, g_min: float = 1 / 75, Delta_phi: float = 0.0048, Delta_delta: float = 0.07,
             bb_min: float = 1.0, adapt_beta: bool = True) -> Controller:
    """Proposed control 1 of 001, eqs. (16)-(25) (see the module docstring).

    Parameters
    ----------
    plant : Model
        The ``seat_mr`` model (states ``xs, vs`` are measured).
    P : ndarray
        2 x 2 solution of the Riccati-like equation (20) (checked by the caller).
    spec : IT2FNNSpec, optional
        Fuzzy sets (default: 3 x 3 grid, see :class:`IT2FNNSpec`).
    K, R, beta, beta_min : float
        Table 1 values.
    gamma : mapping, optional
        ``gamma_f, gamma_g, gamma_D, gamma_beta`` (Table 1: 700 each).
    g_hat0, g_min : float
        Initial value and projection floor of the ``g_hat`` weights.
    Delta_phi, Delta_delta : float
        Bounds of ``|varphi|`` and ``|delta|``.
    bb_min : float
        Projection floor of ``hat beta_beta``.
    adapt_beta : bool
        Adapt ``hat beta_beta`` by (25) (Remark 1); False keeps ``1/beta^2``.

    Returns
    -------
    Controller
    """
    gm = {"gamma_f": 700.0, "gamma_g": 700.0, "gamma_D": 700.0, "gamma_beta": 700.0, **(gamma or {})}
    return _proposed("do2020_control1", plant, np.asarray(P, float), spec=spec or IT2FNNSpec(), K=K, R=R, beta=beta,
                     beta_min1=beta_min, gamma=gm, g_hat0=g_hat0, g_min=g_min, Delta_phi=Delta_phi,
                     Delta_delta=Delta_delta, bb_min=bb_min, adapt_beta=adapt_beta, beta_min2=None,
                     description="001 proposed control 1, eqs. (16)-(25)")


def control2(plant: Model, P: np.ndarray, *, spec: IT2FNNSpec | None = None, K: Sequence[float] = (0.0001, 1.0),
             R: float = 0.1, beta: float = 0.06, beta_min1: float = 0.65, beta_min2: float = 0.65,
             gamma: Mapping[str, float] | None = None, g_hat0: float = 1 / 15, g_min: float = 1 / 75,
             Delta_phi: float = 0.0048, Delta_delta: float = 0.07, bb_min: float = 1.0,
             adapt_beta: bool = True) -> Controller:
    """Proposed control 2 of 001, eqs. (36)-(46): control 1 plus ``u4`` (40) and the law (46).

    Parameters are those of :func:`control1`, with ``beta_min1`` (39),
    ``beta_min2`` (40) and ``gamma["gamma_v"]`` (46); ``P`` solves (41).

    Returns
    -------
    Controller
    """
    gm = {"gamma_f": 700.0, "gamma_g": 700.0, "gamma_D": 700.0, "gamma_beta": 700.0, "gamma_v": 700.0,
          **(gamma or {})}
    return _proposed("do2020_control2", plant, np.asarray(P, float), spec=spec or IT2FNNSpec(), K=K, R=R, beta=beta,
                     beta_min1=beta_min1, gamma=gm, g_hat0=g_hat0, g_min=g_min, Delta_phi=Delta_phi,
                     Delta_delta=Delta_delta, bb_min=bb_min, adapt_beta=adapt_beta, beta_min2=beta_min2,
                     description="001 proposed control 2, eqs. (36)-(46)")


def compared_control1(plant: Model, P: np.ndarray, *, spec: IT2FNNSpec | None = None, K: Sequence[float] = (0.3, 1.0),
                      R: float = 0.1, beta: float = 0.06, theta_plus: float = 0.08, theta_minus: float = -0.08,
                      gamma: Mapping[str, float] | None = None, g_hat0: float = 1 / 15, g_min: float = 1 / 75,
                      Delta_phi: float = 0.0048, Delta_delta: float = 0.07, inverse_width: float = 1e-3) -> Controller:
    """Compared control 1 (001's ref. [23], Table 2), as far as the text defines it.

    Classical dead-zone inverse on the adaptive fuzzy H-infinity control:
    ``v = -(f_hat - xd'' + K^T e) - R^-1 B^T P e - D_hat``,
    ``u = v / (beta g_hat) + (theta+ + theta-)/2 + (theta+ - theta-)/2 tanh(v / inverse_width)``,
    with the laws (22)-(24) and no adaptation of beta (Remarks 1, 8).

    Parameters
    ----------
    plant : Model
        The ``seat_mr`` model (states ``xs, vs`` are measured).
    P : ndarray
        2 x 2 solution of the Riccati-like equation (20) at Table 2's numbers (checked by the caller).
    spec : IT2FNNSpec, optional
        Fuzzy sets (default: 3 x 3 grid, see :class:`IT2FNNSpec`).
    K : sequence of float
        ``K_i`` of Table 2.
    R : float
        H-infinity weight ``R`` (Table 2).
    beta : float
        Dead-zone slope ``beta`` (Table 2), fixed (not adapted).
    theta_plus, theta_minus : float
        Dead-zone break points ``theta+ > 0 > theta-`` of the classical inverse (Table 2).
    gamma : mapping, optional
        ``gamma_f, gamma_g, gamma_D`` (700 each by default).
    g_hat0, g_min : float
        Initial value and projection floor of the ``g_hat`` weights.
    Delta_phi, Delta_delta : float
        Bounds of ``|varphi|`` and ``|delta|`` in the law (23).
    inverse_width : float
        Width of the ``tanh`` smoothing the switch between ``theta+`` and ``theta-``.

    Returns
    -------
    Controller
    """
    gm = {"gamma_f": 700.0, "gamma_g": 700.0, "gamma_D": 700.0, **(gamma or {})}
    cb = ControllerBuilder("do2020_compared1", plant, description="001 compared control 1 (ref. [23]), Table 2")
    c = _common(cb, plant, np.asarray(P, float), spec or IT2FNNSpec(), K, R, beta, gm, g_hat0, g_min, Delta_phi,
                Delta_delta)
    g = c["g"]
    thp = cb.gain("theta_plus", theta_plus, description="dead-zone break theta+ (Table 2)")
    thm = cb.gain("theta_minus", theta_minus, description="dead-zone break theta- (Table 2)")
    v = -(c["f_hat"] - c["xd2"] + c["Ke"]) - c["s"] / g["R"] - c["D_hat"]
    u = v / (g["beta"] * c["g_hat"]) + (thp + thm) / 2 + (thp - thm) / 2 * ca.tanh(v / inverse_width)
    _adapt_fg(cb, c, u, spec or IT2FNNSpec())
    cb.signal("v", v)
    cb.law("u", u)
    return cb.build(measured=["xs", "vs"])


def passive(plant: Model) -> Controller:
    """Uncontrolled baseline: ``u = 0`` (the dead-zone then gives ``F_MR = 0``).

    Returns
    -------
    Controller
    """
    cb = ControllerBuilder("passive", plant, description="no damper force (u = 0)")
    cb.law("u", ca.SX(0.0))
    cb.signal("e1", plant.state("xs"))
    return cb.build(measured=["xs", "vs"])
