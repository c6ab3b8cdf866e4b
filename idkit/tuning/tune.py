"""``tune``: the best certified gains of a design over its identified parameters.

Steps (each a function below): read the design and its ``[tune]`` table
(:func:`idkit.tuning.prepare.prepare`); choose the optimiser (:func:`choose_method`);
search (:mod:`idkit.tuning.cmaes` or :mod:`idkit.tuning.gradient`); write the incumbent
into the design and rebuild it; certify it with the machinery of ``idkit certify``
(:func:`idkit.certification.certify.certify`, a certified box around the point) and
re-verify the certificate (:func:`idkit.certification.certify.verify_certificate`); re-simulate
the tuned and the original design from their design data (:func:`idkit.tuning.measure.measure`).
Only the re-simulated numbers are reported.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from idkit.tuning.prepare import Prepared, prepare
from idkit.tuning.result import TuneResult

__all__ = ["tune_design", "choose_method", "search", "finish"]


def choose_method(prep: Prepared, requested: str) -> tuple[str, str]:
    """``(method, reason)``: the optimiser for this loop.

    Parameters
    ----------
    prep : Prepared
        The design being tuned.
    requested : str
        ``auto``, ``cmaes`` or ``gradient``.

    ``gradient`` (SLSQP on exact sensitivities, :mod:`idkit.tuning.gradient`) needs a smooth
    simulated cost: no delays, no ``peak``/``iae``/``itae`` term, no ``worst``/``cvar`` over
    several samples (:func:`~idkit.tuning.gradient.gradient_obstacles`).  ``auto`` takes it then
    and CMA-ES (derivative-free) otherwise, and says why.

    Raises
    ------
    DesignError
        ``gradient`` requested on a loop it cannot differentiate (key ``tune.method``).
    """
    from idkit.tuning.gradient import gradient_obstacles

    obstacles = gradient_obstacles(prep)
    if requested == "cmaes":
        return "cmaes", "requested (method cmaes)"
    if requested == "gradient":
        if obstacles:
            from idkit.errors import DesignError

            raise DesignError(f"the gradient method cannot run on this loop: {obstacles[0]}", file=prep.file,
                              key="tune.method")
        return "gradient", "requested (method gradient)"
    if obstacles:
        return "cmaes", f"auto: CMA-ES, because {'; '.join(obstacles)}"
    return "gradient", ("auto: gradient (SLSQP on exact sensitivities), because the loop has no delays, the "
                        "objective only sums of squares and energies, and the risk is smooth")


def search(prep: Prepared, method: str, *, threads: int = 2,
           progress: Callable[[Any], None] | None = None) -> tuple[Any, str, dict[str, Any], Any]:
    """Run the optimiser: ``(record, status, optimiser info, evaluator)``.

    Parameters
    ----------
    prep : Prepared
        The design being tuned.
    method : str
        ``cmaes`` or ``gradient``.
    threads : int
        Simulator threads.
    progress : callable, optional
        Called with the search record after each batch.
    """
    from idkit.tuning.evaluate import Evaluator

    ev = Evaluator(prep.run, prep.spec, prep.samples, prep.problem, threads=threads)
    if method == "gradient":
        from idkit.tuning.gradient import run_gradient

        rec, status, info = run_gradient(ev, prep.spec, prep.start, budget=prep.spec.budget, progress=progress)
    else:
        from idkit.tuning.cmaes import run_cmaes

        rec, status, info = run_cmaes(ev, prep.spec, prep.start, seed=prep.spec.seed, budget=prep.spec.budget,
                                      progress=progress)
    return rec, status, info, ev


def _certificate(problem: Any, mod: Any, design: Any, identified: Any) -> tuple[dict[str, Any], list[str]]:
    """The certificate of the tuned design and what re-verifying it from its contents finds."""
    from idkit.certification.certify import certify
    from idkit.certification.verify import verify_certificate

    cert = certify(problem, box=True)
    return cert, verify_certificate(cert, user_design=(mod, design), identified=identified)


def finish(prep: Prepared, rec: Any, status: str, info: Mapping[str, Any], method: str, reason: str,
           simulations: int, wall0: float) -> TuneResult:
    """Certify and re-simulate the incumbent; the typed result.

    Parameters
    ----------
    prep : Prepared
        The design being tuned.
    rec : SearchRecord
        The search's record (its incumbent is certified).
    status : str
        The optimiser's stop.
    info : mapping
        The optimiser's own report.
    method, reason : str
        The optimiser and why.
    simulations : int
        Simulations the search ran.
    wall0 : float
        ``time.perf_counter()`` at the start.
    """
    from idkit.tuning.binding import check_roundtrip, gains_snippet
    from idkit.tuning.measure import measure

    values = dict(zip(prep.spec.names, (float(v) for v in rec.best)))
    data_t, mod_t, design_t = prep.design_with(values)
    run_t = prep.run_of(mod_t, design_t)
    check_roundtrip(run_t, values, prep.file)
    from idkit.certification.fromdesign import effective_identified

    # as idkit certify --params: only the identified ranges that change the problem are used and embedded
    prob_t = mod_t.certification(design_t, effective_identified(mod_t, design_t, prep.identified))
    cert, problems = _certificate(prob_t, mod_t, design_t, prep.identified)
    tuned = measure(run_t, prob_t, prep.spec, prep.samples)
    start = measure(prep.run_of(prep.scenario, prep.design), prep.problem({}), prep.spec, prep.samples)
    # the optimiser's own number for the incumbent against the fresh re-simulation of the tuned design file
    opt = rec.best_objective if rec.best_feasible else None
    res_obj = tuned["objective"]
    tuned["optimiser_objective"] = opt
    tuned["optimiser_consistent"] = bool(opt is None or (res_obj is not None and abs(res_obj - opt)
                                                              <= 1e-6 * max(abs(res_obj), abs(opt), 1e-300)))
    snippet = gains_snippet(prep.data, data_t, prep.spec.names,
                            f"idkit tune {prep.file}: {method}, status {status}")
    return TuneResult(
        prep=prep, method=method, method_reason=reason, status=status, optimiser=dict(info), record=rec,
        tuned=tuned, start=start, cert=cert, verify_problems=problems, tuned_data=data_t, gains_toml=snippet,
        tuned_run=run_t, simulations=simulations + tuned["simulations"] + start["simulations"],
        wall_s=time.perf_counter() - wall0)


def tune_design(design: str, *, params: str | None = None, overrides: Sequence[str] = (),
                options: Mapping[str, Any] | None = None, allow_rejected: bool = False, threads: int = 2,
                progress: Callable[[Any], None] | None = None) -> TuneResult:
    """Tune a design file's free gains (see the module docstring).

    Parameters
    ----------
    design : str
        Design file with a ``[tune]`` table.
    params : str, optional
        Identification result (``--params``).
    overrides : sequence of str
        ``table.key=value`` items.
    options : mapping, optional
        ``method``, ``seed``, ``budget``, ``robustness``, ``risk``, ``max_evaluations`` over the table's.
    allow_rejected : bool
        Use a result that identification rejected.
    threads : int
        Simulator threads.
    progress : callable, optional
        Called with the search record after each batch.

    Raises
    ------
    DesignError
        A bad design or ``[tune]`` table.
    """
    t0 = time.perf_counter()
    prep = prepare(design, params=params, overrides=overrides, options=options, allow_rejected=allow_rejected)
    method, reason = choose_method(prep, prep.spec.method)
    rec, status, info, ev = search(prep, method, threads=threads, progress=progress)
    if rec.best is None:  # pragma: no cover - the start is always evaluated
        rec.best = np.asarray(prep.start, float)
    return finish(prep, rec, status, info, method, reason, ev.simulations, t0)
