"""Logs from in-memory tables: a pandas DataFrame, a mapping of columns, or a numpy array.

:func:`as_log` turns what a notebook user holds into the
:class:`~idkit.identification.logs.Log` the estimators read, with the checks
the CSV reader makes (a finite, strictly increasing time column, numeric
columns of equal length, at least ``MIN_SAMPLES`` rows) and one-line errors
naming the column and row.  Missing samples (``nan``) are kept: the estimator
masks missing output samples out of the cost and refuses a missing input.

* a **DataFrame**: the time is the column ``time_column`` or, without one, a
  numeric index (a ``DatetimeIndex``/``TimedeltaIndex`` is read in seconds
  from its first entry);
* a **mapping** ``{column: samples}`` with the time under ``time_column``;
* a **2-D array**: columns named by ``columns=``, or, given a model, in the
  order time, the model's inputs, then its outputs (all of them, or only the
  first; MATLAB's ``iddata(y, u)`` as one array).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from idkit.errors import DataError
from idkit.identification.logs import MIN_SAMPLES, Log

__all__ = ["as_log", "is_table"]


def is_table(data: Any) -> bool:
    """Whether ``data`` is an in-memory table :func:`as_log` reads (not a path or a Log)."""
    if isinstance(data, (Log, str, bytes)) or hasattr(data, "__fspath__"):
        return False
    return isinstance(data, (Mapping, np.ndarray)) or hasattr(data, "columns") and hasattr(data, "index")


def _frame_columns(df: Any, time_column: str, name: str) -> dict[str, np.ndarray]:
    """Columns of a DataFrame, the time first (from the column or the index)."""
    import pandas as pd

    cols: dict[str, np.ndarray] = {}
    if time_column in df.columns:
        cols[time_column] = df[time_column].to_numpy()
    else:
        idx = df.index
        if isinstance(idx, pd.DatetimeIndex):
            t = (idx - idx[0]).total_seconds().to_numpy()
        elif isinstance(idx, pd.TimedeltaIndex):
            t = idx.total_seconds().to_numpy()
        elif pd.api.types.is_numeric_dtype(idx) and not isinstance(idx, pd.RangeIndex):
            t = idx.to_numpy()
        else:
            raise DataError(f"no time column {time_column!r} and no numeric or datetime index (columns: "
                            f"{', '.join(map(str, df.columns))}; give time_column=NAME)", file=name)
        cols[time_column] = t
    for c in df.columns:
        if c != time_column:
            cols[str(c)] = df[c].to_numpy()
    return cols


def _array_columns(arr: np.ndarray, columns: Sequence[str] | None, model: Any, time_column: str,
                   name: str) -> dict[str, np.ndarray]:
    """Columns of a 2-D array, named by ``columns`` or by the model (time, inputs, outputs)."""
    if arr.ndim != 2:
        raise DataError(f"a log array must be 2-D (samples x columns), got shape {arr.shape}", file=name)
    if columns is None:
        if model is None:
            raise DataError("a numpy array needs column names: give columns=[...] (time first) or the model",
                            file=name)
        columns = [time_column] + list(model.input_names) + list(model.output_names)
        if arr.shape[1] not in (len(columns), 1 + len(model.input_names) + 1):
            raise DataError(f"array has {arr.shape[1]} columns; model {model.name} reads time, inputs "
                            f"{', '.join(model.input_names) or '(none)'}, outputs {', '.join(model.output_names)} "
                            f"({len(columns)} columns): give columns=[...]", file=name)
        columns = columns[:arr.shape[1]]
    if len(columns) != arr.shape[1]:
        raise DataError(f"{len(columns)} column names for {arr.shape[1]} columns", file=name)
    if len(set(columns)) != len(columns):
        raise DataError(f"duplicate column names in {list(columns)}", file=name)
    return {str(c): arr[:, j] for j, c in enumerate(columns)}


def _numeric(col: str, v: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise DataError("column is not numeric", file=name, column=col) from None
    if a.ndim != 1:
        raise DataError(f"column must be one-dimensional, got shape {a.shape}", file=name, column=col)
    if np.any(np.isinf(a)):
        i = int(np.flatnonzero(np.isinf(a))[0])
        raise DataError(f"row {i + 1}: infinite value", file=name, column=col)
    return a


def as_log(data: Any, *, time_column: str = "t", columns: Sequence[str] | None = None, model: Any = None,
           name: str = "<table>") -> Log:
    """A :class:`~idkit.identification.logs.Log` from a DataFrame, a mapping of columns or a 2-D array.

    Parameters
    ----------
    data : DataFrame, mapping or ndarray
        The samples (see the module docstring for the layouts).
    time_column : str
        Name of the time column (default ``"t"``).
    columns : sequence of str, optional
        Column names of a 2-D array (time first).
    model : Model, optional
        Names the columns of a 2-D array given without ``columns``.
    name : str
        Name of the table in messages and in the result (``info.data``).

    Raises
    ------
    DataError
        No time, a non-numeric or infinite entry, columns of unequal length, a
        time that is missing, not finite or not strictly increasing, too few rows.
    """
    if isinstance(data, Log):
        return data
    if hasattr(data, "columns") and hasattr(data, "index"):
        raw = _frame_columns(data, time_column, name)
    elif isinstance(data, Mapping):
        raw = {str(k): v for k, v in data.items()}
        if time_column not in raw:
            raise DataError(f"no time column {time_column!r} (columns: {', '.join(raw)})", file=name)
    elif isinstance(data, np.ndarray):
        raw = _array_columns(np.asarray(data, dtype=float), columns, model, time_column, name)
    else:
        raise DataError(f"cannot read a log from a {type(data).__name__} (give a CSV path, a DataFrame, a "
                        f"mapping of columns or a 2-D array)", file=name)
    cols = {c: _numeric(c, v, name) for c, v in raw.items()}
    n = cols[time_column].size
    for c, v in cols.items():
        if v.size != n:
            raise DataError(f"column has {v.size} rows, the time column {n}", file=name, column=c)
    if n < MIN_SAMPLES:
        raise DataError(f"{n} rows: a log needs at least {MIN_SAMPLES}", file=name)
    t = cols.pop(time_column)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"row {int(bad[0]) + 1}: time is missing or not finite", file=name, column=time_column)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise DataError(f"row {i + 1}: time {t[i]:g} does not increase (previous {t[i - 1]:g})", file=name,
                        column=time_column)
    return Log(name, t, cols, time_column)
