"""``idkit tune DESIGN.toml [--params result.json] --out DIR``: the best certified gains of a design.

The design file's ``[tune]`` table (:mod:`idkit.tuning.spec`) names the free gains and their
bounds, the objective, the robustness over the identified parameters and the risk measure; the
options below override it.  Exit codes: 0 tuned (every constraint met at every sample, the tuned
point certified with a verified box, the certificate re-verified); 1 infeasible within the bounds
(the best point and the binding constraint or condition are printed and written), not certified,
or the budget ran out (best point so far, status ``budget``); 2 bad input (one line).
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from idkit.cli.main import OneLineParser

__all__ = ["main"]


class _Parser(OneLineParser):
    """One error line naming the command once, with a "did you mean" (:class:`~idkit.cli.main.OneLineParser`)."""


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="idkit tune", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Search the free gains of a design's [tune] table for the best simulated performance over the "
                    "identified parameters, keeping the design's constraints at every sample and the scenario's "
                    "conditions; certify the result like idkit certify.  Writes DIR/gains.toml, design.toml, "
                    "cert.json, summary.json and plots.  Exit 0 tuned and certified, 1 infeasible, not certified or "
                    "out of budget, 2 bad input.",
        epilog="example:\n  idkit tune design/sun2018_blf.toml --out out/sun2018_tuned --seed 1 --budget 300\n"
               "  idkit tune examples/dc_motor/motor_pid.toml --params result.json --out out/pid_tuned")
    ap.add_argument("design", help="design file (TOML) with a [tune] table")
    ap.add_argument("--out", required=True, metavar="DIR", help="output folder (required)")
    ap.add_argument("--params", metavar="RESULT.JSON", help="identification result (default: the design's values)")
    ap.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="override a design value, tune.* included; repeatable (default: the file's values)")
    ap.add_argument("--method", choices=("auto", "cmaes", "gradient"), default=None,
                    help="optimiser (default: [tune] method, else auto)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the search and the draws (default: [tune] seed)")
    ap.add_argument("--budget", type=float, default=None, metavar="SECONDS",
                    help="wall-clock budget of the search (default: [tune] budget, else 600)")
    ap.add_argument("--robustness", default=None, metavar="nominal|corners|samples:N",
                    help="parameter samples (default: [tune] robustness, else nominal)")
    ap.add_argument("--risk", default=None, metavar="worst|mean|cvar:ALPHA",
                    help="risk measure over the samples (default: [tune] risk, else worst)")
    ap.add_argument("--max-evaluations", type=int, default=None, metavar="N",
                    help="candidate gain vectors at most (default: [tune] max_evaluations, else 400)")
    ap.add_argument("--threads", type=int, default=2, help="simulator threads (default: 2)")
    ap.add_argument("--allow-rejected", action="store_true", help="use a --params result identify rejected (default: refused)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots (default: written)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (default: a bar when stderr is a terminal)")
    ap.add_argument("--force", action="store_true", help="replace an existing non-empty --out folder whole (default: refused)")
    return ap


def _progress(total: int, enabled: bool) -> tuple[Any, Any]:
    if not enabled or not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="cand", file=sys.stderr, leave=False)

    def update(rec: Any) -> None:
        bar.n = min(rec.evaluations, total)
        best = rec.best_objective if rec.best_feasible else None
        bar.set_postfix_str(f"best {best:.4g}" if best is not None else f"violation {rec.best_violation:.3g}")
        bar.refresh()

    return update, bar


def main(argv: list[str]) -> int:
    """Entry point of ``idkit tune``."""
    args = _parser().parse_args(argv)
    from idkit.api import tune
    from idkit.certification.summary import printable
    from idkit.jsonio import check_output_dir

    check_output_dir(args.out, force=args.force, inputs=[args.design, args.params])
    update, bar = _progress(args.max_evaluations or 400, not args.no_progress)
    try:
        res = tune(args.design, params=args.params, overrides=args.set, method=args.method, seed=args.seed,
                   budget=args.budget, robustness=args.robustness, risk=args.risk,
                   max_evaluations=args.max_evaluations, out=args.out, force=args.force, plots=not args.no_plots,
                   allow_rejected=args.allow_rejected, threads=args.threads, progress=update)
    finally:
        if bar is not None:
            bar.close()
    for line in res.summary().splitlines():
        print(printable(line))
    print(f"wrote {printable(args.out)}/gains.toml, design.toml, cert.json, summary.json"
          + ("" if args.no_plots else ", responses.png, convergence.png"))
    return res.exit_code
