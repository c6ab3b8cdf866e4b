"""Piezo-positioning stage with Bouc-Wen input hysteresis and input saturation.

Li, Zeng, Chen, Ma, Liu, "Adaptive control of a piezo-positioning mechanism
with hysteresis and input saturation using time delay estimation", IEEE
Access 8 (2020), eqs. (1)-(5), with the numbers of Section IV:

* (1), (5): ``M x1'' ... `` written as ``x1' = x2``, ``M x2' = w - D x2 - F x1``;
* (2): ``w = H[u](t) = mu1 u + mu2 theta`` (``mu1 = mu kappa``,
  ``mu2 = (1 - mu) kappa``);
* (3): ``theta' = u' - beta |u'| |theta|^(n-1) theta - chi u' |theta|^n``
  (:func:`idkit.blocks.boucwen_input_rate`), ``beta > |chi|``, ``n >= 1``;
* (4): ``u = sat(v)``, ``|u| <= u_max`` (:func:`idkit.blocks.saturation`).

The Bouc-Wen state is driven by the rate of the *applied* voltage,
``u' = sat'(v) v'`` (:func:`idkit.blocks.saturation_slope`); the simulator
supplies ``v'`` exactly through :meth:`ModelBuilder.input_rate`.

Section IV: ``D = 0.15 N s/m, M = 1 kg, F = 1 N/m`` (the text's "1 M/m" is read
as N/m), ``beta = 1, n = 2, chi = 0.5, mu1 = mu2 = 1, u_max = 3``.

Units (the paper gives none beyond M, D, F): ``u, v, theta`` in V (eq. 3 makes
theta carry the unit of u), ``w`` in N so ``mu1, mu2`` in N/V, ``beta, chi`` in
V^-n.

Two input variants (``build(input=...)``):

``input="v"`` (default, control)
    the plant input is the control signal ``v`` of eq. (4); ``u = sat(v)`` is
    recorded as signal ``u``; parameters include ``u_max``.
``input="u"`` (identification from logs)
    the plant input is the applied voltage ``u`` itself, no saturation (a
    logged voltage is already inside the limits), driving eq. (3) with its
    own rate ``u'``; ``u_max`` is not a parameter (it would be
    unidentifiable).
"""
from __future__ import annotations

from typing import Literal

import casadi as ca

from idkit.blocks import boucwen_input_rate, saturation, saturation_slope
from idkit.errors import ModelError
from idkit.model import Model, ModelBuilder

__all__ = ["NOMINAL", "build", "theta_bound"]

#: Section IV values (SI units, see the module docstring).
NOMINAL: dict[str, float] = {
    "M": 1.0, "D": 0.15, "F": 1.0, "mu1": 1.0, "mu2": 1.0, "beta": 1.0, "chi": 0.5, "n": 2.0, "u_max": 3.0,
}


def theta_bound(beta: float, chi: float, n: float, theta0: float = 0.0) -> float:
    """Bound of Lemma 1 on the Bouc-Wen state of eq. (3).

    ``|theta(t)| <= max(|theta(0)|, (1 / (beta + chi))^(1/n))`` for any
    piecewise continuous ``u, u'`` (Ikhouane et al. 2005, ref. [18] of the
    paper; the extracted text's "dx_1" under the root is the Bouc-Wen
    coefficient of ``u'``, which is 1 in eq. 3).

    Parameters
    ----------
    beta, chi, n : float
        Bouc-Wen parameters, ``beta + chi > 0``, ``beta >= chi``.
    theta0 : float
        Initial condition ``theta(0)``.

    Returns
    -------
    float
        The bound.
    """
    if not beta + chi > 0:
        raise ValueError("Lemma 1 needs beta + chi > 0")
    return max(abs(theta0), (1.0 / (beta + chi)) ** (1.0 / n))


def build(
    *,
    input: Literal["v", "u"] = "v",
    u_max: float = NOMINAL["u_max"],
    velocity_output: bool = False,
    **nominal: float,
) -> Model:
    """Build the piezo-stage model of eqs. (1)-(5).

    Parameters
    ----------
    input : {"v", "u"}
        ``"v"``: control signal ``v`` through ``u = sat(v)`` (eq. 4);
        ``"u"``: applied voltage ``u`` directly (for identification logs).
    u_max : float
        Nominal saturation limit [V] (``input="v"`` only).
    velocity_output : bool
        Also output the velocity ``x2``; it is named ``v`` when ``input="u"``
        (log columns ``t, u, x, v``) and ``x_dot`` when ``input="v"`` (where
        ``v`` is the control signal).
    **nominal : float
        Overrides of the nominal values of ``M, D, F, mu1, mu2, beta, chi, n``.

    Returns
    -------
    Model
        States ``x1`` [m], ``x2`` [m/s], ``theta`` [V]; output ``x`` [m];
        signals ``w`` (eq. 2), ``Gamma = mu2 theta`` (eq. 5) and, for
        ``input="v"``, ``u = sat(v)``.
    """
    if input not in ("v", "u"):
        raise ModelError(f"piezo_boucwen: input must be 'v' or 'u', got {input!r}")
    unknown = set(nominal) - (set(NOMINAL) - {"u_max"})
    if unknown:
        import difflib

        known = ["input", "u_max", "velocity_output"] + [k for k in NOMINAL if k != "u_max"]
        close = difflib.get_close_matches(sorted(unknown)[0], known, n=1, cutoff=0.6)
        raise ModelError(f"piezo_boucwen: unknown build option or parameter value {sorted(unknown)} (options: input, "
                         f"u_max, velocity_output; parameters: {', '.join(known[3:])})"
                         + (f"; did you mean {close[0]!r}?" if close else ""))
    nom = {**NOMINAL, **{k: float(v) for k, v in nominal.items()}, "u_max": float(u_max)}
    b = ModelBuilder("piezo_boucwen", description=__doc__ or "")
    x1 = b.state("x1", unit="m", description="position x (eq. 5)")
    x2 = b.state("x2", unit="m/s", description="velocity x' (eq. 5)")
    th = b.state("theta", unit="V", description="Bouc-Wen state vartheta (eq. 3)", initial=0.0)
    M = b.parameter("M", nom["M"], lower=1e-3, upper=1e3, unit="kg", scale="log", description="mass (eq. 1)")
    D = b.parameter("D", nom["D"], lower=1e-4, upper=1e3, unit="N s/m", scale="log", description="damping (eq. 1)")
    F = b.parameter("F", nom["F"], lower=1e-3, upper=1e4, unit="N/m", scale="log", description="stiffness (eq. 1)")
    mu1 = b.parameter("mu1", nom["mu1"], lower=1e-3, upper=1e3, unit="N/V", scale="log",
                      description="linear gain mu*kappa of the hysteresis (eq. 2)")
    # lower bound 0 so that the linear limit mu2 = 0 is inside the box
    mu2 = b.parameter("mu2", nom["mu2"], lower=0.0, upper=1e2, unit="N/V", scale="lin",
                      description="hysteretic gain (1-mu)*kappa (eq. 2), same sign as mu1")
    beta = b.parameter("beta", nom["beta"], lower=1e-3, upper=1e2, unit="V^-n", scale="log",
                       description="Bouc-Wen shape, beta > |chi| (eq. 3)")
    chi = b.parameter("chi", nom["chi"], lower=-1e2, upper=1e2, unit="V^-n", scale="lin",
                      description="Bouc-Wen amplitude (eq. 3)")
    n = b.parameter("n", nom["n"], lower=1.0, upper=10.0, unit="-", scale="lin",
                    description="Bouc-Wen smoothness, n >= 1 (eq. 3)")
    if input == "v":
        v = b.input("v", unit="V", description="control signal v (eq. 4)")
        vdot = b.input_rate("v")
        umax = b.parameter("u_max", nom["u_max"], lower=1e-2, upper=1e3, unit="V", scale="log",
                           description="saturation limit (eq. 4)")
        u = saturation(v, umax)
        udot = saturation_slope(v, umax) * vdot
        b.signal("u", u)
    else:
        u = b.input("u", unit="V", description="applied voltage u (eq. 1)")
        udot = b.input_rate("u")
    w = mu1 * u + mu2 * th
    b.ode("x1", x2)
    b.ode("x2", (w - D * x2 - F * x1) / M)
    b.ode("theta", boucwen_input_rate(th, udot, beta, chi, n))
    # Lemma 1: |theta(t)| <= max(|theta(0)|, (1/(beta + chi))^(1/n)); with theta(0) = 0 (Remark 1)
    # a trajectory beyond it is an integration artefact (fast input rates), reported by the simulator
    b.invariant("lemma1_theta", th, (1.0 / (beta + chi)) ** (1.0 / n))
    # a log may start mid-experiment, but the stage started from rest at some time, so by Lemma 1 the
    # Bouc-Wen state at the start of any log obeys the same bound (0.8165 V at Section IV's values)
    lemma1 = (1.0 / (beta + chi)) ** (1.0 / n)
    b.initial_bounds("theta", -lemma1, lemma1)
    # eq. (3) and Lemma 1 need beta > |chi| (the hysteresis loop is bounded and dissipative)
    b.constraint("beta_gt_abs_chi", beta - ca.fabs(chi), "beta > |chi| (eq. 3, Lemma 1)")
    b.output("x", x1, unit="m", description="position")
    if velocity_output:
        b.output("v" if input == "u" else "x_dot", x2, unit="m/s", description="velocity")
    b.signal("w", w)
    b.signal("Gamma", mu2 * th)
    return b.build()
