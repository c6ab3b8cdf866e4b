"""Preprocessing of a log before identification: trim, resample, low-pass filter, detrend, split.

Each function takes a :class:`~idkit.identification.logs.Log` (or anything
:func:`~idkit.identification.frames.as_log` reads) and returns a new Log; the
log's ``path`` names what was done (``"run.csv[trim 1:9]"``), so a result
records it.  :func:`preprocess` applies them in the order trim -> resample ->
low-pass -> detrend (the order MATLAB's System Identification Toolbox users
follow: cut the record, bring it to one rate, remove the noise band, then the
offsets), and :func:`split` cuts a log into estimation and validation parts.

* :func:`trim`: the samples with ``start <= t <= stop`` (time stamps kept, so a
  model that reads ``t`` sees the same times);
* :func:`resample`: onto the uniform grid ``t0, t0 + dt, ...`` by linear
  interpolation; when the new rate is lower, every column is first low-pass
  filtered at 0.8 of the new Nyquist frequency (anti-aliasing);
* :func:`lowpass`: zero-phase Butterworth filter (``scipy.signal.butter``,
  second-order sections, forward and backward so no delay is introduced;
  the effective order is twice ``order``); needs uniform sampling;
* :func:`detrend`: removes the mean (``"constant"``) or the least-squares line
  (``"linear"``) of each column.  A grey-box model whose equations hold for the
  physical signals is usually fitted on the raw signals: detrend only signals
  the model treats as deviations from an operating point;
* :func:`split`: the first ``fraction`` of the samples and the rest.

Missing samples (``nan``) are kept by trim, split and detrend (which uses the
samples present); resample and lowpass refuse a column with missing samples
(the filter would spread them): trim or fill it first.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from idkit.errors import DataError
from idkit.identification.frames import as_log
from idkit.identification.logs import MIN_SAMPLES, Log

__all__ = ["trim", "resample", "lowpass", "detrend", "split", "preprocess", "DETRENDS"]

#: Kinds :func:`detrend` removes.
DETRENDS: tuple[str, ...] = ("constant", "linear")


def _columns(log: Log, columns: Sequence[str] | None) -> list[str]:
    names = list(log.columns) if columns is None else list(columns)
    for c in names:
        if c not in log.columns:
            raise DataError(f"no such column (columns: {', '.join(log.columns)})", file=log.path, column=c)
    return names


def _retag(log: Log, tag: str, time: np.ndarray, cols: dict[str, np.ndarray]) -> Log:
    if time.size < MIN_SAMPLES:
        raise DataError(f"{tag}: {time.size} samples left, a log needs at least {MIN_SAMPLES}", file=log.path)
    return replace(log, path=f"{log.path}[{tag}]", time=time, columns=cols)


def trim(data: Any, start: float | None = None, stop: float | None = None) -> Log:
    """The samples with ``start <= t <= stop`` (either bound may be omitted).

    Parameters
    ----------
    data : Log or table
        The log.
    start, stop : float, optional
        Time window (the log's time stamps, kept).
    """
    log = as_log(data)
    lo = -math.inf if start is None else float(start)
    hi = math.inf if stop is None else float(stop)
    if not lo < hi:
        raise DataError(f"trim: start {lo:g} is not before stop {hi:g}", file=log.path)
    keep = (log.time >= lo) & (log.time <= hi)
    tag = f"trim {'' if start is None else f'{lo:g}'}:{'' if stop is None else f'{hi:g}'}"
    return _retag(log, tag, log.time[keep], {c: v[keep] for c, v in log.columns.items()})


def _need_complete(log: Log, names: Sequence[str], what: str) -> None:
    for c in names:
        bad = np.flatnonzero(~np.isfinite(log.columns[c]))
        if bad.size:
            raise DataError(f"{what}: row {int(bad[0]) + 1} is missing (filtering would spread it; trim the log or "
                            f"fill the gap first)", file=log.path, column=c)


def lowpass(data: Any, cutoff: float, *, order: int = 4, columns: Sequence[str] | None = None) -> Log:
    """Zero-phase Butterworth low-pass filter of the columns (default: all but the time).

    Parameters
    ----------
    data : Log or table
        The log (uniformly sampled).
    cutoff : float
        Cut-off frequency in Hz, below the Nyquist frequency.
    order : int
        Butterworth order of each pass (forward and backward: twice this in effect).
    columns : sequence of str, optional
        Columns to filter.
    """
    from scipy.signal import butter, sosfiltfilt

    log = as_log(data)
    if not log.uniform:
        raise DataError("lowpass: needs uniformly sampled data (resample first)", file=log.path,
                        column=log.time_column)
    nyq = 0.5 / log.dt
    if not (math.isfinite(cutoff) and 0 < cutoff < nyq):
        raise DataError(f"lowpass: cut-off {cutoff:g} Hz must be in (0, {nyq:g}) Hz (the Nyquist frequency)",
                        file=log.path)
    if not (isinstance(order, int) and 1 <= order <= 12):
        raise DataError(f"lowpass: order {order} must be an integer in 1..12", file=log.path)
    names = _columns(log, columns)
    _need_complete(log, names, "lowpass")
    sos = butter(order, cutoff / nyq, output="sos")
    cols = dict(log.columns)
    for c in names:
        cols[c] = sosfiltfilt(sos, cols[c])
    return _retag(log, f"lowpass {cutoff:g} Hz", log.time.copy(), cols)


def resample(data: Any, dt: float, *, columns: Sequence[str] | None = None) -> Log:
    """The log on the uniform grid ``t0, t0 + dt, ...`` (linear interpolation, anti-aliased when slower).

    Parameters
    ----------
    data : Log or table
        The log.
    dt : float
        New sample interval.
    columns : sequence of str, optional
        Columns to keep (default: all).
    """
    log = as_log(data)
    if not (math.isfinite(dt) and dt > 0):
        raise DataError(f"resample: interval {dt:g} must be positive", file=log.path)
    names = _columns(log, columns)
    _need_complete(log, names, "resample")
    src = log
    new_nyq = 0.5 / dt
    if log.uniform and 0.8 * new_nyq < 0.5 / log.dt:  # slower: remove what would alias
        src = lowpass(log, 0.8 * new_nyq, columns=names)
    n = int(math.floor((log.time[-1] - log.time[0]) / dt * (1 + 1e-12))) + 1
    t = log.time[0] + dt * np.arange(n)
    cols = {c: np.interp(t, src.time, src.columns[c]) for c in names}
    return _retag(log, f"resample {dt:g} s", t, cols)


def detrend(data: Any, kind: str = "constant", *, columns: Sequence[str] | None = None) -> Log:
    """Remove each column's mean (``"constant"``) or least-squares line (``"linear"``).

    Parameters
    ----------
    data : Log or table
        The log.
    kind : {"constant", "linear"}
        What to remove.
    columns : sequence of str, optional
        Columns to detrend (default: all but the time).
    """
    log = as_log(data)
    if kind not in DETRENDS:
        raise DataError(f"detrend: unknown kind {kind!r} (choose from {', '.join(DETRENDS)})", file=log.path)
    names = _columns(log, columns)
    cols = dict(log.columns)
    tc = log.time - log.time[0]
    for c in names:
        y = cols[c]
        ok = np.isfinite(y)
        if kind == "constant":
            cols[c] = y - float(np.mean(y[ok]))
        else:
            A = np.column_stack([np.ones(int(ok.sum())), tc[ok]])
            coef, *_ = np.linalg.lstsq(A, y[ok], rcond=None)
            cols[c] = y - (coef[0] + coef[1] * tc)
    return _retag(log, f"detrend {kind}", log.time.copy(), cols)


def split(data: Any, fraction: float = 0.5) -> tuple[Log, Log]:
    """The first ``fraction`` of the samples (estimation) and the rest (validation).

    Parameters
    ----------
    data : Log or table
        The log.
    fraction : float
        Share of the samples in the estimation part, in (0, 1).
    """
    log = as_log(data)
    if not (0 < fraction < 1):
        raise DataError(f"split: fraction {fraction:g} must be in (0, 1)", file=log.path)
    k = int(round(fraction * log.n))
    est = _retag(log, f"estimation 1:{k}", log.time[:k], {c: v[:k] for c, v in log.columns.items()})
    val = _retag(log, f"validation {k + 1}:{log.n}", log.time[k:], {c: v[k:] for c, v in log.columns.items()})
    return est, val


def preprocess(data: Any, *, trim_to: tuple[float | None, float | None] | None = None, dt: float | None = None,
               cutoff: float | None = None, detrend_kind: str | None = None,
               columns: Sequence[str] | None = None) -> Log:
    """Trim, resample, low-pass filter and detrend, in that order (each step only when asked for).

    Parameters
    ----------
    data : Log or table
        The log.
    trim_to : (start, stop), optional
        Time window (:func:`trim`).
    dt : float, optional
        New sample interval (:func:`resample`).
    cutoff : float, optional
        Low-pass cut-off in Hz (:func:`lowpass`).
    detrend_kind : {"constant", "linear"}, optional
        :func:`detrend`.
    columns : sequence of str, optional
        Columns the filter and the detrend act on (default: all).
    """
    log = as_log(data)
    if trim_to is not None:
        log = trim(log, *trim_to)
    if dt is not None:
        log = resample(log, dt)
    if cutoff is not None:
        log = lowpass(log, cutoff, columns=columns)
    if detrend_kind is not None:
        log = detrend(log, detrend_kind, columns=columns)
    return log
