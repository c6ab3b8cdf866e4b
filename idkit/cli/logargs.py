"""Command-line options that read a log: time column, column map, input hold and the preprocessing steps.

Shared by ``idkit identify``, ``idkit predict`` and ``idkit compare``:
``--trim T0:T1``, ``--resample DT``, ``--lowpass HZ`` and ``--detrend
constant|linear`` apply :func:`idkit.identification.preprocess.preprocess`
(in that order) to every log after reading it.
"""
from __future__ import annotations

import argparse
import math
from typing import Any

from idkit.errors import DataError
from idkit.identification.inputs import HOLDS
from idkit.identification.logs import Log, read_log
from idkit.identification.preprocess import DETRENDS, preprocess

__all__ = ["add_log_arguments", "read_preprocessed", "preprocessing_record", "HOLD_HELP"]

#: Help text of ``--hold``.
HOLD_HELP = ("input reconstruction between samples (default: automatic, printed: bandlimited when the log is "
             "uniformly sampled and the input energy above 0.75 Nyquist is below 1e-8 of the total, "
             "i.e. periodic and band-limited; else foh; within a factor 10 of that threshold, or when the "
             "other hold would move an estimate by more than 0.2 sd, the better-fitting of the two is kept; "
             "a staircase from a DAC or sample-and-hold wants zoh)")


def add_log_arguments(ap: argparse.ArgumentParser) -> None:
    """Add ``--map``, ``--hold``, ``--time-column`` and the preprocessing options to ``ap``.

    Parameters
    ----------
    ap : ArgumentParser
        The command's parser.
    """
    ap.add_argument("--map", action="append", default=[], metavar="COLUMN=signal",
                    help="read model signal from log column COLUMN; repeatable (default: columns named as the "
                         "signals)")
    ap.add_argument("--hold", choices=HOLDS, default=None, help=HOLD_HELP)
    ap.add_argument("--time-column", default="t", metavar="NAME", help="time column of the logs (default: t)")
    ap.add_argument("--trim", default=None, metavar="T0:T1",
                    help="keep the samples with T0 <= t <= T1 (either side may be empty) (default: all)")
    ap.add_argument("--resample", type=float, default=None, metavar="DT",
                    help="resample every column onto a uniform grid of interval DT s, linear interpolation, "
                         "low-pass filtered first when slower (default: as logged)")
    ap.add_argument("--lowpass", type=float, default=None, metavar="HZ",
                    help="zero-phase 4th-order Butterworth low-pass of every column at HZ (default: none)")
    ap.add_argument("--detrend", choices=DETRENDS, default=None,
                    help="remove each column's mean or line; only for models of deviations from an operating "
                         "point (default: none)")


def _trim_window(text: str | None) -> tuple[float | None, float | None] | None:
    if text is None:
        return None
    lo, sep, hi = text.partition(":")
    if not sep:
        raise DataError(f"--trim {text!r}: expected T0:T1 (either side may be empty)")
    out = []
    for s in (lo, hi):
        s = s.strip()
        if not s:
            out.append(None)
            continue
        try:
            v = float(s) if s.isascii() and "_" not in s else math.nan
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            raise DataError(f"--trim {text!r}: {s!r} is not a finite number")
        out.append(v)
    return out[0], out[1]


def preprocessing_record(a: argparse.Namespace) -> dict[str, Any]:
    """The preprocessing asked for, as recorded in the output files (empty when none).

    Parameters
    ----------
    a : Namespace
        Parsed options of :func:`add_log_arguments`.
    """
    rec: dict[str, Any] = {}
    window = _trim_window(a.trim)
    if window is not None:
        rec["trim"] = list(window)
    for key in ("resample", "lowpass", "detrend"):
        if getattr(a, key) is not None:
            rec[key] = getattr(a, key)
    return rec


def read_preprocessed(path: str, a: argparse.Namespace) -> Log:
    """Read the log at ``path`` and apply the preprocessing options of ``a``.

    Parameters
    ----------
    path : str
        CSV log.
    a : Namespace
        Parsed options of :func:`add_log_arguments`.
    """
    log = read_log(path, time_column=a.time_column)
    rec = preprocessing_record(a)
    if not rec:
        return log
    return preprocess(log, trim_to=_trim_window(a.trim), dt=a.resample, cutoff=a.lowpass, detrend_kind=a.detrend)
