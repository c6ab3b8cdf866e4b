"""The search space of ``idkit tune`` and the record of a search: scaled coordinates, incumbent, history.

The optimisers work in the unit box: each free gain ``g`` in ``[lower, upper]`` maps to
``u = (g - lower) / (upper - lower)`` (``scale = "lin"``) or to the same in ``log g``
(``scale = "log"``, chosen for positive ranges spanning a decade or more).  A
:class:`SearchRecord` keeps every evaluated batch: the incumbent is the best feasible
candidate seen (the start included, so the result is never worse than the start when the start
is feasible); while nothing is feasible, the least-violating one.  Only candidates whose figures
were re-simulated at ``dt / 2`` and held (:data:`idkit.tuning.evaluate.TOL_HALF_STEP`) may become the
incumbent.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from idkit.tuning.spec import FreeGain

__all__ = ["to_unit", "from_unit", "SearchRecord"]


def to_unit(gains: np.ndarray, free: tuple[FreeGain, ...]) -> np.ndarray:
    """Gains (rows or one vector) -> unit-box coordinates.

    Parameters
    ----------
    gains : ndarray
        Gains in the order of ``free``.
    free : tuple of FreeGain
        Bounds and scales.
    """
    g = np.asarray(gains, float)
    out = np.empty_like(g)
    for j, f in enumerate(free):
        x = g[..., j]
        if f.scale == "log":
            out[..., j] = (np.log(np.clip(x, f.lower, None)) - math.log(f.lower)) / (math.log(f.upper) - math.log(f.lower))
        else:
            out[..., j] = (x - f.lower) / (f.upper - f.lower)
    return out


def from_unit(u: np.ndarray, free: tuple[FreeGain, ...]) -> np.ndarray:
    """Unit-box coordinates (clipped to [0, 1]) -> gains.

    Parameters
    ----------
    u : ndarray
        Unit-box coordinates.
    free : tuple of FreeGain
        Bounds and scales.
    """
    u = np.clip(np.asarray(u, float), 0.0, 1.0)
    out = np.empty_like(u)
    for j, f in enumerate(free):
        if f.scale == "log":
            out[..., j] = np.exp(math.log(f.lower) + u[..., j] * (math.log(f.upper) - math.log(f.lower)))
        else:
            out[..., j] = f.lower + u[..., j] * (f.upper - f.lower)
    return out


@dataclass
class SearchRecord:
    """Incumbent and history of one search.

    Attributes
    ----------
    best : ndarray or None
        Incumbent gains.
    best_objective : float
        Its objective (``inf`` while nothing is feasible).
    best_feasible : bool
        Whether the incumbent meets every constraint and condition.
    history : list of dict
        Per batch: ``evaluations``, ``simulations``, ``best_objective``, ``batch_best``, ``feasible``, ``wall_s``.
    """

    best: np.ndarray | None = None
    best_objective: float = math.inf
    best_violation: float = math.inf
    best_feasible: bool = False
    best_binding: tuple[str, float] = ("none", math.inf)
    evaluations: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    t0: float = field(default_factory=time.perf_counter)

    def add(self, ev: Any, simulations: int) -> None:
        """Record an :class:`~idkit.tuning.evaluate.Evaluation` batch.

        Parameters
        ----------
        ev : Evaluation
            The batch.
        simulations : int
            Simulations run so far.
        """
        from idkit.tuning.evaluate import TOL_HALF_STEP

        feas = ev.feasible()
        viol = ev.violation()
        for i in range(len(ev.gains)):
            if ev.step_checked and not ev.step_check.get(i, float("inf")) <= TOL_HALF_STEP:
                continue  # only a candidate whose figures hold at dt / 2 may become the incumbent
            better = (feas[i] and (not self.best_feasible or ev.objective[i] < self.best_objective)) or (
                not feas[i] and not self.best_feasible and viol[i] < self.best_violation)
            if better:
                self.best = np.array(ev.gains[i], float)
                self.best_objective = float(ev.objective[i]) if feas[i] else math.inf
                self.best_violation = float(viol[i])
                self.best_feasible = bool(feas[i])
                self.best_binding = ev.binding(i)
        self.evaluations += len(ev.gains)
        pen = ev.penalised()
        self.history.append({"evaluations": self.evaluations, "simulations": int(simulations),
                             "best_objective": self.best_objective if self.best_feasible else None,
                             "best_violation": self.best_violation, "batch_best": float(np.min(pen)),
                             "feasible": int(np.sum(feas)), "wall_s": time.perf_counter() - self.t0})

    def elapsed(self) -> float:
        """Seconds since the search started."""
        return time.perf_counter() - self.t0
