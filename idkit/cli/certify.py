"""``idkit certify`` and ``idkit verify``.

``idkit certify DESIGN.toml [--set table.key=value ...] [--params result.json] [--out cert.json] [--plots DIR]``
prints the verdict (the certificate is written only with ``--out``) and exits 0 when certified, 1 when refuted or inconclusive, 2 on bad input.

``idkit verify cert.json [--design FILE]`` exits 0 when the certificate re-verifies from its
contents alone, 1 when it does not, and 2 when the file cannot be read or is
not a certificate at all (not JSON, wrong JSON types).  The output paths
(``--out``, ``--plots``) are checked before any work.

Both print the verdict line of :func:`idkit.certification.summary.verdict_line`: "for a modified
design" with every value that differs from the design file (``--set``), and the assumptions the
verdict rests on; every string taken from a certificate or file is escaped.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Mapping

from idkit.cli.main import OneLineParser
from idkit.certification.fromdesign import (PARAMS_NEEDS_DESIGN, design_data_from_file, load_identified,
                                            problem_from_design)
from idkit.certification.summary import (SHOWN_CHARS, certificate_summary, deviation_lines, printable, shown,
                                        verdict_line)
from idkit.errors import DataError, DesignError
from idkit.jsonio import check_output_file, read_json, write_json_atomic

# load_identified, problem_from_design, design_data_from_file live in idkit.certification.fromdesign (the API
# uses them too and must not import the CLI); they stay importable from here
__all__ = ["certify_main", "verify_main", "load_identified", "write_json_atomic", "problem_from_design",
           "design_data_from_file", "PARAMS_NEEDS_DESIGN"]


class _Parser(OneLineParser):
    """One error line naming the command once, with a "did you mean" (:class:`~idkit.cli.main.OneLineParser`)."""


def _check_result_model(design: str, sets: list[str], params: str) -> None:
    """Refuse an identification result for another model than the design's plant.

    A result without a ``model`` name (hand-written intervals) cannot be checked and is let through.
    """
    from idkit.results import load_result
    from idkit.scenario import load_design

    try:
        named = isinstance(json.loads(Path(params).read_text(encoding="utf-8")).get("model"), str)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        named = False  # load_identified reports the file's problem
    mod, d = load_design(design, sets)
    runs = list(mod.runs(d)) if hasattr(mod, "runs") else []
    if runs and named:
        load_result(params).check_model(runs[0].plant)
    if runs:  # also a hand-written result: names the plant declares, intervals that meet its bounds (issue 21)
        _check_against_plant(params, runs[0].plant)


def _check_against_plant(params: str, plant: Any) -> None:
    """Refuse ranges for a parameter the plant lacks, or that lie wholly outside its declared bounds."""
    from idkit.errors import DataError

    for name, (lo, hi) in load_identified(params).items():
        if name not in plant.parameters:
            raise DataError(f"parameter {name!r} is not a parameter of the plant {plant.name} (its parameters: "
                            f"{', '.join(plant.parameters.names)})", file=params, key=name)
        p = plant.parameters[name]
        if hi < p.lower or lo > p.upper:
            raise DataError(f"the range [{lo:.6g}, {hi:.6g}] lies wholly outside the bounds [{p.lower:.6g}, "
                            f"{p.upper:.6g}] that plant {plant.name} declares for {name}", file=params, key=name)


def certify_main(argv: list[str]) -> int:
    """``idkit certify DESIGN.toml [--set k=v ...] [--params result.json] [--out cert.json] [--plots DIR]``.

    Returns
    -------
    int
        0 certified, 1 refuted or inconclusive, 2 bad input (raised as
        :class:`~idkit.errors.DesignError` / :class:`~idkit.errors.DataError`).
    """
    from idkit.certification.certify import certify

    ap = _Parser(prog="idkit certify", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Check a design's gain conditions and certify gains.  Prints the verdict; the\n"
                             "certificate is written only with --out.  Exit code 0 certified, 1 refuted or\n"
                             "inconclusive, 2 bad input.",
                 epilog="example:\n  idkit certify design/sun2018_blf.toml --out sun2018_blf.cert.json --plots slices\n"
                        "  idkit certify design/ehs_ibs.toml --params result.json --out ehs.cert.json")
    ap.add_argument("design", help="design file (TOML)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="TABLE.KEY=VALUE",
                    help="override a design value; repeatable (default: the file's values)")
    ap.add_argument("--params", default=None, metavar="RESULT.JSON",
                    help="identification result.json, its 95%% intervals (default: the design's values)")
    ap.add_argument("--out", default=None, metavar="FILE.cert.json",
                    help="write the certificate here (default: not written, the verdict is printed)")
    ap.add_argument("--plots", default=None, metavar="DIR", help="directory for 2-D slice plots, PNG (default: none)")
    ap.add_argument("--no-box", action="store_true", help="skip the gain-box search (default: searched)")
    ap.add_argument("--no-lmi", action="store_true", help="skip the LMI form (default: checked)")
    ap.add_argument("--allow-rejected", action="store_true",
                    help="use a --params result that identify rejected, recorded in the certificate "
                         "(default: refused)")
    args = ap.parse_args(argv)
    if args.out is not None:
        check_output_file(args.out, inputs=[args.design, args.params])
    if args.plots is not None and (not args.plots.strip() or (Path(args.plots).exists()
                                                               and not Path(args.plots).is_dir())):
        from idkit.errors import OutputError

        raise OutputError("is empty or an existing file (a folder of plots is written here)", path=args.plots,
                          option="--plots")
    rejected = None
    if args.params:  # a result identify rejected is refused (exit 2) unless --allow-rejected
        from idkit.results import check_result_file

        rejected = check_result_file(args.params, args.allow_rejected)
    identified = load_identified(args.params) if args.params else None
    from idkit.api import design_sets

    sets = design_sets(args.design, args.sets, args.params, args.allow_rejected)
    if args.params:  # refuse a result for another model
        _check_result_model(args.design, sets, args.params)
    # every value that differs from the design file (the --set items) is recorded and printed
    _, problem = problem_from_design(args.design, sets, identified,
                                     file_overrides=design_sets(args.design, [], args.params, args.allow_rejected))
    out = args.out
    cert = certify(problem, box=not args.no_box, lmi=not args.no_lmi, plot_dir=args.plots)
    if out is not None:
        write_json_atomic(out, cert)
    if rejected is not None:
        print(printable(f"WARNING: --allow-rejected: {args.params} {rejected}"))
    print(certificate_summary(cert, out))
    used = set((problem.origin.identified or {}) if problem.origin else {})
    unused = sorted(k for k, (lo, hi) in (identified or {}).items() if k not in used and lo < hi)  # fixed: no range
    if unused:  # dropped by effective_identified: the certificate claims nothing about them
        print(f"  note: --params {printable(args.params)}: the ranges of {shown(', '.join(unused))} change nothing "
              f"in this scenario's conditions (not used, not in the certificate)")
    return 0 if cert["verdict"] == "certified" else 1


def verify_main(argv: list[str]) -> int:
    """``idkit verify cert.json [--design FILE]``: 0 when the certificate re-verifies, 1 when not, 2 when malformed.

    The problem is rebuilt from the design embedded in the certificate and
    every claim is re-proved (:func:`idkit.certification.verify.verify_certificate`);
    with ``--design FILE`` the embedded design must also equal that design file.
    """
    from idkit.certification.verify import verify_certificate

    ap = _Parser(prog="idkit verify", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Re-derive a certificate from its embedded design and re-prove every claim.\n"
                             "Exit code 0 re-verified, 1 not, 2 unreadable or not a certificate.",
                 epilog="example:\n  idkit verify sun2018_blf.cert.json --design design/sun2018_blf.toml")
    ap.add_argument("cert", help="certificate file (JSON, from certify --out)")
    ap.add_argument("--design", default=None, metavar="FILE",
                    help="also check that the embedded design equals this design file (needed when the design "
                         "names a plant or scenario file: that code is then loaded as your design file names it; "
                         "default: the embedded design alone)")
    ap.add_argument("--params", default=None, metavar="RESULT.JSON",
                    help="with --design: the identification result the certificate was made with, certify --params "
                         "(default: none)")
    ap.add_argument("--allow-rejected", action="store_true",
                    help="with --params: the certificate was made with certify --allow-rejected (default: off)")
    args = ap.parse_args(argv)
    if args.params and not args.design:
        raise DataError(PARAMS_NEEDS_DESIGN)
    cert = read_json(args.cert, what="certificate")  # unreadable or not JSON: bad input, exit 2
    user = None
    if args.design:
        from idkit.scenario import load_design

        from idkit.api import design_sets

        if not args.params and isinstance(cert, dict) and cert.get("identified"):
            raise DesignError("the certificate was made with identified parameters: give the same "
                              "result with --params RESULT.JSON", key="--params")
        # the user's own file (its code is the user's), with --params as certify applied it
        user = load_design(args.design, design_sets(args.design, [], args.params, args.allow_rejected))
    identified = load_identified(args.params) if args.params else None
    notes: list[str] = []
    try:
        problems = verify_certificate(cert, user_design=user, identified=identified, source=args.cert, notes=notes)
    except (TypeError, KeyError, AttributeError, ValueError, IndexError, OverflowError) as exc:
        # not even the shape of a certificate (wrong JSON types): bad input, exit 2
        raise DataError(f"malformed certificate ({type(exc).__name__}: {' '.join(str(exc).split())[:100]})",
                        file=args.cert) from None
    if problems:
        print(f"{printable(args.cert)}: certificate does NOT verify:")
        for p in problems:
            print(f"  - {shown(p, 4 * SHOWN_CHARS)}")
        return 1
    for line in _verified_lines(cert, args.cert, args.design, args.params):
        print(line)
    for n in notes:
        print(f"  note: {printable(n)}")
    return 0


def _verified_lines(cert: Mapping[str, Any], path: str, design: str | None, params: str | None) -> list[str]:
    """What ``idkit verify`` prints for a certificate that verifies: the verdict line, deviations, assumptions.

    With ``--design FILE`` the embedded design equals FILE (checked), so the verdict is for FILE; without
    it, the deviations are those certify recorded against the file it read (not compared here).
    """
    view = dict(cert)
    recorded = cert.get("deviations")
    if design is not None:
        view["deviations"] = {"design_file": design, "changes": []}
    lines = [verdict_line(view, prefix=f"{printable(path)}: certificate verifies: ", compared=design is not None)]
    lines += deviation_lines(view)  # the assumptions are on the verdict line
    lines.append(f"  re-derived from the embedded design{' = ' + printable(design) if design else ''}"
                 f"{' with ' + printable(params) if params else ''}")
    if design is None and isinstance(recorded, Mapping):
        lines.append(f"  the design file's values are as certify recorded them; give --design "
                     f"{shown(recorded.get('design_file'))} to compare with the file itself")
    elif design is not None and isinstance(recorded, Mapping) and recorded.get("changes"):
        lines.append(f"  note: certify recorded {len(recorded['changes'])} value(s) differing from "
                     f"{shown(recorded.get('design_file'))}; the embedded design equals {printable(design)}")
    return lines
