"""Monte Carlo validation of a closed loop over identified and certified uncertainty.

Samples
    :func:`parameter_distribution` reads an identification result
    (``result.json``: ``parameters`` with ``value``/``std``, and a
    ``covariance`` table ``{"names": [...], "matrix": [[...]]}`` in physical
    units when the identification wrote one).  Without a covariance the
    parameters are taken independent with the reported standard deviations
    (the distribution records which source it used).
    :func:`draw_samples` draws parameter samples from that normal
    distribution (optionally truncated to bounds by rejection) and gain
    samples uniformly from a certified box, all from one seeded
    :class:`numpy.random.Generator`, in a fixed order, so a seed gives the
    same samples wherever they are run.

Runs
    :func:`run_local` runs :func:`idkit.simulation.runner.simulate_samples` (one
    compiled closed loop, mapped over the samples) chunk by chunk on this
    machine; :func:`run_dask` sends the same chunks to a
    :mod:`dask.distributed` cluster (a scheduler address, a ``Client``, or a
    ``LocalCluster`` it starts) and puts the chunks back in order.  Each
    sample's arithmetic does not depend on the chunk it is in, so both paths
    return the same numbers for the same seed.  Workers rebuild the closed loop
    from a :class:`RunSpec` (plain design data: CasADi expressions are not
    sent over the wire).

Summary
    :func:`summarize` gives, per constraint and per tracking bound, the
    fraction of samples that met it (a non-finite run meets nothing).
"""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence, TextIO

import numpy as np

from idkit.errors import DataError, DesignError
from idkit.progress import Progress
from idkit.scenario import Run

__all__ = ["RunSpec", "scenario_data", "ParameterDistribution", "Samples", "MonteCarloResult", "ProgressBar",
           "parameter_distribution", "draw_samples", "split_samples", "run_local", "run_dask", "summarize",
           "QUANTILES", "metric_quantiles", "samples_table", "write_samples_csv", "VarySpec", "parse_vary",
           "resolve_vary", "draw_varied", "estimate_montecarlo", "check_seed", "CONNECT_TIMEOUT_S",
           "LOST_CLUSTER_TIMEOUT_S"]

#: Peak extra memory of writing one samples.csv cell (measured with tracemalloc: about 61 B a cell
#: for write_csv on 200,000 x 20 cells; 96 are counted), on top of the arrays themselves.
_SAMPLES_CSV_BYTES_PER_CELL = 96
#: Seconds to wait for a Dask scheduler before "cannot reach scheduler".
CONNECT_TIMEOUT_S = 5.0
#: Seconds a Dask run may have no worker (or no scheduler) before it is stopped as lost.
LOST_CLUSTER_TIMEOUT_S = 30.0


def check_seed(seed: Any, *, option: str = "seed") -> int:
    """The seed as an int in ``[0, 2**63 - 1]``.

    Raises
    ------
    DesignError
        A seed that is not an integer in that range (numpy refuses negative seeds).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= 2**63 - 1:
        raise DesignError(f"{option} must be an integer in [0, 2**63-1], got {seed!r}")
    return int(seed)


def estimate_montecarlo(run: Run, samples: int, *, threads: int = 1, extra_columns: int = 0,
                        processes: int = 1, recorded_runs: int = 0) -> Any:
    """Upper memory estimate of a Monte Carlo of ``samples`` runs (metrics only) and its samples.csv.

    Parameters
    ----------
    run : Run
        The closed loop.
    samples : int
        Number of samples.
    threads : int
        Threads of each compiled call (each holds one set of delay histories).
    extra_columns : int
        Sampled inputs written per sample (varied keys, certificate gains).
    processes : int
        Worker processes (each counted with its own interpreter's overhead when ``> 1``).
    recorded_runs : int
        Runs simulated again with their trajectories and held at once (the envelope plot).

    Returns
    -------
    idkit.simulation.budget.Estimate
        :func:`~idkit.simulation.budget.estimate_run` with the text of samples.csv added to the
        per-sample part.
    """
    from idkit.simulation.budget import estimate_run

    est = estimate_run(run, samples=samples, chunk=max(1, int(threads)) * max(1, int(processes)), record=False,
                       processes=processes)
    if recorded_runs:
        est = replace(est, trajectory=est.trajectory + int(recorded_runs) * estimate_run(run).trajectory)
    plant, ctrl = run.plant, run.controller
    n_cols = (2 + extra_columns + 2 * len(run.errors) + len(run.constraints) + len(plant.inputs)
              + len(plant.states) + len(ctrl.states))
    return replace(est, metrics=est.metrics + _SAMPLES_CSV_BYTES_PER_CELL * int(samples) * n_cols)


# ------------------------------------------------------------------------------------------------ run spec
def scenario_data(data: Mapping[str, Any], module: Any) -> dict[str, Any]:
    """Design data without the tables the scenario does not read (the ``[tune]`` table of ``idkit tune``).

    Parameters
    ----------
    data : mapping
        Parsed design data.
    module : module
        The scenario module (its ``Design`` schema).
    """
    import dataclasses

    fields = {f.name for f in dataclasses.fields(module.Design)}
    return {k: v for k, v in data.items() if k != "tune" or "tune" in fields}


@dataclass(frozen=True)
class RunSpec:
    """A picklable recipe of one closed-loop run: validated design data plus the run's label.

    Attributes
    ----------
    design_data : dict
        Parsed TOML of a design file (after overrides), starting with
        ``scenario = "..."``.
    label : str or None
        Label of the run in ``runs(design)`` (None: the first, the paper's controller).
    t_final : float or None
        Horizon override [s] (None: the design's).
    file : str or None
        Design file name, for error messages.
    """

    design_data: Mapping[str, Any]
    label: str | None = None
    t_final: float | None = None
    file: str | None = None

    @classmethod
    def from_file(cls, path: str, overrides: Sequence[str] = (), label: str | None = None,
                  t_final: float | None = None) -> "RunSpec":
        """Read a design file (with ``table.key=value`` overrides) into a spec."""
        from idkit.design import apply_overrides, read_toml
        from idkit.scenario import resolve_design_paths

        data = apply_overrides(read_toml(path), list(overrides), file=path)
        data = resolve_design_paths(data, path)  # plant files, CSV references: relative to the design file
        return cls(design_data=data, label=label, t_final=t_final, file=path)

    def build(self) -> Run:
        """Validate the design data and build the run.

        Raises
        ------
        DesignError
            Bad design data, unknown label, or a horizon that is not a
            multiple of the step.
        """
        from idkit.design import parse_design
        from idkit.scenario import load_scenario

        name = self.design_data.get("scenario")
        if not isinstance(name, str):
            raise DesignError("missing value", file=self.file, key="scenario")
        mod = load_scenario(name, file=self.file)
        design = parse_design(scenario_data(self.design_data, mod), mod.Design, file=self.file)
        runs = list(mod.runs(design))
        if self.label is None:
            run = runs[0]
        else:
            match = [r for r in runs if r.label == self.label]
            if not match:
                raise DesignError(f"no run labelled {self.label!r} (runs: {[r.label for r in runs]})",
                                  file=self.file)
            run = match[0]
        if self.t_final is not None:
            if not (isinstance(self.t_final, (int, float)) and math.isfinite(self.t_final) and self.t_final > 0):
                raise DesignError(f"horizon t_final = {self.t_final!r} must be a positive finite number of seconds",
                                  file=self.file, key="t_final")
            if self.t_final / run.dt > 1e12:
                raise DesignError(f"horizon {self.t_final:g} s is over 1e12 steps of dt = {run.dt:g} s",
                                  file=self.file, key="t_final")
            n = int(round(self.t_final / run.dt))
            if n < 1 or abs(n * run.dt - self.t_final) > 1e-9 * max(1.0, self.t_final):
                raise DesignError(f"horizon {self.t_final} is not a positive multiple of dt = {run.dt}",
                                  file=self.file)
            run = replace(run, t_final=float(self.t_final), transient=min(run.transient, 0.5 * self.t_final))
        from idkit.simulation.runner import check_run

        check_run(run, file=self.file)  # horizon, step, transient and delays, naming the design file (issue 12)
        return run


# ----------------------------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class ParameterDistribution:
    """Normal distribution of plant parameters (physical units).

    Attributes
    ----------
    names : tuple of str
        Sampled (free) parameters.
    mean : ndarray, shape (n,)
        Identified values.
    cov : ndarray, shape (n, n)
        Covariance.
    source : str
        ``"covariance"`` (the identification's matrix) or ``"std"``
        (independent, from the reported standard deviations).
    lower, upper : ndarray or None
        Bounds for truncation by rejection (None: untruncated).
    fixed : dict
        Fixed parameters of the identification (name -> value), applied to every sample.
    """

    names: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray
    source: str
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    fixed: Mapping[str, float] = field(default_factory=dict)


def parameter_distribution(result: Mapping[str, Any], names: Sequence[str] | None = None, *,
                           bounds: Mapping[str, tuple[float, float]] | None = None,
                           file: str | None = None) -> ParameterDistribution:
    """The distribution of the identified parameters.

    Parameters
    ----------
    result : mapping
        Identification result (``result.json`` content).
    names : sequence of str, optional
        Parameters to sample (default: every free parameter with a finite std).
    bounds : mapping, optional
        ``name -> (lo, hi)`` truncation bounds (e.g. the model's parameter bounds).
    file : str, optional
        File name for error messages.

    Raises
    ------
    DataError
        Missing parameters, a requested parameter that is fixed or has no
        std, or a covariance that is not symmetric positive semi-definite.
    """
    params = result.get("parameters") if isinstance(result, Mapping) else None
    if not isinstance(params, Mapping) or not params:
        raise DataError("no 'parameters' table", file=file, key="parameters")
    fixed = {n: float(e["value"]) for n, e in params.items() if isinstance(e, Mapping) and e.get("fixed")}
    if names is None:
        names = [n for n, e in params.items() if isinstance(e, Mapping) and not e.get("fixed")
                 and e.get("std") is not None and math.isfinite(float(e["std"]))]
    names = tuple(names)
    for n in names:
        e = params.get(n)
        if not isinstance(e, Mapping):
            raise DataError("parameter not in the identification result", file=file, key=n)
        if e.get("fixed"):
            raise DataError("parameter was fixed in the identification (no uncertainty to sample)", file=file,
                            key=n)
    mean = np.array([float(params[n]["value"]) for n in names])
    cov_tab = result.get("covariance")
    source = "std"
    cov = None
    if cov_tab is not None and not (isinstance(cov_tab, Mapping) and "names" in cov_tab and "matrix" in cov_tab):
        raise DataError("must be null or a table with 'names' and 'matrix'", file=file, key="covariance")
    if isinstance(cov_tab, Mapping) and "names" in cov_tab and "matrix" in cov_tab:
        cn = list(cov_tab["names"])
        M = np.asarray(cov_tab["matrix"], dtype=float)
        if M.shape != (len(cn), len(cn)):
            raise DataError(f"covariance matrix shape {M.shape} does not match {len(cn)} names", file=file,
                            key="covariance")
        if all(n in cn for n in names):
            idx = [cn.index(n) for n in names]
            cov = M[np.ix_(idx, idx)]
            source = "covariance"
    if cov is None:
        std = []
        for n in names:
            s = params[n].get("std")
            if s is None or not math.isfinite(float(s)) or float(s) < 0:
                raise DataError("no finite std to sample from", file=file, key=n)
            std.append(float(s))
        cov = np.diag(np.square(std))
    if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, rtol=1e-8, atol=0.0):
        raise DataError("covariance is not finite and symmetric", file=file, key="covariance")
    cov = 0.5 * (cov + cov.T)
    if names:
        w = np.linalg.eigvalsh(cov)
        if w.min() < -1e-10 * max(w.max(), 0.0):
            raise DataError(f"covariance is not positive semi-definite (min eigenvalue {w.min():.3g})", file=file,
                            key="covariance")
    lo = hi = None
    if bounds:
        lo = np.array([float(bounds[n][0]) if n in bounds else -np.inf for n in names])
        hi = np.array([float(bounds[n][1]) if n in bounds else np.inf for n in names])
    return ParameterDistribution(names, mean, cov, source, lo, hi, fixed)


@dataclass(frozen=True)
class Samples:
    """Parameter and gain samples, name -> array of shape (n,).

    Attributes
    ----------
    n : int
        Number of samples.
    params, gains : dict
        Plant parameter and controller gain samples.
    seed : int or None
        Seed they were drawn with.
    rejected : int
        Parameter draws rejected by the truncation bounds.
    """

    n: int
    params: Mapping[str, np.ndarray]
    gains: Mapping[str, np.ndarray]
    seed: int | None = None
    rejected: int = 0

    def run_of(self, run: Run, i: int) -> Run:
        """``run`` with sample ``i``'s parameters and gains (to re-simulate one sample with its trajectory)."""
        params = {**dict(run.params), **{k: float(v[i]) for k, v in self.params.items()}}
        gains = {**dict(run.gains), **{k: float(v[i]) for k, v in self.gains.items()}}
        return replace(run, label=f"{run.label}_sample{i}", params=params, gains=gains)

    def chunk(self, start: int, stop: int) -> "Samples":
        """Samples ``start:stop``."""
        return Samples(stop - start, {k: v[start:stop] for k, v in self.params.items()},
                       {k: v[start:stop] for k, v in self.gains.items()}, self.seed, 0)


def _sqrt_psd(cov: np.ndarray) -> np.ndarray:
    """A square root ``L`` with ``L L' = cov``, computed on the correlation matrix.

    Identified parameters span many decades (EHS: variances 1e-21 to 1e13); an
    eigen-decomposition of ``cov`` itself would drown the small ones in the
    round-off of the large ones, so the scales are taken out first.
    """
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    safe = np.where(d > 0, d, 1.0)
    R = cov / np.outer(safe, safe)
    w, V = np.linalg.eigh(0.5 * (R + R.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) * d[:, None]


def draw_samples(n: int, seed: int, distribution: ParameterDistribution | None = None,
                 gain_box: Mapping[str, Sequence[float]] | None = None, *, max_rounds: int = 100) -> Samples:
    """Draw ``n`` parameter samples (normal) and gain samples (uniform in a box).

    Parameters
    ----------
    n : int
        Number of samples.
    seed : int
        Seed of :func:`numpy.random.default_rng`.  Parameters are drawn
        first (standard normals, rejection rounds in order), then the gains
        (uniform, box names in sorted order).
    distribution : ParameterDistribution, optional
        Parameter distribution (None: plant parameters at the run's values).
    gain_box : mapping, optional
        ``gain -> (lo, hi)`` (e.g. ``cert["gain_set"]["box"]``; None: gains at the run's values).
    max_rounds : int
        Rejection rounds for truncated distributions.

    Raises
    ------
    DesignError
        ``n < 1``, an empty or reversed box side, or truncation bounds that
        reject almost every draw.
    """
    if n < 1:
        raise DesignError(f"number of samples must be positive, got {n}")
    rng = np.random.default_rng(check_seed(seed))
    params: dict[str, np.ndarray] = {}
    rejected = 0
    if distribution is not None and distribution.names:
        d = distribution
        L = _sqrt_psd(d.cov)
        out = np.empty((0, len(d.names)))
        for _ in range(max_rounds):
            need = n - out.shape[0]
            if need <= 0:
                break
            x = d.mean + rng.standard_normal((need, len(d.names))) @ L.T
            if d.lower is not None and d.upper is not None:
                ok = np.all((x >= d.lower) & (x <= d.upper), axis=1)
                rejected += int(np.sum(~ok))
                x = x[ok]
            out = np.vstack([out, x])
        if out.shape[0] < n:
            raise DesignError(f"truncation bounds reject almost every parameter draw ({rejected} rejected)")
        params = {k: out[:n, i].copy() for i, k in enumerate(d.names)}
    if distribution is not None:
        for k, v in distribution.fixed.items():
            params.setdefault(k, np.full(n, v))
    gains: dict[str, np.ndarray] = {}
    for k in sorted(gain_box or {}):
        lo, hi = (float(v) for v in gain_box[k])  # type: ignore[index]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise DesignError(f"gain box side of {k} must be finite with lo <= hi, got [{lo}, {hi}]")
        gains[k] = rng.uniform(lo, hi, n)
    return Samples(n, params, gains, seed, rejected)


def split_samples(samples: Samples, chunk_size: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of consecutive chunks of at most ``chunk_size`` samples."""
    if chunk_size < 1:
        raise DesignError(f"chunk size must be positive, got {chunk_size}")
    return [(s, min(s + chunk_size, samples.n)) for s in range(0, samples.n, chunk_size)]


# ----------------------------------------------------------------------------------------------- progress
class ProgressBar(Progress):
    """The Monte Carlo's progress bar: :class:`idkit.progress.Progress` (its parameters), labelled "monte carlo"."""

    def __init__(self, total: int, label: str = "monte carlo", stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        super().__init__(total, label, stream, enabled)


# -------------------------------------------------------------------------------------------------- runs
@dataclass
class MonteCarloResult:
    """Metrics of every sample, in sample order.

    Attributes
    ----------
    n : int
        Number of samples.
    metrics : dict
        As :func:`idkit.simulation.runner.simulate_samples` (arrays concatenated over chunks).
    samples : Samples
        The samples that were run.
    wall_s : float
        Wall time of the whole study.
    chunks : int
        Number of chunks.
    backend : str
        ``"local"`` or ``"dask"`` (with the scheduler address).
    """

    n: int
    metrics: dict[str, Any]
    samples: Samples
    wall_s: float
    chunks: int
    backend: str

    def __repr__(self) -> str:  # short: the metrics are arrays of every sample
        from idkit.reporting.display import short_repr

        fin = np.asarray(self.metrics.get("finite", []), dtype=bool)
        return short_repr("MonteCarloResult", [f"{self.n} samples", f"{self.chunks} chunks", self.backend,
                                               f"{self.wall_s:.2f} s", fin.size and f"finite {100 * fin.mean():.1f} %"])


def _run_chunk(spec: RunSpec | Run, params: Mapping[str, np.ndarray], gains: Mapping[str, np.ndarray],
               compile: bool | None, threads: int, n: int | None = None) -> dict[str, Any]:
    from idkit.simulation.runner import simulate_samples

    run = spec.build() if isinstance(spec, RunSpec) else spec
    return simulate_samples(run, params=params, gains=gains, compile=compile, threads=threads, n=n)


def _merge(parts: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"n": int(sum(p["n"] for p in parts))}
    for key in ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs",
                "constraint_max"):
        out[key] = {k: np.concatenate([np.atleast_1d(np.asarray(p[key][k], dtype=float)) for p in parts])
                    for k in parts[0][key]}
    out["finite"] = np.concatenate([np.atleast_1d(np.asarray(p["finite"], dtype=bool)) for p in parts])
    out["limits"] = dict(parts[0]["limits"])
    out["compile_s"] = float(sum(p.get("compile_s", 0.0) for p in parts))
    return out


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this process when its parent is gone (killed, or SIGTERM without clean-up)."""
    import os
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(143)

    threading.Thread(target=watch, daemon=True).start()


def _stop_workers(ex: Any) -> None:
    """Cancel what is queued and end the worker processes now (Ctrl-C, SIGTERM, an error)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown() forgets them
    queue = getattr(ex, "_call_queue", None)
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    if queue is not None:  # do not wait at exit to flush queued chunks into a pipe nobody reads
        queue.cancel_join_thread()
    for proc in procs:
        proc.join(timeout=2)


def _chunk_size(n: int, chunk_size: int | None, parts: int) -> int:
    if chunk_size is not None:
        return int(chunk_size)
    return max(1, math.ceil(n / parts))


def run_local(spec: RunSpec | Run, samples: Samples, *, chunk_size: int | None = None, progress: bool = True,
              compile: bool | None = None, threads: int = 2, processes: int = 1,
              stream: TextIO | None = None) -> MonteCarloResult:
    """Run every sample on this machine, one mapped call per chunk.

    Parameters
    ----------
    spec : RunSpec or Run
        The closed loop.
    samples : Samples
        From :func:`draw_samples`.
    chunk_size : int, optional
        Samples per mapped call (default: ``ceil(n / 10)``, so the progress
        bar moves; ``chunk_size = n`` is one call).
    progress : bool
        Show a progress bar on ``stream`` (stderr).
    compile : bool or None
        As in :func:`idkit.simulation.runner.simulate_run`.
    threads : int
        Threads of each mapped call.
    processes : int
        Worker processes (``> 1`` needs a :class:`RunSpec`: each process
        rebuilds the closed loop; chunks are put back in order, so the
        numbers are those of one process).
    """
    t0 = time.perf_counter()
    if processes > 1 and not isinstance(spec, RunSpec):
        raise DesignError("run_local with processes > 1 needs a RunSpec (closed loops are rebuilt per process)")
    bounds = split_samples(samples, _chunk_size(samples.n, chunk_size, max(10, 4 * processes)))
    bar = ProgressBar(samples.n, "monte carlo (local)", stream, progress)
    parts: list[Any] = [None] * len(bounds)
    if processes > 1:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        from idkit.interrupts import deferred_interrupts

        import os

        # SIGINT/SIGTERM deferred while waiting on the workers (never raised inside the executor's locks), then
        # delivered once they are stopped (issue 12)
        with deferred_interrupts() as intr, ProcessPoolExecutor(
                max_workers=processes, mp_context=multiprocessing.get_context("spawn"),
                initializer=_exit_with_parent, initargs=(os.getpid(),)) as ex:
            try:
                futs = {}
                for i, (a, b) in enumerate(bounds):
                    ch = samples.chunk(a, b)
                    futs[ex.submit(_run_chunk, spec, dict(ch.params), dict(ch.gains), compile, threads, ch.n)] = i
                waiting = set(futs)
                while waiting and not intr.pending:
                    finished, waiting = wait(waiting, timeout=0.2, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        i = futs[fut]
                        parts[i] = fut.result()
                        bar.update(bounds[i][1] - bounds[i][0])
                if intr.pending:
                    _stop_workers(ex)
            except BaseException:  # workers end with their parent (Ctrl-C, SIGTERM, a failed chunk)
                _stop_workers(ex)
                raise
        backend = f"local ({processes} processes)"
    else:
        run = spec.build() if isinstance(spec, RunSpec) else spec
        for i, (a, b) in enumerate(bounds):
            ch = samples.chunk(a, b)
            parts[i] = _run_chunk(run, ch.params, ch.gains, compile, threads, ch.n)
            bar.update(b - a)
        backend = "local"
    return MonteCarloResult(samples.n, _merge(parts), samples, time.perf_counter() - t0, len(bounds), backend)


def run_dask(spec: RunSpec, samples: Samples, *, scheduler: Any = None, chunk_size: int | None = None,
             n_workers: int = 2, processes: bool = True, progress: bool = True, compile: bool | None = None,
             threads: int = 1, stream: TextIO | None = None,
             connect_timeout: float = CONNECT_TIMEOUT_S, lost_timeout: float = LOST_CLUSTER_TIMEOUT_S
             ) -> MonteCarloResult:
    """Run the samples as chunks on a :mod:`dask.distributed` cluster.

    Parameters
    ----------
    spec : RunSpec
        The closed loop (rebuilt on each worker).
    samples : Samples
        From :func:`draw_samples`.
    scheduler : str, Client or None
        A scheduler address (``"tcp://host:8786"``), an existing
        ``dask.distributed.Client``, or None to start a ``LocalCluster`` of
        ``n_workers`` workers (closed afterwards).
    chunk_size : int, optional
        Samples per task (default: ``ceil(n / (4 * n_workers))``).
    n_workers, processes : int, bool
        LocalCluster size and whether its workers are processes.
    progress : bool
        Progress bar on ``stream`` (stderr), advanced as chunks complete.
    compile : bool or None
        As in :func:`idkit.simulation.runner.simulate_run` (each worker compiles once, cached).
    threads : int
        Threads of each mapped call on a worker.
    stream : TextIO, optional
        Where the progress bar goes (stderr).
    connect_timeout : float
        Seconds to wait for the scheduler at ``scheduler`` (an address), also for one that
        accepts the connection and never answers.
    lost_timeout : float
        Seconds the cluster may have no worker, or the client no scheduler, before the run is
        stopped.  A chunk whose worker dies is re-run on another worker by Dask; when every
        worker is gone (or the scheduler is) for longer than this, the run stops with the
        chunks that were not run named.

    Raises
    ------
    DesignError
        When ``dask.distributed`` is not installed, the scheduler cannot be reached within
        ``connect_timeout``, or the cluster is lost (no worker or no scheduler for ``lost_timeout``,
        or a chunk that killed its workers again and again).
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise DesignError("the Dask path needs dask[distributed] (pip install 'idkit[dask]')") from None
    if not isinstance(spec, RunSpec):
        raise DesignError("run_dask needs a RunSpec (closed loops are rebuilt on the workers)")
    t0 = time.perf_counter()
    owned: list[Any] = []
    if scheduler is None:
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=processes,
                               dashboard_address=None)
        client = Client(cluster)
        owned = [client, cluster]
    elif isinstance(scheduler, str):
        client = _connect(Client, scheduler, connect_timeout)
        owned = [client]
    else:
        client = scheduler
    try:
        workers = max(1, len(client.scheduler_info().get("workers", {})) or n_workers)
        bounds = split_samples(samples, _chunk_size(samples.n, chunk_size, 4 * workers))
        bar = ProgressBar(samples.n, "monte carlo (dask)", stream, progress)
        futures = []
        index = {}
        for i, (a, b) in enumerate(bounds):
            ch = samples.chunk(a, b)
            fut = client.submit(_run_chunk, spec, dict(ch.params), dict(ch.gains), compile, threads, ch.n,
                                pure=False)
            futures.append(fut)
            index[fut.key] = i
        parts: list[Any] = [None] * len(bounds)
        address = getattr(getattr(client, "scheduler", None), "address", None) or "local cluster"
        watch = _ClusterWatch(client, address, lost_timeout, len(bounds))
        for fut, result in _completed(futures, watch):
            i = index[fut.key]
            parts[i] = result
            watch.done += 1
            bar.update(bounds[i][1] - bounds[i][0])
    finally:
        for obj in owned:
            with contextlib.suppress(Exception):  # a dead scheduler: closing must not hide the message
                obj.close(timeout=2)
    return MonteCarloResult(samples.n, _merge(parts), samples, time.perf_counter() - t0, len(bounds),
                            f"dask ({address})")


def _connect(client_class: Any, address: str, timeout: float) -> Any:
    """A Client of ``address`` within ``timeout`` seconds, also when the port accepts and never answers.

    The connection is made in a helper thread with a hard deadline: Dask's own ``timeout`` does not
    cover a peer that accepts the TCP connection and then stays silent (it hung past 90 s).
    """
    import threading

    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = client_class(address, timeout=timeout)
        except BaseException as exc:  # noqa: BLE001 - reported below, in the caller's thread
            box["error"] = exc

    th = threading.Thread(target=connect, name="idkit-dask-connect", daemon=True)
    th.start()
    th.join(timeout + 2.0)
    if th.is_alive():
        raise DesignError(f"scheduler {address} accepted the connection but did not answer within {timeout:g} s "
                          "(not a Dask scheduler, or a hung one)")
    if "error" in box:
        raise DesignError(f"cannot reach scheduler {address} within {timeout:g} s "
                          f"({type(box['error']).__name__})") from None
    return box["client"]


class _ClusterWatch:
    """Stops a Dask run whose cluster is gone: no worker, or no scheduler, for ``timeout`` seconds."""

    def __init__(self, client: Any, address: str, timeout: float, chunks: int) -> None:
        self.client, self.address, self.timeout, self.chunks = client, address, float(timeout), chunks
        self.done = 0
        self._since: dict[str, float] = {}

    def _lost(self, what: str, now: bool) -> None:
        if not now:
            self._since.pop(what, None)
            return
        t0 = self._since.setdefault(what, time.monotonic())
        if time.monotonic() - t0 > self.timeout:
            raise DesignError(f"the Dask cluster at {self.address} has {what} for {self.timeout:g} s: "
                              f"{self.chunks - self.done} of {self.chunks} chunks not run; nothing written")

    def check(self) -> None:
        """Raise :class:`DesignError` when the scheduler or every worker has been gone for ``timeout``."""
        status = str(getattr(self.client, "status", "running"))
        self._lost("lost its scheduler (client " + status + ")", status not in ("running", "newly-created"))
        if status == "running":
            try:
                workers = len((self.client.scheduler_info() or {}).get("workers", {}))
            except Exception:  # noqa: BLE001 - a client between reconnections
                workers = 0
            self._lost("had no worker", workers == 0)


def _completed(futures: Sequence[Any], watch: _ClusterWatch, poll: float = 0.5) -> Any:
    """Yield ``(future, result)`` as chunks finish, checking the cluster between polls."""
    from concurrent.futures import CancelledError

    from dask.distributed import wait

    pending = set(futures)
    while pending:
        try:
            done, pending = wait(pending, timeout=poll, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        except (OSError, CancelledError) as exc:
            raise DesignError(f"lost the Dask cluster at {watch.address} ({type(exc).__name__}): "
                              f"{watch.chunks - watch.done} of {watch.chunks} chunks not run; nothing written"
                              ) from None
        for fut in done:
            try:
                yield fut, fut.result()
            except CancelledError:
                raise DesignError(f"the Dask cluster at {watch.address} cancelled a chunk (scheduler lost?): "
                                  f"{watch.chunks - watch.done} of {watch.chunks} chunks not run; nothing written"
                                  ) from None
            except Exception as exc:  # noqa: BLE001 - KilledWorker: a chunk that keeps killing its workers
                if type(exc).__name__ != "KilledWorker":
                    raise
                raise DesignError(f"the Dask cluster at {watch.address} lost the workers of a chunk again and "
                                  f"again ({' '.join(str(exc).split())[:120]}); nothing written") from None
        if not done:
            watch.check()


# ------------------------------------------------------------------------------------------------ summary
def summarize(result: MonteCarloResult | Mapping[str, Any], *,
              tracking_bounds: Mapping[str, float] | None = None,
              rmse_bounds: Mapping[str, float] | None = None,
              state_bounds: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Fraction of samples meeting each constraint and each tracking bound.

    Parameters
    ----------
    result : MonteCarloResult or metrics dict
        Monte Carlo metrics.
    tracking_bounds : mapping, optional
        ``error -> bound`` on ``max |e|`` after the transient.
    rmse_bounds : mapping, optional
        ``error -> bound`` on the RMSE of the error.
    state_bounds : mapping, optional
        ``state -> bound`` on ``max |state|`` over the run (requirements the
        scenario does not declare as constraints, e.g. a stroke).

    Returns
    -------
    dict
        ``n``, ``finite`` (fraction), ``constraints`` (name -> {limit,
        fraction_met, worst}), ``state_bounds`` (name -> {bound, fraction_met,
        worst}), ``tracking`` (name -> {bound, fraction_met,
        worst, median}), ``rmse`` (same), ``percentiles`` of the tracking
        RMSE and max error (5, 50, 95), ``quantiles`` of every metric
        (:func:`metric_quantiles`).  ``worst``, medians and percentiles
        are taken over the finite runs; a non-finite run counts as a miss.

    Raises
    ------
    DesignError
        A bound names an error the closed loop does not have.
    """
    m = result.metrics if isinstance(result, MonteCarloResult) else result
    fin = np.asarray(m["finite"], dtype=bool)
    n = int(fin.size)
    out: dict[str, Any] = {"n": n, "finite": float(np.mean(fin)) if n else math.nan, "constraints": {},
                           "state_bounds": {}, "tracking": {}, "rmse": {}, "percentiles": {}}

    def worst(x: np.ndarray) -> float:  # over the finite runs (non-finite runs are counted as misses)
        y = x[fin & np.isfinite(x)]
        return float(np.max(y)) if y.size else math.nan

    for name, lim in m["limits"].items():
        x = np.asarray(m["constraint_max"][name], dtype=float)
        ok = fin & np.isfinite(x) & (x <= lim)
        out["constraints"][name] = {"limit": float(lim), "fraction_met": float(np.mean(ok)), "worst": worst(x)}
    for name, bnd in (state_bounds or {}).items():
        if name not in m["state_max_abs"]:
            raise DesignError(f"no state {name!r} (states: {sorted(m['state_max_abs'])})",
                              key=f"montecarlo.state_bounds.{name}")
        x = np.asarray(m["state_max_abs"][name], dtype=float)
        ok = fin & np.isfinite(x) & (x <= bnd)
        out["state_bounds"][name] = {"bound": float(bnd), "fraction_met": float(np.mean(ok)), "worst": worst(x)}
    for key, bounds, src in (("tracking", tracking_bounds, "tracking_max_after_transient"),
                             ("rmse", rmse_bounds, "tracking_rmse")):
        for name, bnd in (bounds or {}).items():
            if name not in m[src]:
                raise DesignError(f"no tracking error {name!r} (errors: {sorted(m[src])})",
                                  key=f"montecarlo.{key}_bounds.{name}")
            x = np.asarray(m[src][name], dtype=float)
            ok = fin & np.isfinite(x) & (x <= bnd)
            y = x[fin & np.isfinite(x)]
            out[key][name] = {"bound": float(bnd), "fraction_met": float(np.mean(ok)), "worst": worst(x),
                              "median": float(np.median(y)) if y.size else math.nan}
    for src in ("tracking_rmse", "tracking_max_after_transient"):
        pc = {}
        for name, x in m[src].items():
            y = np.asarray(x, dtype=float)[fin]
            y = y[np.isfinite(y)]
            pc[name] = [float(v) for v in np.percentile(y, [5, 50, 95])] if y.size else [math.nan] * 3
        out["percentiles"][src] = pc
    out["quantiles"] = metric_quantiles(m)
    return out


# ------------------------------------------------------------------------------------------- quantiles
#: Quantiles reported for every metric (per cent).
QUANTILES = (0, 5, 25, 50, 75, 95, 100)

_METRIC_GROUPS = ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs",
                  "constraint_max")


def metric_quantiles(metrics: Mapping[str, Any]) -> dict[str, dict[str, dict[str, float]]]:
    """Quantiles (:data:`QUANTILES`) and the mean of every metric over the finite runs.

    Parameters
    ----------
    metrics : mapping
        Monte Carlo metrics (``MonteCarloResult.metrics``).

    Returns
    -------
    dict
        ``group -> name -> {"q0": ..., "q5": ..., ..., "q100": ..., "mean": ..., "n": finite count}``;
        NaN entries when no run is finite.
    """
    fin = np.asarray(metrics["finite"], dtype=bool)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for group in _METRIC_GROUPS:
        out[group] = {}
        for name, x in metrics.get(group, {}).items():
            y = np.asarray(x, dtype=float)[fin]
            y = y[np.isfinite(y)]
            if y.size:
                q = np.percentile(y, QUANTILES)
                entry = {f"q{p}": float(v) for p, v in zip(QUANTILES, q)}
                entry["mean"] = float(np.mean(y))
            else:
                entry = {f"q{p}": math.nan for p in QUANTILES}
                entry["mean"] = math.nan
            entry["n"] = int(y.size)
            out[group][name] = entry
    return out


# ------------------------------------------------------------------------------------- samples table
_CSV_PREFIX = {"tracking_rmse": "rmse", "tracking_max_after_transient": "max_after_transient",
               "control_energy": "energy", "state_max_abs": "state_max", "constraint_max": "constraint_max"}


def samples_table(samples: Samples, metrics: Mapping[str, Any]) -> tuple[list[str], list[np.ndarray]]:
    """Columns of the per-sample table: the sampled inputs, then every metric.

    Parameters
    ----------
    samples : Samples
        The samples that were run (``param:<name>``, ``gain:<name>`` columns).
    metrics : mapping
        Their metrics, in sample order (``rmse:``, ``max_after_transient:``, ``energy:``,
        ``state_max:``, ``constraint_max:`` columns and ``finite`` as 1/0).

    Returns
    -------
    (names, columns)
        Column names and arrays of length ``samples.n``.
    """
    names: list[str] = []
    cols: list[np.ndarray] = []
    for prefix, src in (("param", samples.params), ("gain", samples.gains)):
        for k, v in src.items():
            names.append(f"{prefix}:{k}")
            cols.append(np.asarray(v, dtype=float))
    for group in ("tracking_rmse", "tracking_max_after_transient", "constraint_max", "control_energy",
                  "state_max_abs"):
        for k, v in metrics.get(group, {}).items():
            names.append(f"{_CSV_PREFIX[group]}:{k}")
            cols.append(np.asarray(v, dtype=float))
    names.append("finite")
    cols.append(np.asarray(metrics["finite"], dtype=float))
    return names, cols


def write_samples_csv(path: str | Path, samples: Samples, metrics: Mapping[str, Any]) -> None:
    """Write :func:`samples_table` as CSV with a ``sample`` index column (atomically).

    Parameters
    ----------
    path : str or Path
        Output file.
    samples : Samples
        The samples that were run.
    metrics : mapping
        Their metrics, in sample order.
    """
    from idkit.simulation.runner import write_csv

    names, cols = samples_table(samples, metrics)
    write_csv(path, ["sample", *names], [np.arange(samples.n), *cols])


# ---------------------------------------------------------------------------------- varied design keys
@dataclass(frozen=True)
class VarySpec:
    """A design value drawn per sample: ``table.key=uniform:LO:HI`` or ``table.key=normal:MU:SD``.

    Attributes
    ----------
    key : str
        Dotted design key (e.g. ``plant.theta1``, ``gains.k1``).
    kind : str
        ``"uniform"`` or ``"normal"``.
    a, b : float
        ``LO, HI`` (uniform) or ``MU, SD`` (normal).
    """

    key: str
    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws from ``rng``."""
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, n)
        return rng.normal(self.a, self.b, n)

    def probe_values(self) -> tuple[float, float]:
        """Two distinct values inside the distribution's bulk (to find where the key goes)."""
        if self.kind == "uniform":
            return (0.75 * self.a + 0.25 * self.b, 0.25 * self.a + 0.75 * self.b)
        return (self.a - 0.5 * self.b, self.a + 0.5 * self.b)


def parse_vary(item: str, *, option: str = "--vary") -> VarySpec:
    """Parse ``table.key=uniform:LO:HI`` or ``table.key=normal:MU:SD``.

    Parameters
    ----------
    item : str
        The option's value.
    option : str
        Option name for error messages.

    Raises
    ------
    DesignError
        Malformed item, non-finite numbers, ``LO >= HI`` or ``SD <= 0``.
    """
    key, eq, dist = item.partition("=")
    key = key.strip()
    if not eq or not key or "." not in key:
        raise DesignError(f"{option} {item!r}: expected table.key=uniform:LO:HI or table.key=normal:MU:SD")
    dist = dist.strip()
    what = f"{option} value {dist!r}"  # the key is named once, by the error's key part
    parts = dist.split(":")
    if len(parts) != 3 or parts[0] not in ("uniform", "normal"):
        raise DesignError(f"{what}: expected uniform:LO:HI or normal:MU:SD", key=key)
    try:
        a, b = float(parts[1]), float(parts[2])
    except ValueError:
        raise DesignError(f"{what}: {parts[1]!r} and {parts[2]!r} must be numbers", key=key) from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise DesignError(f"{what}: the numbers must be finite", key=key)
    if parts[0] == "uniform" and not a < b:
        raise DesignError(f"{what}: needs LO < HI", key=key)
    if parts[0] == "normal" and not b > 0:
        raise DesignError(f"{what}: needs SD > 0", key=key)
    return VarySpec(key, parts[0], a, b)


def resolve_vary(spec: RunSpec, vary: Sequence[VarySpec]) -> dict[str, str]:
    """Which plant parameter or gain of the compiled closed loop each varied design key sets.

    Each key is probed: the run is built with two values of the key, and the key is accepted
    only when the closed loop's structure (its compiled form) and initial state stay the same
    and exactly one entry of the parameter vector changes, to the value set (so a sampled value
    is passed to the loop as it is).

    Parameters
    ----------
    spec : RunSpec
        The closed loop.
    vary : sequence of VarySpec
        The varied keys.

    Returns
    -------
    dict
        ``design key -> parameter or gain name``.

    Raises
    ------
    DesignError
        A key that changes the structure (e.g. a delay, the step, a reference frequency), the
        initial state, several parameters or a parameter through a formula; two keys that set
        the same parameter.
    """
    from idkit.design import apply_overrides
    from idkit.simulation.closedloop import assemble
    from idkit.simulation.driver import structural_key
    from idkit.simulation.runner import initial_state, parameter_vector

    def probe(key: str | None, value: float = 0.0) -> tuple[np.ndarray, np.ndarray, str, list[str]]:
        data = dict(spec.design_data) if key is None else apply_overrides(dict(spec.design_data),
                                                                          [f"{key}={value!r}"], file=spec.file)
        run = replace(spec, design_data=data).build()
        names = list(run.plant.parameters.names) + list(run.controller.gains.names)
        return (parameter_vector(run), initial_state(run), structural_key(assemble(run), run.dt, record=False),
                names)

    P0, z0, key0, names = probe(None)
    out: dict[str, str] = {}
    for v in vary:
        a, b = v.probe_values()
        Pa, za, ka, _ = probe(v.key, a)
        Pb, zb, kb, _ = probe(v.key, b)
        if ka != key0 or kb != key0:
            raise DesignError("changes the structure of the closed loop, not only a parameter value (sample plant "
                              "parameters or gains)", file=spec.file, key=v.key)
        if not (np.array_equal(za, z0) and np.array_equal(zb, z0)):
            raise DesignError("sets an initial state; initial states are not sampled", file=spec.file, key=v.key)
        idx = np.flatnonzero(Pa != Pb)
        if len(idx) != 1 or Pa[idx[0]] != a or Pb[idx[0]] != b:
            raise DesignError("does not set exactly one plant parameter or gain to its value", file=spec.file,
                              key=v.key)
        name = names[idx[0]]
        if names.count(name) != 1:
            raise DesignError(f"sets {name!r}, which names both a plant parameter and a gain", file=spec.file,
                              key=v.key)
        if name in out.values():
            raise DesignError(f"sets {name!r}, like another varied key", file=spec.file, key=v.key)
        out[v.key] = name
    return out


def draw_varied(n: int, seed: int, spec: RunSpec, vary: Sequence[VarySpec],
                gain_box: Mapping[str, Sequence[float]] | None = None) -> tuple[Samples, dict[str, str]]:
    """Draw ``n`` samples of the varied design keys and of a certified gain box.

    Parameters
    ----------
    n : int
        Number of samples.
    seed : int
        Seed of :func:`numpy.random.default_rng`; the keys are drawn in sorted order, then the
        box's gains in sorted order, so a seed gives the same samples whatever the order of
        the options.
    spec : RunSpec
        The closed loop (see :func:`resolve_vary`).
    vary : sequence of VarySpec
        Varied design keys.
    gain_box : mapping, optional
        ``gain -> (lo, hi)`` (a certificate's ``gain_set.box``): uniform in the box.

    Returns
    -------
    (Samples, dict)
        The samples (plant parameters in ``params``, gains in ``gains``) and the map
        ``design key -> parameter or gain``.

    Raises
    ------
    DesignError
        ``n < 1``, a key given twice, a key that :func:`resolve_vary` refuses, a box gain the
        closed loop does not have or one that is also varied, or a bad box side.
    """
    if n < 1:
        raise DesignError(f"number of samples must be positive, got {n}")
    check_seed(seed)
    keys = [v.key for v in vary]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise DesignError("varied twice", file=spec.file, key=dup[0])
    mapping = resolve_vary(spec, vary)
    run = spec.build()
    pnames, gnames = set(run.plant.parameters.names), set(run.controller.gains.names)
    rng = np.random.default_rng(seed)
    params: dict[str, np.ndarray] = {}
    gains: dict[str, np.ndarray] = {}
    for v in sorted(vary, key=lambda s: s.key):
        name = mapping[v.key]
        (params if name in pnames else gains)[name] = v.draw(rng, n)
    for g in sorted(gain_box or {}):
        if g not in gnames and g not in pnames:
            raise DesignError(f"gain {g!r} of the certificate's box is not a gain of {run.controller.name}")
        if g in params or g in gains:
            raise DesignError(f"gain {g!r} is both varied and sampled from the certificate's box")
        lo, hi = (float(x) for x in gain_box[g])  # type: ignore[index]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise DesignError(f"gain box side of {g} must be finite with lo <= hi, got [{lo}, {hi}]")
        (gains if g in gnames else params)[g] = rng.uniform(lo, hi, n)
    return Samples(n, params, gains, seed, 0), mapping
