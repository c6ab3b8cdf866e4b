"""Reading and validating CSV data logs.

A log is a CSV file with a header row and a time column.  Every cell is
parsed as a float with :func:`float` (never ``eval``).  Problems are reported
as one-line :class:`~idkit.errors.DataError` naming the file, the column and
the row.  Rows are reported as *data rows*, 1-based, counting the first row
after the header as data row 1 (file line = data row + 1); the message says so.

Columns map to model signals by name, or through ``COLUMN=signal`` mappings
(``--map`` on the command line).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from idkit.errors import DataError

__all__ = ["Log", "read_log", "parse_mapping", "signal_columns", "MIN_SAMPLES"]

#: Fewest samples accepted in a log.
MIN_SAMPLES = 10


@dataclass(frozen=True)
class Log:
    """A validated data log.

    Attributes
    ----------
    path : str
        File the log was read from.
    time : ndarray
        Strictly increasing sample times, shape ``(N,)``.
    columns : dict
        ``{column name: ndarray (N,)}`` for every non-time column.
    time_column : str
        Name of the time column.
    """

    path: str
    time: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    time_column: str = "t"

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.time.size)

    @property
    def dt(self) -> float:
        """Mean sample interval."""
        return float((self.time[-1] - self.time[0]) / (self.n - 1))

    @property
    def uniform(self) -> bool:
        """Whether the sampling is uniform to within 1e-4 of the mean interval."""
        d = np.diff(self.time)
        return bool(np.max(np.abs(d - self.dt)) <= 1e-4 * self.dt)


def _where_row(i: int) -> str:
    return f"data row {i} (file line {i + 1})"


def read_log(path: str | Path, *, time_column: str = "t", required: Iterable[str] = (),
             min_samples: int = MIN_SAMPLES) -> Log:
    """Read and validate a CSV log.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row.
    time_column : str
        Name of the time column.
    required : iterable of str
        Columns that must be present (besides time).
    min_samples : int
        Fewest data rows accepted.

    Returns
    -------
    Log

    Raises
    ------
    DataError
        Unreadable file, missing column, empty/NaN/non-numeric cell, ragged
        row, non-increasing or duplicated time, too few samples.
    """
    p = str(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise DataError("file not found", file=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read: {exc}", file=p) from None
    # drop fully blank trailing lines
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    if not rows:
        raise DataError("empty file (no header row)", file=p)
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})[0]
        raise DataError("duplicated column name in header", file=p, column=dup)
    for name in [time_column, *required]:
        if name not in header:
            raise DataError(f"missing column (header has: {', '.join(header)})", file=p, column=name)
    data = rows[1:]
    if len(data) < min_samples:
        raise DataError(f"too few samples: {len(data)} data rows, need at least {min_samples}", file=p)
    ncol = len(header)
    arr = np.empty((len(data), ncol))
    for i, row in enumerate(data, start=1):
        if len(row) != ncol:
            raise DataError(f"{_where_row(i)}: has {len(row)} cells, header has {ncol}", file=p)
        for j, cell in enumerate(row):
            s = cell.strip()
            if not s:
                raise DataError(f"{_where_row(i)}: empty cell", file=p, column=header[j])
            try:
                v = float(s)
            except ValueError:
                raise DataError(f"{_where_row(i)}: not a number: {s[:30]!r}", file=p, column=header[j]) from None
            if not math.isfinite(v):
                raise DataError(f"{_where_row(i)}: {s!r} is not a finite number", file=p, column=header[j])
            arr[i - 1, j] = v
    it = header.index(time_column)
    t = arr[:, it]
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 2  # data row of the offending (second) sample
        what = "duplicated time" if dt[bad[0]] == 0 else "time decreases"
        raise DataError(f"{_where_row(i)}: {what} ({t[i - 2]:g} then {t[i - 1]:g}); time must increase strictly",
                        file=p, column=time_column)
    cols = {h: arr[:, j].copy() for j, h in enumerate(header) if j != it}
    return Log(path=p, time=t.copy(), columns=cols, time_column=time_column)


def parse_mapping(items: Sequence[str] | None, *, what: str = "--map") -> dict[str, str]:
    """Parse ``COLUMN=signal`` items into ``{signal: column}``.

    Raises
    ------
    DataError
        On an item without ``=`` or with an empty side, or a signal mapped twice.
    """
    out: dict[str, str] = {}
    for item in items or ():
        col, sep, sig = item.partition("=")
        col, sig = col.strip(), sig.strip()
        if not sep or not col or not sig:
            raise DataError(f"{what} {item!r}: expected COLUMN=signal")
        if sig in out:
            raise DataError(f"{what}: signal {sig!r} mapped twice")
        out[sig] = col
    return out


def signal_columns(log: Log, signals: Sequence[str], mapping: Mapping[str, str] | None = None, *,
                   optional: bool = False) -> dict[str, np.ndarray]:
    """Arrays of the named model signals, read by name or through ``mapping``.

    Parameters
    ----------
    log : Log
        The validated log.
    signals : sequence of str
        Model signal names (inputs or outputs).
    mapping : dict, optional
        ``{signal: column}`` overrides (from :func:`parse_mapping`).
    optional : bool
        When true, signals without a column are skipped instead of raising.

    Raises
    ------
    DataError
        When a signal has no column (and ``optional`` is false).
    """
    mapping = dict(mapping or {})
    out: dict[str, np.ndarray] = {}
    for s in signals:
        col = mapping.get(s, s)
        if col in log.columns:
            out[s] = log.columns[col]
        elif col == log.time_column:
            out[s] = log.time
        elif not optional:
            hint = f" (mapped from --map {col}={s})" if s in mapping else " (use --map COLUMN=" + s + ")"
            raise DataError(f"missing column for model signal {s!r}{hint}", file=log.path, column=col)
    return out
