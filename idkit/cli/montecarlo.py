"""``idkit montecarlo DESIGN.toml --samples N --seed S [--vary table.key=uniform:LO:HI | normal:MU:SD ...] [--gains cert.json] [--scheduler ADDR] --out DIR``.

Runs one closed loop of a design file (the first run, the paper's controller, or ``--run
LABEL``) over ``N`` samples: every ``--vary`` design key is drawn from its distribution (it must
set one plant parameter or gain of the compiled loop), and with ``--gains cert.json`` the gains
of the certificate's verified box are drawn uniformly in it.  The samples run in one compiled
call per chunk (OpenMP threads over the samples) on this machine, or as chunks on a Dask
cluster with ``--scheduler ADDR``; the numbers are the same.

Writes ``DIR/summary.json`` (``wall_s``, quantiles of every metric, pass rates of the
constraints and of the ``--bound``/``--rmse-bound`` tracking bounds) and ``DIR/samples.csv``
(each sample's inputs and metrics), with a progress bar on stderr.  The request is sized
first against ``--max-memory`` (exit code 4 when over); an unreachable ``--scheduler`` is a
one-line error after a short connection timeout.
"""
from __future__ import annotations

import argparse
import math
import os
import time
from typing import Any

__all__ = ["main", "parse_bounds", "failures", "ENVELOPE_SAMPLES"]


def parse_bounds(items: list[str], option: str) -> dict[str, float]:
    """``NAME=VALUE`` items as a dict of positive finite bounds.

    Parameters
    ----------
    items : list of str
        The option's values.
    option : str
        Option name for error messages.

    Raises
    ------
    DesignError
        A malformed item or a value that is not a positive finite number.
    """
    from idkit.errors import DesignError

    out: dict[str, float] = {}
    for item in items:
        name, eq, val = item.partition("=")
        try:
            v = float(val)
        except ValueError:
            v = math.nan
        if not eq or not name.strip() or not (math.isfinite(v) and v > 0):
            raise DesignError(f"{option} {item!r}: expected NAME=VALUE with a positive number")
        out[name.strip()] = v
    return out


def _add_units(doc: dict[str, Any], run: Any) -> None:
    """Put a ``unit`` beside each metric of ``summary.json`` (quantiles, constraints, bounds), when it is known."""
    from idkit.reporting.units import metric_units, run_units

    mu = metric_units(run)
    ru = run_units(run)  # plant-limit constraints are named after their signal
    mu["constraints"] = {**{n: ru[n] for n in (doc.get("constraints") or {}) if n in ru}, **mu.get("constraints", {})}
    group_units = {g: mu.get(g, {}) for g in ("tracking_rmse", "tracking_max_after_transient", "control_energy",
                                              "state_max_abs")}
    group_units["constraint_max"] = mu.get("constraints", {})
    for group, entries in (doc.get("quantiles") or {}).items():
        for name, entry in (entries or {}).items():
            unit = group_units.get(group, {}).get(name)
            if unit is not None and isinstance(entry, dict):
                entry["unit"] = unit
    for key, group in (("constraints", "constraint_max"), ("tracking_bounds", "tracking_max_after_transient"),
                       ("rmse_bounds", "tracking_rmse")):
        for name, entry in (doc.get(key) or {}).items():
            unit = group_units[group].get(name)
            if unit is not None and isinstance(entry, dict):
                entry["unit"] = unit
    doc["units"] = {"wall_s": "s", "compile_s": "s", "t_final": "s", "dt": "s"}


#: Samples re-simulated with their trajectories for mc_envelope.png (plus the worst of each constraint).
ENVELOPE_SAMPLES = 12


def _parser() -> Any:
    from idkit.cli.main import OneLineParser

    ap = OneLineParser(
        prog="idkit montecarlo", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run one closed loop of a design file over N sampled parameters and gains: DIR/summary.json\n"
                    "(quantiles of every metric with units, pass rates), DIR/samples.csv (one row per sample) and\n"
                    "PNG plots.  Exit code 1 when a sample diverges, violates a constraint or misses a --bound /\n"
                    "--rmse-bound (as idkit simulate), 0 only when every sample passes.",
        epilog="example:\n  idkit certify design/li2020_piezo_sf.toml --out li2020_sf.cert.json\n"
               "  idkit montecarlo design/li2020_piezo_sf.toml --samples 200 --seed 1 --out out/mc \\\n"
               "      --vary plant.D=uniform:0.1:0.2 --gains li2020_sf.cert.json")
    ap.add_argument("design", help="design file (TOML)")
    ap.add_argument("--samples", type=int, required=True, metavar="N", help="number of samples (required)")
    ap.add_argument("--seed", type=int, required=True, metavar="S", help="seed of the sample draws (required)")
    ap.add_argument("--vary", action="append", default=[], metavar="TABLE.KEY=uniform:LO:HI|normal:MU:SD",
                    help="draw a design value per sample (a plant parameter or gain); repeatable (default: none)")
    ap.add_argument("--gains", metavar="CERT.JSON",
                    help="draw the gains uniformly in a certificate's gain box (default: the design's gains)")
    ap.add_argument("--scheduler", metavar="ADDR",
                    help="run the chunks on a Dask cluster, tcp://host:port (default: this machine)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="override a design value; repeatable (default: the file's values)")
    ap.add_argument("--run", metavar="LABEL", help="the design's run to sample (default: the first)")
    ap.add_argument("--t-final", type=float, metavar="S", help="horizon of each sample [s] (default: the design's)")
    ap.add_argument("--bound", action="append", default=[], metavar="ERROR=VALUE",
                    help="tracking bound on max |error| after the transient, pass rate in summary.json "
                         "(default: none)")
    ap.add_argument("--rmse-bound", action="append", default=[], metavar="ERROR=VALUE",
                    help="bound on the RMSE of a tracking error, pass rate in summary.json (default: none)")
    ap.add_argument("--chunk", type=int, metavar="N", help="samples per compiled call (default: about N / 10)")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, metavar="N",
                    help="threads per call (default: all cores)")
    ap.add_argument("--no-compile", action="store_true", help="run in CasADi's virtual machine (default: compiled C)")
    ap.add_argument("--no-plots", action="store_true",
                    help="skip the PNG plots (default: mc_tracking, mc_constraints, mc_gains, mc_envelope)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (default: shown)")
    ap.add_argument("--force", action="store_true",
                    help="replace an existing non-empty --out folder whole (default: refused)")
    ap.add_argument("--max-memory", default=None, metavar="SIZE",
                    help="memory budget of the request (4G, 500M; default: half the RAM); exit code 4 when over")
    return ap


def _check_args(args: Any) -> None:
    from idkit.errors import DesignError
    from idkit.simulation.montecarlo import check_seed

    check_seed(args.seed, option="--seed")
    if args.samples < 1:
        raise DesignError(f"--samples must be at least 1, got {args.samples}")
    if args.chunk is not None and args.chunk < 1:
        raise DesignError(f"--chunk must be at least 1, got {args.chunk}")
    if args.threads < 1:
        raise DesignError(f"--threads must be at least 1, got {args.threads}")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise DesignError(f"--t-final {args.t_final}: must be a positive finite number of seconds")
    if args.scheduler is not None and not args.scheduler.strip():
        raise DesignError("--scheduler '': empty address (give tcp://host:port, or leave the option out to run "
                          "on this machine)")


def _gain_box(args: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The verified gain box of ``--gains`` (checked exactly as simulate --gains checks it), and its verdict record.

    The certificate's verdict line and deviations are printed here, before anything runs.
    """
    from idkit.cli.simulate import certificate_said, check_gains_certificate
    from idkit.errors import DataError
    from idkit.scenario import load_design

    # the design loaded as simulate loads it: the certificate must verify for this design and hold a verified
    # gain box (exit 2 otherwise), before anything runs
    mod, design = load_design(args.design, list(args.set))
    cert = check_gains_certificate(args.gains, mod, design)
    said, record = certificate_said(cert, args.gains)
    try:
        box = dict(cert["gain_set"]["box"] or {})
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"not a certificate with gain_set.box ({exc})", file=args.gains) from None
    for n, iv in box.items():
        if not (isinstance(iv, list) and len(iv) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in iv)
                and iv[0] <= iv[1]):
            raise DataError("needs [lo, hi] with finite numbers lo <= hi", file=args.gains,
                            key=f"gain_set.box.{n}")
    if not box:
        raise DataError("the certificate has no verified gain box to sample", file=args.gains, key="gain_set.box")
    print("\n".join(said))
    return box, record


def failures(summary: dict[str, Any]) -> list[str]:
    """What makes a Monte Carlo fail (exit code 1): diverged samples, unmet constraints and bounds.

    Parameters
    ----------
    summary : dict
        :func:`idkit.simulation.montecarlo.summarize` output.

    Returns
    -------
    list of str
        One phrase per failure (empty when every sample passes).
    """
    out = []
    n = summary["n"]
    if summary["finite"] < 1:
        out.append(f"{round((1 - summary['finite']) * n)} of {n} samples diverged")
    for key, what in (("constraints", "{k} <= {lim:g}"), ("tracking", "max|{k}| <= {lim:g}"),
                      ("rmse", "rmse {k} <= {lim:g}")):
        for k, v in summary[key].items():
            if v["fraction_met"] < 1:
                lim = v.get("limit", v.get("bound"))
                out.append(f"{round((1 - v['fraction_met']) * n)} of {n} samples miss "
                           + what.format(k=k, lim=lim))
    return out


def _envelope_indices(summary_metrics: dict[str, Any], n: int) -> list[int]:
    """The first samples drawn (a random subset) and the worst sample of each constraint."""
    import numpy as np

    idx = list(range(min(n, ENVELOPE_SAMPLES)))
    for x in summary_metrics.get("constraint_max", {}).values():
        y = np.where(np.isfinite(x), x, -np.inf)
        if y.size and np.isfinite(y).any():
            idx.append(int(np.argmax(y)))
    return sorted(set(idx))


def _plots(tmp: Any, run: Any, samples: Any, res: Any, summ: dict[str, Any], box: dict[str, Any],
           compile_opt: bool | None) -> None:
    """The pipeline's histograms and gain scatter, and the envelope of re-simulated samples."""
    from idkit.reporting.mc_envelope import plot_mc_envelope
    from idkit.reporting.report import figures
    from idkit.simulation.runner import simulate_run

    figures(tmp, mc_metrics=res.metrics, samples=samples, summary=summ, run=run, gain_box=box or None)
    center = simulate_run(run, compile=compile_opt)
    again = [simulate_run(samples.run_of(run, i), compile=compile_opt)
             for i in _envelope_indices(res.metrics, samples.n)]
    plot_mc_envelope(center, again, tmp / "mc_envelope.png", run=run, limits=res.metrics.get("limits"),
                     n_total=samples.n)


def main(argv: list[str]) -> int:
    """Run the command; returns the exit code."""
    args = _parser().parse_args(argv)

    from idkit.errors import DesignError
    from idkit.jsonio import check_output_dir, staged_directory, write_json_atomic
    from idkit.simulation.budget import check_budget, parse_size
    from idkit.userfiles import referenced_files
    from idkit.simulation.montecarlo import (RunSpec, draw_varied, estimate_montecarlo, parse_vary, run_dask,
                                             run_local, summarize, write_samples_csv)

    _check_args(args)
    budget = parse_size(args.max_memory) if args.max_memory is not None else None
    vary = [parse_vary(v) for v in args.vary]
    bounds = parse_bounds(args.bound, "--bound")
    rmse_bounds = parse_bounds(args.rmse_bound, "--rmse-bound")
    spec = RunSpec.from_file(args.design, args.set, label=args.run, t_final=args.t_final)
    inputs = [args.design, args.gains, *referenced_files(spec.design_data, os.path.dirname(args.design))]
    check_output_dir(args.out, force=args.force, inputs=inputs)  # before any work
    box, cert_record = _gain_box(args) if args.gains else ({}, None)
    run = spec.build()
    errors = set(run.errors)
    for opt, bd in (("--bound", bounds), ("--rmse-bound", rmse_bounds)):
        unknown = sorted(set(bd) - errors)
        if unknown:
            raise DesignError(f"{opt}: no tracking error {unknown[0]!r} (errors: {sorted(errors)})")
    # sized before any sample is drawn (exit code 4 when over --max-memory)
    envelope = 0 if args.no_plots else min(args.samples, ENVELOPE_SAMPLES) + len(run.constraints) + 1
    check_budget(estimate_montecarlo(run, args.samples, threads=args.threads, extra_columns=len(vary) + len(box),
                                     recorded_runs=envelope),
                 budget, what=f"monte carlo of {args.samples} samples of {run.label}")
    samples, mapping = draw_varied(args.samples, args.seed, spec, vary, box)
    compile_opt = False if args.no_compile else None
    t0 = time.perf_counter()
    if args.scheduler:
        res = run_dask(spec, samples, scheduler=args.scheduler, chunk_size=args.chunk,
                       progress=not args.no_progress, compile=compile_opt, threads=args.threads)
    else:
        res = run_local(spec, samples, chunk_size=args.chunk, progress=not args.no_progress, compile=compile_opt,
                        threads=args.threads)
    wall = time.perf_counter() - t0
    summ = summarize(res, tracking_bounds=bounds, rmse_bounds=rmse_bounds)
    doc = _summary_doc(args, run, samples, vary, mapping, box, res, wall, summ)
    failed = failures(summ)
    doc["all_pass"], doc["failures"] = not failed, failed
    if cert_record is not None:
        doc["certificate_verdict"] = cert_record
    with staged_directory(args.out, ".idkit-mc-", force=args.force, inputs=inputs) as tmp:
        write_json_atomic(tmp / "summary.json", doc, indent=2)
        write_samples_csv(tmp / "samples.csv", samples, res.metrics)
        if not args.no_plots:
            _plots(tmp, run, samples, res, summ, box, compile_opt)
    line = f"{samples.n} samples of {run.label} in {wall:.2f} s ({res.backend}); finite {summ['finite']:.1%}"
    line += "".join(f"; {k} <= {v['limit']:g} met {v['fraction_met']:.1%}" for k, v in summ["constraints"].items())
    line += "".join(f"; max|{k}| <= {v['bound']:g} met {v['fraction_met']:.1%}" for k, v in summ["tracking"].items())
    line += "".join(f"; rmse {k} <= {v['bound']:g} met {v['fraction_met']:.1%}" for k, v in summ["rmse"].items())
    print(line)
    print(f"wrote {args.out}/summary.json and {args.out}/samples.csv" + ("" if args.no_plots else " and plots"))
    if failed:
        print(f"FAILED: {'; '.join(failed)}")
        return 1
    return 0


def _summary_doc(args: Any, run: Any, samples: Any, vary: list[Any], mapping: dict[str, str], box: dict[str, Any],
                 res: Any, wall: float, summ: dict[str, Any]) -> dict[str, Any]:
    """The content of summary.json (with units)."""
    doc = {
        "design": os.path.abspath(args.design), "overrides": args.set, "run": run.label,
        "t_final": run.t_final, "dt": run.dt, "samples": samples.n, "seed": args.seed,
        "vary": {v.key: {"distribution": v.kind, **({"lo": v.a, "hi": v.b} if v.kind == "uniform"
                                                     else {"mean": v.a, "std": v.b}),
                         "sets": mapping[v.key]} for v in vary},
        "gain_box": box, "certificate": os.path.abspath(args.gains) if args.gains else None,
        "backend": res.backend, "chunks": res.chunks, "wall_s": wall, "compile_s": res.metrics.get("compile_s", 0.0),
        "finite": summ["finite"], "constraints": summ["constraints"], "tracking_bounds": summ["tracking"],
        "rmse_bounds": summ["rmse"], "quantiles": summ["quantiles"],
    }
    _add_units(doc, run)
    return doc
