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

__all__ = ["Condition", "ConditionResult", "FLOAT", "ARB", "DUAL", "Ops", "Dual", "exact_arb", "interval_arb",
           "check_point", "check_box", "check_box_plain", "exact_point", "ARB_PREC", "at_arb_precision"]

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
    """Arithmetic namespace handed to margin functions.

    ``kind`` is ``"float"`` (plain floats), ``"arb"`` (balls) or ``"dual"``
    (balls carrying rigorous enclosures of their partial derivatives, see
    :class:`Dual`); margins are written once against this namespace.
    """

    def __init__(self, kind: Literal["float", "arb", "dual"]) -> None:
        self.kind = kind
        if kind == "float":
            self.pi = math.pi
        else:
            self.pi = flint.arb.pi()

    def sqrt(self, x: Any) -> Any:
        """Square root."""
        if self.kind == "float":
            return math.sqrt(x)
        return x.sqrt() if isinstance(x, Dual) else flint.arb(x).sqrt()

    def exp(self, x: Any) -> Any:
        """Exponential."""
        if self.kind == "float":
            return math.exp(x)
        return x.exp() if isinstance(x, Dual) else flint.arb(x).exp()

    def log(self, x: Any) -> Any:
        """Natural logarithm."""
        if self.kind == "float":
            return math.log(x)
        return x.log() if isinstance(x, Dual) else flint.arb(x).log()

    def abs(self, x: Any) -> Any:
        """Absolute value."""
        return abs(x)

    def _fold(self, xs: tuple[Any, ...], dual_op: str, arb_op: str) -> Any:
        """Fold ``xs`` with a dual-number or arb ball extremum (``dual_op``/``arb_op`` method names)."""
        if any(isinstance(x, Dual) for x in xs):
            out = Dual.lift(xs[0], xs)
            for x in xs[1:]:
                out = getattr(out, dual_op)(Dual.lift(x, xs))
            return out
        out = flint.arb(xs[0])
        for x in xs[1:]:
            out = getattr(out, arb_op)(flint.arb(x))
        return out

    def min(self, *xs: Any) -> Any:
        """Minimum (ball-valued for arb)."""
        return min(xs) if self.kind == "float" else self._fold(xs, "minimum", "min")

    def max(self, *xs: Any) -> Any:
        """Maximum (ball-valued for arb)."""
        return max(xs) if self.kind == "float" else self._fold(xs, "maximum", "max")

    def const(self, x: float | str | Fraction) -> Any:
        """A constant given as text or rational (exact in arb)."""
        if self.kind == "float":
            return float(Fraction(x) if isinstance(x, str) else x)
        return exact_arb(x)


def _as_arb(x: Any) -> flint.arb:
    if isinstance(x, flint.arb):
        return x
    if isinstance(x, Fraction):
        return flint.arb(flint.fmpq(x.numerator, x.denominator))
    return flint.arb(x)


# A partial-derivative enclosure is a triple (ball, nonneg, nonpos): the ball encloses the derivative
# over the box, and the flags record a sign proved along the way (arb cannot represent [0, u] by a
# ball whose lower bound is exactly 0: its radii are rounded up).
_Comp = tuple  # (flint.arb, bool, bool)


def _comp(b: flint.arb, p: bool = False, n: bool = False) -> _Comp:
    return (b, p or bool(b >= 0), n or bool(b <= 0))


def _cadd(x: _Comp, y: _Comp) -> _Comp:
    return _comp(x[0] + y[0], x[1] and y[1], x[2] and y[2])


def _cneg(x: _Comp) -> _Comp:
    return (-x[0], x[2], x[1])


def _cscale(x: _Comp, v: flint.arb) -> _Comp:
    vp, vn = bool(v >= 0), bool(v <= 0)
    return _comp(x[0] * v, (x[1] and vp) or (x[2] and vn), (x[1] and vn) or (x[2] and vp))


def _cdiv(x: _Comp, v: flint.arb) -> _Comp:
    vp, vn = bool(v > 0), bool(v < 0)
    return _comp(x[0] / v, (x[1] and vp) or (x[2] and vn), (x[1] and vn) or (x[2] and vp))


def _chull(x: _Comp, y: _Comp) -> _Comp:
    return _comp(x[0].union(y[0]), x[1] and y[1], x[2] and y[2])


def _czero() -> _Comp:
    return (flint.arb(0), True, True)


class Dual:
    """A ball with rigorous enclosures of its partial derivatives (forward-mode AD over arb).

    ``v`` encloses the value of a function over a box of gains, ``d[i]`` the
    partial derivative with respect to the ``i``-th box gain over the same box,
    as ``(ball, nonneg, nonpos)``: the ball encloses the derivative and the
    flags record a sign proved on the way (for ``min``, ``max`` and ``abs`` at a
    possible kink: the hull of the one-sided derivatives, which still bounds
    every difference quotient).  A derivative proved ``>= 0`` on the box proves
    the function non-decreasing in that gain on the box.

    Parameters
    ----------
    v : arb
        Value enclosure.
    d : tuple
        Partial-derivative enclosures ``(ball, nonneg, nonpos)``.
    """

    __slots__ = ("v", "d")

    def __init__(self, v: flint.arb, d: tuple[_Comp, ...]) -> None:
        self.v = v
        self.d = d

    @staticmethod
    def variable(v: flint.arb, i: int, n: int) -> "Dual":
        """The ``i``-th of ``n`` box gains, ranging over the ball ``v``."""
        one = (flint.arb(1), True, False)
        return Dual(v, tuple(one if j == i else _czero() for j in range(n)))

    @staticmethod
    def lift(x: Any, like: Any) -> "Dual":
        """``x`` as a :class:`Dual` (a constant gets zero derivatives, sized after the duals in ``like``)."""
        if isinstance(x, Dual):
            return x
        n = next(len(y.d) for y in (like if isinstance(like, (tuple, list)) else (like,)) if isinstance(y, Dual))
        return Dual(_as_arb(x), tuple(_czero() for _ in range(n)))

    def _c(self, x: Any) -> "Dual":
        return x if isinstance(x, Dual) else Dual(_as_arb(x), tuple(_czero() for _ in self.d))

    def __add__(self, o: Any) -> "Dual":
        o = self._c(o)
        return Dual(self.v + o.v, tuple(_cadd(a, b) for a, b in zip(self.d, o.d)))

    __radd__ = __add__

    def __neg__(self) -> "Dual":
        return Dual(-self.v, tuple(_cneg(a) for a in self.d))

    def __pos__(self) -> "Dual":
        return self

    def __sub__(self, o: Any) -> "Dual":
        return self + (-self._c(o))

    def __rsub__(self, o: Any) -> "Dual":
        return self._c(o) + (-self)

    def __mul__(self, o: Any) -> "Dual":
        o = self._c(o)
        return Dual(self.v * o.v, tuple(_cadd(_cscale(a, o.v), _cscale(b, self.v)) for a, b in zip(self.d, o.d)))

    __rmul__ = __mul__

    def __truediv__(self, o: Any) -> "Dual":
        o = self._c(o)
        q = self.v / o.v
        return Dual(q, tuple(_cdiv(_cadd(a, _cneg(_cscale(b, q))), o.v) for a, b in zip(self.d, o.d)))

    def __rtruediv__(self, o: Any) -> "Dual":
        return self._c(o) / self

    def __pow__(self, k: Any) -> "Dual":
        if isinstance(k, Dual):
            return (k * self.log()).exp()
        if isinstance(k, int) or (isinstance(k, float) and k.is_integer() and abs(k) < 2**31):
            k = int(k)
            if k == 0:
                return Dual(flint.arb(1), tuple(_czero() for _ in self.d))
            if k == 1:
                return self
            pk1 = self.v ** (k - 1)
            return Dual(pk1 * self.v, tuple(_cscale(a, k * pk1) for a in self.d))
        ka = _as_arb(k)
        pk1 = self.v ** (ka - 1)
        return Dual(pk1 * self.v, tuple(_cscale(a, ka * pk1) for a in self.d))

    def __rpow__(self, base: Any) -> "Dual":
        return (self * _as_arb(base).log()).exp()

    def __abs__(self) -> "Dual":
        if self.v > 0:
            return self
        if self.v < 0:
            return -self
        return Dual(abs(self.v), tuple(_chull(a, _cneg(a)) for a in self.d))

    def sqrt(self) -> "Dual":
        """Square root."""
        r = self.v.sqrt()
        return Dual(r, tuple(_cdiv(a, 2 * r) for a in self.d))

    def exp(self) -> "Dual":
        """Exponential."""
        e = self.v.exp()
        return Dual(e, tuple(_cscale(a, e) for a in self.d))

    def log(self) -> "Dual":
        """Natural logarithm."""
        return Dual(self.v.log(), tuple(_cdiv(a, self.v) for a in self.d))

    def minimum(self, o: "Dual") -> "Dual":
        """Pointwise minimum."""
        if self.v < o.v:
            return self
        if o.v < self.v:
            return o
        return Dual(self.v.min(o.v), tuple(_chull(a, b) for a, b in zip(self.d, o.d)))

    def maximum(self, o: "Dual") -> "Dual":
        """Pointwise maximum."""
        if self.v > o.v:
            return self
        if o.v > self.v:
            return o
        return Dual(self.v.max(o.v), tuple(_chull(a, b) for a, b in zip(self.d, o.d)))


FLOAT = Ops("float")
ARB = Ops("arb")
DUAL = Ops("dual")


def _exact(x: Any) -> flint.arb:
    if isinstance(x, flint.arb):
        return x
    if isinstance(x, Fraction):
        return flint.arb(flint.fmpq(x.numerator, x.denominator))
    if isinstance(x, str):
        fr = Fraction(x)
        return flint.arb(flint.fmpq(fr.numerator, fr.denominator))
    if isinstance(x, int):
        return flint.arb(x)
    return flint.arb(float(x))  # a double is a dyadic rational: exact in arb


def _interval(lo: Any, hi: Any) -> flint.arb:
    return _exact(lo).union(_exact(hi))


@at_arb_precision
def exact_arb(x: float | int | str | Fraction) -> flint.arb:
    """The exact value of ``x`` as an arb ball.

    Floats are taken at their exact binary value; strings are parsed as exact
    decimals (``"0.0197"`` is 197/10000, held to 256 bits).
    """
    return _exact(x)


@at_arb_precision
def interval_arb(lo: float, hi: float) -> flint.arb:
    """The ball enclosing ``[lo, hi]`` (endpoints taken exactly)."""
    return _interval(lo, hi)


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


def _refuted(ball: flint.arb, strict: bool) -> bool:
    return bool((ball <= 0) if strict else (ball < 0))


def _proved(ball: flint.arb, strict: bool) -> bool:
    return bool((ball > 0) if strict else (ball >= 0))


@at_arb_precision
def check_box_plain(cond: Condition, point: Mapping[str, float], box: Mapping[str, tuple[Any, Any]]
                    ) -> ConditionResult:
    """Check ``cond`` on a box by plain interval evaluation (every box gain an interval at once).

    The reference that :func:`check_box` refines; ``lower``/``upper`` enclose
    the margin's range over the box, ``holds`` is False only when it is
    negative on the whole box.

    Parameters
    ----------
    cond : Condition
        The condition.
    point : mapping
        Values of every variable (those in ``box`` are replaced by intervals).
    box : mapping
        ``gain -> (lo, hi)``, taken exactly.
    """
    avals: dict[str, Any] = {k: _exact(v) for k, v in point.items()}
    for k, (lo, hi) in box.items():
        avals[k] = _interval(lo, hi)
    ball = flint.arb(cond.margin(avals, ARB))
    holds, lo, hi = _decide(ball, cond.strict)
    fm = float(cond.margin({k: float(Fraction(v)) if isinstance(v, str) else float(v) for k, v in point.items()},
                           FLOAT))
    return ConditionResult(cond.id, cond.expression, fm, fm, holds, "arb interval evaluation over box", lo, hi)


def _monotone_sides(cond: Condition, base: Mapping[str, Any], ivals: Mapping[str, flint.arb]
                    ) -> tuple[dict[str, str], flint.arb | None]:
    """Gains in which the margin is provably monotone on the box, with the side of its minimum.

    Evaluates the margin once with :class:`Dual` numbers (value and partial
    derivative enclosures over the whole box).  Returns ``{gain: "lo" | "hi"}``
    (``"lo"``: non-decreasing, so the minimum over the gain is at its lower end)
    and the value enclosure (None when the dual evaluation is not possible).
    """
    gains = [g for g in ivals if not cond.variables or g in cond.variables]
    if not gains:
        return {}, None
    n = len(gains)
    dvals: dict[str, Any] = dict(base)
    dvals.update(ivals)
    for i, g in enumerate(gains):
        dvals[g] = Dual.variable(ivals[g], i, n)
    try:
        r = cond.margin(dvals, DUAL)
    except (ZeroDivisionError, ValueError, OverflowError, TypeError, AttributeError):
        return {}, None
    if not isinstance(r, Dual):
        return {g: "lo" for g in gains}, _as_arb(r)
    sides: dict[str, str] = {}
    for g, (_, nonneg, nonpos) in zip(gains, r.d):
        if nonneg:
            sides[g] = "lo"
        elif nonpos:
            sides[g] = "hi"
    return sides, r.v


@at_arb_precision
def exact_point(point: Mapping[str, float | str | Fraction]) -> dict[str, flint.arb]:
    """Every value of ``point`` as an exact arb ball (:func:`exact_arb`), for reuse across :func:`check_box` calls."""
    return {k: _exact(v) for k, v in point.items()}


@at_arb_precision
def check_box(cond: Condition, point: Mapping[str, float], box: Mapping[str, tuple[Any, Any]],
              base: Mapping[str, flint.arb] | None = None) -> ConditionResult:
    """Check ``cond`` on a box: gains in ``box`` range over intervals, the rest are exact points.

    Monotonicity first: the margin is evaluated with :class:`Dual` numbers,
    and every gain whose partial-derivative enclosure over the whole box has
    one sign is fixed at the end where the margin is smallest (the minimum of
    the margin over the box equals its minimum over that face).  The margin is
    then evaluated by interval arithmetic over the remaining face (a single
    exact point when the margin is monotone in every gain).  Without a proof,
    the margin is evaluated exactly at one point of the box (the worst corner
    in the monotone gains, the midpoint in the others) to detect a violation.

    Parameters
    ----------
    cond : Condition
        The condition.
    point : mapping
        Values of every variable (those in ``box`` are replaced by intervals).
    box : mapping
        ``gain -> (lo, hi)`` (numbers, decimal strings or rationals, taken exactly).
    base : mapping, optional
        ``exact_point(point)``, precomputed by a caller that checks many boxes.

    Returns
    -------
    ConditionResult
        ``lower``/``upper`` enclose the *minimum* of the margin over the box;
        ``holds`` is True when proved on the whole box, False when some point
        of the box provably violates the condition, None otherwise.
    """
    if base is None:
        base = exact_point(point)
    ivals = {k: _interval(lo, hi) for k, (lo, hi) in box.items()}
    sides, vball = _monotone_sides(cond, base, ivals)
    red: dict[str, Any] = dict(base)
    red.update(ivals)
    for g, side in sides.items():
        red[g] = _exact(box[g][0] if side == "lo" else box[g][1])
    ball = flint.arb(cond.margin(red, ARB))
    lo, hi = float(ball.lower()), float(ball.upper())
    if vball is not None and math.isfinite(float(vball.lower())):
        lo = max(lo, float(vball.lower())) if math.isfinite(lo) else float(vball.lower())
    holds: bool | None
    if _proved(ball, cond.strict) or (vball is not None and _proved(vball, cond.strict)):
        holds = True
    elif _refuted(ball, cond.strict):
        holds = False
    else:
        pt: dict[str, Any] = dict(base)
        for g, (a, b) in box.items():
            side = sides.get(g)
            pt[g] = _exact(a if side == "lo" else b if side == "hi" else (Fraction(a) + Fraction(b)) / 2)
        pball = flint.arb(cond.margin(pt, ARB))
        if math.isfinite(float(pball.upper())):
            hi = min(hi, float(pball.upper())) if math.isfinite(hi) else float(pball.upper())
        holds = False if _refuted(pball, cond.strict) else None
    method = ("arb ball arithmetic: monotone gains fixed at their worst end by dual-number derivative enclosures "
              f"({', '.join(f'{g}:{s}' for g, s in sides.items()) or 'none'}), interval evaluation over the rest")
    return ConditionResult(cond.id, cond.expression, math.nan, math.nan, holds, method, lo, hi)
