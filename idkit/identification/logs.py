"""Reading and validating CSV data logs.

A log is a CSV file with a header row and a time column.  The numbers are parsed by
pandas' C reader (:func:`pandas.read_csv`, never ``eval``) once a byte screen has
passed the file as plain numbers; a file the screen or pandas refuses is read again
row by row with idkit's rules, to name its first bad cell.  Problems are reported
as one-line :class:`~idkit.errors.DataError` naming the file, the column and
the row.  Rows are reported as *data rows*, 1-based, counting the first row
after the header as data row 1 (file line = data row + 1); the message says so.

Columns map to model signals by name, or through ``COLUMN=signal`` mappings
(``--map`` on the command line).
"""
from __future__ import annotations

import csv
import io
import math
import re
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from idkit.errors import DataError

__all__ = ["Log", "read_log", "parse_mapping", "signal_columns", "MIN_SAMPLES", "MAX_CELL"]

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


#: A log cell: a plain decimal number (ASCII digits, optional sign, point and exponent; no ``_``).
_NUMBER = re.compile(r"[ \t]*[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t]*")
#: Bytes of a body pandas may parse: digits, exponents, points, signs, commas, blanks and line ends
#: (no letters, so no ``nan``, ``inf``, ``True``, hexadecimal; no quotes, no ``_``, nothing non-ASCII).
_SCREEN = b"0123456789eE.,+- \t\r\n"
#: Largest cell accepted (Python's csv module refuses larger fields).
MAX_CELL = 128 * 1024
_BOM = b"\xef\xbb\xbf"


def _bad_cell(p: str, i: int, header: list[str], row: list[str]) -> DataError:
    """The error for the first cell of ``row`` that is not a finite plain number."""
    for j, cell in enumerate(row):
        s = cell.strip()
        col = header[j]
        if not s:
            return DataError(f"{_where_row(i)}: empty cell", file=p, column=col)
        if s.lower().lstrip("+-") in ("nan", "inf", "infinity"):
            return DataError(f"{_where_row(i)}: {s!r} is not a finite number", file=p, column=col)
        if _NUMBER.fullmatch(cell) is None:
            hint = " (digit separators '_' are not accepted)" if "_" in s else ""
            return DataError(f"{_where_row(i)}: not a number: {s[:30]!r}{hint}", file=p, column=col)
    return DataError(f"{_where_row(i)}: bad cell", file=p)


def _read_bytes(p: str) -> bytes:
    """The file's bytes; one-line errors for what cannot be read."""
    from idkit.textfiles import refuse_special_file

    refuse_special_file(p, DataError, "CSV log")  # a FIFO would block, /dev/zero never end (issue 21)
    try:
        with open(p, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise DataError("file not found", file=p) from None
    except IsADirectoryError:
        raise DataError("is a directory, not a CSV log", file=p) from None
    except PermissionError:
        raise DataError("permission denied (cannot read)", file=p) from None
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror or exc}", file=p) from None
    return raw


def _split_header(raw: bytes, p: str) -> tuple[list[str], int]:
    """The header's column names (a byte-order mark and blank lines before it skipped), where the data start."""
    pos = len(_BOM) if raw.startswith(_BOM) else 0
    while True:
        end = raw.find(b"\n", pos)
        line = raw[pos:] if end < 0 else raw[pos:end + 1]
        if not line:
            raise DataError("empty file (no header row)", file=p)
        if line.strip():
            break
        pos = len(raw) if end < 0 else end + 1
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text (byte {pos + exc.start} of the header)", file=p) from None
    if "\r" in text.rstrip("\r\n"):
        raise DataError("line ends are bare carriage returns (CR): save the file with LF or CR LF line ends", file=p)
    try:
        first = next(csv.reader([text]), [])
    except csv.Error as exc:
        raise DataError(f"header: not CSV: {exc} (a cell may hold at most 128 KiB)", file=p) from None
    return [h.strip() for h in first], pos + len(line)


def _check_header(header: list[str], p: str, names: Iterable[str]) -> None:
    if "" in header:
        raise DataError(f"header: column {header.index('') + 1} has no name (a trailing comma?)", file=p)
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})[0]
        raise DataError("duplicated column name in header", file=p, column=dup)
    for name in names:
        if name not in header:
            raise DataError(f"missing column (header has: {', '.join(header)[:200]})", file=p, column=name)


def _parse_fast(raw: bytes, start: int, ncol: int) -> np.ndarray | None:
    """``(ncol, n)`` values parsed by pandas' C reader, or None when the body needs the row-by-row reader.

    Only plain-number bytes are given to pandas (a C-speed ``bytes.translate`` screen); pandas then
    refuses malformed numbers, empty cells, blank lines and rows with too many or too few cells, and
    a non-finite value (``1e999``) or a column count other than the header's sends the file to the
    row-by-row reader, which names the first bad cell.
    """
    end = len(raw)
    while end > start and raw[end - 1] in b"\r\n":  # blank lines at the end are allowed
        end -= 1
    if end == start or len(raw.translate(None, _SCREEN)) != len(raw[:start].translate(None, _SCREEN)):
        return None  # a byte other than those of plain numbers after the header
    import pandas as pd

    trailing = raw[end:] not in (b"", b"\n", b"\r\n", b"\r")  # blank lines at the end: give pandas the rows only
    fh = io.BytesIO(raw[start:end] if trailing else raw)  # bytes are shared, not copied, when not sliced
    fh.seek(0 if trailing else start)
    try:
        df = pd.read_csv(fh, header=None, dtype=float, engine="c", na_filter=False, skip_blank_lines=False)
    except (ValueError, pd.errors.ParserError):
        return None
    if df.shape[1] != ncol:
        return None
    arr = np.empty((ncol, len(df)))  # one contiguous row per column
    for j in range(ncol):
        arr[j] = df[j].to_numpy()
    del df
    return arr if np.isfinite(arr).all() else None


def _parse_checked(raw: bytes, start: int, p: str, header: list[str]) -> np.ndarray:
    """``(ncol, n)`` values read row by row with idkit's rules; the first bad cell raises its DataError."""
    ncol = len(header)
    try:
        text = raw[start:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text (byte {exc.start} after the header)", file=p) from None
    buf = array("d")
    n = blank_run = 0
    match = _NUMBER.fullmatch
    try:
        for row in csv.reader(io.StringIO(text, newline="")):
            if not any(c.strip() for c in row):
                blank_run += 1  # blank lines are allowed only at the end
                continue
            if blank_run:
                raise DataError(f"{_where_row(n + 1)}: blank line inside the data", file=p)
            n += 1
            if len(row) != ncol:
                raise DataError(f"{_where_row(n)}: has {len(row)} cells, header has {ncol}", file=p)
            if not all(map(match, row)):
                raise _bad_cell(p, n, header, row)
            vals = [float(c) for c in row]
            if not all(map(math.isfinite, vals)):  # a plain number too large for a float (1e999)
                col = header[[math.isfinite(v) for v in vals].index(False)]
                raise DataError(f"{_where_row(n)}: not a finite number (overflows a float)", file=p, column=col)
            buf.extend(vals)
    except csv.Error as exc:
        raise DataError(f"{_where_row(n + 1)}: not CSV: {exc} (a cell may hold at most 128 KiB)", file=p) from None
    return np.ascontiguousarray(np.frombuffer(buf, dtype=float).reshape(-1, ncol).T)


def _check_time(t: np.ndarray, p: str, time_column: str) -> None:
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 2  # data row of the offending (second) sample
        what = "duplicated time" if dt[bad[0]] == 0 else "time decreases"
        raise DataError(f"{_where_row(i)}: {what} ({t[i - 2]:g} then {t[i - 1]:g}); time must increase strictly",
                        file=p, column=time_column)


def _warn_quantised_time(t: np.ndarray, p: str, time_column: str) -> None:
    """Warn when the time stamps are so large that a float holds them coarsely (an epoch offset, issue 21).

    A double near ``|t|`` is exact to ``spacing(|t|)``: at 1e12 s that is 1.2e-4 s, an eighth of a
    1 ms sample interval, so every interval the fit integrates over is off by up to that much.
    """
    if t.size < 2:
        return
    step = float(np.median(np.diff(t)))
    ulp = float(np.spacing(np.max(np.abs(t))))
    if step > 0 and ulp > 1e-3 * step:  # 0.1 % of an interval: a Unix-epoch log at 1 ms (2.4e-4) passes
        import sys

        print(f"idkit: warning: file {p}, column '{time_column}': time stamps near {np.max(np.abs(t)):.3g} s are "
              f"held to {ulp:.2g} s by a float ({ulp / step:.2g} of the {step:.3g} s sample interval); subtract "
              "the start time so the log starts near 0", file=sys.stderr, flush=True)


def read_log(path: str | Path, *, time_column: str = "t", required: Iterable[str] = (),
             min_samples: int = MIN_SAMPLES) -> Log:
    """Read and validate a CSV log.

    The numbers are parsed by pandas' C reader when a byte screen passes the data as plain
    numbers (digits, signs, points, exponents, commas, blanks); otherwise, or when pandas refuses
    a cell, the file is read row by row with idkit's rules to name its first bad cell.  A UTF-8
    byte-order mark is accepted.  A cell is a plain decimal number: ``1_0``, ``nan``, ``inf``,
    ``True``, hexadecimal and non-ASCII digits are refused.  Memory: the file's bytes plus 8 bytes
    a cell (measured by ``benchmarks/bench_logs.py``).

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
        Columns are rows of one column-major array (no copies).

    Raises
    ------
    DataError
        Unreadable file, missing column, empty/NaN/non-numeric cell, a cell
        over 128 KiB, ragged row, non-increasing or duplicated time, too few
        samples.
    """
    p = str(path)
    if not p:
        raise DataError("empty file name (expected a CSV log)")
    raw = _read_bytes(p)
    header, start = _split_header(raw, p)
    _check_header(header, p, [time_column, *required])
    arr = _parse_fast(raw, start, len(header))
    if arr is None:
        arr = _parse_checked(raw, start, p, header)
    del raw
    if arr.shape[1] < min_samples:
        raise DataError(f"too few samples: {arr.shape[1]} data rows, need at least {min_samples}", file=p)
    it = header.index(time_column)
    t = arr[it]
    _check_time(t, p, time_column)
    _warn_quantised_time(t, p, time_column)
    cols = {h: arr[j] for j, h in enumerate(header) if j != it}
    return Log(path=p, time=t, columns=cols, time_column=time_column)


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
