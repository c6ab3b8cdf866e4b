"""``idkit simulate DESIGN.toml --out DIR [--set table.key=value ...] [--gains cert.json]``.

Writes ``DIR/metrics.json`` (one entry per controller run), ``DIR/trajectory.csv``
(the first run, the paper's controller) and ``DIR/trajectory_<label>.csv`` for
every other run (each run's file is named in ``metrics.json``; no table is written
twice), and PNG plots.  A written trajectory has at most ``--max-rows`` rows (5,000 by
default: every k-th recorded sample, k recorded as ``trajectory_every``); metrics and
plots use every sample.  With ``--gains cert.json`` the paper's controller is
also run at every corner of the certificate's verified gain box; the
certificate must verify for this design (it is re-derived from its embedded
design, which must equal the simulated one), else exit 2.  Each corner's gains
are recorded in ``metrics.json`` and ``box_envelope.png`` draws the corner runs
as an envelope around the design point's run.

Each run's step is chosen by refinement (:func:`refined_run`: ``dt`` against
``dt/2``, halved up to six times until two steps agree); ``--fixed-step``
runs at the design's ``dt`` only.  Exit code 1 when any run is numerically
unreliable (no half-step agreement, divergence, a broken invariant) or
violates a constraint; 0 only when every run passes.  ``DIR`` is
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
import sys
from dataclasses import replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from idkit.errors import DataError
from idkit.jsonio import staged_directory, write_json_atomic

__all__ = ["main", "box_corner_runs", "check_gains_certificate", "certificate_said", "refined_run", "design_files"]


def _outputs(result: Any) -> dict[str, np.ndarray]:
    return {n: result.outputs[:, i] for i, n in enumerate(result.output_names)}


def _inward(lo: Fraction, hi: Fraction) -> tuple[float, float]:
    """Floats inside ``[lo, hi]`` nearest to its ends (a corner run never leaves the certified box)."""
    a, b = float(lo), float(hi)
    if Fraction(a) < lo:
        a = math.nextafter(a, math.inf)
    if Fraction(b) > hi:
        b = math.nextafter(b, -math.inf)
    return a, b


def check_gains_certificate(cert_path: str, module: Any, design: Any,
                            identified: Mapping[str, tuple[float, float]] | None = None) -> dict[str, Any]:
    """Read ``--gains cert.json`` and verify it for this design, before anything is built or run.

    The embedded design (and identified ranges) must equal the simulated ones; the comparison
    comes first, so no code a certificate names is ever imported (a design naming a plant file is
    rebuilt from the user's own design).

    Parameters
    ----------
    cert_path : str
        The certificate.
    module : module
        The design's scenario module.
    design : object
        The validated design being simulated.
    identified : mapping, optional
        The identified ranges of ``--params`` (None without).

    Raises
    ------
    DataError
        Malformed, or it does not verify for this design, or it has no verified gain box (exit 2).
    """
    from idkit.certification.verify import verify_certificate
    from idkit.jsonio import read_json

    cert = read_json(cert_path, what="certificate")
    try:
        problems = verify_certificate(cert, user_design=(module, design), identified=identified, source=cert_path)
    except (TypeError, KeyError, AttributeError, ValueError, IndexError, OverflowError) as exc:
        raise DataError(f"malformed certificate ({type(exc).__name__}: {' '.join(str(exc).split())[:100]})",
                        file=cert_path) from None
    if problems:
        more = f" (and {len(problems) - 1} more; run idkit verify)" if len(problems) > 1 else ""
        raise DataError(f"the certificate does not verify for this design: {problems[0]}{more}", file=cert_path)
    gs = cert["gain_set"]
    if gs.get("verified") is not True or not gs.get("box_exact"):
        raise DataError(f"the certificate has no verified gain box ({gs.get('reason', 'none')})", file=cert_path,
                        key="gain_set")
    return cert


def certificate_said(cert: Mapping[str, Any], cert_path: str) -> tuple[list[str], dict[str, Any]]:
    """What ``--gains`` prints before anything runs, and records: the certificate's verdict line and deviations.

    The same verdict line as ``idkit verify`` (:func:`idkit.certification.summary.verdict_line`): what was
    certified, for the named design file or "for a modified design", under which assumptions; every
    string from the certificate escaped.

    Parameters
    ----------
    cert : mapping
        The certificate (already checked by :func:`check_gains_certificate`).
    cert_path : str
        Its file, named in the first line.

    Returns
    -------
    (list of str, dict)
        The printed lines and ``{"verdict_line", "deviations"}`` for the output's JSON.
    """
    from idkit.certification.summary import deviation_lines, verdict_line
    from idkit.text import printable

    line = verdict_line(cert)
    lines = [f"--gains {printable(cert_path)}: the certificate verifies for this design; it says:", line]
    return lines + deviation_lines(cert), {"verdict_line": line, "deviations": deviation_lines(cert, indent="")}


def box_corner_runs(run: Any, cert_path: str, design: Any, cert: Mapping[str, Any] | None = None
                    ) -> tuple[list[Any], dict[str, Any]]:
    """Runs of ``run``'s controller at the corners of a certificate's verified gain box.

    The certificate must verify for this design: it is re-derived from its
    embedded design (:func:`idkit.certification.verify.verify_certificate`),
    which must equal ``design``, and its gain box must be verified.  Corner
    gains are the box's exact ends rounded inwards to floats.

    Parameters
    ----------
    run : Run
        The design point's run of the paper's controller.
    cert_path : str
        The certificate.
    design : dataclass
        The validated design being simulated.

    Returns
    -------
    (list of Run, dict)
        The corner runs (labels ``<label>_corner<i>``) and a record for
        ``metrics.json``: the certificate, its box and every corner's gains.

    Raises
    ------
    DataError
        Malformed certificate, one that does not verify for this design, or
        one without a verified gain box (exit 2).
    """
    if cert is None:  # the design's class lives in its scenario module
        cert = check_gains_certificate(cert_path, sys.modules[type(design).__module__], design)
    gs = cert["gain_set"]
    names = list(gs["split_order"])
    if len(names) > 12:
        raise DataError(f"gain box has {len(names)} gains: 2^{len(names)} corners is too many to run (at most 12)",
                        file=cert_path, key="gain_set.box")
    unknown = [n for n in names if n not in run.controller.gains and n not in run.plant.parameters]
    if unknown:
        raise DataError(f"gain {unknown[0]!r} is not a gain of {run.controller.name}", file=cert_path)
    ends = {n: _inward(Fraction(gs["box_exact"][n][0]), Fraction(gs["box_exact"][n][1])) for n in names}
    out, corners = [], []
    for i, corner in enumerate(itertools.product(*[ends[n] for n in names])):
        g = dict(run.gains)
        g.update({n: float(v) for n, v in zip(names, corner)})
        label = f"{run.label}_corner{i}"
        out.append(replace(run, label=label, gains=g))
        corners.append({"label": label, "gains": {n: float(v) for n, v in zip(names, corner)}})
    info = {"certificate": os.path.abspath(cert_path), "sha256": (cert.get("integrity") or {}).get("sha256"),
            "verified": True, "box_exact": gs["box_exact"], "corners": corners}
    return out, info


def _scalar_metrics(m: dict[str, Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key in ("tracking_rmse", "tracking_max_after_transient", "control_energy"):
        for k, v in (m.get(key) or {}).items():
            if isinstance(v, (int, float)):
                out[f"{key}.{k}"] = float(v)
    for c in m.get("constraints") or []:
        if isinstance(c.get("max"), (int, float)):
            out[f"constraint.{c['name']}"] = float(c["max"])
    return out


def box_spread(results: list[tuple[Any, Any]]) -> dict[str, dict[str, Any]]:
    """Spread of every reported figure over the runs at the gain box's corners, against the design point's run.

    Parameters
    ----------
    results : list of (Run, SimulationResult)
        The design point's run first, then the runs labelled ``*_corner<i>``.

    Returns
    -------
    dict
        ``figure -> {design, min, max, worst}`` (``worst``: the corner label with the largest value;
        a corner that diverged counts as ``inf``), for every figure of :func:`_scalar_metrics`.
    """
    base = _scalar_metrics(results[0][1].metrics)
    corners = [(r.label, res.metrics) for r, res in results if "_corner" in r.label]
    out: dict[str, dict[str, Any]] = {}
    for key, v0 in base.items():
        vals = [(math.inf if not m.get("finite", True) else _scalar_metrics(m).get(key, math.nan), lab)
                for lab, m in corners]
        vals = [(v, lab) for v, lab in vals if not math.isnan(v)]
        if vals:
            out[key] = {"design": v0, "min": min(v for v, _ in vals), "max": max(v for v, _ in vals),
                        "worst": max(vals)[1]}
    return out


def _agreement(coarse: Any, fine: Any) -> tuple[float, float, str]:
    """(worst relative difference of the outputs, of the reported metrics, and what it is)."""
    worst_o, what = 0.0, ""
    if coarse.outputs.shape == fine.outputs.shape and fine.outputs.size:
        diff = np.abs(coarse.outputs - fine.outputs)
        scale = np.nanmax(np.abs(fine.outputs), axis=0) + 1e-12
        rel = np.nanmax(diff, axis=0) / scale
        k = int(np.nanargmax(rel))
        worst_o, what = float(rel[k]), f"output {fine.output_names[k]}"
    else:
        return math.inf, math.inf, "trajectories on different grids"
    a, b = _scalar_metrics(coarse.metrics), _scalar_metrics(fine.metrics)
    worst_m = 0.0
    for k, v in b.items():
        if k in a:
            r = abs(a[k] - v) / max(abs(v), 1e-9)
            if r > worst_m:
                worst_m, mwhat = r, k
    if worst_m > worst_o:
        what = mwhat
    return worst_o, worst_m, what


def refined_run(run: Any, *, compile: bool | None = None, tol: float = 1e-2, max_halvings: int = 6,
                budget: int | None = None) -> tuple[Any, dict[str, Any]]:
    """Simulate ``run`` with its step chosen by refinement (half-step agreement).

    The run is simulated at ``dt`` and at ``dt/2`` (recording on the same time
    grid); when the two agree, the ``dt/2`` result is kept, else the step is
    halved again (``dt/2`` against ``dt/4``...), at most ``max_halvings`` times.
    Agreement: both runs finite, the finer one breaks no invariant, every plant
    output differs by at most ``tol`` times its largest magnitude over the run,
    and every reported figure (tracking RMSE and maximum after the transient,
    control energy, each constrained signal's maximum) by at most ``tol``
    relative.  Internal states (controller states, hysteresis) are not
    compared: on the papers' discontinuous laws (dead bands, saturation,
    hysteresis switching on sign(u')) they converge slowly, and the figures
    reported are what must be right.

    Parameters
    ----------
    run : Run
        The run (its ``dt`` is the first step tried).
    compile : bool or None
        Passed to :func:`idkit.simulation.runner.simulate_run`.
    tol : float
        Relative agreement required.
    max_halvings : int
        Most halvings of ``dt``.
    budget : int, optional
        Memory budget [bytes] (default half the RAM): a halving whose estimate
        (:func:`idkit.simulation.budget.estimate_refinement`) is over it is not run, and the
        result is reported unreliable, saying so.

    Returns
    -------
    (SimulationResult, dict)
        The kept result (its ``metrics["integration_reliable"]`` is False when
        no pair agreed) and the refinement record ``{dt_design, dt_used,
        halvings, agreement_outputs, agreement_metrics, tolerance, reliable, reason}``.
    """
    from idkit.simulation.budget import default_budget, estimate_refinement, format_bytes
    from idkit.simulation.runner import simulate_run

    dt0, every0 = float(run.dt), max(1, int(run.record_every))
    limit = default_budget() if budget is None else int(budget)
    coarse = simulate_run(run, compile=compile)
    rec: dict[str, Any] = {"dt_design": dt0, "tolerance": tol, "halvings": 0, "agreement_outputs": None,
                           "agreement_metrics": None}
    what, over = "", ""
    for k in range(1, max_halvings + 1):
        need = estimate_refinement(run, k).total
        if need > limit:  # sized before it runs: the budget covers every halving, not only the first
            over = (f"; the next halving (dt = {dt0 / 2 ** k:g} s) would need about {format_bytes(need)}, over the "
                    f"memory budget of {format_bytes(limit)}")
            break
        fine_run = replace(run, dt=dt0 / 2 ** k, record_every=every0 * 2 ** k)
        fine = simulate_run(fine_run, compile=compile)
        rec.update(halvings=k, dt_used=fine_run.dt)
        finite = bool(coarse.metrics["finite"] and fine.metrics["finite"])
        inv = all(v["holds"] for v in fine.metrics["invariants"])
        if finite:
            ro, rm, what = _agreement(coarse, fine)
            rec.update(agreement_outputs=ro, agreement_metrics=rm)
            if ro <= tol and rm <= tol and inv:
                rec.update(reliable=True, reason=f"dt = {fine_run.dt:g} s and {2 * fine_run.dt:g} s agree: outputs "
                                                  f"to {ro:.2g}, reported figures to {rm:.2g} (tolerance {tol:g})")
                fine.metrics["step_refinement"] = rec
                return fine, rec
        coarse = fine
    if rec["halvings"] == 0:
        reason = "no half-step check was run"
    elif rec["agreement_outputs"] is None:
        reason = f"the run is not finite down to dt = {rec.get('dt_used', dt0):g} s"
    else:
        reason = (f"no half-step agreement down to dt = {rec.get('dt_used', dt0):g} s (worst: {what}, relative "
                  f"{max(rec['agreement_outputs'], rec['agreement_metrics']):.3g} > {tol:g})")
    rec.update(reliable=False, reason=reason + over)
    coarse.metrics["step_refinement"] = rec
    coarse.metrics["integration_reliable"] = False
    return coarse, rec


def design_files(design: str, overrides: list[str]) -> list[str]:
    """The files a design file names (plant and scenario files, CSV references, result files), for ``--out`` checks.

    Parameters
    ----------
    design : str
        The design file.
    overrides : list of str
        Its ``--set`` overrides (they may name files too).
    """
    from idkit.design import apply_overrides, read_toml
    from idkit.userfiles import referenced_files

    return referenced_files(apply_overrides(read_toml(design), list(overrides), file=design), os.path.dirname(design))


MAX_ROWS = 5_000  # rows per written trajectory by default: about 0.9 MB of CSV for 20 columns


def trajectory_every(n: int, max_rows: int) -> int:
    """Stride k of a written trajectory: every k-th of ``n`` samples and the last, at most ``max_rows`` rows.

    ``max_rows`` 0: every sample (k = 1).  With k = ceil((n - 1) / (max_rows - 1)) the samples
    0, k, 2k, ... number at most ``max_rows - 1`` below the last, so with the last one at most ``max_rows``.
    """
    return 1 if max_rows <= 0 or n <= max_rows else -(-(n - 1) // (max_rows - 1))


def main(argv: list[str]) -> int:
    """Run the command; returns the exit code."""
    from idkit.cli.main import OneLineParser

    ap = OneLineParser(
        prog="idkit simulate", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Simulate a design file's closed loops: DIR/metrics.json (one entry per run, units beside\n"
                    "the metrics), DIR/trajectory*.csv and PNG plots.  Exit code 1 when a run is numerically\n"
                    "unreliable or violates a constraint, 0 only when every run passes.",
        epilog="example:\n  idkit simulate design/sun2018_blf.toml --out out/sun2018\n"
               "  idkit simulate design/ehs_ibs.toml --out out/ehs --params result.json --param-corners")
    ap.add_argument("design", help="design file (TOML)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="override a design value; repeatable (default: the file's values)")
    ap.add_argument("--gains", metavar="CERT.JSON",
                    help="also run at the corners of a certified gain box (default: the design's gains only)")
    ap.add_argument("--params", metavar="RESULT.JSON",
                    help="take the plant's parameters from an identification (default: the design's values)")
    ap.add_argument("--param-corners", action="store_true",
                    help="with --params: also run at every corner of the identified 95 %% intervals (default: off)")
    ap.add_argument("--allow-rejected", action="store_true",
                    help="use a --params result that identify rejected, recorded in metrics.json (default: refused)")
    ap.add_argument("--no-compile", action="store_true",
                    help="run in CasADi's virtual machine (default: compiled C)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots (default: plots written)")
    ap.add_argument("--fixed-step", action="store_true",
                    help="run at the design's dt only, no half-step refinement; reliability then unchecked "
                         "(default: refined)")
    ap.add_argument("--force", action="store_true",
                    help="replace an existing non-empty --out folder whole (default: refused)")
    ap.add_argument("--max-memory", default=None, metavar="SIZE",
                    help="refuse runs estimated above SIZE, e.g. 4G, 500M (default: half the RAM); exit code 4")
    ap.add_argument("--max-rows", type=int, default=MAX_ROWS, metavar="N",
                    help="write at most N rows per trajectory CSV, every k-th sample (metrics and plots use all); "
                         f"0 writes every sample (default: {MAX_ROWS})")
    args = ap.parse_args(argv)
    if args.max_rows < 0 or args.max_rows == 1:
        from idkit.errors import DesignError

        raise DesignError(f"--max-rows must be 0 (every sample) or at least 2, got {args.max_rows}")

    from idkit.jsonio import check_output_dir
    from idkit.scenario import load_design
    from idkit.simulation.budget import check_budget, estimate_refinement, estimate_run, parse_size
    from idkit.simulation.runner import simulate_run

    budget = parse_size(args.max_memory) if args.max_memory is not None else None
    # before any work; never over the design, --params, --gains or a file the design names (plant, CSV, result)
    inputs = [args.design, args.params, args.gains, *design_files(args.design, args.set)]
    check_output_dir(args.out, force=args.force, inputs=inputs)
    from idkit.api import design_sets, identified_runs

    rejected = None
    if args.params:  # a result identify rejected is refused (exit 2) unless --allow-rejected
        from idkit.results import check_result_file

        rejected = check_result_file(args.params, args.allow_rejected)
    mod, design = load_design(args.design, design_sets(args.design, args.set, args.params, args.allow_rejected))
    cert = None
    if args.gains:  # compare the certificate with this design before anything is built
        from idkit.cli.certify import load_identified

        cert = check_gains_certificate(args.gains, mod, design, load_identified(args.params) if args.params else None)
        said, cert_record = certificate_said(cert, args.gains)
        print("\n".join(said))  # before any run: what the box's certificate proves, and for which design
    runs = identified_runs(mod, list(mod.runs(design)), args.params, corners=args.param_corners,
                           allow_rejected=args.allow_rejected)
    from idkit.simulation.runner import check_run

    for r in runs:  # horizon, step, transient and delays, naming this design file (issue 12)
        check_run(r, file=args.design)
    box_info = None
    if args.gains:
        corner_runs, box_info = box_corner_runs(runs[0], args.gains, design, cert=cert)
        runs += corner_runs
    for run in runs:  # sized before the first one runs (a refined run: the dt/2 run beside the dt one)
        check_budget(estimate_run(run) if args.fixed_step else estimate_refinement(run), budget,
                     what=f"run {run.label}")
    results = []
    failed: list[str] = []
    for run in runs:
        if args.fixed_step:
            res = simulate_run(run, compile=False if args.no_compile else None)
        else:
            res, _ = refined_run(run, compile=False if args.no_compile else None, budget=budget)
        results.append((run, res))
        m = res.metrics
        if run.gains and "_corner" in run.label:
            m["gains"] = {k: float(v) for k, v in run.gains.items()}
        errs = ", ".join(f"{k} rmse {v:.4g}" for k, v in m["tracking_rmse"].items() if v is not None)
        if not m["finite"]:
            errs = f"DIVERGED at t = {m['diverged_at_s']:.4g} s"
        broken = [v["name"] for v in m["invariants"] if not v["holds"]]
        if broken:
            errs += f"; NUMERICALLY UNRELIABLE: the trajectory breaks {', '.join(broken)}"
        ref = m.get("step_refinement")
        if ref is not None and not ref["reliable"]:
            errs += f"; NUMERICALLY UNRELIABLE: {ref['reason']}"
        elif ref is not None:
            # the kept result is the finer run, recorded on the design's grid (dt x record_every)
            errs += (f"; integrated at step {ref['dt_used']:g} s (checked against {2 * ref['dt_used']:g} s), "
                     f"recorded every {run.dt * run.record_every:g} s")
        viol = [c["name"] for c in m["constraints"] if c["violated"]]
        if viol or not m["integration_reliable"]:
            failed.append(run.label)
        print(f"{run.label:>14}: {errs}; constraints violated: {viol or 'none'}; {m['wall_s']:.2f} s")
    spread = box_spread(results) if box_info is not None else {}
    if spread:  # "certified" is about the conditions, not about how well the corners perform
        print(f"performance over the certified box ({len(box_info['corners'])} corners; certified means the "
              f"conditions hold there, not that it performs well):")
        for key, sp in spread.items():
            print(f"  {key}: design point {sp['design']:.4g}, corners {sp['min']:.4g} .. {sp['max']:.4g} "
                  f"(worst {sp['worst']})")
    out = Path(args.out)
    with staged_directory(out, ".idkit-sim-", force=args.force, inputs=inputs) as tmp:
        from idkit.reporting.units import metric_units, run_units

        for run, res in results:  # the units beside the metrics: group -> name -> unit (CSV columns stay plain)
            mu = res.metrics.setdefault("units", metric_units(run, res.metrics))
            ru = run_units(run)
            for c in res.metrics.get("constraints", []):  # plant-limit constraints are named after their signal
                unit = mu.setdefault("constraints", {}).get(c["name"]) or ru.get(c["name"])
                if unit is not None:
                    mu["constraints"][c["name"]] = unit
                    c.setdefault("unit", unit)
        metrics = {"design": os.path.abspath(args.design), "scenario": mod.NAME, "overrides": args.set,
                   "runs": {run.label: res.metrics for run, res in results},
                   "all_pass": not failed, "failed_runs": failed}
        if rejected is not None:
            metrics["identification_rejected"] = f"{args.params} {rejected} (used because of --allow-rejected)"
            print(f"WARNING: --allow-rejected: {args.params} {rejected}")
        if box_info is not None:
            metrics["gain_box"] = box_info
            metrics["gain_box"]["spread"] = spread
            metrics["gain_box"].update(cert_record)
        for i, (run, res) in enumerate(results):  # the first run in trajectory.csv, no table twice
            every = trajectory_every(len(res.time), args.max_rows)
            res.metrics["trajectory_file"] = "trajectory.csv" if i == 0 else f"trajectory_{run.label}.csv"
            res.metrics["trajectory_every"] = every
            res.to_csv(tmp / res.metrics["trajectory_file"], every=every)
        write_json_atomic(tmp / "metrics.json", metrics, indent=2)
        if not args.no_plots:
            from idkit.reporting.plots import plot_runs

            main_runs = [(r, s) for r, s in results if "_corner" not in r.label]
            limits = {c["name"]: c["limit"] for c in main_runs[0][1].metrics["constraints"]}
            refs = [n for n, _ in results[0][0].controller.reference_names]
            plot_runs([s for _, s in main_runs], {r.label: _outputs(s) for r, s in main_runs}, refs, limits, tmp,
                      runs=[r for r, _ in main_runs])
            corner_res = [s for r, s in results if "_corner" in r.label]
            if corner_res:
                from idkit.reporting.plots import plot_box_envelope

                plot_box_envelope(results[0][1], corner_res, tmp, run=results[0][0], limits=limits)
    print(f"wrote {out}/metrics.json, {out}/trajectory.csv" + ("" if args.no_plots else " and plots"))
    if failed:
        print(f"FAILED: {len(failed)} of {len(results)} runs are numerically unreliable or violate a constraint: "
              f"{', '.join(failed[:8])}{' ...' if len(failed) > 8 else ''}")
        return 1
    return 0
