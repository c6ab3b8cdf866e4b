"""Benchmark of the Monte Carlo layer on the sun2018 scenario (002, Section 4).

1,000 closed-loop samples of 20 s at 1 ms (theta1, theta2 normal around the design values with
10 % standard deviations; k1, k2 uniform in [1.5, 2.5]), run by :func:`idkit.simulation.montecarlo.run_local`
(one compiled closed loop mapped over the samples, 10 chunks, 2 threads).  Target: <= 30 s on the
2-core machine.  The compile time (once, cached) is reported separately.  With ``--dask`` the same
samples also run on a LocalCluster of 2 worker processes and the results are checked equal.

Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--samples N] [--dask]``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from idkit.simulation.montecarlo import ParameterDistribution, RunSpec, draw_samples, run_dask, run_local, summarize


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--dask", action="store_true", help="also run the Dask path (LocalCluster, 2 processes)")
    args = ap.parse_args()
    spec = RunSpec.from_file("design/sun2018_blf.toml")
    run = spec.build()
    dist = ParameterDistribution(("theta1", "theta2"), np.array([0.1, 0.2]), np.diag([0.01**2, 0.02**2]), "std")
    samples = draw_samples(args.samples, 2018, dist, {"k1": (1.5, 2.5), "k2": (1.5, 2.5)})
    warm = run_local(spec, draw_samples(2, 0, dist), progress=False)  # compile once (cached)
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_local(run, samples, threads=2)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = summarize(res, tracking_bounds={"e": 0.5})
    steps = int(round(run.t_final / run.dt))
    print(f"sun2018: {args.samples} closed-loop samples, {run.t_final:g} s at {run.dt:g} s ({steps} RK4 steps each)")
    print(f"  compile (first call, cached afterwards): {warm.metrics['compile_s']:.2f} s")
    print(f"  local, {res.chunks} chunks x 2 threads:   {wall:.2f} s  ({args.samples / wall:.1f} runs/s, "
          f"{args.samples * steps / wall / 1e6:.2f} M steps/s)   target <= 30 s: {'met' if wall <= 30 else 'MISSED'}")
    print(f"  CPU time of this process: {cpu:.2f} s (wall ~ CPU / 2 when both cores are free; a larger wall "
          f"means the cores were shared)")
    print(f"  finite {s['finite']:.1%}; x1 <= 1.5 met {s['constraints']['x1']['fraction_met']:.1%}; "
          f"x2 <= 1.5 met {s['constraints']['x2']['fraction_met']:.1%}; "
          f"max|e| after 5 s <= 0.5 met {s['tracking']['e']['fraction_met']:.1%}")
    t0, c0 = time.perf_counter(), time.process_time()
    res2 = run_local(spec, samples, processes=2, threads=1)
    wall2 = time.perf_counter() - t0
    same2 = all(np.array_equal(res2.metrics["tracking_rmse"][k], v) for k, v in res.metrics["tracking_rmse"].items())
    print(f"  local, 2 processes x 1 thread:          {wall2:.2f} s  ({args.samples / wall2:.1f} runs/s)   "
          f"target <= 30 s: {'met' if wall2 <= 30 else 'MISSED'}; identical results: {same2}")
    if args.dask:
        t0 = time.perf_counter()
        dk = run_dask(spec, samples, n_workers=2)
        wd = time.perf_counter() - t0
        same = all(np.array_equal(dk.metrics["tracking_rmse"][k], v) for k, v in res.metrics["tracking_rmse"].items())
        print(f"  dask LocalCluster (2 processes):       {wd:.2f} s incl. cluster start; identical results: {same}")


if __name__ == "__main__":
    main()
