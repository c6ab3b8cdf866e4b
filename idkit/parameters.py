"""Parameter declarations: name, nominal value, bounds, unit and scale.

A :class:`Parameter` is declared once, with the model or controller it belongs
to; every consumer (identification, certification, simulation) reads its scale
and bounds from here, in the spirit of a PEtab parameter table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable, Iterator, Literal, Mapping, Sequence

import numpy as np

from idkit.errors import ModelError

__all__ = ["Parameter", "ParameterTable", "ValidationIssue"]

Scale = Literal["lin", "log"]


@dataclass(frozen=True)
class ValidationIssue:
    """One finding of :meth:`ParameterTable.validate`.

    Attributes
    ----------
    severity : {"error", "warning", "info"}
        How serious the finding is.
    name : str
        Parameter the finding is about.
    message : str
        Plain-language description.
    """

    severity: Literal["error", "warning", "info"]
    name: str
    message: str


@dataclass(frozen=True)
class Parameter:
    """A scalar parameter with nominal value, bounds, unit and scale.

    Parameters
    ----------
    name : str
        Identifier (the paper's symbol, ASCII).
    nominal : float
        Nominal value (the paper's value, or the truth for synthetic data).
    lower, upper : float
        Bounds; ``-inf``/``inf`` allowed for ``scale='lin'``.
    unit : str
        SI unit, free text.
    scale : {"lin", "log"}
        Scale on which optimisers see the parameter.  ``log`` requires
        ``0 < lower``.
    description : str
        One line saying what it is and where it comes from (equation, table).
    """

    name: str
    nominal: float
    lower: float = -math.inf
    upper: float = math.inf
    unit: str = "-"
    scale: Scale = "lin"
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ModelError(f"parameter name {self.name!r} is not an identifier")
        if self.scale not in ("lin", "log"):
            raise ModelError(f"parameter {self.name}: scale must be 'lin' or 'log', got {self.scale!r}")
        if not self.lower <= self.upper:
            raise ModelError(f"parameter {self.name}: lower bound {self.lower} > upper bound {self.upper}")
        if not (isinstance(self.nominal, (int, float, np.floating, np.integer)) and math.isfinite(self.nominal)):
            raise ModelError(f"parameter {self.name}: nominal value {self.nominal!r} is not a finite number")
        if not self.lower <= self.nominal <= self.upper:
            raise ModelError(f"parameter {self.name}: nominal value {self.nominal:g} lies outside its own bounds "
                             f"[{self.lower:g}, {self.upper:g}]")
        if self.scale == "log" and not self.lower > 0:
            raise ModelError(f"parameter {self.name}: log scale needs a positive lower bound")

    def to_scaled(self, value: float) -> float:
        """Map a physical value to the optimiser's scale.

        ``log`` parameters map to ``log10(value)``; ``lin`` parameters are
        divided by ``|nominal|`` (or left as they are when the nominal is 0).
        """
        if self.scale == "log":
            return math.log10(value)
        return value / self.typical

    def from_scaled(self, s: float) -> float:
        """Inverse of :meth:`to_scaled`."""
        if self.scale == "log":
            return 10.0**s
        return s * self.typical

    @property
    def typical(self) -> float:
        """Magnitude used to normalise a ``lin`` parameter."""
        return abs(self.nominal) if self.nominal != 0 else 1.0


@dataclass(frozen=True)
class ParameterTable:
    """An ordered, immutable collection of :class:`Parameter`.

    Indexing by name returns the parameter; iteration yields parameters in
    declaration order, which is the order of the CasADi parameter vector.
    """

    parameters: tuple[Parameter, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [p.name for p in self.parameters]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ModelError(f"duplicate parameter names: {sorted(dup)}")

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self.parameters)

    def __len__(self) -> int:
        return len(self.parameters)

    def __contains__(self, name: object) -> bool:
        return any(p.name == name for p in self.parameters)

    def __getitem__(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        """Names in declaration order."""
        return [p.name for p in self.parameters]

    def index(self, name: str) -> int:
        """Position of ``name`` in the parameter vector."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(name) from None

    @property
    def nominal(self) -> np.ndarray:
        """Nominal values as a vector."""
        return np.array([p.nominal for p in self.parameters], dtype=float)

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds as a vector."""
        return np.array([p.lower for p in self.parameters], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds as a vector."""
        return np.array([p.upper for p in self.parameters], dtype=float)

    def vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Nominal vector with some entries overridden by name.

        Raises
        ------
        KeyError
            When ``values`` names an undeclared parameter.
        """
        v = self.nominal
        for k, val in (values or {}).items():
            v[self.index(k)] = float(val)
        return v

    def as_dict(self, vector: Sequence[float] | None = None) -> dict[str, float]:
        """``{name: value}`` for a vector (nominal when ``None``)."""
        vec = self.nominal if vector is None else np.asarray(vector, dtype=float)
        return {p.name: float(x) for p, x in zip(self.parameters, vec)}

    def with_nominal(self, values: Mapping[str, float]) -> "ParameterTable":
        """A copy with new nominal values (bounds and scale unchanged)."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(sorted(unknown)[0])
        return ParameterTable(
            tuple(replace(p, nominal=float(values[p.name])) if p.name in values else p for p in self.parameters)
        )

    def subset(self, names: Iterable[str]) -> "ParameterTable":
        """Table of the named parameters, in the given order."""
        return ParameterTable(tuple(self[n] for n in names))

    def to_scaled(self, vector: Sequence[float], names: Sequence[str] | None = None) -> np.ndarray:
        """Scale a vector of values (all parameters, or ``names``)."""
        ps = self.parameters if names is None else [self[n] for n in names]
        return np.array([p.to_scaled(float(v)) for p, v in zip(ps, vector)])

    def from_scaled(self, vector: Sequence[float], names: Sequence[str] | None = None) -> np.ndarray:
        """Inverse of :meth:`to_scaled`."""
        ps = self.parameters if names is None else [self[n] for n in names]
        return np.array([p.from_scaled(float(s)) for p, s in zip(ps, vector)])

    def validate(self) -> list[ValidationIssue]:
        """Report problems by severity.

        Warnings: a ``lin`` parameter whose bounds span more than four decades
        (it should be ``log``); info: a parameter with no unit.  (A non-finite
        nominal or one outside the bounds cannot be declared: :class:`Parameter`
        refuses it with :class:`~idkit.errors.ModelError`.)
        """
        out: list[ValidationIssue] = []
        for p in self.parameters:
            if p.scale == "lin" and p.lower > 0 and math.isfinite(p.upper) and p.upper / p.lower > 1e4:
                out.append(ValidationIssue("warning", p.name, "bounds span more than 4 decades on a linear scale"))
            if not p.unit:
                out.append(ValidationIssue("info", p.name, "no unit given"))
        return out
