"""Li et al. 2020 (IEEE Access 8): adaptive backstepping with time-delay estimation.

Controllers for the piezo stage :mod:`idkit.models.piezo_boucwen` (plant input
``v``), with the paper's gain conditions beside them.

State feedback, Section III-A
    (8)-(10) ``z1 = x1 - xd``, ``alpha1 = -c1 z1``, ``z2 = x2 - xd' - alpha1``;
    (13) auxiliary saturation system ``xi``; (15) control law with the sign
    function replaced by ``tanh(z2 / varsigma)`` (Remark 6, eq. 56,
    ``varsigma = 0.01``); (16) TDE; (17)-(20) adaptive laws.
    ``alpha1' = -c1 (x2 - xd')`` (eq. 47) is exact here.
Output feedback, Section III-B
    high-gain observer (26)-(29), control law (33) (its "\\hat x_d + alpha_1"
    is read as ``xd'' + alpha1'``, as in (36)), sigma-modified laws (34)-(37),
    auxiliary system (38).  ``alpha1' = -c1 (x2 - xd')`` needs the
    unmeasured ``x2``; it is evaluated with the observer's ``x2_hat`` (the
    proof, eq. 48, treats exactly this substitution error).  The sign in (33)
    is replaced by ``tanh(z2_hat / varsigma)`` with the paper's ``zeta = 0.1``.

Time-delay estimate (16)
    ``Gamma_hat = w(t-h) - mu1 u(t-h)``.  Since ``w = mu1 u + mu2 theta``
    (eq. 2) this is exactly ``Gamma(t-h) = mu2 theta(t-h)``; it is declared as
    a controller delayed argument ``theta(t - h)`` and the controllers are
    built with ``delay_only=["theta"]``, so the structural check proves the
    laws read ``theta`` only one delay ``h`` late.  ``mu2`` enters as a
    controller constant equal to the plant's: it stands for the measured
    ``w(t-h) - mu1 u(t-h)``, not for knowledge of the hysteresis.  The
    controller's ``mu1`` and ``u_max`` are the known constants of eq. (4)
    and Remark 3.

Baselines
    :func:`pid`: PID on ``e = xd - x1`` with a filtered derivative and
    back-calculation anti-windup (only ``x1`` measured), gains by pole
    placement (:func:`pid_pole_placement`).
    ``tde=False`` in :func:`state_feedback` / :func:`output_feedback`: the
    "hysteresis as a bounded disturbance" comparator, ref. [18] of the paper
    (Ikhouane, Manosa, Rodellar, Automatica 41, 2005): the same backstepping
    law and adaptive laws, but no TDE (``Gamma_hat = 0``); the robust term
    ``B_hat tanh(z2/varsigma)`` then has to dominate ``Gamma = mu2 theta``
    itself, bounded by Lemma 1 (``|Gamma| <= mu2 (1/(beta+chi))^(1/n)``),
    and ``B_hat`` adapts to that bound instead of the TDE error bound.  This
    is the structure of [18] (linear part handled adaptively, nonlinear
    hysteretic part as a bounded disturbance) on the paper's own law, so the
    comparison isolates the TDE; it is not a transcription of [18], whose
    plant has the hysteresis in the restoring force.

Conditions
    :func:`remark4_conditions` (Remark 4 and positivity, Theorem 1) and
    :func:`remark5_conditions` (Remark 5, Theorem 2), with :func:`kappa1`,
    :func:`c1_bound` (eqs. 53-54), :func:`v2_initial` and :func:`omega_radius`
    (eq. 55), and :func:`largest_admissible` for the largest
    ``beta = (eps l2)^2`` at which every Remark 5 condition holds.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import casadi as ca

from idkit.blocks import saturation, smooth_sign
from idkit.certification.conditions import ARB, FLOAT, Condition, Ops, at_arb_precision, exact_arb
from idkit.controller import Controller, ControllerBuilder
from idkit.errors import ModelError
from idkit.model import Model

__all__ = [
    "SF_GAINS", "SF_INITIAL", "OF_GAINS", "OF_INITIAL", "TDE_DELAY",
    "state_feedback", "output_feedback", "pid", "pid_pole_placement",
    "remark4_conditions", "remark5_conditions", "kappa1", "c1_bound", "v2_initial", "omega_radius",
    "largest_admissible",
]

#: h of eq. (16), Section IV [s].
TDE_DELAY = 1e-3

#: Section IV, state feedback (Theorem 1); ``varsigma`` of (56); mu1, mu2, u_max: plant constants.
SF_GAINS: dict[str, float] = {
    "c1": 0.4, "c2": 17.2, "K": 10.0, "Kv": 1.0, "sigma": 0.1,
    "gamma_D": 0.005, "gamma_F": 20.0, "gamma_M": 0.2, "gamma_B": 0.2, "varsigma": 0.01,
    "mu1": 1.0, "mu2": 1.0, "u_max": 3.0,
}
#: Section IV, state feedback initial estimates.
SF_INITIAL: dict[str, float] = {"D_hat": 0.2, "F_hat": 1.2, "M_hat": 0.6, "B_hat": 1.0, "xi": 0.1}

#: Section IV, output feedback (Theorem 2); ``varsigma`` is the paper's zeta = 0.1; ``lambda1`` is not
#: given by the paper (see the design file for the choice).
OF_GAINS: dict[str, float] = {
    "c1": 10.0, "c21": 0.4, "d1": 1.0, "Kv1": 1.0, "K1": 10.0, "sigma1": 0.01,
    "gamma_D1": 0.001, "gamma_F1": 1e-5, "gamma_M1": 0.001, "gamma_B1": 0.01,
    "sigma_D": 35.0, "sigma_F": 2.1, "sigma_M": 145.0, "sigma_B": 2.0,
    "eps": 0.0197, "lambda1": 1.0, "varsigma": 0.1,
    "mu1": 1.0, "mu2": 1.0, "u_max": 3.0,
}
#: Section IV, output feedback initial estimates; the observer's omega1(0), omega2(0) are not given.
OF_INITIAL: dict[str, float] = {"D_hat": 0.2, "F_hat": 1.3, "M_hat": 0.6, "B_hat": 0.8, "xi1": 0.02,
                                "omega1": 0.0, "omega2": 0.0}

# unit and description of each gain; all are positive (bounds (0, inf)).
_GAIN_INFO: dict[str, tuple[str, str]] = {
    "c1": ("1/s", "virtual-control gain, alpha1 = -c1 z1 (10)"),
    "c2": ("N s/m", "z2 gain of (15)"),
    "c21": ("N s/m", "z2_hat gain of (33)"),
    "d1": ("N s/m", "extra z2_hat damping of (33)"),
    "K": ("1/s", "decay of the auxiliary system (13)"),
    "K1": ("1/s", "decay of the auxiliary system (38)"),
    "Kv": ("N s/m", "coupling to the auxiliary state in (15)"),
    "Kv1": ("N s/m", "coupling to the auxiliary state in (33)"),
    "sigma": ("N", "dead band of (13)"),
    "sigma1": ("N", "dead band of (38)"),
    "gamma_D": ("-", "adaptation gain (17)"), "gamma_F": ("-", "adaptation gain (18)"),
    "gamma_M": ("-", "adaptation gain (19)"), "gamma_B": ("-", "adaptation gain (20)"),
    "gamma_D1": ("-", "adaptation gain (34)"), "gamma_F1": ("-", "adaptation gain (35)"),
    "gamma_M1": ("-", "adaptation gain (36)"), "gamma_B1": ("-", "adaptation gain (37)"),
    "sigma_D": ("1/s", "sigma-modification of (34)"), "sigma_F": ("1/s", "sigma-modification of (35)"),
    "sigma_M": ("1/s", "sigma-modification of (36)"), "sigma_B": ("1/s", "sigma-modification of (37)"),
    "eps": ("s", "high-gain observer epsilon (28)-(29)"),
    "lambda1": ("-", "observer coefficient, s + lambda1 Hurwitz (29)"),
    "varsigma": ("m/s", "tanh width replacing sign (56)"),
    "mu1": ("N/V", "known linear hysteresis gain (Remark 3), equal to the plant's"),
    "mu2": ("N/V", "scales the measured w(t-h) - mu1 u(t-h) = mu2 theta(t-h) of (16); equal to the plant's"),
    "u_max": ("V", "known saturation limit (4)"),
}


def _gains(cb: ControllerBuilder, defaults: Mapping[str, float], overrides: Mapping[str, float] | None,
           names: Sequence[str]) -> dict[str, ca.SX]:
    vals = dict(defaults)
    unknown = set(overrides or {}) - set(defaults)
    if unknown:
        raise ModelError(f"{cb.name}: unknown gains {sorted(unknown)}")
    vals.update(overrides or {})
    out: dict[str, ca.SX] = {}
    for g in names:
        unit, desc = _GAIN_INFO[g]
        out[g] = cb.gain(g, float(vals[g]), lower=0.0, unit=unit, description=desc)
    return out


def _initial(defaults: Mapping[str, float], overrides: Mapping[str, float] | None, what: str) -> dict[str, float]:
    unknown = set(overrides or {}) - set(defaults)
    if unknown:
        raise ModelError(f"{what}: unknown initial values {sorted(unknown)}")
    return {**defaults, **{k: float(v) for k, v in (overrides or {}).items()}}


def _check_plant(plant: Model) -> None:
    if plant.input_names != ["v"] or plant.state_names != ["x1", "x2", "theta"]:
        raise ModelError("li2020 controllers need piezo_boucwen built with input='v'")


def _aux_rate(xi: ca.SX, z2: ca.SX, v: ca.SX, u: ca.SX, mu1: ca.SX, K: ca.SX, sigma: ca.SX,
              quad: ca.SX) -> ca.SX:
    """Auxiliary saturation system (13)/(38): ``xi'`` with the dead band ``|xi| < sigma``.

    ``quad`` is the coefficient of ``Delta u^2``: ``(mu1/2)^2`` in (13),
    ``(mu1/2)^2 + 1/2`` in (38).
    """
    du = u - v
    active = ca.fabs(xi) >= sigma
    xi_safe = ca.if_else(active, xi, 1.0)  # both branches are evaluated: keep the division finite
    rate = -K * xi - (ca.fabs(z2 * mu1 * du) + quad * du**2) / xi_safe + mu1 * (v - u)
    return ca.if_else(active, rate, 0.0)


def _start(plant: Model, nm: str, gain_defaults: Mapping[str, float], gains: Mapping[str, float] | None,
           initial_defaults: Mapping[str, float], initial: Mapping[str, float] | None
           ) -> tuple[ControllerBuilder, dict[str, ca.SX], dict[str, float]]:
    """Builder, gains and initial values of one of the two schemes (after checking the plant)."""
    _check_plant(plant)
    cb = ControllerBuilder(nm, plant, description=__doc__ or "")
    return cb, _gains(cb, gain_defaults, gains, list(gain_defaults)), _initial(initial_defaults, initial, nm)


def _estimates(cb: ControllerBuilder, ini: Mapping[str, float], eqs: Sequence[str], b_description: str
               ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Adaptive states ``D_hat, F_hat, M_hat, B_hat`` whose laws are equations ``eqs``."""
    return (cb.state("D_hat", initial=ini["D_hat"], unit="N s/m", description=f"estimate of D ({eqs[0]})"),
            cb.state("F_hat", initial=ini["F_hat"], unit="N/m", description=f"estimate of F ({eqs[1]})"),
            cb.state("M_hat", initial=ini["M_hat"], unit="kg", description=f"estimate of M ({eqs[2]})"),
            cb.state("B_hat", initial=ini["B_hat"], unit="N", description=f"{b_description} ({eqs[3]})"))


def _disturbance_terms(cb: ControllerBuilder, plant: Model, g: Mapping[str, ca.SX], z2: ca.SX, h: float, tde: bool,
                       robust: str) -> tuple[ca.SX, ca.SX]:
    """``Gamma_hat`` (the TDE (16), or 0 without it) and the robust term: ``tanh(z2/varsigma)`` (56) or ``sign(z2)``."""
    gamma_hat = _tde_estimate(cb, plant, g["mu2"], h) if tde else ca.SX(0.0)
    sgn = smooth_sign(z2, g["varsigma"]) if robust == "tanh" else ca.sign(z2)
    return gamma_hat, sgn


def _voltage(cb: ControllerBuilder, g: Mapping[str, ca.SX], v0: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Declare the law ``v = v0 / mu1``; return ``v`` and the applied ``u = sat(v)`` (4) as the controller knows it."""
    v = v0 / g["mu1"]
    u = saturation(v, g["u_max"])
    cb.law("v", v)
    return v, u


def _finish(cb: ControllerBuilder, plant: Model, g: Mapping[str, ca.SX], v0: ca.SX, v: ca.SX, u: ca.SX,
            gamma_hat: ca.SX, tde: bool, measured: Sequence[str]) -> Controller:
    """Record ``v0``, ``delta_u``, ``Gamma_hat`` and the TDE error ``e_d`` (below 16), and build."""
    cb.signal("v0", v0)
    cb.signal("delta_u", u - v)
    cb.signal("Gamma_hat", gamma_hat)
    cb.signal("e_d", g["mu2"] * plant.state("theta") - gamma_hat)  # TDE error (below 16)
    return cb.build(measured=list(measured), delay_only=["theta"] if tde else ())


def state_feedback(plant: Model, *, tde: bool = True, gains: Mapping[str, float] | None = None,
                   initial: Mapping[str, float] | None = None, h: float = TDE_DELAY,
                   robust: str = "tanh", name: str | None = None) -> Controller:
    """State-feedback controller of Section III-A (Theorem 1).

    Parameters
    ----------
    plant : Model
        :func:`idkit.models.piezo_boucwen.build` with ``input="v"``.
    tde : bool
        True: the proposed law with the TDE (16).  False: the bounded-disturbance
        comparator (``Gamma_hat = 0``, see the module docstring).
    gains : mapping, optional
        Overrides of :data:`SF_GAINS`.
    initial : mapping, optional
        Overrides of :data:`SF_INITIAL` (``D_hat, F_hat, M_hat, B_hat, xi``).
    h : float
        TDE delay [s] (16).
    robust : {"tanh", "sign"}
        Robust term of (15): ``tanh(z2/varsigma)`` (56) or the original ``sign(z2)``.
    name : str, optional
        Controller name (default ``li2020_sf`` or ``li2020_sf_bounded``).

    Returns
    -------
    Controller
        Built with ``measured=["x1", "x2"]`` (and ``delay_only=["theta"]`` with the TDE).
    """
    cb, g, ini = _start(plant, name or ("li2020_sf" if tde else "li2020_sf_bounded"), SF_GAINS, gains, SF_INITIAL,
                        initial)
    x1, x2 = plant.state("x1"), plant.state("x2")
    xd, xd1, xd2 = cb.reference("xd", 2)
    Dh, Fh, Mh, Bh = _estimates(cb, ini, ("17", "18", "19", "20"), "estimate of the TDE error bound B")
    xi = cb.state("xi", initial=ini["xi"], unit="N", description="auxiliary saturation state (13)")
    z1 = x1 - xd                                   # (8)
    alpha1 = -g["c1"] * z1                         # (10)
    z2 = x2 - xd1 - alpha1                         # (8)
    alpha1_dot = -g["c1"] * (x2 - xd1)             # (47)
    gamma_hat, sgn = _disturbance_terms(cb, plant, g, z2, h, tde, robust)
    v0 = (-z1 - g["c2"] * z2 - g["Kv"] * (z2 + xi) - gamma_hat + Dh * x2 + Fh * x1
          + Mh * (xd2 + alpha1_dot) - Bh * sgn)    # (15)
    v, u = _voltage(cb, g, v0)
    cb.ode("D_hat", -g["gamma_D"] * z2 * x2)                   # (17)
    cb.ode("F_hat", -g["gamma_F"] * z2 * x1)                   # (18)
    cb.ode("M_hat", -g["gamma_M"] * z2 * (xd2 + alpha1_dot))   # (19)
    cb.ode("B_hat", g["gamma_B"] * ca.fabs(z2))                # (20): z2 sign(z2) = |z2|
    cb.ode("xi", _aux_rate(xi, z2, v, u, g["mu1"], g["K"], g["sigma"], (g["mu1"] / 2) ** 2))  # (13)
    cb.signal("z1", z1)
    cb.signal("z2", z2)
    return _finish(cb, plant, g, v0, v, u, gamma_hat, tde, ["x1", "x2"])


def _tde_estimate(cb: ControllerBuilder, plant: Model, mu2: ca.SX, h: float) -> ca.SX:
    """``Gamma_hat = w(t-h) - mu1 u(t-h) = mu2 theta(t-h)`` (16)."""
    return mu2 * cb.delayed(plant.state("theta"), h, name="theta_h")


def output_feedback(plant: Model, *, tde: bool = True, gains: Mapping[str, float] | None = None,
                    initial: Mapping[str, float] | None = None, h: float = TDE_DELAY,
                    robust: str = "tanh", name: str | None = None) -> Controller:
    """Output-feedback controller of Section III-B (Theorem 2), only ``x1`` measured.

    Parameters
    ----------
    plant : Model
        :func:`idkit.models.piezo_boucwen.build` with ``input="v"``.
    tde : bool
        True: the proposed law with the TDE (16).  False: bounded-disturbance comparator.
    gains : mapping, optional
        Overrides of :data:`OF_GAINS`.
    initial : mapping, optional
        Overrides of :data:`OF_INITIAL`.
    h : float
        TDE delay [s].
    robust : {"tanh", "sign"}
        Robust term of (33).
    name : str, optional
        Controller name (default ``li2020_of`` or ``li2020_of_bounded``).

    Returns
    -------
    Controller
        Built with ``measured=["x1"]`` (and ``delay_only=["theta"]`` with the TDE): the
        structural check proves that ``x2`` is not used.
    """
    cb, g, ini = _start(plant, name or ("li2020_of" if tde else "li2020_of_bounded"), OF_GAINS, gains, OF_INITIAL,
                        initial)
    x1 = plant.state("x1")
    xd, xd1, xd2 = cb.reference("xd", 2)
    w1 = cb.state("omega1", initial=ini["omega1"], unit="m", description="observer state omega1 (28)")
    w2 = cb.state("omega2", initial=ini["omega2"], unit="m", description="observer state omega2 (29)")
    Dh, Fh, Mh, Bh = _estimates(cb, ini, ("34", "35", "36", "37"), "estimate of B")
    xi1 = cb.state("xi1", initial=ini["xi1"], unit="N", description="auxiliary saturation state (38)")
    eps = g["eps"]
    x2h = w2 / eps                                 # (26)
    z1 = x1 - xd
    alpha1 = -g["c1"] * z1
    z2h = x2h - xd1 - alpha1                       # (27)
    alpha1_dot = -g["c1"] * (x2h - xd1)            # (47) with x2 -> x2_hat
    gamma_hat, sgn = _disturbance_terms(cb, plant, g, z2h, h, tde, robust)
    v0 = (-z1 - g["c21"] * z2h - g["d1"] * z2h - g["Kv1"] * (z2h + xi1) - gamma_hat + Dh * x2h + Fh * x1
          + Mh * (xd2 + alpha1_dot) - Bh * sgn)    # (33)
    v, u = _voltage(cb, g, v0)
    cb.ode("omega1", w2 / eps)                                          # (28)
    cb.ode("omega2", (-g["lambda1"] * w2 - w1 + x1) / eps)              # (29)
    cb.ode("D_hat", -g["gamma_D1"] * (z2h * x2h + g["sigma_D"] * Dh))   # (34)
    cb.ode("F_hat", -g["gamma_F1"] * (z2h * x1 + g["sigma_F"] * Fh))    # (35)
    cb.ode("M_hat", -g["gamma_M1"] * (z2h * (xd2 + alpha1_dot) + g["sigma_M"] * Mh))  # (36)
    cb.ode("B_hat", g["gamma_B1"] * (ca.fabs(z2h) - g["sigma_B"] * Bh))  # (37)
    cb.ode("xi1", _aux_rate(xi1, z2h, v, u, g["mu1"], g["K1"], g["sigma1"],
                            (g["mu1"] / 2) ** 2 + 0.5))                   # (38)
    x2 = plant.state("x2")
    cb.signal("z1", z1)
    cb.signal("z2", x2 - xd1 - alpha1)
    cb.signal("z2_hat", z2h)
    cb.signal("x2_hat", x2h)
    cb.signal("x2_tilde", x2 - x2h)                # the error (eps l2)^2 = beta bounds, (30)-(32)
    return _finish(cb, plant, g, v0, v, u, gamma_hat, tde, ["x1"])


def pid_pole_placement(M: float, D: float, F: float, mu1: float, pole: float) -> dict[str, float]:
    """PID gains placing the three closed-loop poles at ``-pole``.

    Design model: ``M x'' + D x' + F x = mu1 u`` (the hysteretic part
    ``mu2 theta`` treated as a disturbance), ``u = kp e + ki int(e) + kd e'``.
    Characteristic polynomial ``M s^3 + (D + mu1 kd) s^2 + (F + mu1 kp) s + mu1 ki
    = M (s + pole)^3``.

    Returns
    -------
    dict
        ``{"kp", "ki", "kd"}``.
    """
    if not (M > 0 and mu1 > 0 and pole > 0):
        raise ValueError("pid_pole_placement needs M, mu1, pole > 0")
    return {"kp": (3 * pole**2 * M - F) / mu1, "ki": pole**3 * M / mu1, "kd": (3 * pole * M - D) / mu1}


def pid(plant: Model, *, kp: float, ki: float, kd: float, tf: float, u_max: float = 3.0,
        x1_initial: float = 0.0, name: str = "pid") -> Controller:
    """PID baseline, ``v = kp e + i + kd e_f'`` with ``e = xd - x1``.

    The derivative uses ``x1`` through a first-order filter
    ``q' = (x1 - q)/tf``, ``x1' ~ (x1 - q)/tf``, and the exact ``xd'``; the
    integral term ``i`` has conditional-integration anti-windup (clamping):
    ``i' = ki e`` except while ``|v| > u_max`` and ``e`` has the sign of
    ``v``, when ``i' = 0``.  Only ``x1`` is measured.

    Parameters
    ----------
    plant : Model
        Piezo model with ``input="v"``.
    kp, ki, kd : float
        Gains (see :func:`pid_pole_placement`).
    tf : float
        Derivative filter time constant [s].
    u_max : float
        Saturation limit used by the anti-windup.
    x1_initial : float
        Initial filter state ``q(0)`` (the first measurement, so there is no derivative kick).
    name : str
        Controller name.

    Returns
    -------
    Controller
        Built with ``measured=["x1"]``.
    """
    _check_plant(plant)
    cb = ControllerBuilder(name, plant, description="PID baseline: " + (pid.__doc__ or ""))
    Kp = cb.gain("kp", kp, lower=0.0, unit="V/m", description="proportional gain")
    Ki = cb.gain("ki", ki, lower=0.0, unit="V/(m s)", description="integral gain")
    Kd = cb.gain("kd", kd, lower=0.0, unit="V s/m", description="derivative gain")
    Tf = cb.gain("tf", tf, lower=0.0, unit="s", description="derivative filter time constant")
    Um = cb.gain("u_max", u_max, lower=0.0, unit="V", description="known saturation limit (4)")
    x1 = plant.state("x1")
    xd, xd1 = cb.reference("xd", 1)
    q = cb.state("q", initial=x1_initial, unit="m", description="derivative filter state")
    it = cb.state("i_term", initial=0.0, unit="V", description="integral term")
    e = xd - x1
    x1_dot_f = (x1 - q) / Tf
    v = Kp * e + it + Kd * (xd1 - x1_dot_f)
    cb.law("v", v)
    cb.ode("q", x1_dot_f)
    windup = ca.logic_or(ca.logic_and(v > Um, e > 0), ca.logic_and(v < -Um, e < 0))
    cb.ode("i_term", ca.if_else(windup, 0.0, Ki * e))
    cb.signal("z1", -e)
    return cb.build(measured=["x1"])


# --------------------------------------------------------------------------------------------
# Conditions
# --------------------------------------------------------------------------------------------
def _positive(prefix: str, name: str, source: str) -> Condition:
    return Condition(id=f"{prefix}.positive.{name}", expression=f"{name} > 0",
                     margin=lambda v, ops, _n=name: v[_n], strict=True, source=source, variables=(name,))


def remark4_conditions() -> list[Condition]:
    """Remark 4 (Theorem 1): ``Kv - 1/2 > 0``, ``K - 1 - Kv^2/2 > 0`` and positive gains.

    ``remark4.a`` and ``remark4.b`` make (25) negative definite; the gains
    ``c1, c2, K, Kv, gamma_*`` are "positive constants" (below 10, 15, 20),
    ``sigma`` of (13) and ``varsigma`` of (56) small positive constants.

    Returns
    -------
    list of Condition
    """
    src = "Li et al. 2020, Remark 4 / eq. (25)"
    out = [
        Condition("remark4.a", "K_v - 1/2 > 0", lambda v, ops: v["Kv"] - ops.const("1/2"), True, src, ("Kv",)),
        Condition("remark4.b", "K - 1 - K_v^2/2 > 0",
                  lambda v, ops: v["K"] - 1 - v["Kv"] ** 2 / 2, True, src, ("K", "Kv")),
    ]
    for g in ("c1", "c2", "K", "Kv", "gamma_D", "gamma_F", "gamma_M", "gamma_B", "sigma", "varsigma"):
        out.append(_positive("remark4", g, "Li et al. 2020, (10), (13), (15), (17)-(20), (56): positive constants"))
    return out


_R5_SRC = ("Li et al. 2020, Remark 5 / eqs. (52)-(53). remark5.a follows the proof ((48): c1^2 beta/2 z1^2, "
           "(52), (53)); Remark 5 prints c1^2 beta / 2^2, a stray square.")


def remark5_conditions() -> list[Condition]:
    """Remark 5 (Theorem 2), with ``beta = (eps l2)^2`` a variable, and positive gains.

    ``remark5.a`` is ``c1 - beta/2 - c1^2 beta/2 - c1 beta/2 > 0`` as in the
    proof (52)-(53); the text of Remark 5 prints ``c1^2 beta / 2^2``, a stray
    square (the term comes from ``c1^2 beta/2 z1^2`` in (48)).

    Returns
    -------
    list of Condition
    """
    def a(v: Mapping[str, Any], ops: Ops) -> Any:
        c1, b = v["c1"], v["beta"]
        return c1 - b / 2 - c1**2 * b / 2 - c1 * b / 2

    def b_(v: Mapping[str, Any], ops: Ops) -> Any:
        return v["c21"] / 2 - v["c1"] * v["beta"] / 2 + v["d1"] / 2 - 1 - v["beta"] / 2 + v["Kv1"] / 2

    out = [
        Condition("remark5.a", "c1 - beta/2 - c1^2 beta/2 - c1 beta/2 > 0", a, True, _R5_SRC, ("c1", "beta")),
        Condition("remark5.b", "c21/2 - c1 beta/2 + d1/2 - 1 - beta/2 + Kv1/2 > 0", b_, True, _R5_SRC,
                  ("c21", "c1", "beta", "d1", "Kv1")),
        Condition("remark5.c", "K1 - 1 - Kv1^2/2 > 0", lambda v, ops: v["K1"] - 1 - v["Kv1"] ** 2 / 2, True,
                  _R5_SRC, ("K1", "Kv1")),
        Condition("remark5.d", "sigma_D/2 - 1 - c1/2 - beta > 0",
                  lambda v, ops: v["sigma_D"] / 2 - 1 - v["c1"] / 2 - v["beta"], True, _R5_SRC,
                  ("sigma_D", "c1", "beta")),
        Condition("remark5.e", "sigma_F/2 - 1 > 0", lambda v, ops: v["sigma_F"] / 2 - 1, True, _R5_SRC,
                  ("sigma_F",)),
        Condition("remark5.f", "sigma_M/2 - 1/2 - c1/2 - c1^2/2 > 0",
                  lambda v, ops: v["sigma_M"] / 2 - ops.const("1/2") - v["c1"] / 2 - v["c1"] ** 2 / 2, True,
                  _R5_SRC, ("sigma_M", "c1")),
        Condition("remark5.g", "sigma_B - 1 > 0", lambda v, ops: v["sigma_B"] - 1, True,
                  _R5_SRC + " The step from the 4th to the 5th line of (51) bounds -(B - B~)^2 by "
                  "-(2B^2 + 2B~^2), the wrong direction; with (B - B~)^2 >= B~^2/2 - B^2 the condition "
                  "sigma_B > 1 is unchanged, only its kappa_1 entry and C_1 term change.", ("sigma_B",)),
    ]
    for gname in ("c1", "c21", "d1", "Kv1", "K1", "sigma1", "gamma_D1", "gamma_F1", "gamma_M1", "gamma_B1",
                  "sigma_D", "sigma_F", "sigma_M", "sigma_B", "eps", "lambda1", "varsigma"):
        out.append(_positive("remark5", gname, "Li et al. 2020, (28)-(29), (33)-(38): positive constants"))
    return out


def kappa1(v: Mapping[str, Any], ops: Ops = FLOAT) -> Any:
    """``kappa_1`` of (53), the decay rate in ``V2' <= -kappa_1 V2 + C_1`` (52).

    Needs the gains of :data:`OF_GAINS`, ``beta`` and the true mass ``M``.
    The last entry is printed ``2 gamma_M1 (sigma_B - 1)``; ``V_1`` of (39)
    weighs ``B~`` with ``1/(2 gamma_B1)``, so ``gamma_B1`` is used.
    """
    b, c1 = v["beta"], v["c1"]
    return ops.min(
        2 * (c1 - b / 2 - c1**2 * b / 2 - c1 * b / 2),
        2 / v["M"] * (v["c21"] / 2 - c1 * b / 2 + v["d1"] / 2 - 1 - b / 2 + v["Kv1"] / 2),
        2 * (v["K1"] - 1 - v["Kv1"] ** 2 / 2),
        2 * v["gamma_D1"] * (v["sigma_D"] / 2 - 1 - c1 / 2 - b),
        2 * v["gamma_F1"] * (v["sigma_F"] / 2 - 1),
        2 * v["gamma_M1"] * (v["sigma_M"] / 2 - ops.const("1/2") - c1 / 2 - c1**2 / 2),
        2 * v["gamma_B1"] * (v["sigma_B"] - 1),
    )


def c1_bound(v: Mapping[str, Any], ops: Ops = FLOAT) -> Any:
    """``C_1`` of (54) (the constant in (52)).

    ``x_d^2`` and ``x_d''^2`` are replaced by their suprema ``xd_sup^2`` and
    ``xdd_sup^2`` (the printed ``x_4`` is ``x_d``, and ``(sigma_{D+beta}/2)``
    is ``(sigma_D + beta)/2``, as in (52)); ``B`` is the TDE error bound,
    ``M, D, F, mu1`` the plant's.
    """
    b = v["beta"]
    xd2, xdd2, B = v["xd_sup"] ** 2, v["xdd_sup"] ** 2, v["B"]
    return (v["c21"] / 2 * b + b / 2 * xd2 + v["sigma_F"] / 2 * v["F"] ** 2 + b / 2 * xdd2
            + v["sigma_M"] / 2 * v["M"] ** 2 + (v["sigma_D"] + b) / 2 * v["D"] ** 2 + b / 2 * xd2
            + v["d1"] * b / 2 + v["Kv1"] * b / 2 + v["mu1"] ** 2 * b / 2 + ops.sqrt(b) * B + b / 2
            + (1 - v["sigma_B"] / 2) * B**2)


def v2_initial(v: Mapping[str, Any], ops: Ops = FLOAT) -> Any:
    """``V_2(0) = V_1(0) - z~2^2/2`` of (39), from the initial errors.

    Reads ``z1_0, z2_0, xi1_0`` and the parameter errors ``D~ = D - D_hat(0)``
    etc. through ``D, F, M, B`` and ``D_hat0, F_hat0, M_hat0, B_hat0``.
    """
    return (v["z1_0"] ** 2 / 2 + v["M"] * v["z2_0"] ** 2 / 2 + v["xi1_0"] ** 2 / 2
            + (v["D"] - v["D_hat0"]) ** 2 / (2 * v["gamma_D1"]) + (v["F"] - v["F_hat0"]) ** 2 / (2 * v["gamma_F1"])
            + (v["M"] - v["M_hat0"]) ** 2 / (2 * v["gamma_M1"]) + (v["B"] - v["B_hat0"]) ** 2 / (2 * v["gamma_B1"]))


def omega_radius(v: Mapping[str, Any], ops: Ops = FLOAT) -> dict[str, Any]:
    """Radius ``sqrt(Z)`` of the set Omega of (55), ``Z = 2 (V_2(0) + C_1/kappa_1)``.

    Returns
    -------
    dict
        ``kappa1, C1, V2_0, Z, radius`` and ``radius_asymptotic = sqrt(2 C_1/kappa_1)``
        (the limit of the comparison bound ``V_2(t) <= V_2(0) e^{-kappa_1 t} + C_1/kappa_1``).
    """
    k = kappa1(v, ops)
    c = c1_bound(v, ops)
    v20 = v2_initial(v, ops)
    Z = 2 * (v20 + c / k)
    return {"kappa1": k, "C1": c, "V2_0": v20, "Z": Z, "radius": ops.sqrt(Z), "radius_asymptotic": ops.sqrt(2 * c / k)}


@at_arb_precision
def largest_admissible(conditions: Sequence[Condition], values: Mapping[str, float | str], var: str = "beta"
                       ) -> dict[str, Any]:
    """Largest ``var`` (``>= 0``) for which every condition holds, for margins affine in ``var``.

    Each margin is evaluated in ball arithmetic (exact inputs) at ``var = 0``
    and ``var = 1``; affinity is checked at ``var = 2``.  A margin
    ``m(var) = m0 - s var`` with ``s > 0`` holds for ``var < m0 / s``; one with
    ``s = 0`` must hold outright.

    Parameters
    ----------
    conditions : sequence of Condition
        Conditions; those not reading ``var`` must hold at ``values``.
    values : mapping
        Every other variable (floats taken exactly, strings as exact decimals).
    var : str
        The variable to bound.

    Returns
    -------
    dict
        ``sup`` (float, the supremum; the conditions are strict so ``var`` must
        stay below it; 0.0 and ``admissible=False`` when none is admissible),
        ``lower``/``upper`` (rigorous ball bounds of the supremum),
        ``binding`` (id of the condition that sets it), ``limits`` (per-condition
        limits), ``failing`` (conditions that fail for every ``var >= 0``).
    """
    import flint

    base = {k: exact_arb(x) for k, x in values.items() if k != var}
    sup: flint.arb | None = None
    binding = None
    limits: dict[str, float] = {}
    failing: list[str] = []
    for c in conditions:
        if var not in c.variables:
            m = flint.arb(c.margin(base, ARB))
            if not (m > 0 if c.strict else m >= 0):
                failing.append(c.id)
            continue
        m0 = flint.arb(c.margin({**base, var: flint.arb(0)}, ARB))
        m1 = flint.arb(c.margin({**base, var: flint.arb(1)}, ARB))
        m2 = flint.arb(c.margin({**base, var: flint.arb(2)}, ARB))
        s = m0 - m1
        if not abs(float((m2 - (m0 - 2 * s)).mid())) <= 1e-30 + 1e-12 * abs(float(m0.mid())):
            raise ValueError(f"largest_admissible: margin of {c.id} is not affine in {var}")
        if not m0 > 0:
            failing.append(c.id)
            continue
        if s > 0:
            lim = m0 / s
            limits[c.id] = float(lim.mid())
            if sup is None or float(lim.mid()) < float(sup.mid()):
                sup, binding = lim, c.id
        elif not s >= 0:
            raise ValueError(f"largest_admissible: margin of {c.id} increases with {var}")
    if failing:
        return {"sup": 0.0, "lower": 0.0, "upper": 0.0, "binding": None, "limits": limits, "failing": failing,
                "admissible": False}
    if sup is None:
        return {"sup": math.inf, "lower": math.inf, "upper": math.inf, "binding": None, "limits": limits,
                "failing": [], "admissible": True}
    return {"sup": float(sup.mid()), "lower": float(sup.lower()), "upper": float(sup.upper()), "binding": binding,
            "limits": limits, "failing": [], "admissible": True}
