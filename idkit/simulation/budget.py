"""Sizing a simulation request before it runs.

:func:`estimate_run` gives an upper estimate of the memory a closed-loop run
(or a Monte Carlo over ``samples`` of it) needs, from the horizon, the step,
the numbers of states, inputs, outputs, signals and delayed arguments, the
recording stride and the sample count; :func:`check_budget` refuses a request
whose estimate exceeds the budget with :class:`~idkit.errors.BudgetError`
(exit code 4), the estimate and its largest part in the message, before any
array is allocated.

What the simulator holds (see :mod:`idkit.simulation.runner`):

* the recorded trajectory, ``n_steps / record_every + 1`` rows of every state,
  input, output and signal: the array and, while it is written as CSV, its
  text (measured: about 70 bytes a cell at the peak of ``to_csv``; 96 are
  counted);
* for every delayed argument the grid history and its rates, ``n_steps + 1``
  values each, for each sample run at once (a Monte Carlo chunk);
* per-sample metrics, a few dozen floats each.

The budget is ``--max-memory`` (``"4G"``, ``"500M"``, bytes) or, by default,
:data:`DEFAULT_FRACTION` of the physical memory.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from typing import Any

from idkit.errors import BudgetError, DesignError

__all__ = ["Estimate", "estimate_run", "check_budget", "parse_size", "physical_memory", "default_budget",
           "format_bytes", "DEFAULT_FRACTION"]

#: Default budget as a fraction of the physical memory.
DEFAULT_FRACTION = 0.5
_BYTES_PER_RECORDED_CELL = 96  # float array + CSV text while writing (measured peak ~72 B/cell, sun2018 and li2020)
_FIXED_OVERHEAD = 64 * 2**20  # CasADi functions, compiled libraries, the interpreter's own arrays


@dataclass(frozen=True)
class Estimate:
    """Memory estimate of a request [bytes], by part.

    Attributes
    ----------
    steps : int
        RK4 steps of one run.
    trajectory : int
        Recorded trajectory (all copies).
    history : int
        Delay histories of the samples run at once.
    metrics : int
        Per-sample metrics.
    fixed : int
        Fixed overhead.
    """

    steps: int
    trajectory: int
    history: int
    metrics: int
    fixed: int = _FIXED_OVERHEAD

    @property
    def total(self) -> int:
        """Sum of the parts."""
        return self.trajectory + self.history + self.metrics + self.fixed

    def largest(self) -> str:
        """The largest part as text."""
        parts = {"recorded trajectory": self.trajectory, "delay history": self.history,
                 "per-sample metrics": self.metrics}
        name = max(parts, key=parts.__getitem__)
        return f"{name} {format_bytes(parts[name])}"


def format_bytes(n: float) -> str:
    """``n`` bytes as text (``1.5 GiB``)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def parse_size(text: str, *, option: str = "--max-memory") -> int:
    """Parse a size such as ``4G``, ``500M``, ``2GiB`` or ``1000000`` (bytes).

    Raises
    ------
    DesignError
        When the text is not a positive size.
    """
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([kKmMgGtT]?)(i?[bB])?\s*", str(text))
    if not m:
        raise DesignError(f"{option} {text!r}: expected a size such as 4G, 500M or a number of bytes")
    value = float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " ")
    if not 0 < value < 2**70:
        raise DesignError(f"{option} {text!r}: must be positive")
    return int(value)


def physical_memory() -> int | None:
    """Physical memory of the machine [bytes] (None when unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def default_budget() -> int:
    """:data:`DEFAULT_FRACTION` of the physical memory (4 GiB when unknown)."""
    ram = physical_memory()
    return int(DEFAULT_FRACTION * ram) if ram else 4 * 2**30


def estimate_run(run: Any, *, samples: int = 1, chunk: int | None = None, record: bool = True) -> Estimate:
    """Upper estimate of the memory of simulating ``run``.

    Parameters
    ----------
    run : idkit.scenario.Run
        The closed loop (its ``t_final``, ``dt``, ``record_every``, plant and controller).
    samples : int
        Number of samples (Monte Carlo); 1 for a single run.
    chunk : int, optional
        Samples run at once (their delay histories coexist); default all.
    record : bool
        Whether the trajectory is recorded (single runs) or only metrics (Monte Carlo).

    Returns
    -------
    Estimate
    """
    steps = int(round(float(run.t_final) / float(run.dt))) if run.dt > 0 else 0
    plant, ctrl = run.plant, run.controller
    n_delay = len(plant.delays) + len(getattr(ctrl, "delays", ())) + len(plant.input_delays)
    n_rec = (len(plant.states) + len(ctrl.states) + len(plant.inputs) + len(plant.outputs)
             + len(plant.signals) + len(ctrl.signals) + len(run.errors) + 1)
    every = max(1, int(getattr(run, "record_every", 1)))
    rows = steps // every + 1
    traj = _BYTES_PER_RECORDED_CELL * rows * n_rec if record else 0
    at_once = max(1, min(int(samples), int(chunk) if chunk else int(samples)))
    # each delay's grid history and rates: its pre-history (tau_max / dt points before t = 0) and the steps
    pre = 0
    for d in [*plant.delays, *getattr(ctrl, "delays", ())]:
        tmax = float(getattr(d, "tau_max", 0.0))
        pre += int(min(tmax / run.dt, 1e15)) + 1 if run.dt > 0 and math.isfinite(tmax) else 0
    history = 2 * 8 * ((steps + 2) * n_delay + pre) * at_once
    n_met = 2 * len(run.errors) + len(plant.inputs) + len(plant.states) + len(ctrl.states) + len(run.constraints)
    metrics = 8 * int(samples) * (n_met + len(plant.parameters) + len(ctrl.gains) + 4) * 3
    return Estimate(steps=steps, trajectory=traj, history=history, metrics=metrics)


def check_budget(estimate: Estimate, budget: int | None = None, *, what: str = "simulation") -> None:
    """Refuse a request whose estimate exceeds ``budget`` (default :func:`default_budget`).

    Parameters
    ----------
    estimate : Estimate
        From :func:`estimate_run`.
    budget : int, optional
        Bytes allowed.
    what : str
        What is sized, for the message.

    Raises
    ------
    BudgetError
        With the estimate, its largest part, the budget and how to proceed.
    """
    limit = default_budget() if budget is None else int(budget)
    if estimate.total > limit:
        raise BudgetError(f"{what} needs about {format_bytes(estimate.total)} ({estimate.steps:.3g} steps; "
                          f"{estimate.largest()}), over the memory budget of {format_bytes(limit)}; shorten the "
                          f"horizon, raise record_every or the step, or raise --max-memory")
