"""Strict-feedback system with state delays: the example of 002 (Sun et al. 2018), eq. (34).

``x1' = x2 + theta1 x1^2 + sin(x1(t - tau1)) + d1(t)``
``x2' = u + theta2 x1 x2 - 0.2 x1 + x2(t - tau2) cos(x2(t - tau2)) + d2(t)``
``y = x1``, with ``d1 = d2 = 0.2 cos t`` (Section 4), ``tau1 = 1 s``, ``tau2 = 2 s`` and the
state constraints ``|x_i| <= k_ci = 1.5`` of Section 4 (eq. 2) recorded as state limits.
"""
from __future__ import annotations

import casadi as ca

from idkit.model import Model, ModelBuilder

__all__ = ["build"]


def build(tau1: float = 1.0, tau2: float = 2.0, kc1: float = 1.5, kc2: float = 1.5) -> Model:
    """Build the 002 example plant.

    Parameters
    ----------
    tau1, tau2 : float
        State delays [s] of the first and second equation (Section 4: 1 and 2).
    kc1, kc2 : float
        State constraints ``|x_i| <= k_ci`` (Section 4: 1.5), monitored by the simulator.
    """
    b = ModelBuilder("strict_feedback", description=__doc__ or "")
    x1 = b.state("x1", description="output state, eq. (34)", limit=kc1, initial=0.6)
    x2 = b.state("x2", description="second state, eq. (34)", limit=kc2, initial=-0.2)
    u = b.input("u", description="control input")
    th1 = b.parameter("theta1", 0.1, lower=-10, upper=10, description="eq. (34), Section 4: 0.1")
    th2 = b.parameter("theta2", 0.2, lower=-10, upper=10, description="eq. (34), Section 4: 0.2")
    dA = b.parameter("d_amp", 0.2, lower=0.0, upper=10, description="disturbance amplitude, d_i = d_amp cos t")
    x1d = b.delayed("x1", tau1, name="x1_tau1")
    x2d = b.delayed("x2", tau2, name="x2_tau2")
    t = b.t
    b.ode("x1", x2 + th1 * x1**2 + ca.sin(x1d) + dA * ca.cos(t))
    b.ode("x2", u + th2 * x1 * x2 - 0.2 * x1 + x2d * ca.cos(x2d) + dA * ca.cos(t))
    b.output("y", x1)
    return b.build()
