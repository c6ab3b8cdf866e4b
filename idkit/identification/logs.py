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
#: Characters of a block the fast path may parse.
_CHARS = re.compile(r"[0-9eE.,+\-\r\n]*")
#: Largest cell accepted (Python's csv module refuses larger fields).
MAX_CELL = 128 * 1024
#: Characters read per block.
_BLOCK_CHARS = 1 << 20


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


def _fast_block(lines: list[str], ncol: int) -> np.ndarray | None:
    """A block of plain-number rows parsed in C, or None when it needs the row-by-row reader.

    Only digits, signs, points, exponents, commas and newlines pass the character
    check (so no ``nan``, ``inf``, ``1_0``, hexadecimal, blanks or quotes); numpy's
    reader then refuses malformed numbers, empty cells and ragged rows, and blank
    lines (which it would skip) are looked for explicitly.
    """
    text = "".join(lines)
    ok = bool(_CHARS.fullmatch(text)) and text[0] not in "\r\n" and "\n\n" not in text and "\n\r\n" not in text
    del text
    if not ok:
        return None
    try:
        block = np.loadtxt(lines, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        return None
    return block if block.shape[1] == ncol else None


def read_log(path: str | Path, *, time_column: str = "t", required: Iterable[str] = (),
             min_samples: int = MIN_SAMPLES) -> Log:
    """Read and validate a CSV log, streaming.

    The file is read in blocks of about 1 MB: a block of plain numbers is
    parsed by numpy's C reader, and a block that is not (or that the reader
    refuses) is parsed row by row to name its first bad cell; the values are
    kept as floats (8 bytes a cell), so memory stays within a few times the
    file size.  A UTF-8 byte-order mark is accepted.  A
    cell is a plain decimal number: ``1_0``, ``nan``, ``inf``, hexadecimal and
    non-ASCII digits are refused.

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
    from idkit.textfiles import refuse_special_file

    refuse_special_file(p, DataError, "CSV log")  # a FIFO would block, /dev/zero never end (issue 21)
    try:
        fh = open(p, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise DataError("file not found", file=p) from None
    except IsADirectoryError:
        raise DataError("is a directory, not a CSV log", file=p) from None
    except PermissionError:
        raise DataError("permission denied (cannot read)", file=p) from None
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror or exc}", file=p) from None
    blocks: list[np.ndarray] = []
    n = 0
    blank_run = 0
    with fh:
        try:
            line = fh.readline()
            while line and not line.strip():
                line = fh.readline()
            if not line:
                raise DataError("empty file (no header row)", file=p)
            first = next(csv.reader([line]), [])
            header = [h.strip() for h in first]
            if len(set(header)) != len(header):
                dup = sorted({h for h in header if header.count(h) > 1})[0]
                raise DataError("duplicated column name in header", file=p, column=dup)
            for name in [time_column, *required]:
                if name not in header:
                    raise DataError(f"missing column (header has: {', '.join(header)[:200]})", file=p,
                                    column=name)
            ncol = len(header)
            match = _NUMBER.fullmatch
            while True:
                lines = fh.readlines(_BLOCK_CHARS)
                if not lines:
                    break
                if not lines[-1].endswith("\n"):
                    lines[-1] += "\n"
                block = _fast_block(lines, ncol) if not blank_run else None
                if block is not None:  # the common case: the block parsed by numpy's C reader
                    n += block.shape[0]
                    blocks.append(block)
                    continue
                buf = array("d")
                for row in csv.reader(lines):  # row by row, to name the first bad cell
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
                    buf.extend(map(float, row))
                if len(buf):
                    blocks.append(np.frombuffer(buf, dtype=float).reshape(-1, ncol))
        except csv.Error as exc:
            raise DataError(f"{_where_row(n + 1)}: not CSV: {exc} (a cell may hold at most 128 KiB)", file=p) \
                from None
        except UnicodeDecodeError as exc:
            raise DataError(f"not UTF-8 text (byte {exc.start} of a block after data row {n})", file=p) from None
        except OSError as exc:
            raise DataError(f"cannot read: {exc.strerror or exc}", file=p) from None
    if n < min_samples:
        raise DataError(f"too few samples: {n} data rows, need at least {min_samples}", file=p)
    arr = np.empty((ncol, n))  # one contiguous row per column, filled block by block
    k = 0
    for block in blocks:
        bad = ~np.isfinite(block)
        if bad.any():  # a plain number too large for a float (1e999)
            i, j = (int(v) for v in np.argwhere(bad)[0])
            raise DataError(f"{_where_row(k + i + 1)}: not a finite number (overflows a float)", file=p,
                            column=header[j])
        arr[:, k:k + block.shape[0]] = block.T
        k += block.shape[0]
    del blocks
    it = header.index(time_column)
    t = arr[it]
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 2  # data row of the offending (second) sample
        what = "duplicated time" if dt[bad[0]] == 0 else "time decreases"
        raise DataError(f"{_where_row(i)}: {what} ({t[i - 2]:g} then {t[i - 1]:g}); time must increase strictly",
                        file=p, column=time_column)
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
