"""``idkit design-experiment``: the input that makes the identification's intervals smallest.

``idkit design-experiment --model M|plant.py [--option key=value ...] [--params result.json]
[--free NAME ...] [--fix NAME=VALUE ...] --duration T --dt DT --u-min A --u-max B [--rate-max R]
[--state-limit NAME=LO:HI ...] [--criterion D|A|E] [--basis multisine|piecewise-constant]
[--band LO:HI] [--levels N] [--robust samples:N] [--seed S] [--noise OUTPUT=SIGMA ...]
[--max-iter N] [--force] [--no-progress] --out DIR``

Writes ``DIR/input.csv`` (``t, u``, ready to play on the rig), ``DIR/design.json``
(criterion, predicted standard deviation of every free parameter for the design and
for the baselines of the same limits, predicted improvement, constraint margins) and
``DIR/design.png``, all at once (a staging folder renamed into place).  The noise
levels come from ``--params`` (its ``info.noise_std``) or ``--noise``; they name the
measured outputs.  Exit codes: 2 bad input (infeasible limits, a duration shorter
than the slowest time constant, unknown names, no free parameter), 3 a parameter
combination no admissible input identifies (named), 1 a design that does not improve
on the baselines (nothing written).

Example::

    idkit design-experiment --model piezo_boucwen --option input=u --fix M=1 --noise x=5e-3 \\
        --duration 10 --dt 0.002 --u-min -2.5 --u-max 2.5 --out piezo_design
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Sequence

from idkit.cli.main import OneLineParser, usage_hint
from idkit.errors import DataError

__all__ = ["main", "parse_limit", "parse_values"]


class _Parser(OneLineParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        # the dispatcher names the command; a "did you mean" for a mistyped option or choice
        raise DataError(f"{' '.join(message.split())}{usage_hint(self, message)} (see {self.prog} --help)")


def parse_values(items: Sequence[str] | None, option: str) -> dict[str, float]:
    """``NAME=VALUE`` items as floats (never evaluated)."""
    out: dict[str, float] = {}
    for it in items or ():
        k, sep, v = it.partition("=")
        try:
            x = float(v)
        except ValueError:
            x = math.nan
        if not sep or not k.strip() or not math.isfinite(x):
            raise DataError(f"{option} {it!r}: expected NAME=NUMBER")
        out[k.strip()] = x
    return out


def parse_limit(item: str) -> tuple[str, tuple[float, float]]:
    """``NAME=LO:HI`` -> ``(NAME, (LO, HI))``."""
    k, sep, v = item.partition("=")
    lo, sep2, hi = v.partition(":")
    try:
        a, b = float(lo), float(hi)
    except ValueError:
        a = b = math.nan
    if not (sep and sep2 and k.strip()) or not (math.isfinite(a) and math.isfinite(b)):
        raise DataError(f"--state-limit {item!r}: expected NAME=LO:HI")
    return k.strip(), (a, b)


_EPILOG = """example:
  idkit design-experiment --model piezo_boucwen --option input=u --fix M=1 --noise x=5e-3 \\
      --duration 10 --dt 0.002 --u-min -2.5 --u-max 2.5 --out piezo_design

Writes DIR/input.csv (t, u), DIR/design.json and DIR/design.png at once. Exit codes: 2 bad input,
3 a parameter combination no admissible input identifies (named), 1 no improvement on the baselines."""


def _parser() -> _Parser:
    ap = _Parser(prog="idkit design-experiment", formatter_class=argparse.RawDescriptionHelpFormatter,
                 description="Design the input that makes the identification's 95 % intervals smallest.",
                 epilog=_EPILOG)
    add = ap.add_argument
    add("--model", required=True, help="required: built-in name, plug-in or plant file path/to/plant.py[:factory]")
    add("--option", action="append", default=[], metavar="KEY=VALUE",
        help="model build option, repeatable (default: the --params result's, else none)")
    add("--params", help="result.json of a previous identification: values, noise levels, sd (default: nominal values)")
    add("--free", nargs="+", action="extend", default=None, metavar="NAME",
        help="parameters to design for (default: identification's default free set)")
    add("--fix", action="append", default=[], metavar="NAME=VALUE", help="hold a parameter, repeatable (default: none)")
    add("--duration", type=float, required=True, help="required: length of the experiment [s]")
    add("--dt", type=float, required=True, help="required: sample interval [s]")
    add("--u-min", type=float, required=True, help="required: lowest input value")
    add("--u-max", type=float, required=True, help="required: highest input value")
    add("--rate-max", type=float, default=None, help="largest |du/dt| (default: unlimited)")
    add("--state-limit", action="append", default=[], metavar="NAME=LO:HI",
        help="state limit, repeatable (default: the model's declared limits, e.g. the EHS stroke)")
    add("--criterion", default="D", help="D (log det), A (trace of the covariance) or E (smallest eigenvalue); default D")
    add("--basis", default="multisine", help="multisine or piecewise-constant (default multisine)")
    add("--band", default=None, metavar="LO:HI", help="multisine band [Hz] (default 1/T to min(50/T, 0.1 Nyquist))")
    add("--levels", type=int, default=None, help="levels of the piecewise-constant input (default 2.5 T f_hi)")
    add("--robust", default=None, metavar="samples:N", help="average the criterion over N parameter samples (default: nominal only)")
    add("--seed", type=int, default=0, help="seed of the baselines, the start and the samples (default 0)")
    add("--noise", action="append", default=[], metavar="OUTPUT=SIGMA",
        help="noise level of a measured output, repeatable (default: the --params result's)")
    add("--max-iter", type=int, default=60, help="IPOPT iterations (default 60)")
    add("--force", action="store_true", help="replace an existing non-empty --out folder (default: refuse)")
    add("--no-progress", action="store_true", help="no progress bar (default: a bar on stderr)")
    add("--out", required=True, help="required: output folder")
    return ap


def _robust(text: str | None) -> int:
    if text is None:
        return 0
    head, sep, n = text.partition(":")
    if head != "samples" or not sep or not n.isdigit() or int(n) < 1:
        raise DataError(f"--robust {text!r}: expected samples:N with N >= 1 (omit --robust for the nominal design)")
    return int(n)


def _band(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    try:
        return float(lo), float(hi)
    except ValueError:
        raise DataError(f"--band {text!r}: expected LO:HI in Hz") from None


class _LazyBar:
    """A tqdm bar on stderr opened at the first IPOPT iteration (a refused request prints only its error line)."""

    def __init__(self, total: int) -> None:
        self.total, self._bar = total, None

    def update(self, n: int = 1) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, unit="it", desc="design-experiment (IPOPT)", file=sys.stderr,
                             leave=False)
        self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


_NUMERIC = ("--duration", "--dt", "--u-min", "--u-max", "--rate-max")


def _join_negative_numbers(argv: Sequence[str]) -> list[str]:
    """``--u-min -1e-3`` -> ``--u-min=-1e-3`` (argparse takes ``-1e-3`` for an option)."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        a = argv[i]
        if a in _NUMERIC and i + 1 < len(argv) and argv[i + 1].startswith("-") and not argv[i + 1].startswith("--"):
            try:
                float(argv[i + 1])
            except ValueError:
                out.append(a)
                continue
            out.append(f"{a}={argv[i + 1]}")
            next(it)
            continue
        out.append(a)
    return out


def main(argv: list[str]) -> int:
    """Run ``idkit design-experiment``; returns the exit code."""
    from idkit.api import design_experiment
    from idkit.cli.identify import parse_options
    from idkit.jsonio import check_output_dir

    a = _parser().parse_args(_join_negative_numbers(argv))
    check_output_dir(a.out, force=a.force, inputs=[a.params])
    limits = dict(parse_limit(s) for s in a.state_limit)
    bar = None if a.no_progress else _LazyBar(a.max_iter)
    try:
        res = design_experiment(a.model, duration=a.duration, dt=a.dt, u_min=a.u_min, u_max=a.u_max, params=a.params,
                                options=parse_options(a.option) if a.option else None, free=a.free,
                                fixed=parse_values(a.fix, "--fix"), rate_max=a.rate_max, state_limits=limits,
                                criterion=a.criterion, basis=a.basis, band=_band(a.band), levels=a.levels,
                                robust=_robust(a.robust), seed=a.seed, noise=parse_values(a.noise, "--noise"),
                                max_iter=a.max_iter, bar=bar)
    finally:
        if bar is not None:
            bar.close()
    print(res.summary())
    res.write_folder(a.out, force=a.force)
    print(f"design-experiment: wrote {a.out}/input.csv, design.json, design.png")
    return 0
