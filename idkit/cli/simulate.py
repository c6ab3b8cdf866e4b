"""``idkit simulate DESIGN.toml --out DIR [--set table.key=value ...] [--gains cert.json]``.

Writes ``DIR/metrics.json`` (one entry per controller run), ``DIR/trajectory.csv``
(the first run, the paper's controller) and ``DIR/trajectory_<label>.csv`` for
every run, and PNG plots.  With ``--gains cert.json`` the paper's controller is
also run at every corner of the certificate's verified gain box.  ``DIR`` is
built beside its final place and renamed into it: an existing non-empty
``DIR`` is refused unless ``--force`` (which replaces it whole), and every run
is sized first against ``--max-memory`` (exit code 4 when over).
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from idkit.errors import DataError
from idkit.jsonio import staged_directory, write_json_atomic

__all__ = ["main", "box_corner_runs"]


def _outputs(result: Any) -> dict[str, np.ndarray]:
    return {n: result.outputs[:, i] for i, n in enumerate(result.output_names)}


def box_corner_runs(run: Any, cert_path: str) -> list[Any]:
    """Runs of ``run``'s controller at the corners of a certificate's gain box."""
    from idkit.jsonio import read_json

    cert = read_json(cert_path, what="certificate")
    try:
        box = cert["gain_set"]["box"]
    except (KeyError, TypeError) as exc:
        raise DataError(f"not a certificate with gain_set.box ({exc})", file=cert_path) from None
    if not box:
        return []
    if not isinstance(box, dict):
        raise DataError("gain_set.box is not a table of gain intervals", file=cert_path, column="gain_set.box")
    for n, iv in box.items():
        if not (isinstance(iv, list) and len(iv) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                              and math.isfinite(v) for v in iv) and iv[0] <= iv[1]):
            raise DataError("needs [lo, hi] with finite numbers lo <= hi", file=cert_path, column=f"gain_set.box.{n}")
    names = sorted(box)
    if len(names) > 12:
        raise DataError(f"gain box has {len(names)} gains: 2^{len(names)} corners is too many to run (at most 12)",
                        file=cert_path, column="gain_set.box")
    unknown = [n for n in names if n not in run.controller.gains and n not in run.plant.parameters]
    if unknown:
        raise DataError(f"gain {unknown[0]!r} is not a gain of {run.controller.name}", file=cert_path)
    out = []
    for i, corner in enumerate(itertools.product(*[box[n] for n in names])):
        g = dict(run.gains)
        g.update({n: float(v) for n, v in zip(names, corner)})
        out.append(replace(run, label=f"{run.label}_corner{i}", gains=g))
    return out


def main(argv: list[str]) -> int:
    """Run the command; returns the exit code."""
    ap = argparse.ArgumentParser(prog="idkit simulate", description=__doc__.splitlines()[0])
    ap.add_argument("design", help="design file (TOML)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE", help="override a design value")
    ap.add_argument("--gains", metavar="CERT.JSON", help="also run at the corners of a certified gain box")
    ap.add_argument("--params", metavar="RESULT.JSON", help="take the plant's parameters from an identification")
    ap.add_argument("--param-corners", action="store_true",
                    help="with --params: also run at every corner of the identified 95 %% intervals")
    ap.add_argument("--no-compile", action="store_true", help="run in CasADi's virtual machine")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--force", action="store_true", help="replace an existing non-empty --out folder whole")
    ap.add_argument("--max-memory", default=None, metavar="SIZE",
                    help="refuse runs estimated above SIZE (4G, 500M; default half the RAM)")
    args = ap.parse_args(argv)

    from idkit.jsonio import check_output_dir
    from idkit.scenario import load_design
    from idkit.simulation.budget import check_budget, estimate_run, parse_size
    from idkit.simulation.runner import simulate_run

    budget = parse_size(args.max_memory) if args.max_memory is not None else None
    check_output_dir(args.out, force=args.force)  # before any work
    from idkit.api import design_sets, identified_runs

    mod, design = load_design(args.design, design_sets(args.design, args.set, args.params))
    runs = identified_runs(mod, list(mod.runs(design)), args.params, corners=args.param_corners)
    if args.gains:
        runs += box_corner_runs(runs[0], args.gains)
    for run in runs:  # sized before the first one runs
        check_budget(estimate_run(run), budget, what=f"run {run.label}")
    results = []
    for run in runs:
        res = simulate_run(run, compile=False if args.no_compile else None)
        results.append((run, res))
        m = res.metrics
        errs = ", ".join(f"{k} rmse {v:.4g}" for k, v in m["tracking_rmse"].items() if v is not None)
        if not m["finite"]:
            errs = f"DIVERGED at t = {m['diverged_at_s']:.4g} s"
        broken = [v["name"] for v in m["invariants"] if not v["holds"]]
        if broken:
            errs += f"; NUMERICALLY UNRELIABLE: the trajectory breaks {', '.join(broken)} (reduce dt)"
        viol = [c["name"] for c in m["constraints"] if c["violated"]]
        print(f"{run.label:>14}: {errs}; constraints violated: {viol or 'none'}; {m['wall_s']:.2f} s")
    out = Path(args.out)
    with staged_directory(out, ".idkit-sim-", force=args.force) as tmp:
        metrics = {"design": os.path.abspath(args.design), "scenario": mod.NAME, "overrides": args.set,
                   "runs": {run.label: res.metrics for run, res in results}}
        write_json_atomic(tmp / "metrics.json", metrics, indent=2)
        for run, res in results:
            res.to_csv(tmp / f"trajectory_{run.label}.csv")
        # the first run's table is formatted once; trajectory.csv is a byte copy of it
        shutil.copyfile(tmp / f"trajectory_{results[0][0].label}.csv", tmp / "trajectory.csv")
        if not args.no_plots:
            from idkit.reporting.plots import plot_runs

            main_runs = [(r, s) for r, s in results if "_corner" not in r.label]
            limits = {c["name"]: c["limit"] for c in main_runs[0][1].metrics["constraints"]}
            refs = [n for n, _ in results[0][0].controller.reference_names]
            plot_runs([s for _, s in main_runs], {r.label: _outputs(s) for r, s in main_runs}, refs, limits, tmp)
    print(f"wrote {out}/metrics.json, {out}/trajectory.csv and plots")
    return 0
