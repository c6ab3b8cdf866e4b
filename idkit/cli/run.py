"""``idkit run PIPELINE.toml --out DIR [--scheduler ADDRESS] [--samples N] [--set table.key=value ...]``.

Runs identify -> certify -> simulate (nominal and Monte Carlo) -> report (see
:mod:`idkit.pipeline`) and prints where the report is.  ``--scheduler
tcp://host:8786`` runs the Monte Carlo on a Dask cluster (``--scheduler
local`` starts a LocalCluster); the results are the same as the local run for
the same seed.  Every stage is checked before the first one runs (the design,
the log, the parameter names, the output folder, the memory of the nominal run
and of the Monte Carlo).  ``DIR`` is built beside its final place and renamed
into it; an existing non-empty ``DIR`` is refused unless ``--force``.  The
scheduler address must be one you trust: Dask moves pickles, and a pickle can
run code.  Exit codes: 0 done, 2 bad input (one line naming the file and key),
3 unidentifiable parameters, 4 over the memory budget (docs/exit_codes.md).
"""
from __future__ import annotations

import argparse
from typing import Sequence

from idkit.cli.main import OneLineParser

__all__ = ["main"]


def main(argv: Sequence[str]) -> int:
    """Run the command; returns the exit code."""
    ap = OneLineParser(prog="idkit run", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Run an identify -> certify -> simulate (-> Monte Carlo) pipeline file; every stage\n"
                             "writes into --out, and a report (Markdown and HTML) ties them together.",
                 epilog="example:\n  idkit run design/pipeline_ehs.toml --out out/ehs --samples 100")
    ap.add_argument("pipeline", help="pipeline file (TOML)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory (required)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="Dask scheduler address for the Monte Carlo, 'local' starts a LocalCluster "
                         "(default: this process)")
    ap.add_argument("--samples", type=int, default=None, metavar="N",
                    help="number of Monte Carlo samples (default: the file's)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="override a pipeline value; repeatable (default: the file's values)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar (default: shown)")
    ap.add_argument("--force", action="store_true",
                    help="replace an existing non-empty --out folder whole (default: refused)")
    ap.add_argument("--max-memory", default=None, metavar="SIZE",
                    help="refuse stages estimated above SIZE, e.g. 4G, 500M (default: half the RAM)")
    args = ap.parse_args(list(argv))

    from idkit.jsonio import check_output_dir
    from idkit.pipeline import run_pipeline
    from idkit.simulation.budget import parse_size

    budget = parse_size(args.max_memory) if args.max_memory is not None else None
    if args.scheduler is not None and not args.scheduler.strip():
        from idkit.errors import DesignError

        raise DesignError("--scheduler '': empty address (give tcp://host:port or 'local', or leave the option out "
                          "to run in this process)")
    check_output_dir(args.out, force=args.force, inputs=[args.pipeline])
    res = run_pipeline(args.pipeline, args.out, scheduler=args.scheduler, samples=args.samples,
                       overrides=args.sets, progress=not args.no_progress, force=args.force, max_memory=budget)
    print(f"report: {res.report}")
    html = res.report.with_suffix(".html")
    if html.exists():
        print(f"        {html}")
    return 0
