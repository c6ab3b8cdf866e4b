"""A scenario file for the tuning tests: two copies of a linear plant under one state feedback.

Plant (each copy ``c`` in a, b): ``x1' = x2``, ``x2' = a1 x1 + a2 x2 + u``; law ``u = -(k1 x1 + k2 x2)``
on both copies with the same gains.  Copy a starts at ``(1, 0)``, copy b at ``(0, 1)``, so the
summed cost ``int sum_c (q1 x1^2 + q2 x2^2 + r u^2) dt = trace(P_K diag(1, 1))`` has the LQR gain
as its unique minimiser over static gains (the tests compute it with scipy).  Conditions:
Routh-Hurwitz of ``s^2 + (k2 - a2) s + (k1 - a1)``.  An optional ``u_limit`` is a constraint on ``|ua|``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from idkit.certification.conditions import Condition
from idkit.certification.problem import CertificationProblem, records_origin
from idkit.controller import ControllerBuilder
from idkit.model import ModelBuilder
from idkit.references import ReferenceSpec
from idkit.scenario import Constraint, Run

NAME = "tune_lqr_test"

#: A design file for this scenario (``str.format`` fields: scenario path, head lines, seed, evaluations,
#: budget): cost weights Q = diag(1, 0.5) on both copies, r = 0.2.
DESIGN_TEMPLATE = """scenario = "{scenario}"
{head}
[tune]
seed = {seed}
max_evaluations = {evals}
budget = {budget}
[tune.gains]
k1 = [2.5, 40.0]
k2 = [0.5, 40.0]
[tune.objective]
ise = {{ x1a = 1.0, x2a = 0.5, x1b = 1.0, x2b = 0.5 }}
effort = {{ ua = 0.2, ub = 0.2 }}
"""


@dataclass(frozen=True)
class Gains:
    """State-feedback gains."""

    k1: float = 6.0
    k2: float = 4.0


@dataclass(frozen=True)
class Design:
    """Schema."""

    scenario: str
    a1: float = 2.0
    a2: float = -1.0
    gains: Gains = field(default_factory=Gains)
    t_final: float = 20.0
    dt: float = 1e-3
    u_limit: float = 0.0


def _plant(design: Design):
    b = ModelBuilder("double_linear")
    a1 = b.parameter("a1", design.a1, lower=-100, upper=100)
    a2 = b.parameter("a2", design.a2, lower=-100, upper=100)
    for c in ("a", "b"):
        x1 = b.state(f"x1{c}", initial=0.0)
        x2 = b.state(f"x2{c}", initial=0.0)
        u = b.input(f"u{c}")
        b.ode(f"x1{c}", x2)
        b.ode(f"x2{c}", a1 * x1 + a2 * x2 + u)
    return b.build()


def runs(design: Design) -> list[Run]:
    """The two copies under the same state feedback."""
    p = _plant(design)
    cb = ControllerBuilder("sf2", p)
    k1 = cb.gain("k1", design.gains.k1)
    k2 = cb.gain("k2", design.gains.k2)
    cb.reference("r", derivatives=0)
    for c in ("a", "b"):
        cb.law(f"u{c}", -(k1 * p.state(f"x1{c}") + k2 * p.state(f"x2{c}")))
    ctrl = cb.build()
    errors = {n: p.state(n) for n in ("x1a", "x2a", "x1b", "x2b")}
    cons = (Constraint("|ua| <= u_limit", "ua", design.u_limit),) if design.u_limit > 0 else ()
    return [Run("sf", p, ctrl, {"r": ReferenceSpec(kind="constant", offset=0.0)}, design.t_final, design.dt,
                gains={"k1": design.gains.k1, "k2": design.gains.k2}, x0={"x1a": 1.0, "x2b": 1.0},
                errors=errors, constraints=cons)]


@records_origin(NAME)
def certification(design: Design, identified=None) -> CertificationProblem:
    """Routh-Hurwitz of the closed loop in (k1, k2)."""
    conds = [Condition("rh.c1", "k2 - a2 > 0", lambda v, o: v["k2"] - v["a2"], True, "Routh-Hurwitz", ("k2", "a2")),
             Condition("rh.c0", "k1 - a1 > 0", lambda v, o: v["k1"] - v["a1"], True, "Routh-Hurwitz", ("k1", "a1"))]
    point = {"k1": design.gains.k1, "k2": design.gains.k2, "a1": design.a1, "a2": design.a2}
    return CertificationProblem(design=NAME, point=point, conditions=conds, box_gains=("k1", "k2"),
                                box_limits={"k1": (0.0, 100.0), "k2": (0.0, 100.0)})
