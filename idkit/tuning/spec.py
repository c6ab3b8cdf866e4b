"""The ``[tune]`` table of a design file: what ``idkit tune`` may change and what it minimises.

::

    [tune]
    method = "auto"              # auto | cmaes | gradient
    robustness = "corners"       # nominal | corners | samples:N   (over the identified parameters)
    risk = "worst"               # worst | mean | cvar:ALPHA       (over those samples)
    seed = 0
    budget = 300.0               # wall-clock seconds; exhausted -> best point so far, status "budget"
    max_evaluations = 400        # candidate gain vectors
    safety = 1e-3                # every condition's float margin must exceed this while searching
    [tune.gains]                 # free gains (the controller's gain names) and their search bounds
    k1 = [0.5, 20.0]
    [tune.objective]             # term = { name = weight }: sums of weight * term
    ise = { e = 1.0 }            # integral of e^2 dt       (tracking errors of the run)
    iae = { e = 0.0 }            # integral of |e| dt
    itae = { e = 0.0 }           # integral of t |e| dt
    effort = { u = 1e-3 }        # integral of u^2 dt       (plant inputs)
    peak = { u = 0.0 }           # max |u| over the horizon (inputs, states or recorded signals)
    start = "design"             # design | lmi: the design's gains, or an LMI state feedback (generic
    lmi_decay = 1.0              #   state-feedback/LQR designs; every closed-loop eigenvalue left of -lmi_decay)
    [tune.uncertainty]           # without --params / plant.params: ranges of plant parameters
    theta1 = [0.05, 0.15]

The design's own constraints (``[[constraints]]``, state and input limits of the plant) are always
hard constraints at every parameter sample.  Every mistake is a one-line :class:`DesignError` naming
the file and the key (exit 2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from idkit.errors import DesignError

__all__ = ["TERMS", "METHODS", "FreeGain", "Term", "TuneSpec", "parse_tune"]

#: Objective terms and what they measure.
TERMS = {"ise": "integral of e^2 dt", "iae": "integral of |e| dt", "itae": "integral of t |e| dt",
         "effort": "integral of u^2 dt", "peak": "max |signal| over the horizon"}
METHODS = ("auto", "cmaes", "gradient")
_KEYS = {"method", "robustness", "risk", "seed", "budget", "max_evaluations", "safety", "gains", "objective",
         "uncertainty", "population", "start", "lmi_decay"}
_MAX_CORNERS = 256


@dataclass(frozen=True)
class FreeGain:
    """A free gain: controller gain name, search bounds and the scale searched (``log`` for wide positive ranges)."""

    name: str
    lower: float
    upper: float
    scale: str = "lin"


@dataclass(frozen=True)
class Term:
    """One objective term: ``weight * kind(signal)``."""

    kind: str
    signal: str
    weight: float

    @property
    def label(self) -> str:
        """``kind.signal``, the term's name in summaries."""
        return f"{self.kind}.{self.signal}"


@dataclass(frozen=True)
class TuneSpec:
    """A validated ``[tune]`` table (see the module docstring)."""

    gains: tuple[FreeGain, ...]
    terms: tuple[Term, ...]
    method: str = "auto"
    robustness: str = "nominal"
    samples: int = 0
    risk: str = "worst"
    alpha: float = 0.9
    seed: int = 0
    budget: float = 600.0
    max_evaluations: int = 400
    safety: float = 1e-3
    population: int = 0
    uncertainty: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    start: str = "design"
    lmi_decay: float = 1.0

    @property
    def names(self) -> list[str]:
        """The free gains' names in order."""
        return [g.name for g in self.gains]


def _err(msg: str, file: str | None, key: str) -> DesignError:
    return DesignError(msg, file=file, key=key)


def _number(v: Any, file: str | None, key: str, *, lo: float | None = None, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise _err(f"needs a finite number, got {v!r}", file, key)
    x = float(v)
    if positive and not x > 0:
        raise _err(f"needs a positive number, got {x:g}", file, key)
    if lo is not None and x < lo:
        raise _err(f"needs a number >= {lo:g}, got {x:g}", file, key)
    return x


def _pair(v: Any, file: str | None, key: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise _err("needs [lower, upper]", file, key)
    lo, hi = (_number(x, file, key) for x in v)
    if not lo < hi:
        raise _err(f"needs lower < upper, got [{lo:g}, {hi:g}]", file, key)
    return lo, hi


def _gains(tab: Any, file: str | None, gain_names: list[str]) -> tuple[FreeGain, ...]:
    if not isinstance(tab, Mapping) or not tab:
        raise _err("no tunable gains: give [tune.gains] name = [lower, upper] (gains of the controller: "
                   f"{', '.join(gain_names)})", file, "tune.gains")
    out = []
    for name, v in tab.items():
        key = f"tune.gains.{name}"
        if name not in gain_names:
            raise _err(f"unknown gain {name!r} (the controller's gains: {', '.join(gain_names)})", file, key)
        lo, hi = _pair(v, file, key)
        out.append(FreeGain(name, lo, hi, "log" if lo > 0 and hi / lo >= 10 else "lin"))
    return tuple(out)


def _terms(tab: Any, file: str | None, signals: Mapping[str, list[str]]) -> tuple[Term, ...]:
    if not isinstance(tab, Mapping) or not tab:
        raise _err(f"no objective: give [tune.objective] term = {{ name = weight }} (terms: {', '.join(TERMS)})",
                   file, "tune.objective")
    out = []
    for kind, names in tab.items():
        if kind not in TERMS:
            raise _err(f"unknown objective term {kind!r} (known: {', '.join(TERMS)})", file, f"tune.objective.{kind}")
        if not isinstance(names, Mapping) or not names:
            raise _err("needs a table { name = weight }", file, f"tune.objective.{kind}")
        known = signals["errors"] if kind in ("ise", "iae", "itae") else (
            signals["inputs"] if kind == "effort" else signals["peak"])
        for name, w in names.items():
            key = f"tune.objective.{kind}.{name}"
            if name not in known:
                raise _err(f"unknown signal {name!r} for {kind} (known: {', '.join(known)})", file, key)
            out.append(Term(kind, name, _number(w, file, key, lo=0.0)))
    if not any(t.weight > 0 for t in out):
        raise _err("every weight is 0: nothing to minimise", file, "tune.objective")
    return tuple(out)


def _robustness(v: Any, file: str | None) -> tuple[str, int]:
    if not isinstance(v, str):
        raise _err("needs nominal, corners or samples:N", file, "tune.robustness")
    if v in ("nominal", "corners"):
        return v, 0
    if v.startswith("samples:"):
        n = v.split(":", 1)[1]
        if n.isdigit() and 1 <= int(n) <= 4096:
            return "samples", int(n)
    raise _err(f"needs nominal, corners or samples:N (1 <= N <= 4096), got {v!r}", file, "tune.robustness")


def _risk(v: Any, file: str | None) -> tuple[str, float]:
    if v in ("worst", "mean"):
        return str(v), 0.9
    if isinstance(v, str) and v.startswith("cvar:"):
        try:
            a = float(v.split(":", 1)[1])
        except ValueError:
            a = math.nan
        if 0 < a < 1:
            return "cvar", a
    raise _err(f"needs worst, mean or cvar:ALPHA (0 < ALPHA < 1), got {v!r}", file, "tune.risk")


def _integer(v: Any, file: str | None, key: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _err(f"needs an integer in [{lo}, {hi}], got {v!r}", file, key)
    return int(v)


def parse_tune(table: Any, *, file: str | None, gain_names: list[str], signals: Mapping[str, list[str]],
               parameter_names: list[str]) -> TuneSpec:
    """Validate a ``[tune]`` table.

    Parameters
    ----------
    table : mapping or None
        The ``tune`` table of the design data (after ``--set`` overrides).
    file : str or None
        The design file (named in errors).
    gain_names : list of str
        The controller's gains (the names ``[tune.gains]`` may use).
    signals : mapping
        ``errors``, ``inputs`` and ``peak`` (inputs, states and recorded signals): the names each
        objective term may use.
    parameter_names : list of str
        The plant's parameters (the names ``[tune.uncertainty]`` may use).

    Raises
    ------
    DesignError
        A missing table, an unknown key, gain, term or signal, no free gain, bad bounds or options.
    """
    if not isinstance(table, Mapping):
        raise _err("no [tune] table: give [tune.gains] (free gains and bounds) and [tune.objective]", file, "tune")
    extra = sorted(set(table) - _KEYS)
    if extra:
        raise _err(f"unknown key (known: {', '.join(sorted(_KEYS))})", file, f"tune.{extra[0]}")
    gains = _gains(table.get("gains"), file, gain_names)
    terms = _terms(table.get("objective"), file, signals)
    method = table.get("method", "auto")
    if method not in METHODS:
        raise _err(f"needs one of {', '.join(METHODS)}, got {method!r}", file, "tune.method")
    rob, n = _robustness(table.get("robustness", "nominal"), file)
    risk, alpha = _risk(table.get("risk", "worst"), file)
    unc = {}
    for name, v in (table.get("uncertainty") or {}).items():
        if name not in parameter_names:
            raise _err(f"unknown plant parameter {name!r} (known: {', '.join(parameter_names)})", file,
                       f"tune.uncertainty.{name}")
        unc[name] = _pair(v, file, f"tune.uncertainty.{name}")
    start = table.get("start", "design")
    if start not in ("design", "lmi"):
        raise _err(f"needs design or lmi, got {start!r}", file, "tune.start")
    if rob == "corners" and 2 ** len(unc) > _MAX_CORNERS:
        raise _err(f"{len(unc)} uncertain parameters: 2^{len(unc)} corners, at most {_MAX_CORNERS}", file,
                   "tune.uncertainty")
    return TuneSpec(
        gains=gains, terms=terms, method=str(method), robustness=rob, samples=n, risk=risk, alpha=alpha,
        seed=_integer(table.get("seed", 0), file, "tune.seed", 0, 2**32 - 1),
        budget=_number(table.get("budget", 600.0), file, "tune.budget", positive=True),
        max_evaluations=_integer(table.get("max_evaluations", 400), file, "tune.max_evaluations", 4, 10**6),
        safety=_number(table.get("safety", 1e-3), file, "tune.safety", lo=0.0),
        population=_integer(table.get("population", 0), file, "tune.population", 0, 1000),
        uncertainty=unc, start=str(start),
        lmi_decay=_number(table.get("lmi_decay", 1.0), file, "tune.lmi_decay", lo=0.0))
