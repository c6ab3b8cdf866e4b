"""Benchmark of ``idkit tune`` (issue 18).

1. sun2018 (002), robust: k1, k2 free in [0.5, 20], the other gains the paper's; 16 parameter
   samples (the nominal point and 15 uniform draws in theta1 [0.05, 0.15], theta2 [0.1, 0.3],
   d_amp [0.1, 0.3]: the plant has 3 parameters, 8 corners, so 16 samples are drawn rather than
   cornered), worst case, CMA-ES, ``max_evaluations`` candidates.  Target: <= 60 s on 2 cores.
   Baseline measured in the same run: the same candidates x samples as separate
   ``simulate_run`` calls (one closed loop per call, as a loop around ``idkit simulate`` would run
   them), timed on the first 40 and scaled to the count (the ratio is per simulation).
   The tune wall time includes the certification of every candidate (Theorem 1's conditions
   need max |alpha1| from a simulation at the candidate) and the final certificate.
2. Smooth loop (the two-copy linear plant of tests/tune_lqr_scenario.py, ise + effort,
   nominal): simulations until the best objective is within 1e-6 (relative) of CMA-ES's final
   objective, gradient (SLSQP on exact sensitivities; one sensitivity evaluation counted as one
   simulation, as it is one pass of the extended step) vs CMA-ES.  Target: >= 5x fewer.

Run: ``.venv/bin/python benchmarks/bench_tune.py [--evals N]``.  The machine is shared: CPU times
are printed beside the wall times.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUN_TABLE = """
[tune]
robustness = "samples:15"
risk = "worst"
seed = 1
max_evaluations = {evals}
budget = 600
[tune.gains]
k1 = [0.5, 20.0]
k2 = [0.5, 20.0]
[tune.objective]
ise = {{ e = 1.0 }}
effort = {{ u = 1e-4 }}
[tune.uncertainty]
theta1 = [0.05, 0.15]
theta2 = [0.1, 0.3]
d_amp = [0.1, 0.3]
"""


def sun_robust(tmp: Path, evals: int) -> None:
    """Part 1: wall time of a robust sun2018 tuning and the one-run-per-call baseline."""
    import idkit
    from idkit.simulation.runner import simulate_run
    from idkit.tuning.measure import worst_sample

    design = tmp / "sun2018_tune.toml"
    paper = (ROOT / "design" / "sun2018_blf.toml").read_text().split("\n[tune]\n")[0]  # the bench's own [tune]
    design.write_text(paper + SUN_TABLE.format(evals=evals))
    c0, t0 = time.process_time(), time.perf_counter()
    res = idkit.tune(design, plots=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n_sims = res.record.history[-1]["simulations"]
    # baseline: the same candidates and samples, one simulate_run per (candidate, sample)
    run = dataclasses.replace(res.prep.run, gains={**res.prep.run.gains, **res.gains})
    base = [worst_sample(run, res.prep.samples, i % res.prep.samples.n) for i in range(40)]
    simulate_run(base[0])  # compiled once, not timed
    tb, cb = time.perf_counter(), time.process_time()
    for r in base:
        simulate_run(r)
    per, per_cpu = (time.perf_counter() - tb) / len(base), (time.process_time() - cb) / len(base)
    print(f"sun2018 robust, 2 gains, {res.prep.samples.n} samples ({res.prep.samples.source}):")
    print(f"  tune: {wall:.1f} s wall ({cpu:.1f} s CPU), {res.record.evaluations} candidates, {n_sims} simulations "
          f"in the search, status {res.status}; {res.verdict()}")
    print(f"  baseline: one simulate_run per simulation {per * 1e3:.1f} ms ({per_cpu * 1e3:.1f} ms CPU) -> "
          f"{per * n_sims:.1f} s ({per_cpu * n_sims:.1f} s CPU) for the search's {n_sims} simulations; tune / baseline "
          f"= {wall / (per * n_sims):.2f} wall, {cpu / (per_cpu * n_sims):.2f} CPU (target: tune <= 60 s wall)")


def to_reach(history: list[dict], target: float) -> int | None:
    """Simulations until the best feasible objective is within 1e-6 of ``target``."""
    for h in history:
        if h["best_objective"] is not None and h["best_objective"] <= target * (1 + 1e-6):
            return int(h["simulations"])
    return None


def smooth(tmp: Path) -> None:
    """Part 2: gradient vs CMA-ES, simulations to the CMA-ES objective."""
    import idkit

    sys.path.insert(0, str(ROOT / "tests"))
    from tune_lqr_scenario import DESIGN_TEMPLATE

    design = tmp / "smooth.toml"
    design.write_text(DESIGN_TEMPLATE.format(scenario=ROOT / "tests" / "tune_lqr_scenario.py",
                                             head="t_final = 12.0\ndt = 1e-3", seed=3, evals=400, budget=600))
    out = {}
    for m in ("cmaes", "gradient"):
        t0 = time.perf_counter()
        r = idkit.tune(design, method=m, plots=False)
        out[m] = (r, time.perf_counter() - t0)
    target = out["cmaes"][0].record.best_objective
    n_c, n_g = to_reach(out["cmaes"][0].record.history, target), to_reach(out["gradient"][0].record.history, target)
    print("smooth loop (two-copy linear plant, ise + effort, nominal):")
    for m, (r, w) in out.items():
        print(f"  {m:8s}: best {r.record.best_objective:.10g}, {r.record.history[-1]['simulations']} simulations, "
              f"{w:.1f} s wall, gains {r.gains}")
    if n_c and n_g:
        print(f"  simulations to reach CMA-ES's objective {target:.10g}: CMA-ES {n_c}, gradient {n_g}: "
              f"{n_c / n_g:.1f}x fewer (target >= 5x)")
    else:
        print(f"  gradient did not reach CMA-ES's objective {target:.10g} (best {out['gradient'][0].record.best_objective})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--evals", type=int, default=120, help="candidates of the sun2018 search (default 120)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        sun_robust(Path(d), args.evals)
        smooth(Path(d))


if __name__ == "__main__":
    main()
