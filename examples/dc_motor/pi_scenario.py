"""A user's scenario file: a PI speed controller for the DC motor, written next to its gain conditions.

Design files name it with ``scenario = "pi_scenario.py"`` (relative to the design file).  Like the
papers' scenarios it exposes ``NAME``, the schema ``Design``, ``runs(design)`` and
``certification(design)``; this file runs as Python code, the design file stays data.

Controller: ``V = V_op + kp (r - omega) + I``, ``I' = ki (r - omega)``, ``V`` clipped to the supply.

Conditions (derived here, not taken from a paper): linearised at the speed omega_op, with
``b_e = b + Tc / w_s sech^2(omega_op / w_s)`` the friction slope, the closed loop (i, omega, I) has the
characteristic polynomial

    s^3 + a2 s^2 + a1 s + a0,   a2 = R/L + b_e/J,   a1 = (R b_e + K (K + kp)) / (L J),   a0 = K ki / (L J),

which is Hurwitz iff a2 > 0, a0 > 0 and a2 a1 - a0 > 0 (Routh-Hurwitz, third order).  ``idkit certify``
proves them rigorously at the design point and searches a certified box of (kp, ki).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from idkit.blocks import saturation
from idkit.certification.conditions import Condition
from idkit.certification.problem import CertificationProblem
from idkit.controller import ControllerBuilder
from idkit.models import get_model
from idkit.references import ReferenceSpec
from idkit.results import load_result
from idkit.scenario import Run

NAME = "motor_pi_routh"
W_S = 0.1  # the plant file's default friction_width


@dataclass(frozen=True)
class Gains:
    """PI gains."""

    kp: float = 0.5
    ki: float = 5.0


@dataclass(frozen=True)
class Design:
    """Schema of the design files of this scenario."""

    scenario: str
    plant: str = "dc_motor.py"
    params: str = "result.json"
    fixed: dict[str, float] = field(default_factory=dict)
    gains: Gains = field(default_factory=Gains)
    omega_op: float = 30.0
    step: float = 10.0
    supply: float = 24.0
    t_final: float = 1.5
    dt: float = 1e-4


def resolve_paths(data, base: Path):
    """Plant file and result relative to the design file."""
    for key in ("plant", "params"):
        if isinstance(data.get(key), str) and data[key]:
            data[key] = str((base / data[key]).resolve())
    return data


def _values(design: Design) -> tuple:
    model = get_model(design.plant)
    values = model.parameters.as_dict()
    if design.params:
        report = load_result(design.params, model)
        report.check_accepted()  # a result identify rejected is not a plant to design on
        values.update(report.values)
    values.update(design.fixed)
    return model, values


def _operating_point(v: dict, omega: float) -> tuple[float, float]:
    i = (v["b"] * omega + v["Tc"] * math.tanh(omega / W_S)) / v["K"]
    return i, v["R"] * i + v["K"] * omega


def runs(design: Design) -> list[Run]:
    """The PI loop on the nonlinear motor: a speed step from omega_op."""
    model, v = _values(design)
    i_op, V_op = _operating_point(v, design.omega_op)
    cb = ControllerBuilder("pi", model, description="PI speed controller with voltage feedforward")
    kp = cb.gain("kp", design.gains.kp, lower=0.0, upper=100.0, unit="V s/rad")
    ki = cb.gain("ki", design.gains.ki, lower=0.0, upper=1000.0, unit="V/rad")
    r = cb.reference("r", derivatives=0)[0]
    integ = cb.state("I", initial=0.0)
    e = r - model.state("omega")
    cb.ode("I", ki * e)
    cb.law("V", saturation(V_op + kp * e + integ, design.supply))
    ctrl = cb.build()
    ref = ReferenceSpec(kind="step", offset=design.omega_op, amplitude=design.step, step_time=0.2)
    return [Run("pi", model, ctrl, {"r": ref}, design.t_final, design.dt, params=v,
                gains={"kp": design.gains.kp, "ki": design.gains.ki}, x0={"i": i_op, "omega": design.omega_op},
                errors={"e": model.state("omega") - ctrl.r[0]}, transient=0.6)]


def conditions() -> list[Condition]:
    """Routh-Hurwitz conditions of the linearised PI loop (see the module docstring)."""
    def a2(v, o):
        return v["R"] / v["L"] + v["b_e"] / v["J"]

    def a1(v, o):
        return (v["R"] * v["b_e"] + v["K"] * (v["K"] + v["kp"])) / (v["L"] * v["J"])

    def a0(v, o):
        return v["K"] * v["ki"] / (v["L"] * v["J"])

    names = ("R", "L", "K", "J", "b_e", "kp", "ki")
    return [
        Condition("rh.a0", "a0 = K ki / (L J) > 0", a0, True, "Routh-Hurwitz, 3rd order", names),
        Condition("rh.a2a1", "a2 a1 - a0 > 0", lambda v, o: a2(v, o) * a1(v, o) - a0(v, o), True,
                  "Routh-Hurwitz, 3rd order", names),
    ]


def certification(design: Design, identified=None) -> CertificationProblem:
    """The conditions at the identified values; a certified box of (kp, ki)."""
    _, v = _values(design)
    b_e = v["b"] + v["Tc"] / W_S / math.cosh(design.omega_op / W_S) ** 2
    point = {k: v[k] for k in ("R", "L", "K", "J")}
    point.update({"b_e": b_e, "kp": design.gains.kp, "ki": design.gains.ki})
    return CertificationProblem(design=NAME, point=point, conditions=conditions(), box_gains=("kp", "ki"),
                                box_limits={"kp": (0.0, 100.0), "ki": (0.0, 1000.0)},
                                findings=[f"Linearised at omega = {design.omega_op:g} rad/s with the plant at "
                                          f"the identified values (b_e = {b_e:.6g} N m s/rad)."])
