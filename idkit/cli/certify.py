"""``idkit certify`` and ``idkit verify``.

``idkit certify DESIGN.toml [--set table.key=value ...] [--params result.json] [--out cert.json] [--plots DIR]``
prints the verdict (the certificate is written only with ``--out``) and exits 0 when certified, 1 when refuted or inconclusive, 2 on bad input.

``idkit verify cert.json [--design FILE]`` exits 0 when the certificate re-verifies from its
contents alone, 1 when it does not, and 2 when the file cannot be read or is
not a certificate at all (not JSON, wrong JSON types).  The output paths
(``--out``, ``--plots``) are checked before any work.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Mapping

from idkit.errors import CertificateError, DataError, DesignError
from idkit.jsonio import check_output_file, read_json, write_json_atomic

__all__ = ["certify_main", "verify_main", "load_identified", "write_json_atomic", "problem_from_design",
           "design_data_from_file"]

#: The error of ``idkit verify --params`` (and :func:`idkit.verify`) without a design file.
PARAMS_NEEDS_DESIGN = "--params needs --design (they are compared together with the certificate)"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise DesignError(f"{self.prog}: {message}")


def load_identified(path: str | Path) -> dict[str, tuple[float, float]]:
    """Read an identification result's 95 % intervals: ``{name: (lo, hi)}``.

    The file holds ``{"parameters": {name: {"value", "std", "ci95": [lo, hi], "fixed"}}}``;
    a fixed parameter (or one without ``ci95``) gives the degenerate interval ``(value, value)``.
    """
    p = str(path)
    data = read_json(p, what="result file")
    params = data.get("parameters") if isinstance(data, dict) else None
    if not isinstance(params, dict) or not params:
        raise DataError("no 'parameters' table", file=p, column="parameters")
    out: dict[str, tuple[float, float]] = {}
    for name, entry in params.items():
        if not isinstance(entry, dict):
            raise DataError("parameter entry is not a table", file=p, column=name)
        ci = entry.get("ci95")
        try:
            if ci is None or entry.get("fixed"):
                v = float(entry["value"])
                lo, hi = v, v
            else:
                lo, hi = float(ci[0]), float(ci[1])
        except (KeyError, TypeError, ValueError, IndexError, OverflowError):
            raise DataError("needs 'value' or 'ci95': [lo, hi]", file=p, column=name) from None
        if any(isinstance(v, bool) for v in ([entry.get("value")] + (ci if isinstance(ci, list) else []))):
            raise DataError("needs numbers, not true/false", file=p, column=name)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise DataError(f"bad interval [{lo}, {hi}]", file=p, column=name)
        out[name] = (lo, hi)
    return out


def problem_from_design(path: str, overrides: list[str], identified: Mapping[str, tuple[float, float]] | None):
    """Read and validate a design file and return ``(scenario_name, CertificationProblem)``.

    Parameters
    ----------
    path : str
        The design file (TOML); its ``scenario`` key selects the scenario module.
    overrides : list of str
        ``table.key=value`` overrides applied before validation (``--set``).
    identified : mapping or None
        Identified parameter intervals ``{name: (lo, hi)}`` (:func:`load_identified`),
        passed to the scenario's ``certification``; only those that change the problem are kept
        (:func:`idkit.certification.verify.effective_identified`).

    Returns
    -------
    (str, CertificationProblem)

    Raises
    ------
    DesignError
        Bad design file, unknown scenario, or a scenario without ``certification``.
    """
    from idkit.design import apply_overrides, read_toml
    from idkit.scenario import design_from_data

    from idkit.certification.verify import effective_identified

    data = apply_overrides(read_toml(path), overrides, file=path)
    mod, design = design_from_data(data, path)
    name = mod.NAME
    if not hasattr(mod, "certification"):
        raise DesignError(f"scenario {name!r} has no certification conditions", file=path, key="scenario")
    # only the identified ranges that change the problem are used (and embedded in the certificate)
    return name, mod.certification(design, identified=effective_identified(mod, design, identified))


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
    if not named:
        return
    mod, d = load_design(design, sets)
    runs = list(mod.runs(d)) if hasattr(mod, "runs") else []
    if runs:
        load_result(params).check_model(runs[0].plant)


def _summary(cert: Mapping[str, Any], out: str | None) -> str:
    lines = [f"design {cert['design']}: {cert['verdict'].upper()}"]
    for c in cert["conditions"]:
        mark = {True: "ok  ", False: "FAIL", None: "??  "}[c["holds"]]
        val = c["value"]
        lines.append(f"  [{mark}] {c['id']}: {c['expression']}  (margin {val:.6g})" if isinstance(val, float)
                     else f"  [{mark}] {c['id']}: {c['expression']}")
    for r in cert["riccati"]:
        res = r.get("residual")
        lines.append(f"  riccati {r['equation']}: exists={r['solution_exists']} P>0={r['positive_definite']} "
                     f"stabilizing={r['stabilizing']} residual={res if res is None else format(res, '.3g')}")
    gs = cert["gain_set"]
    if gs.get("box"):
        box = ", ".join(f"{g} in [{lo:.6g}, {hi:.6g}]" for g, (lo, hi) in gs["box"].items())
        lines.append(f"  gain box ({'verified' if gs['verified'] else 'NOT verified'}): {box}")
        for f in gs.get("faces") or []:
            lines.append(f"    {f['gain']} {f['side']} face: {f['bound_by']}"
                         + (f" {f['condition']}" if f.get("condition") else "") + f" ({f.get('note', '')})")
    elif gs.get("reason"):
        lines.append(f"  gain box: none ({gs['reason']})")
    for f in cert["findings"][:12]:
        lines.append(f"  - {f}")
    lines.append(f"  certificate written to {out}" if out else "  certificate not written (give --out FILE.cert.json)")
    return "\n".join(lines)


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
    _, problem = problem_from_design(args.design, sets, identified)
    out = args.out
    cert = certify(problem, box=not args.no_box, lmi=not args.no_lmi, plot_dir=args.plots)
    if out is not None:
        write_json_atomic(out, cert)
    if rejected is not None:
        print(f"WARNING: --allow-rejected: {args.params} {rejected}")
    print(_summary(cert, out))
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
        print(f"{args.cert}: certificate does NOT verify:")
        for p in problems:
            print(f"  - {p}")
        return 1
    print(f"{args.cert}: certificate verifies (design {cert.get('design')}, verdict {cert.get('verdict')}; "
          f"re-derived from the embedded design{' = ' + args.design if args.design else ''}"
          f"{' with ' + args.params if args.params else ''})")
    for n in notes:
        print(f"  note: {n}")
    return 0


def design_data_from_file(path: str, overrides: list[str] | None = None) -> dict[str, Any]:
    """The canonical data of a validated design file (what a certificate embeds as ``design_data``).

    Parameters
    ----------
    path : str
        The design file (TOML).
    overrides : list of str, optional
        ``table.key=value`` overrides (``--set``).
    """
    from idkit.design import design_to_dict
    from idkit.jsonio import to_jsonable
    from idkit.scenario import load_design

    _, design = load_design(path, list(overrides or []))
    return to_jsonable(design_to_dict(design))
