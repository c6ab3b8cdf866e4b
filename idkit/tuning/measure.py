"""The numbers ``idkit tune`` reports: a fresh re-simulation of a design at its own gains.

:func:`measure` rebuilds nothing from the optimiser: it takes a run built from a design file
(the tuned one or the original), simulates it at every parameter sample with the gains the run
itself carries, and evaluates the scenario's conditions from the design's own certification
problem.  ``summary.json`` holds these numbers only.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from idkit.tuning.binding import run_gains
from idkit.tuning.evaluate import TOL_HALF_STEP, Evaluator, condition_margins
from idkit.tuning.samples import ParameterSamples
from idkit.tuning.spec import TuneSpec

__all__ = ["measure", "worst_sample"]


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def measure(run: Any, problem: Any, spec: TuneSpec, samples: ParameterSamples, threads: int = 2) -> dict[str, Any]:
    """Objective, every term, every constraint margin and every condition margin of ``run``'s gains.

    Parameters
    ----------
    run : Run
        A run built from a design file (its gains are the design's).
    problem : CertificationProblem
        That design's certification problem.
    spec : TuneSpec
        Objective, risk measure, safety margin.
    samples : ParameterSamples
        The parameter samples (sample 0 nominal).
    threads : int
        Threads of the simulator.

    Returns
    -------
    dict
        ``gains``, ``objective`` (risk measure), ``objective_nominal``, ``objective_worst``,
        ``terms`` (label -> nominal, worst), ``constraints`` (name -> nominal and worst margin),
        ``conditions`` (id -> float margin), ``feasible`` (which needs ``integration.reliable``: every
        term and constrained maximum within :data:`TOL_HALF_STEP` of its value at ``dt / 2``, at every
        sample), ``binding``, ``worst_sample``, ``finite_samples``, ``simulations``, ``integration``.
    """
    g = run_gains(run)
    ev = Evaluator(run, spec, samples, lambda _values: problem, threads=threads)
    G = np.array([[g[n] for n in spec.names]], float)
    res = ev.evaluate(G)
    d = res.step_check.get(0, math.inf)
    integration = {"checked_dt": run.dt / 2, "max_relative_difference": _num(d), "tolerance": TOL_HALF_STEP,
                   "reliable": bool(d <= TOL_HALF_STEP)}
    per = res.per_sample[0]
    worst = int(np.argmax(np.where(np.isfinite(per), per, math.inf)))
    margins = condition_margins(problem)
    feasible = bool(res.feasible()[0])
    name, margin = res.binding(0)
    return {
        "gains": {n: g[n] for n in spec.names},
        "objective": _num(res.objective[0]), "objective_nominal": _num(per[0]),
        "objective_worst": _num(np.max(np.where(np.isfinite(per), per, math.inf))),
        "terms": {k: {"nominal": _num(v[0, 0]), "worst": _num(np.nanmax(v[0]) if np.all(np.isfinite(v[0]))
                                                              else math.inf)}
                  for k, v in res.terms.items()},
        "constraints": {k: {"nominal": _num(v[0, 0]), "worst": _num(np.min(v[0]))} for k, v in res.constraints.items()},
        "conditions": {k: _num(v) for k, v in margins.items()},
        "feasible": feasible, "binding": {"name": name, "margin": _num(margin)},
        "worst_sample": worst, "finite_samples": int(np.sum(np.isfinite(per))), "samples": samples.n,
        "simulations": ev.simulations, "integration": integration,
    }


def worst_sample(run: Any, samples: ParameterSamples, i: int) -> Any:
    """``run`` at parameter sample ``i`` (for its trajectory).

    Parameters
    ----------
    run : Run
        The run.
    samples : ParameterSamples
        The samples.
    i : int
        Index of the sample.
    """
    from dataclasses import replace

    params: Mapping[str, float] = {**dict(run.params), **samples.sample(i)}
    return replace(run, label=f"{run.label}_sample{i}", params=params)
