"""Simulating given parameter values on a log: the shared core of ``predict``, ``compare`` and validation.

:func:`simulate_log` integrates a model on a log's inputs with the parameters
held (the initial state fitted to the log, given, or the model's), with at
least the substeps the fit used; :func:`fit_figures` gives RMSE, NRMSE and
MATLAB's ``compare`` fit % over the samples present; :func:`series_csv` writes
the time, measured, predicted and error series of every output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from idkit.errors import DataError
from idkit.identification.dataset import Dataset
from idkit.identification.discretization import prediction_substeps
from idkit.identification.estimator import fit_initial_state
from idkit.identification.initial import resolve_initial_state
from idkit.identification.openloop import OpenLoop
from idkit.model import Model

__all__ = ["SimulatedLog", "simulate_log", "fit_figures", "series_csv", "initial_state_values"]


@dataclass(frozen=True)
class SimulatedLog:
    """A model simulated on a log.

    Attributes
    ----------
    x0 : ndarray
        Initial state used.
    outputs : ndarray (N, ny)
        Simulated outputs (all of the model's, in ``model.output_names`` order).
    substeps : int
        RK4 substeps per sample.
    x0_fitted : bool
        Whether the initial state was fitted to the log.
    """

    x0: np.ndarray
    outputs: np.ndarray
    substeps: int
    x0_fitted: bool


def initial_state_values(model: Model, values: Mapping[str, float] | None) -> np.ndarray:
    """The model's initial state with the given ``{state: value}`` entries replaced (names checked).

    Parameters
    ----------
    model : Model
        Plant.
    values : mapping, optional
        Values by state name.
    """
    init = resolve_initial_state(model, {}, values=dict(values or {}), fit_x0=False)
    return np.asarray(init.value, dtype=float)


def simulate_log(model: Model, data: Dataset, p: np.ndarray, *, info: Any = None,
                 x0: Mapping[str, float] | None = None, fit_x0: bool = True) -> SimulatedLog:
    """Simulate ``model`` with parameters ``p`` on ``data``.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log (inputs, hold).
    p : ndarray
        Full parameter vector (held).
    info : dict, optional
        The fit's ``info`` record (its substeps are a floor).
    x0 : mapping, optional
        ``{state: value}``: start values of the fitted initial state, or the
        values used when ``fit_x0`` is false (other states: the model's).
    fit_x0 : bool
        Fit the initial state to the log's first samples (parameters held).

    Raises
    ------
    DataError
        Simulated outputs that are not finite (naming the first row).
    """
    ns = prediction_substeps(model, data, p, info)
    if fit_x0:
        x = fit_initial_state(model, data, p, x0=dict(x0) if x0 else None, substeps=ns)
    else:
        x = initial_state_values(model, x0)
    Y = np.asarray(OpenLoop(model, data.time, data.inputs, data.hold, ns).outputs(p, x), dtype=float)
    bad = np.nonzero(~np.all(np.isfinite(Y), axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise DataError(f"the simulated outputs are not finite from t = {data.time[i]:g} (data row {i + 1}): an "
                        "input or parameter value out of the model's working range", file=data.path)
    return SimulatedLog(np.asarray(x, dtype=float), Y, int(ns), bool(fit_x0))


def fit_figures(model: Model, data: Dataset, Y: np.ndarray) -> dict[str, dict[str, float]]:
    """Per measured output: ``rmse``, ``nrmse_percent`` and ``fit_percent`` over the samples present.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log.
    Y : ndarray (N, ny)
        Simulated outputs.

    Returns
    -------
    dict
        ``{"rmse": {...}, "nrmse_percent": {...}, "fit_percent": {...}}``; fit % is
        ``100 (1 - |y - y_sim| / |y - mean y|)`` (MATLAB's ``compare``).
    """
    out: dict[str, dict[str, float]] = {"rmse": {}, "nrmse_percent": {}, "fit_percent": {}}
    for j, n in enumerate(model.output_names):
        if n not in data.outputs:
            continue
        y = np.asarray(data.outputs[n], dtype=float)[: Y.shape[0]]
        ok = np.isfinite(y)
        e = y[ok] - Y[ok, j]
        rmse = float(np.sqrt(np.mean(e**2)))
        sd = float(np.std(y[ok]))
        dev = float(np.linalg.norm(y[ok] - np.mean(y[ok])))
        out["rmse"][n] = rmse
        out["nrmse_percent"][n] = 100.0 * rmse / sd if sd > 0 else math.nan
        out["fit_percent"][n] = 100.0 * (1.0 - float(np.linalg.norm(e)) / dev) if dev > 0 else math.nan
    return out


def series_csv(model: Model, data: Dataset, Y: np.ndarray, fh: Any) -> None:
    """Write ``t`` and, per output, ``<y>_predicted`` and, when measured, ``<y>_measured`` and ``<y>_error``.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log.
    Y : ndarray (N, ny)
        Simulated outputs.
    fh : text file
        Destination (missing measured samples are written as empty cells).
    """
    cols, names = [np.asarray(data.time, dtype=float)[: Y.shape[0]]], ["t"]
    for j, n in enumerate(model.output_names):
        names.append(f"{n}_predicted")
        cols.append(Y[:, j])
        if n in data.outputs:
            y = np.asarray(data.outputs[n], dtype=float)[: Y.shape[0]]
            names += [f"{n}_measured", f"{n}_error"]
            cols += [y, y - Y[:, j]]
    fh.write(",".join(names) + "\n")
    for row in np.column_stack(cols):
        fh.write(",".join("" if not math.isfinite(v) else repr(float(v)) for v in row) + "\n")
