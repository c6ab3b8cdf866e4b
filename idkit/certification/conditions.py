"""Scalar gain conditions written once, checked in floating point and rigorously.

A :class:`Condition` is a margin function ``margin(v, ops)`` that must be
positive (``strict``) or non-negative for the condition to hold.  The same
function is evaluated

* in floating point (``ops = FLOAT``) for reporting;
* in ball arithmetic (python-flint ``arb``, ``ops = ARB``) with every input
  converted exactly from its decimal text, so that a positive lower bound is
  a proof that the condition holds at the point, and over a box of gains,
  where each gain is an interval, a proof that it holds on the whole box.

Write margins with ``ops.sqrt``, ``ops.min``, ``ops.pi`` ... rather than
:mod:`math` so that both evaluations see the same formula.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Callable, Literal, Mapping, TypeVar

import flint

__all__ = ["Condition", "ConditionResult", "FLOAT", "ARB", "Ops", "exact_arb", "interval_arb", "check_point",
           "check_box",
           "ARB_PREC", "at_arb_precision"]

ARB_PREC = 256  # bits of the ball arithmetic used for verdicts

_F = TypeVar("_F", bound=Callable[..., Any])


def at_arb_precision(fn: _F) -> _F:
    """Run ``fn`` with flint's working precision at :data:`ARB_PREC` bits.

    The precision is set for the call only (``flint.ctx.workprec``), so importing
    idkit leaves flint's global context alone.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with flint.ctx.workprec(ARB_PREC):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


class Ops:
    """Arithmetic namespace handed to margin functions."""

    def __init__(self, kind: Literal["float", "arb"]) -> None:
        self.kind = kind
        if kind == "float":
            self.pi = math.pi
        else:
            self.pi = flint.arb.pi()

    def sqrt(self, x: Any) -> Any:
        """Square root."""
        return math.sqrt(x) if self.kind == "float" else flint.arb(x).sqrt()

    def exp(self, x: Any) -> Any:
        """Exponential."""
        return math.exp(x) if self.kind == "float" else flint.arb(x).exp()

    def log(self, x: Any) -> Any:
        """Natural logarithm."""
        return math.log(x) if self.kind == "float" else flint.arb(x).log()

    def abs(self, x: Any) -> Any:
        """Absolute value."""
        return abs(x)

    def min(self, *xs: Any) -> Any:
        """Minimum (ball-valued for arb)."""
        if self.kind == "float":
            return min(xs)
        out = flint.arb(xs[0])
        for x in xs[1:]:
            out = out.min(flint.arb(x))
        return out

    def max(self, *xs: Any) -> Any:
        """Maximum (ball-valued for arb)."""
        if self.kind == "float":
            return max(xs)
        out = flint.arb(xs[0])
        for x in xs[1:]:
            out = out.max(flint.arb(x))
        return out

    def const(self, x: float | str | Fraction) -> Any:
        """A constant given as text or rational (exact in arb)."""
        if self.kind == "float":
            return float(Fraction(x) if isinstance(x, str) else x)
        return exact_arb(x)


FLOAT = Ops("float")
ARB = Ops("arb")


@at_arb_precision
def exact_arb(x: float | int | str | Fraction) -> flint.arb:
    """The exact value of ``x`` as an arb ball.

    Floats are taken at their exact binary value; strings are parsed as exact
    decimals (``"0.0197"`` is 197/10000, held to 256 bits).
    """
    if isinstance(x, Fraction):
        return flint.arb(flint.fmpq(x.numerator, x.denominator))
    if isinstance(x, str):
        fr = Fraction(x)
        return flint.arb(flint.fmpq(fr.numerator, fr.denominator))
    if isinstance(x, int):
        return flint.arb(x)
    fr = Fraction(float(x))
    return flint.arb(flint.fmpq(fr.numerator, fr.denominator))


@at_arb_precision
def interval_arb(lo: float, hi: float) -> flint.arb:
    """The ball enclosing ``[lo, hi]`` (endpoints taken exactly)."""
    a, b = exact_arb(lo), exact_arb(hi)
    return a.union(b)


@dataclass(frozen=True)
class Condition:
    """A paper's scalar condition on gains and parameters.

    Attributes
    ----------
    id : str
        Names the paper's equation or remark, e.g. ``"remark4.a"``.
    expression : str
        The condition as the paper states it (plain text).
    margin : callable
        ``margin(values, ops)``: positive when the condition holds.
    strict : bool
        ``margin > 0`` (True) or ``margin >= 0`` (False).
    source : str
        Where it comes from, and any re-derivation.
    variables : tuple of str
        Names the margin reads (gains, parameters, constants).
    """

    id: str
    expression: str
    margin: Callable[[Mapping[str, Any], Ops], Any]
    strict: bool = True
    source: str = ""
    variables: tuple[str, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class ConditionResult:
    """Outcome of checking one condition.

    ``holds`` is True only when proved (ball lower bound above 0), False when
    refuted (ball upper bound below 0) and None when inconclusive.
    """

    id: str
    expression: str
    value: float
    margin: float
    holds: bool | None
    method: str
    lower: float
    upper: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"id": self.id, "expression": self.expression, "value": self.value, "margin": self.margin,
                "holds": self.holds, "method": self.method, "lower": self.lower, "upper": self.upper}


def _decide(ball: flint.arb, strict: bool) -> tuple[bool | None, float, float]:
    lo = float(ball.lower())
    hi = float(ball.upper())
    if (ball > 0) if strict else (ball >= 0):
        return True, lo, hi
    if (ball <= 0) if strict else (ball < 0):
        return False, lo, hi
    return None, lo, hi


@at_arb_precision
def check_point(cond: Condition, values: Mapping[str, float | str | Fraction]) -> ConditionResult:
    """Check ``cond`` at a point: float margin for reporting, arb margin for the verdict."""
    fvals = {k: float(Fraction(v)) if isinstance(v, str) else float(v) for k, v in values.items()}
    try:
        fm = float(cond.margin(fvals, FLOAT))
    except (ZeroDivisionError, ValueError, OverflowError):
        fm = math.nan
    avals = {k: exact_arb(v) for k, v in values.items()}
    ball = flint.arb(cond.margin(avals, ARB))
    holds, lo, hi = _decide(ball, cond.strict)
    return ConditionResult(cond.id, cond.expression, fm, fm, holds, "arb ball arithmetic (256 bit), exact inputs",
                           lo, hi)


@at_arb_precision
def check_box(cond: Condition, point: Mapping[str, float], box: Mapping[str, tuple[float, float]]) -> ConditionResult:
    """Check ``cond`` on a box: gains in ``box`` are intervals, the rest exact points."""
    avals: dict[str, Any] = {k: exact_arb(v) for k, v in point.items()}
    for k, (lo, hi) in box.items():
        avals[k] = interval_arb(lo, hi)
    ball = flint.arb(cond.margin(avals, ARB))
    holds, lo, hi = _decide(ball, cond.strict)
    fm = float(cond.margin({k: float(v) for k, v in point.items()}, FLOAT))
    return ConditionResult(cond.id, cond.expression, fm, fm, holds, "arb interval evaluation over box", lo, hi)
