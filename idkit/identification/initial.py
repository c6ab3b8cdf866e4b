"""Initial states of a log, as a grey-box engineer handles them.

A log rarely starts where the model's defaults start.  For each log and each
state the estimator needs a value at the first sample and whether it is
fitted (a nuisance parameter) or held:

* **value**: given by the user (``--x0 NAME=VALUE``), else, where an output
  measures the state directly (the output expression *is* the state symbol,
  e.g. the piezo position ``x = x1`` or the EHS pressures ``P1 = p1``), the
  log's first sample of that output, else the model's declared initial value;
* **fitted or held**: fitted by default; ``fix`` holds named states,
  ``fit_x0=False`` holds all of them (``free`` frees named ones again);
* **bounds** on a fitted initial state: declared with the model
  (:meth:`idkit.model.ModelBuilder.initial_bounds`, e.g. Lemma 1 of 000 for
  the Bouc-Wen state), expressions of the parameters evaluated at the
  parameter values of the fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError
from idkit.model import Model

__all__ = ["InitialState", "measured_states", "resolve_initial_state", "initial_bounds"]


@dataclass(frozen=True)
class InitialState:
    """Initial state of one log.

    Attributes
    ----------
    value : ndarray (nx,)
        Start value (fitted entries) or held value.
    free : ndarray of bool (nx,)
        Which entries are fitted.
    source : list of str
        Per state: ``"user"``, ``"log:<output>"`` (first sample of that output) or ``"model default"``.
    """

    value: np.ndarray
    free: np.ndarray
    source: list[str]


def measured_states(model: Model) -> dict[str, str]:
    """``{state: output}`` for the outputs that are exactly one state (``y_j == x_i``)."""
    out: dict[str, str] = {}
    for j, name in enumerate(model.output_names):
        yj = model.y[j]
        for i, s in enumerate(model.state_names):
            if ca.is_equal(ca.simplify(yj - model.x[i]), ca.SX(0.0), 10) and s not in out:
                out[s] = name
    return out


def resolve_initial_state(model: Model, outputs: Mapping[str, np.ndarray], *,
                          values: Mapping[str, float] | Sequence[float] | None = None,
                          fit_x0: bool = True, fix: Sequence[str] = (), free: Sequence[str] = (),
                          where: str | None = None) -> InitialState:
    """Start values and free/held flags of the initial state of one log.

    Parameters
    ----------
    model : Model
        Plant.
    outputs : mapping
        The log's measured outputs ``{output name: samples}``.
    values : mapping or sequence, optional
        ``{state: value}`` given by the user, or a full vector (old API).
    fit_x0 : bool
        Fit the initial state (all entries not in ``fix``); when false, only
        the entries in ``free`` are fitted.
    fix, free : sequence of str
        States held / fitted regardless of ``fit_x0``.
    where : str, optional
        File name for error messages.

    Raises
    ------
    DataError
        A name that is not a state of the model, a non-finite value, a state
        both fixed and freed.
    """
    names = model.state_names
    x0 = model.x0.copy()
    src = ["model default"] * model.nx
    for s, o in measured_states(model).items():
        if o in outputs and math.isfinite(float(np.asarray(outputs[o])[0])):  # a missing first sample: default
            x0[names.index(s)] = float(np.asarray(outputs[o])[0])
            src[names.index(s)] = f"log:{o}"
    if values is not None and not isinstance(values, Mapping):
        v = np.asarray(values, dtype=float).ravel()
        if v.size != model.nx:
            raise DataError(f"initial state has {v.size} entries, model {model.name} has {model.nx} states "
                            f"({', '.join(names)})", file=where)
        values = dict(zip(names, v))
    for s, v in dict(values or {}).items():
        _check_state(model, s, "--x0")
        if not math.isfinite(float(v)):
            raise DataError(f"--x0 {s}={v}: value must be finite", file=where)
        x0[names.index(s)] = float(v)
        src[names.index(s)] = "user"
    for s in list(fix) + list(free):
        _check_state(model, s, "--fix-x0" if s in fix else "--free-x0")
    both = set(fix) & set(free)
    if both:
        raise DataError(f"initial states both fixed and free: {', '.join(sorted(both))}", file=where)
    fr = np.array([(fit_x0 and s not in fix) or s in free for s in names], dtype=bool)
    return InitialState(x0, fr, src)


def _check_state(model: Model, name: str, what: str) -> None:
    if name not in model.state_names:
        raise DataError(f"{what} {name}: model {model.name} has no state {name!r} "
                        f"(states: {', '.join(model.state_names)})")


def initial_bounds(model: Model, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Declared bounds on the initial state, evaluated at the parameter vector ``p``.

    States without a declaration get ``(-inf, inf)``.
    """
    lo = np.full(model.nx, -math.inf)
    hi = np.full(model.nx, math.inf)
    for s, (le, ue) in model.initial_bounds.items():
        f = ca.Function("x0_bounds", [model.p], [le, ue])
        a, b = f(np.asarray(p, dtype=float))
        i = model.state_names.index(s)
        lo[i], hi[i] = float(a), float(b)
        if not lo[i] <= hi[i]:
            lo[i], hi[i] = -math.inf, math.inf
    return lo, hi
