"""Benchmark of the Monte Carlo layer on the sun2018 scenario (002, Section 4), against the C floor.

1,000 closed-loop samples of 20 s at 1 ms (theta1, theta2 normal around the design values with
10 % standard deviations; k1, k2 uniform in [1.5, 2.5]), run by
:func:`idkit.simulation.montecarlo.run_local`: one compiled call per chunk (10 chunks), OpenMP
threads over the samples inside C, one history buffer per thread.  The floor is the plain-C
transcription of the same scheme (``baselines/sun2018_rk4.c``, compiled here with ``cc -O2``):
``t_C x samples / cores``, ``t_C`` its best whole run in this process.  Target: at most 1.5x.
The same samples also run on 2 spawned processes x 1 thread and (``--dask``) on a Dask
LocalCluster of 2 worker processes; their results must be identical.

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--samples N] [--dask]``.
The machine is shared: the CPU time of this process is printed beside the wall time.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "baselines"))

import cbaseline  # noqa: E402

from idkit.simulation.montecarlo import (ParameterDistribution, RunSpec, draw_samples, run_dask,  # noqa: E402
                                         run_local, summarize)


def same(a: dict, b: dict) -> bool:
    """Whether two Monte Carlo metric dicts hold identical numbers."""
    return all(np.array_equal(a[g][k], b[g][k]) for g in ("tracking_rmse", "constraint_max", "state_max_abs")
               for k in a[g])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--dask", action="store_true", help="also run the Dask path (LocalCluster, 2 processes)")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    spec = RunSpec.from_file("design/sun2018_blf.toml")
    run = spec.build()
    steps = int(round(run.t_final / run.dt))
    dist = ParameterDistribution(("theta1", "theta2"), np.array([0.1, 0.2]), np.diag([0.01**2, 0.02**2]), "std")
    samples = draw_samples(args.samples, 2018, dist, {"k1": (1.5, 2.5), "k2": (1.5, 2.5)})
    warm = run_local(spec, draw_samples(2, 0, dist), progress=False)  # compile once (cached)
    with tempfile.TemporaryDirectory() as tmp:
        lib = cbaseline.compile_c(Path(tmp))
        ts, cs = [], []
        for _ in range(7):
            t0, c0 = time.perf_counter(), time.process_time()
            cbaseline.run_c(lib, steps, run.dt)
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
    t_c, cpu_c = min(ts), float(np.median(cs))
    floor = t_c * args.samples / cores
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_local(run, samples, threads=cores)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = summarize(res, tracking_bounds={"e": 0.5})
    print(f"sun2018: {args.samples} closed-loop samples, {run.t_final:g} s at {run.dt:g} s ({steps} RK4 steps each); "
          f"cores: {cores}")
    print(f"  compile (first call, cached afterwards): {warm.metrics['compile_s']:.2f} s")
    print(f"  plain-C transcription, one whole run:    {t_c * 1e3:.2f} ms -> floor t_C x {args.samples} / {cores} = "
          f"{floor:.2f} s")
    print(f"  local, {res.chunks} chunks x {cores} threads:   {wall:.2f} s  ({args.samples / wall:.1f} runs/s, "
          f"{args.samples * steps / wall / 1e6:.2f} M steps/s): {wall / floor:.2f} x the floor "
          f"(target <= 1.5 x: {'met' if wall / floor <= 1.5 else 'MISSED'})")
    print(f"  CPU time of this process: {cpu:.2f} s = {cpu / args.samples * 1e3:.2f} ms per sample; C: "
          f"{cpu_c * 1e3:.2f} ms CPU per run (median of 7): {cpu / (args.samples * cpu_c):.2f} x in CPU time "
          f"(the load-independent ratio; wall ~ CPU / {cores} when the cores are free)")
    print(f"  finite {s['finite']:.1%}; x1 <= 1.5 met {s['constraints']['x1']['fraction_met']:.1%}; "
          f"x2 <= 1.5 met {s['constraints']['x2']['fraction_met']:.1%}; "
          f"max|e| after 5 s <= 0.5 met {s['tracking']['e']['fraction_met']:.1%}")
    t0 = time.perf_counter()
    res2 = run_local(spec, samples, processes=2, threads=1, progress=False)
    wall2 = time.perf_counter() - t0
    print(f"  local, 2 processes x 1 thread:          {wall2:.2f} s incl. process start "
          f"({args.samples / wall2:.1f} runs/s); identical results: {same(res2.metrics, res.metrics)}")
    if args.dask:
        t0 = time.perf_counter()
        dk = run_dask(spec, samples, n_workers=2, progress=False)
        wd = time.perf_counter() - t0
        print(f"  dask LocalCluster (2 processes):       {wd:.2f} s incl. cluster start; identical results: "
              f"{same(dk.metrics, res.metrics)}")


if __name__ == "__main__":
    main()
