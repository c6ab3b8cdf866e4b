"""Multi-start: local fits from space-filling starts, in parallel, stopped once several agree.

Start 0 is the user's start (nominal values unless given).  The others are a
scrambled Sobol sequence (:class:`scipy.stats.qmc.Sobol`, fixed seed) in the
box of the *scaled* free parameters: the declared bounds intersected with
``start +- spread`` scaled units (``spread = 1``: a decade either side for a
log parameter, +-100 % of the nominal magnitude for a linear one), so that a
parameter with a box of five decades is not started at physically absurd
values.  Starts that break a declared parameter constraint
(:meth:`idkit.model.ModelBuilder.constraint`) are skipped.  The initial
states start from the log (see :mod:`idkit.identification.initial`).

Each start is a local fit (``local(theta0) -> (theta, summary)``).  The fits
run in ``workers`` forked processes (the compiled simulation is inherited, not
pickled); results are taken in start order (deterministic: the same log
gives the same result whatever the timing) and the run stops once
``agree`` starts have reached the best cost found so far (same minimum:
weighted cost within ``1e-6`` relative or ``1e-3`` absolute), or as soon as the
best start found so far fits every output at its noise level (its summary
says ``at_noise_level``: the lack-of-fit test of :mod:`idkit.identification.verdict`
passes, so no other minimum can fit better than the noise allows; this is what
keeps a good start as cheap as a single fit).  Such a start need not be
stationary yet (a slow valley can outlast its iteration budget): the caller
polishes the best start to stationarity, and the verdict checks it there.  The result says how many starts
were tried and how many reached the best minimum.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
from typing import Any, Callable, Sequence

import numpy as np

from idkit.interrupts import deferred_interrupts, die_on_sigterm, stop_processes

__all__ = ["sobol_starts", "run_starts", "same_minimum", "default_workers"]

# Local fits of the current multi-start, read by the forked workers (a fork inherits this
# dictionary; entries are removed when the run ends).  Keyed by a per-run token.
_FORKED: dict[int, Callable[[np.ndarray], tuple[np.ndarray, dict[str, Any]]]] = {}


def default_workers() -> int:
    """Cores available to this process (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def same_minimum(c: float, best: float) -> bool:
    """Whether weighted cost ``c`` is at the minimum of cost ``best`` (1e-6 relative or 1e-3 absolute)."""
    return math.isfinite(c) and c - best <= max(1e-6 * abs(best), 1e-3)


def sobol_starts(theta0: np.ndarray, lb: np.ndarray, ub: np.ndarray, count: int, *, spread: float = 1.0,
                 seed: int = 0, accept: Callable[[np.ndarray], bool] | None = None) -> list[np.ndarray]:
    """``count`` space-filling start points of the scaled free parameters.

    Parameters
    ----------
    theta0 : ndarray
        The user's start (scaled).
    lb, ub : ndarray
        Scaled bounds.
    count : int
        Points wanted (fewer when ``accept`` rejects most of them).
    spread : float
        Half-width of the box around ``theta0`` in scaled units.
    seed : int
        Sobol scrambling seed.
    accept : callable, optional
        Filter (e.g. the declared constraints).
    """
    from scipy.stats import qmc

    n = theta0.size
    if n == 0 or count <= 0:
        return []
    lo = np.maximum(lb, theta0 - spread)
    hi = np.minimum(ub, theta0 + spread)
    span = np.where(hi > lo, hi - lo, 0.0)
    eng = qmc.Sobol(d=n, scramble=True, seed=seed)
    out: list[np.ndarray] = []
    for _ in range(8):
        pts = eng.random(max(8, 2 ** int(math.ceil(math.log2(max(count, 2))))))
        for q in pts:
            th = lo + q * span
            if accept is None or accept(th):
                out.append(th)
            if len(out) == count:
                return out
    return out


def _worker_init() -> None:
    """Forked workers die on SIGTERM (the CLI's parent turns SIGTERM into an exception; a worker must not)."""
    die_on_sigterm()  # ends a compiler it started (its own process group) before exiting
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent stops the workers


def _forked_local(args: tuple[int, int, np.ndarray]) -> tuple[int, np.ndarray, dict[str, Any]]:
    token, k, th = args
    theta, summ = _FORKED[token](th)
    return k, theta, summ


def _stop_pool(pool: Any, timeout: float = 5.0) -> None:
    """End ``pool`` and its workers within about ``timeout`` seconds (SIGKILL for a worker that does not end)."""
    import threading

    procs = list(getattr(pool, "_pool", None) or [])
    t = threading.Thread(target=pool.terminate, daemon=True)
    t.start()
    t.join(timeout)
    stop_processes(procs, timeout=1.0)


def run_starts(local: Callable[[np.ndarray], tuple[np.ndarray, dict[str, Any]]], starts: Sequence[np.ndarray], *,
               workers: int = 1, agree: int = 3,
               on_result: Callable[[int, dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run ``local`` from each start, stopping once ``agree`` of them reach the best cost.

    Parameters
    ----------
    local : callable
        ``local(theta0) -> (theta, summary)``; ``summary["cost"]`` is the final
        weighted cost (``inf`` when the fit failed), ``summary["at_noise_level"]``
        whether it passes the lack-of-fit test.
    starts : sequence of ndarray
        Start points; start 0 is the user's.
    workers : int
        Processes (1: in this process).
    agree : int
        Early stop once this many starts reached the best cost (or the best fits at the noise level).
    on_result : callable, optional
        ``on_result(k, summary)`` in this process as each start's result is taken (a progress line).

    Returns
    -------
    dict
        ``theta`` (best), ``best`` (index), ``runs`` (per finished start: index,
        cost, status, iterations), ``reached_best``, ``tried``, ``stopped_early``.
    """
    results: dict[int, tuple[np.ndarray, dict[str, Any]]] = {}

    def done() -> bool:
        summ = [s for _, s in results.values() if math.isfinite(s["cost"])]
        if not summ:
            return False
        best = min(summ, key=lambda s: s["cost"])
        if best.get("at_noise_level", False):
            return True
        return sum(same_minimum(s["cost"], best["cost"]) for s in summ) >= agree

    stopped = False
    if workers <= 1 or len(starts) <= 1 or "fork" not in mp.get_all_start_methods():
        for k, th in enumerate(starts):
            results[k] = local(np.asarray(th, dtype=float))
            if on_result is not None:
                on_result(k, results[k][1])
            if done():
                stopped = k < len(starts) - 1
                break
    else:
        token = id(local)
        _FORKED[token] = local
        try:
            # SIGINT/SIGTERM are deferred while the pool runs and delivered after it is stopped: raised inside
            # the pool's Condition.wait they could leave its locks held and the clean-up hanging (issue 12)
            with deferred_interrupts() as intr:
                ctx = mp.get_context("fork")
                pool = ctx.Pool(processes=min(workers, len(starts)), initializer=_worker_init)
                try:
                    # results are taken in start order (the pool computes ahead): the early stop, and so the
                    # result, does not depend on which process finishes first
                    it = pool.imap(_forked_local, [(token, k, np.asarray(th, float)) for k, th in enumerate(starts)])
                    while not intr.pending:
                        try:
                            k, theta, summ = it.next(timeout=0.2)
                        except mp.TimeoutError:
                            continue
                        except StopIteration:
                            break
                        results[k] = (theta, summ)
                        if on_result is not None:
                            on_result(k, summ)
                        if done():
                            stopped = len(results) < len(starts)
                            break
                finally:
                    _stop_pool(pool)
        finally:
            _FORKED.pop(token, None)
    costs = {k: s["cost"] for k, (_, s) in results.items()}
    finite = {k: c for k, c in costs.items() if math.isfinite(c)}
    best = min(finite, key=finite.get) if finite else 0
    bc = finite.get(best, math.inf)
    runs = [{"start": k, "cost": float(s["cost"]) if math.isfinite(s["cost"]) else None, "status": s["status"],
             "iterations": int(s["iterations"]), "same_minimum": bool(same_minimum(s["cost"], bc)),
             "at_noise_level": bool(s.get("at_noise_level", False))}
            for k, (_, s) in sorted(results.items())]
    theta = results[best][0] if best in results else np.asarray(starts[0], dtype=float)
    return {"theta": theta, "best": int(best), "runs": runs,
            "reached_best": int(sum(r["same_minimum"] for r in runs)), "tried": len(results),
            "stopped_early": bool(stopped)}
