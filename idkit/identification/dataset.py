"""One log made model-ready: the model's inputs and outputs as arrays, the input hold, the noise level.

:func:`make_dataset` maps a log's columns to a model's inputs and outputs
(``--map`` renames) and chooses the input reconstruction
(:func:`idkit.identification.inputs.choose_hold`); :func:`estimate_noise`
is the noise level estimated from a signal's third differences.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from idkit.errors import DataError
from idkit.identification.frames import as_log
from idkit.identification.inputs import HOLDS, choose_hold
from idkit.identification.logs import MIN_SAMPLES, Log, signal_columns
from idkit.model import Model

__all__ = ["Dataset", "make_dataset", "estimate_noise"]


@dataclass(frozen=True)
class Dataset:
    """Model-ready arrays of one log.

    Attributes
    ----------
    path : str
        Log file.
    time : ndarray (N,)
        Sample times.
    inputs : ndarray (N, nu)
        Inputs in ``model.inputs`` order.
    outputs : dict
        ``{output name: ndarray (N,)}`` for the measured model outputs.
    hold : str
        Input reconstruction.
    hold_reason : str
        Why that reconstruction (``"user"`` when given).
    noise_hint : dict or None
        ``{output: sigma}`` estimated on a longer record this one was cut from
        (used instead of the estimate on this record; the user's ``noise`` wins).
    """

    path: str
    time: np.ndarray
    inputs: np.ndarray
    outputs: dict[str, np.ndarray]
    hold: str
    hold_reason: str
    noise_hint: dict[str, float] | None = None


def make_dataset(model: Model, log: Log | Any, mapping: Mapping[str, str] | None = None,
                 hold: str | None = None) -> Dataset:
    """Map a log's columns to ``model``'s inputs and outputs.

    Every model input must have a column; at least one output must.  Outputs
    without a column are treated as unmeasured.  Missing output samples
    (``nan``) are kept and masked out of the cost by the estimator.

    Parameters
    ----------
    model : Model
        Plant.
    log : Log, DataFrame, mapping or ndarray
        The log; an in-memory table is read by
        :func:`~idkit.identification.frames.as_log` (time column ``t`` or the
        index; a 2-D array in the order time, inputs, outputs).
    mapping : mapping, optional
        ``{signal: column}`` renames.
    hold : str, optional
        Input reconstruction (default: chosen from the data).

    Raises
    ------
    DataError
        Missing input column, no output column, unknown hold, mapping naming
        an unknown signal or column, clashing columns (one column read as two
        signals, or a signal that has both a column of its own name and a
        mapped column), a zero-order hold on a model driven by the input rate.
    """
    if not isinstance(log, Log):
        log = as_log(log, model=model, name=f"<{type(log).__name__}>")
    mapping = dict(mapping or {})
    used: dict[str, str] = {}
    for sig in list(model.input_names) + list(model.output_names):
        col = mapping.get(sig, sig)
        if col not in log.columns:
            continue
        if col in used:
            raise DataError(f"column read as two signals, {used[col]} and {sig} (clashing columns; "
                            f"fix the --map)", file=log.path, column=col)
        used[col] = sig
        if sig in mapping and mapping[sig] != sig and sig in log.columns:
            raise DataError(f"signal {sig} has a column of its own name and is also mapped from column "
                            f"{mapping[sig]!r} (clashing columns: rename one or drop the --map)",
                            file=log.path, column=sig)
    known = set(model.input_names) | set(model.output_names)
    for sig, col in mapping.items():
        if sig not in known:
            raise DataError(f"--map {col}={sig}: model {model.name} has no input or output {sig!r} "
                            f"(inputs: {', '.join(model.input_names)}; outputs: {', '.join(model.output_names)})",
                            file=log.path)
        if col not in log.columns and col != log.time_column:
            raise DataError(f"--map {col}={sig}: no such column", file=log.path, column=col)
    ins = signal_columns(log, model.input_names, mapping)
    outs = signal_columns(log, model.output_names, mapping, optional=True)
    if not outs:
        raise DataError(f"no column for any output of model {model.name} "
                        f"(outputs: {', '.join(model.output_names)}; use --map COLUMN=output)", file=log.path)
    u = np.column_stack([ins[n] for n in model.input_names]) if model.nu else np.zeros((log.n, 0))
    _check_missing(model, log, u, outs, mapping)
    if hold is None:
        h, why = choose_hold(log.time, u)
    else:
        if hold not in HOLDS:
            raise DataError(f"unknown hold {hold!r} (choose from {', '.join(HOLDS)})")
        if hold == "bandlimited" and not log.uniform:
            raise DataError("band-limited hold needs uniform sampling", file=log.path, column=log.time_column)
        h, why = hold, "user"
    if h == "zoh" and model.nu and model.uses_input_rate:
        raise DataError(f"zero-order hold refused for model {model.name}: it is driven by the input rate du/dt, "
                        f"which a held input makes a Dirac impulse at every sample; the simulator would see "
                        f"du/dt = 0 between samples and the rate-driven states (e.g. a rate-independent "
                        f"hysteresis, which jumps at each held step) would never move. Use --hold foh or "
                        f"bandlimited", file=log.path)
    return Dataset(log.path, log.time, u, outs, h, why)


def _check_missing(model: Model, log: Log, u: np.ndarray, outs: Mapping[str, np.ndarray],
                   mapping: Mapping[str, str]) -> None:
    """Missing samples (nan) are allowed in outputs (masked out of the cost), not in inputs (the simulation needs them).

    Raises
    ------
    DataError
        A missing input sample (naming its column and row), or an output with
        fewer than ``MIN_SAMPLES`` samples present.
    """
    bad = ~np.isfinite(u)
    if np.any(bad):
        i, j = (int(v) for v in np.argwhere(bad)[0])
        name = model.input_names[j]
        raise DataError(f"row {i + 1}: input {name} is missing or not finite (an input must be known at every "
                        f"sample: fill it, or trim the log)", file=log.path, column=mapping.get(name, name))
    for name, y in outs.items():
        present = int(np.sum(np.isfinite(y)))
        if present < MIN_SAMPLES:
            raise DataError(f"output {name} has {present} samples present (at least {MIN_SAMPLES} needed)",
                            file=log.path, column=mapping.get(name, name))


def estimate_noise(y: np.ndarray) -> float:
    """Noise standard deviation of a sampled signal from its third differences.

    ``median(|Delta^3 y|) / (0.6745 sqrt(20))`` over the differences whose four
    samples are present (missing samples are ``nan``), floored at ``1e-9`` of
    the signal's RMS (noise-free logs).
    """
    y = np.asarray(y, dtype=float)
    d3 = np.diff(y, 3)
    d3 = d3[np.isfinite(d3)]
    y = y[np.isfinite(y)]
    s = float(np.median(np.abs(d3)) / (0.6745 * math.sqrt(20.0)))
    floor = 1e-9 * max(float(np.sqrt(np.mean(y**2))), 1e-300)
    return max(s, floor)
