"""The checked arguments of an identification: free and fixed parameters, per-log options, start checks.

Shared by both estimators (:mod:`idkit.identification.estimator` and
:mod:`idkit.identification.shooting`): which parameters are free
(:func:`resolve_free_fixed`, :func:`default_fixed`), the checks of the
noise levels and substeps a user gives, one experiment given twice, a held
initial state outside its declared bounds, and the message for a start
point where the simulation is not finite.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError
from idkit.identification.dataset import Dataset
from idkit.identification.initial import InitialState, initial_bounds
from idkit.model import Model

__all__ = ["default_fixed", "resolve_free_fixed", "check_noise", "check_substeps", "check_distinct",
           "check_held_x0", "per_log", "nonfinite_start_message"]


def default_fixed(model: Model) -> dict[str, float]:
    """Parameters held at their nominal values when the user names no free set.

    Empty for every model except the EHS of paper 004 (``ehs_pump``, both
    forms), where the default free set is the 8 of Section 4's 10 uncertain
    parameters (Xi_0 ... Xi_4: M, b1, b23, b4, V10, V20, C_cli, C_cpil, D1,
    1/beta_e) that an open-loop log of ``x, v, P1, P2`` identifies:

    * ``A1, A2, d_f, K_dr``: Table 2's manufacturer constants (known);
    * ``C_cpil``: its flow ``C_cpil K_dr u'`` is below 1e-6 of the pump flow
      ``D1 K_dr u`` for any input the pump can follow (structurally
      unidentifiable; the model docstring says so);
    * ``b4``: the friction of (15)-(16) is ``b23 v + b4 tanh(v)`` with the
      standard ``tanh`` (lam2 = 2 s/m), and at the velocities the pump can
      reach (|v| < 0.14 m/s at 16 l/min) ``tanh(v) = v (1 - v^2/3 + ...)``
      differs from ``v`` by less than 0.7 %: only ``b23 + b4`` is determined
      (the SVD check finds the ``b23, b4`` direction at 5e-8 of the largest
      singular value on data/ehs_random.csv).  ``b4`` is held at Section 4's
      532 N and ``b23`` absorbs the rest.

    Naming ``--free`` (or ``free=``) overrides this.
    """
    if model.name in ("ehs_pump", "ehs_pump_control"):
        names = ("A1", "A2", "d_f", "K_dr", "C_cpil", "b4")
        return {n: float(model.parameters[n].nominal) for n in names if n in model.parameters}
    return {}


def resolve_free_fixed(model: Model, free: Sequence[str] | None, fixed: dict[str, float],
                       start: Mapping[str, float]) -> tuple[list[str], dict[str, float]]:
    """The free parameters (in declaration order) and the fixed values, checked.

    Parameters
    ----------
    model : Model
        The plant.
    free : sequence of str or None
        Parameters to estimate; ``None``: all except :func:`default_fixed` and ``fixed``.
    fixed : dict
        Values to hold (parameters neither free nor fixed are held at their nominal).
    start : mapping
        Start values of free parameters (checked against the bounds).

    Raises
    ------
    DataError
        Unknown names, a parameter both fixed and free, a value outside its bounds.
    """
    table = model.parameters
    _check_names(model, fixed, "--fix")
    _check_names(model, start, "--start")
    _check_names(model, list(free or []), "--free")
    if free is None:
        fixed = {**default_fixed(model), **fixed}
        free_l = [n for n in table.names if n not in fixed]
    else:
        free_l = [n for n in table.names if n in set(free)]
        for n in table.names:
            if n not in free_l and n not in fixed:
                fixed[n] = table[n].nominal
    both = set(free_l) & set(fixed)
    if both:
        raise DataError(f"parameters both fixed and free: {', '.join(sorted(both))}")
    for n, v in {**start, **fixed}.items():
        par = table[n]
        if not (par.lower <= v <= par.upper):
            raise DataError(f"value {v:g} of {n} outside its bounds [{par.lower:g}, {par.upper:g}]")
    return free_l, fixed

def check_noise(model: Model, noise: Mapping[str, float] | None) -> dict[str, float]:
    """The user's ``{output: sigma}`` noise levels, checked (known outputs, positive finite values).

    Raises
    ------
    DataError
        An unknown output or a level that is not a positive number.
    """
    noise = dict(noise or {})
    for k, v in noise.items():
        if k not in model.output_names:
            raise DataError(f"--noise {k}: model {model.name} has no output {k!r}")
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"--noise {k}={v}: must be positive")
    return noise


def check_substeps(substeps: Any, n_logs: int) -> list[int | None]:
    """The RK4 substeps per log (``None``: chosen automatically), checked.

    Parameters
    ----------
    substeps : int, list of int or None
        One value for every log, or one per log.
    n_logs : int
        Number of logs.

    Raises
    ------
    DataError
        A value that is not an integer >= 1, or a list of the wrong length.
    """
    if substeps is None:
        return [None] * n_logs
    for v in (substeps if isinstance(substeps, (list, tuple)) else [substeps]):
        if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
            raise DataError(f"--substeps {v}: must be an integer >= 1")
    if isinstance(substeps, (list, tuple)):
        if len(substeps) != n_logs:
            raise DataError(f"substeps: {len(substeps)} values for {n_logs} logs")
        return [int(v) for v in substeps]
    return [int(substeps)] * n_logs


def check_distinct(datasets: Sequence[Dataset], model: Model) -> None:
    """Refuse one experiment given twice (same samples): its noise would count as independent evidence.

    For a model that does not read the time ``t``, the same samples with
    shifted time stamps (absolute against relative time) are the same experiment too.
    """
    timed = bool(ca.depends_on(ca.vertcat(ca.vec(model.rhs), ca.vec(model.y)), model.t)) if model.nx else True
    for j, b in enumerate(datasets):
        for a in datasets[:j]:
            same = (a.time.shape == b.time.shape
                    and (np.array_equal(a.time, b.time)
                         or (not timed and np.allclose(np.diff(a.time), np.diff(b.time), rtol=1e-9, atol=0.0)))
                    and np.array_equal(a.inputs, b.inputs) and a.outputs.keys() == b.outputs.keys()
                    and all(np.array_equal(a.outputs[k], b.outputs[k]) for k in a.outputs))
            if same:
                what = f"{a.path} is given twice" if a.path == b.path else f"{a.path} and {b.path} hold the same samples"
                raise DataError(f"--data: {what}: one experiment counted twice would narrow every interval by "
                                f"sqrt(2); give each experiment once")


def _check_names(model: Model, names: Sequence[str], what: str) -> None:
    table = model.parameters
    for n in names:
        if n in table:
            continue
        if n in model.state_names:
            raise DataError(f"{what} {n}: {n!r} is a state of model {model.name}, not a parameter; give its "
                            f"initial value with --x0 {n}=VALUE (and --fix-x0 {n} to hold it)")
        raise DataError(f"unknown parameter {n!r} of model {model.name} (known: {', '.join(table.names)})")


def per_log(value: Any, n: int, what: str) -> list[Any]:
    """A per-log option: one value for every log, or a list with one entry per log.

    Parameters
    ----------
    value : any
        The option (a list of ``n`` mappings/sequences/None is read as one per log).
    n : int
        Number of logs.
    what : str
        Option name (for messages).
    """
    if n > 1 and isinstance(value, (list, tuple)) and len(value) == n and all(
            v is None or isinstance(v, (Mapping, list, tuple, np.ndarray)) for v in value):
        return list(value)
    return [value] * n


def check_held_x0(model: Model, inits: Sequence[InitialState], datasets: Sequence[Dataset], p: np.ndarray) -> None:
    """Refuse a user-given initial state that is held outside its declared bounds (at the start parameters).

    Parameters
    ----------
    model : Model
        Plant.
    inits : sequence of InitialState
        One per log.
    datasets : sequence of Dataset
        The logs (named in the message).
    p : ndarray
        Start parameter vector (the bounds may depend on it).
    """
    lo, hi = initial_bounds(model, p)
    for ini, d in zip(inits, datasets):
        for i, s in enumerate(model.state_names):
            if ini.free[i] or ini.source[i] != "user":
                continue
            if not (lo[i] <= ini.value[i] <= hi[i]):
                raise DataError(f"--x0 {s}={ini.value[i]:g} is held but outside the declared bounds of {s}(0), "
                                f"[{lo[i]:.4g}, {hi[i]:.4g}] at the start parameters (model {model.name}); give a "
                                f"value inside or let it be fitted", file=d.path)


def nonfinite_start_message(model: Model, free: Sequence[str], p: np.ndarray, inits: Sequence[InitialState]) -> str:
    """One line naming the start values where the simulation is not finite.

    Parameters
    ----------
    model : Model
        Plant.
    free : sequence of str
        Free parameters.
    p : ndarray
        Start parameter vector.
    inits : sequence of InitialState
        Initial states (the first log's is named).
    """
    table = model.parameters
    vals = ", ".join(f"{n}={p[table.index(n)]:.6g}" for n in free) or "(no free parameters)"
    x0 = ", ".join(f"{s}(0)={v:.6g}" for s, v in zip(model.state_names, inits[0].value))
    return (f"the simulation of model {model.name} is not finite at the start point ({vals}; {x0}): give start "
            f"values where the model is finite (--start NAME=VALUE), or check the initial states, hold and substeps")
