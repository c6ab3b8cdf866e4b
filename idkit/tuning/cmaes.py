"""Derivative-free search of the gains: CMA-ES (the ``cma`` package) in the unit box.

Each generation's candidates are simulated together at every parameter sample
(:meth:`idkit.tuning.evaluate.Evaluator.evaluate`); the optimiser sees the penalised
objective (infeasible candidates rank after every feasible one, by their total shortfall).
The start (the design's own gains, clipped into the bounds) is evaluated first.  The
search stops when CMA-ES meets its tolerances (``converged``), after ``max_evaluations``
candidates (``max_evaluations``) or when the wall-clock budget is spent (``budget``).
The same seed gives the same sequence of candidates, hence the same result, unless the
budget ends the search.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from idkit.tuning.search import SearchRecord, from_unit, to_unit
from idkit.tuning.spec import TuneSpec

__all__ = ["run_cmaes"]


def _options(spec: TuneSpec, seed: int, d: int) -> dict[str, Any]:
    pop = spec.population or max(6, 4 + int(3 * np.log(d)))
    return {"bounds": [0.0, 1.0], "seed": int(seed) + 1,  # cma treats seed 0 as "from the clock"
            "popsize": pop, "maxfevals": spec.max_evaluations, "tolx": 1e-5, "tolfun": 1e-12,
            "tolflatfitness": 10, "verbose": -9, "verb_log": 0, "verb_disp": 0}


def run_cmaes(evaluator: Any, spec: TuneSpec, start: np.ndarray, *, seed: int, budget: float,
              progress: Callable[[SearchRecord], None] | None = None, sigma0: float = 0.25
              ) -> tuple[SearchRecord, str, dict[str, Any]]:
    """Minimise the penalised objective with CMA-ES from ``start``.

    Parameters
    ----------
    evaluator : Evaluator
        Measures batches of candidates.
    spec : TuneSpec
        Free gains, bounds, ``max_evaluations``, ``population``.
    start : ndarray
        Starting gains (in the order of ``spec.gains``).
    seed : int
        Seed of CMA-ES's sampling.
    budget : float
        Wall-clock seconds.
    progress : callable, optional
        Called with the record after every generation.
    sigma0 : float
        Initial step size in the unit box.

    Returns
    -------
    (SearchRecord, str, dict)
        The record, the status (``converged``, ``max_evaluations``, ``budget``) and the optimiser's
        own stop reasons (reported, not trusted).
    """
    import cma

    rec = SearchRecord()
    x0 = np.clip(to_unit(np.asarray(start, float), spec.gains), 0.0, 1.0)
    rec.add(evaluator.evaluate(from_unit(x0[None, :], spec.gains)), evaluator.simulations)
    if progress:
        progress(rec)
    es = cma.CMAEvolutionStrategy(x0.tolist(), sigma0, _options(spec, seed, len(x0)))
    status = "converged"
    while not es.stop():
        if rec.elapsed() >= budget:
            status = "budget"
            break
        if rec.evaluations >= spec.max_evaluations:
            status = "max_evaluations"
            break
        X = np.array(es.ask(), float)
        ev = evaluator.evaluate(from_unit(X, spec.gains))
        es.tell(list(X), ev.penalised().tolist())
        rec.add(ev, evaluator.simulations)
        if progress:
            progress(rec)
    stop = {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in dict(es.stop()).items()}
    if status == "converged" and "maxfevals" in stop:
        status = "max_evaluations"
    return rec, status, stop
