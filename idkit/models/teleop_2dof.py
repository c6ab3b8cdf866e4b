"""Bilateral teleoperation: master and slave 2-link planar arms with dead-zones (paper 003, eqs. 1-5, 57).

Master (eq. 1) and slave (eq. 2)::

    P_m(q_m) q_m'' + Q_m(q_m, q_m') q_m' + G_m(q_m) + Delta_m = D_m(tau_m) + tau_h
    P_s(q_s) q_s'' + Q_s(q_s, q_s') q_s' + G_s(q_s) + Delta_s = D_s(tau_s) + tau_e

Choices (the paper takes the arm data from its ref. [30] and gives none):

* Arms: a standard 2-link planar arm moving in the vertical plane, angles from
  the horizontal, links uniform slender rods (centre of mass at ``l/2``,
  inertia about it ``m l^2 / 12``).  Nominal values, both sides identical:
  ``m1 = m2 = 1 kg``, ``l1 = l2 = 0.5 m``, ``g = 9.81 m/s^2``.  Then
  ``P = [[a + 2 b cos q2, c + b cos q2], [c + b cos q2, c]]`` with
  ``a = m1 lc1^2 + I1 + m2 l1^2 + m2 lc2^2 + I2``, ``b = m2 l1 lc2``,
  ``c = m2 lc2^2 + I2``; ``Q`` is the Christoffel-symbol Coriolis matrix
  (``Q = [[-h q2', -h (q1' + q2')], [h q1', 0]]``, ``h = b sin q2``), for which
  ``P' - 2 Q`` is skew-symmetric (Property 1); ``G = dV/dq`` with
  ``V = (m1 lc1 + m2 l1) g sin q1 + m2 lc2 g sin(q1 + q2)``.
* Dead-zones (eq. 5, block :func:`idkit.blocks.deadzone_breakpoints`) on every
  joint of both arms, with time-varying breakpoints (the paper says only that
  they are unknown and time-varying)::

      pi_r(t) = dz_r0 + dz_r1 sin(dz_w t),  pi_l(t) = dz_l0 + dz_l1 cos(dz_w t)

  nominal ``dz_r0 = 0.3, dz_l0 = 0.25, dz_r1 = dz_l1 = 0.05 N m``, ``dz_w = 1 rad/s``
  (a dead band of about 0.5 N m against control torques of order 10 N m).
* Disturbances: Section 4 prints ``Delta_i = [0.5 sin(2) 0.5 sin(2)]^T``; the
  time argument is lost in the text, we read ``Delta_i = 0.5 sin(2 t)`` on each
  joint of both arms (``delta_amp``, ``delta_w``).
* Human torque ``tau_h = h_amp cos t`` on both master joints (``h_amp = 5 N m``).
* Environment (eq. 57), per slave joint: ``tau_e = p_e (q_s - q_e)`` for
  ``q_s >= q_e`` and 0 otherwise, ``p_e = 1``, ``q_e = 1.5``.  It enters
  eq. (2) with the paper's ``+`` sign (the slave law (19) cancels it with
  ``- tau_e``, and the master's impedance model (32) subtracts it).

The communication delay ``d(t)`` of Section 4 belongs to the controllers
(:func:`communication_delay`), not to the plant.
"""
from __future__ import annotations

import casadi as ca

from idkit.blocks import deadzone_breakpoints
from idkit.model import Model, ModelBuilder

__all__ = ["build", "arm_dynamics", "arm_energy", "environment_torque", "communication_delay",
           "breakpoints", "ARM_NOMINAL"]

#: Nominal arm data (both sides): masses [kg], lengths [m].
ARM_NOMINAL = {"m1": 1.0, "m2": 1.0, "l1": 0.5, "l2": 0.5}


def arm_dynamics(q: ca.SX, dq: ca.SX, m1: ca.SX, m2: ca.SX, l1: ca.SX, l2: ca.SX,
                 g: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Inertia ``P``, Coriolis ``Q`` and gravity ``G`` of a 2-link planar arm (uniform rods).

    Parameters
    ----------
    q, dq : SX (2,)
        Joint angles (from the horizontal) and rates.
    m1, m2, l1, l2 : SX or float
        Link masses and lengths.
    g : SX or float
        Gravitational acceleration.

    Returns
    -------
    P : SX (2, 2)
        Symmetric positive-definite inertia matrix (Property 2).
    Q : SX (2, 2)
        Coriolis/centrifugal matrix with ``P' - 2 Q`` skew-symmetric (Property 1).
    G : SX (2,)
        Gravity torques.
    """
    lc1, lc2 = l1 / 2, l2 / 2
    i1, i2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    a = m1 * lc1**2 + i1 + m2 * l1**2 + m2 * lc2**2 + i2
    b = m2 * l1 * lc2
    c = m2 * lc2**2 + i2
    c2, s2 = ca.cos(q[1]), ca.sin(q[1])
    P = ca.vertcat(ca.horzcat(a + 2 * b * c2, c + b * c2), ca.horzcat(c + b * c2, c))
    h = b * s2
    Q = ca.vertcat(ca.horzcat(-h * dq[1], -h * (dq[0] + dq[1])), ca.horzcat(h * dq[0], 0))
    g1 = (m1 * lc1 + m2 * l1) * g * ca.cos(q[0]) + m2 * lc2 * g * ca.cos(q[0] + q[1])
    g2 = m2 * lc2 * g * ca.cos(q[0] + q[1])
    return P, Q, ca.vertcat(g1, g2)


def arm_energy(q: ca.SX, dq: ca.SX, m1: ca.SX, m2: ca.SX, l1: ca.SX, l2: ca.SX, g: ca.SX) -> ca.SX:
    """Kinetic plus gravitational energy ``dq^T P dq / 2 + V(q)`` of the arm of :func:`arm_dynamics`.

    Parameters
    ----------
    q, dq : SX
        Joint angles [rad] and rates [rad/s] (2-vectors).
    m1, m2 : SX
        Link masses [kg].
    l1, l2 : SX
        Link lengths [m].
    g : SX
        Gravity [m/s^2].
    """
    P, _, _ = arm_dynamics(q, dq, m1, m2, l1, l2, g)
    lc1, lc2 = l1 / 2, l2 / 2
    V = (m1 * lc1 + m2 * l1) * g * ca.sin(q[0]) + m2 * lc2 * g * ca.sin(q[0] + q[1])
    return 0.5 * ca.dot(dq, ca.mtimes(P, dq)) + V


def environment_torque(q: ca.SX, p_e: ca.SX, q_e: ca.SX) -> ca.SX:
    """Passive spring contact of eq. (57): ``p_e (q - q_e)`` for ``q >= q_e``, else 0 (elementwise)."""
    q = ca.SX(q)
    return ca.vertcat(*[ca.if_else(q[k] >= q_e, p_e * (q[k] - q_e), 0.0) for k in range(q.numel())])


def communication_delay(t: ca.SX | float) -> ca.SX | float:
    """Section 4's delay on both channels: ``d(t) = 0.2 + 0.02 sin 4t + 0.05 cos 7t`` (in [0.13, 0.27])."""
    if isinstance(t, (int, float)):
        import math

        return 0.2 + 0.02 * math.sin(4 * t) + 0.05 * math.cos(7 * t)
    return 0.2 + 0.02 * ca.sin(4 * t) + 0.05 * ca.cos(7 * t)


def breakpoints(t: ca.SX, r0: ca.SX, r1: ca.SX, l0: ca.SX, l1: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Time-varying dead-zone breakpoints ``(pi_r(t), pi_l(t))`` (our choice, see the module docstring).

    Parameters
    ----------
    t : SX
        Time.
    r0, r1 : SX
        Right breakpoint ``pi_r = r0 + r1 sin(w t)`` [N m].
    l0, l1 : SX
        Left breakpoint ``pi_l = l0 + l1 cos(w t)`` [N m].
    w : SX
        Angular frequency [rad/s].
    """
    return r0 + r1 * ca.sin(w * t), l0 + l1 * ca.cos(w * t)


def build(**opts: object) -> Model:
    """Build the master-slave teleoperation plant (003 eqs. 1-5, 57).

    Parameters
    ----------
    **opts
        None are used; accepted for the common ``build(**opts)`` signature.

    Returns
    -------
    Model
        States ``(q_m1, q_m2, dq_m1, dq_m2, q_s1, q_s2, dq_s1, dq_s2)``, inputs
        ``(tau_m1, tau_m2, tau_s1, tau_s2)`` (commanded torques, before the
        dead-zones), outputs the four joint angles.
    """
    b = ModelBuilder("teleop_2dof", description=__doc__ or "")
    t = b.t
    q0 = 0.1  # Section 4: q_i(0) = dq_i(0) = [0.1, 0.1]
    xs = {}
    for side, word in (("m", "master"), ("s", "slave")):
        for j in (1, 2):
            xs[f"q_{side}{j}"] = b.state(f"q_{side}{j}", unit="rad", initial=q0,
                                         description=f"{word} joint {j} angle (eq. {1 if side == 'm' else 2})")
        for j in (1, 2):
            xs[f"dq_{side}{j}"] = b.state(f"dq_{side}{j}", unit="rad/s", initial=q0,
                                          description=f"{word} joint {j} rate")
    us = {}
    for side in ("m", "s"):
        for j in (1, 2):
            us[f"tau_{side}{j}"] = b.input(f"tau_{side}{j}", unit="N m",
                                           description=f"commanded torque {side}{j}, before the dead-zone (eq. 5)")
    par = {}
    for side, word in (("m", "master"), ("s", "slave")):
        for k, v in ARM_NOMINAL.items():
            unit = "kg" if k.startswith("m") else "m"
            par[f"{k[0]}_{side}{k[1]}"] = b.parameter(f"{k[0]}_{side}{k[1]}", v, lower=1e-3, upper=100.0, unit=unit,
                                                      description=f"{word} link {k[1]} {'mass' if unit == 'kg' else 'length'} (our choice; paper: ref. [30])")
    g = b.parameter("g", 9.81, lower=0.0, upper=20.0, unit="m/s^2", description="gravitational acceleration")
    dz = {
        "dz_r0": (0.3, "right breakpoint mean (eq. 5, our choice)"),
        "dz_r1": (0.05, "right breakpoint oscillation amplitude"),
        "dz_l0": (0.25, "left breakpoint mean"),
        "dz_l1": (0.05, "left breakpoint oscillation amplitude"),
    }
    for k, (v, dsc) in dz.items():
        par[k] = b.parameter(k, v, lower=0.0, upper=10.0, unit="N m", description=dsc)
    par["dz_w"] = b.parameter("dz_w", 1.0, lower=0.0, upper=100.0, unit="rad/s", description="breakpoint frequency")
    par["delta_amp"] = b.parameter("delta_amp", 0.5, lower=0.0, upper=100.0, unit="N m",
                                   description="disturbance amplitude, Delta_i = delta_amp sin(delta_w t) (Sec. 4)")
    par["delta_w"] = b.parameter("delta_w", 2.0, lower=0.0, upper=100.0, unit="rad/s",
                                 description="disturbance frequency (Sec. 4 prints 'sin(2)'; read as sin(2t))")
    par["h_amp"] = b.parameter("h_amp", 5.0, lower=0.0, upper=100.0, unit="N m",
                               description="human torque tau_h = h_amp cos t on both master joints (Sec. 4)")
    par["p_e"] = b.parameter("p_e", 1.0, lower=0.0, upper=1e4, unit="N m/rad",
                             description="environment stiffness (eq. 57)")
    par["q_e"] = b.parameter("q_e", 1.5, lower=-10.0, upper=10.0, unit="rad",
                             description="environment contact position (eq. 57)")

    pi_r, pi_l = breakpoints(t, par["dz_r0"], par["dz_r1"], par["dz_l0"], par["dz_l1"], par["dz_w"])
    disturbance = par["delta_amp"] * ca.sin(par["delta_w"] * t)
    tau_h = par["h_amp"] * ca.cos(t)
    for side in ("m", "s"):
        q = ca.vertcat(xs[f"q_{side}1"], xs[f"q_{side}2"])
        dq = ca.vertcat(xs[f"dq_{side}1"], xs[f"dq_{side}2"])
        P, Q, G = arm_dynamics(q, dq, par[f"m_{side}1"], par[f"m_{side}2"], par[f"l_{side}1"],
                               par[f"l_{side}2"], g)
        D = ca.vertcat(*[deadzone_breakpoints(us[f"tau_{side}{j}"], pi_r, pi_l) for j in (1, 2)])  # eq. (5)
        if side == "m":
            ext = ca.vertcat(tau_h, tau_h)  # eq. (1)
        else:
            ext = environment_torque(q, par["p_e"], par["q_e"])  # eqs. (2), (57)
        rhs = D + ext - ca.mtimes(Q, dq) - G - disturbance
        det = P[0, 0] * P[1, 1] - P[0, 1] * P[1, 0]
        ddq = ca.vertcat(P[1, 1] * rhs[0] - P[0, 1] * rhs[1], P[0, 0] * rhs[1] - P[1, 0] * rhs[0]) / det
        for j in (1, 2):
            b.ode(f"q_{side}{j}", xs[f"dq_{side}{j}"])
            b.ode(f"dq_{side}{j}", ddq[j - 1])
            b.output(f"y_{side}{j}", xs[f"q_{side}{j}"], unit="rad")
            b.signal(f"D_{side}{j}", D[j - 1])
        if side == "s":
            for j in (1, 2):
                b.signal(f"tau_e{j}", ext[j - 1])
    b.signal("tau_h", tau_h)
    b.signal("pi_r", pi_r)
    b.signal("pi_l", pi_l)
    return b.build()
