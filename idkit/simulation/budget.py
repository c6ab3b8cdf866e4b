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

__all__ = ["Estimate", "estimate_run", "estimate_refinement", "check_budget", "parse_size", "physical_memory",
           "default_budget", "format_bytes", "DEFAULT_FRACTION"]

#: Default budget as a fraction of the physical memory.
DEFAULT_FRACTION = 0.5
_BYTES_PER_RECORDED_CELL = 96  # float array + CSV text while writing (measured peak ~72 B/cell, sun2018 and li2020)
# The interpreter with numpy, CasADi, the compiled libraries and matplotlib: peak RSS of the smallest runs measured
# at 118-154 MiB (simulate and montecarlo of 0.5 s with plots, the five papers' designs; issue 21); 192 counted.
_FIXED_OVERHEAD = 192 * 2**20
# One worker process of a multi-process Monte Carlo (spawned: its own interpreter, CasADi, closed loop): peak RSS
# measured at 75-110 MiB for the five papers' designs; 128 counted per process.
_PROCESS_OVERHEAD = 128 * 2**20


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
        Fixed overhead of this process.
    workers : int
        Fixed overhead of the worker processes it starts (each its own interpreter).
    """

    steps: int
    trajectory: int
    history: int
    metrics: int
    fixed: int = _FIXED_OVERHEAD
    workers: int = 0

    @property
    def total(self) -> int:
        """Sum of the parts."""
        return self.trajectory + self.history + self.metrics + self.fixed + self.workers

    def largest(self) -> str:
        """The largest part as text."""
        parts = {"recorded trajectory": self.trajectory, "delay history": self.history,
                 "per-sample metrics": self.metrics, "worker processes": self.workers}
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


def estimate_run(run: Any, *, samples: int = 1, chunk: int | None = None, record: bool = True,
                 processes: int = 1) -> Estimate:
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
    processes : int
        Worker processes started besides this one (``> 1``: each counted with its own fixed overhead).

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
    workers = int(processes) * _PROCESS_OVERHEAD if int(processes) > 1 else 0
    return Estimate(steps=steps, trajectory=traj, history=history, metrics=metrics, workers=workers)


def estimate_refinement(run: Any, halvings: int = 1) -> Estimate:
    """Upper estimate of one step of a half-step refinement: the run at ``dt / 2**halvings`` and the coarser one.

    The finer run records on the same grid (``record_every`` doubled) but integrates twice the
    steps of the coarser one, whose result is kept alive for the comparison.

    Parameters
    ----------
    run : idkit.scenario.Run
        The run at the design's step.
    halvings : int
        Which halving (1: ``dt/2`` against ``dt``).

    Returns
    -------
    Estimate
    """
    from dataclasses import replace as _replace

    k = 2 ** int(halvings)
    fine = estimate_run(_replace(run, dt=float(run.dt) / k, record_every=max(1, int(run.record_every)) * k))
    coarse = estimate_run(_replace(run, dt=2 * float(run.dt) / k, record_every=max(1, int(run.record_every)) * k // 2))
    return _replace(fine, trajectory=fine.trajectory + coarse.trajectory)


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
