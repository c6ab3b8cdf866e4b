"""Benchmark of the closed-loop simulator against two baselines of the same scheme, in one run.

1. sun2018 (002, Section 4), 20 s at 1 ms, whole-run wall time against whole-run wall time:

   * ``simulate_run`` (``wall_s``: assembling the closed loop, the cached setup, the compiled
     driver call, the result object);
   * a plain-C transcription of the same scheme (``baselines/sun2018_rk4.c``, compiled here with
     ``cc -O2``; the call includes allocating its record buffer);
   * a plain-Python loop of the same scheme (``baselines/sun2018_rk4.py``: floats, ``math``,
     lists, no CasADi).

   All three record the trajectory and accumulate the metrics; their states must agree.
   Targets: ``simulate_run`` at most 1.5x the C transcription and at least 25x faster than
   the Python loop.
2. 1,000 gain samples (k1, k2 ~ U[1, 3]) with ``simulate_samples`` (one compiled call, OpenMP
   over the samples) against the C floor ``t_C x 1000 / cores``.  Target: at most 1.5x.
3. Per-step cost of the first run (the paper's controller) of every design file in design/,
   horizon capped at ``--max-steps`` steps: the cold first run (a fresh interpreter with an
   empty temporary ``IDKIT_CACHE``: nothing cached in memory or on disk, no shared cache
   touched) and its compile time, then the fastest of 3 warm whole runs, its cost per step and
   the compiled call's share (``integration_s``) of that same call.

Run: ``.venv/bin/python benchmarks/bench_simulate.py [--samples N] [--max-steps N]``.
The machine is shared: figures are noisy, ratios are measured in the same run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "baselines"))

import cbaseline  # noqa: E402
import sun2018_rk4  # noqa: E402


def timed(fn, repeat: int) -> tuple[float, float, object]:
    """Smallest wall time of ``repeat`` calls, the median CPU time, and the result of the fastest call.

    The result comes from the same call as the wall time, so figures read from it (``wall_s``,
    ``integration_s``) belong to the same sample as the time printed beside them.
    """
    best_t, best_out = math.inf, None
    cs = []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        t = time.perf_counter() - t0
        cs.append(time.process_time() - c0)
        if t < best_t:
            best_t, best_out = t, out
    return best_t, float(np.median(cs)), best_out


_COLD = """
import json, sys, time
from dataclasses import replace
from idkit.scenario import load_design
from idkit.simulation.runner import simulate_run
mod, design = load_design(sys.argv[1])
r = mod.runs(design)[0]
steps = int(sys.argv[2])
r = replace(r, t_final=steps * r.dt, transient=min(r.transient, 0.5 * steps * r.dt))
t0 = time.perf_counter()
res = simulate_run(r)
print(json.dumps({"compile_s": res.metrics["compile_s"], "first_s": time.perf_counter() - t0}))
"""


def cold_first_run(path: Path, steps: int) -> dict[str, float]:
    """First run of a design in a fresh interpreter with an empty disk cache (truly cold).

    Parameters
    ----------
    path : Path
        Design file.
    steps : int
        Horizon in steps.
    """
    with tempfile.TemporaryDirectory(prefix="idkit-cold-") as cache:
        env = {**os.environ, "IDKIT_CACHE": cache}
        out = subprocess.run([sys.executable, "-c", _COLD, str(path), str(steps)], env=env, check=True,
                             capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--max-steps", type=int, default=100_000, help="horizon cap of the per-design table")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="idkit-bench-")
    os.environ["IDKIT_CACHE"] = str(Path(tmp.name) / "cache")  # cold compiles, no shared cache touched
    cores = os.cpu_count() or 1

    from idkit.scenario import load_design
    from idkit.simulation.runner import simulate_run, simulate_samples

    mod, design = load_design("design/sun2018_blf.toml")
    run = mod.runs(design)[0]
    n = int(round(run.t_final / run.dt))
    first = simulate_run(run)  # cold: builds and compiles the driver
    t_id, c_id, res = timed(lambda: simulate_run(run), args.repeat)
    integ = res.metrics["integration_s"]  # of the fastest call, the one t_id is
    lib = cbaseline.compile_c(Path(tmp.name))
    t_c, c_c, (rec_c, met_c) = timed(lambda: cbaseline.run_c(lib, n, run.dt), args.repeat)
    t_py, c_py, (rows_py, met_py) = timed(
        lambda: sun2018_rk4.run(n, run.dt, cbaseline.SUN2018_PAR, cbaseline.SUN2018_Z0), 2)
    vm = simulate_run(run, compile=False).metrics["wall_s"]
    d_c = float(np.max(np.abs(rec_c[:, :3] - res.states)))
    d_py = float(np.max(np.abs(np.array(rows_py)[:, :3] - res.states)))
    print(f"sun2018, 20 s at 1 ms ({n} steps), best of {args.repeat}; cores: {cores}")
    print(f"  simulate_run, first call (driver compiled, -O2): {first.metrics['wall_s']:8.3f} s "
          f"(compile {first.metrics['compile_s']:.2f} s; cached on disk and in memory afterwards)")
    print(f"  simulate_run, whole run (wall_s):       {t_id * 1e3:8.2f} ms  (its compiled call {integ * 1e3:.2f} ms)")
    print(f"  plain-C transcription (cc -O2), whole:  {t_c * 1e3:8.2f} ms")
    print(f"  plain-Python loop (floats, math):       {t_py * 1e3:8.1f} ms")
    print(f"  CasADi VM block runner (no compiler):   {vm * 1e3:8.1f} ms")
    r_c, r_py = t_id / t_c, t_py / t_id
    print(f"  idkit / C:       {r_c:6.2f} x wall, {c_id / c_c:.2f} x CPU (median)   "
          f"(target <= 1.5 x: {'met' if r_c <= 1.5 else 'MISSED'})")
    print(f"  Python / idkit:  {r_py:6.1f} x wall, {c_py / c_id:.1f} x CPU (median)   "
          f"(target >= 25 x: {'met' if r_py >= 25 else 'MISSED'})")
    print(f"  max |state difference|: vs C {d_c:.1e}, vs Python {d_py:.1e}; "
          f"sum e^2: idkit {res.metrics['tracking_rmse']['e'] ** 2 * n:.12g}, C {met_c[0]:.12g}, "
          f"Python {met_py['sse']:.12g}")

    rng = np.random.default_rng(0)
    ns = args.samples
    k1, k2 = rng.uniform(1, 3, ns), rng.uniform(1, 3, ns)
    simulate_samples(run, gains={"k1": k1[:2], "k2": k2[:2]})  # compile the metrics-only driver
    t0, c0 = time.perf_counter(), time.process_time()
    mc = simulate_samples(run, gains={"k1": k1, "k2": k2}, threads=cores)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    floor = t_c * ns / cores
    print(f"{ns} gain samples (k1, k2 ~ U[1, 3]), one compiled call, {cores} threads: {wall:.2f} s "
          f"({ns / wall:.0f} runs/s); C floor t_C x {ns} / {cores} = {floor:.2f} s: {wall / floor:.2f} x "
          f"(target <= 1.5 x: {'met' if wall / floor <= 1.5 else 'MISSED'}); CPU {cpu:.2f} s = "
          f"{cpu / (ns * c_c):.2f} x {ns} C runs; "
          f"x2 <= 1.5 violated in {np.mean(mc['constraint_max']['x2'] > 1.5) * 100:.1f} % of samples")

    print(f"\nper-step cost, first run of every design file (horizon capped at {args.max_steps} steps); "
          f"'cold' = first call in a fresh interpreter with an empty IDKIT_CACHE (compile included), "
          f"the other columns from the fastest of 3 warm calls (same call for all three):")
    print(f"  {'design':32s} {'run':>10s} {'dt':>8s} {'steps':>8s} {'cold compile':>12s} {'cold 1st run':>12s} "
          f"{'warm run':>10s} {'us/step':>8s} {'call us/step':>12s}")
    for path in sorted(Path("design").glob("*.toml")):
        if path.name.startswith("pipeline"):
            continue
        mod, design = load_design(str(path))
        r = mod.runs(design)[0]
        steps = min(int(round(r.t_final / r.dt)), args.max_steps)
        r = replace(r, t_final=steps * r.dt, transient=min(r.transient, 0.5 * steps * r.dt))
        cold = cold_first_run(path, steps)
        simulate_run(r)  # warm this process's caches
        tw, _, warm = timed(lambda: simulate_run(r), 3)
        ic = warm.metrics["integration_s"]
        print(f"  {path.name:32s} {r.label:>10s} {r.dt:8.0e} {steps:8d} {cold['compile_s']:11.2f}s "
              f"{cold['first_s']:11.2f}s {tw * 1e3:8.1f}ms {tw / steps * 1e6:8.3f} {ic / steps * 1e6:12.3f}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
