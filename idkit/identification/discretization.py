"""Does the integration error of the fixed-step simulator move the estimate?

The estimator integrates with RK4 at ``substeps`` steps per sample (chosen by
:func:`~idkit.identification.openloop.choose_substeps` from the agreement of
the outputs with twice as many steps, *relative to the outputs' size*).  What
matters for the estimate is the error relative to the parameters'
uncertainty: with ``N`` samples, an output error far below the noise can
still shift an estimate by a standard deviation.  So at the estimate the
outputs are simulated again with twice the substeps, and the Gauss-Newton
step the difference would cause, ``delta = -J^+ W (y_coarse - y_fine)``, is
expressed in standard deviations of each fitted variable (the parameters'
shifts decide; the initial states' are reported).  A shift above
:data:`SHIFT_WARN_SD` is a warning naming the variable and the substeps to
use; it is not a rejection (the estimate is still a stationary fit of the
discretised model; the user decides whether a tenth of a standard deviation
matters).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from idkit.identification.lm import gauss_newton_step
from idkit.identification.openloop import OpenLoop, choose_substeps
from idkit.identification.problem import StackedProblem
from idkit.model import Model

__all__ = ["discretization_shift", "SHIFT_WARN_SD", "fitted_substeps", "prediction_substeps"]

#: Shift of an estimate (in its standard deviations) above which the integration error is a warning.
SHIFT_WARN_SD = 0.2


def discretization_shift(model: Model, prob: StackedProblem, theta: np.ndarray, J: np.ndarray, cov: np.ndarray,
                         names: Sequence[str], held: np.ndarray, n_params: int) -> dict[str, Any]:
    """Shift of each fitted variable, in its standard deviations, if the logs were integrated with twice the substeps.

    Parameters
    ----------
    model : Model
        Plant.
    prob : StackedProblem
        The fitted problem (its logs, weights and substeps).
    theta : ndarray
        Estimate (scaled decision vector).
    J : ndarray
        Weighted Jacobian at ``theta``.
    cov : ndarray
        Covariance of ``theta`` (scaled).
    names : sequence of str
        Name of each entry of ``theta``.
    held : ndarray of bool
        Entries held at a bound (left out of the step).
    n_params : int
        The first ``n_params`` entries are the model's parameters (the rest
        initial states: their shifts are reported, ``max_shift_sd`` and
        ``worst`` are over the parameters only, the nuisance initial states
        do not call for a finer integration).

    Returns
    -------
    dict
        ``substeps`` (per log), ``checked_with`` (twice that), ``max_output_change``
        (in noise levels, per log), ``shift_sd`` (``{name: shift}``, initial
        states included), ``max_shift_sd`` and ``worst`` (over the parameters).
    """
    diffs, change = [], []
    p = prob.params(theta)
    for q, thk, x0k in zip(prob.parts, prob.split(theta), prob.x0s(theta)):
        fine = OpenLoop(model, q.data.time, q.data.inputs, q.data.hold, 2 * q.ol.substeps, horizon=q.ol.n)
        Yf = fine.outputs(p, x0k)[:, q.out_idx]
        Yc = q.simulate(thk)
        D = (Yc - Yf) * q.sample_weights.T  # r_fine - r_coarse, in noise levels (missing samples 0)
        diffs.append(D.T.ravel())  # output-major, as the residual
        change.append(float(np.max(np.abs(D))) if D.size else 0.0)
    e = np.concatenate(diffs)
    fr = ~np.asarray(held, dtype=bool)
    shift = np.full(theta.size, math.nan)
    if np.all(np.isfinite(e)) and np.all(np.isfinite(J[:, fr])) and np.any(fr):
        step = gauss_newton_step(J[:, fr], e)
        sd = np.sqrt(np.maximum(np.diag(cov)[fr], 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            shift[fr] = np.where(np.isfinite(sd) & (sd > 0), np.abs(step) / sd, math.nan)
    finite = {n: float(s) for n, s in zip(names, shift) if math.isfinite(s)}
    pars = {n: finite[n] for n in list(names)[:n_params] if n in finite}
    worst = max(pars, key=pars.get) if pars else None
    return {"substeps": [int(q.ol.substeps) for q in prob.parts],
            "checked_with": [2 * int(q.ol.substeps) for q in prob.parts],
            "max_output_change": change, "shift_sd": finite,
            "max_shift_sd": pars[worst] if worst else None, "worst": worst}


def fitted_substeps(info: Any) -> int:
    """Most RK4 substeps per sample the fit of a result used (its ``info`` table; 1 when it says nothing).

    A prediction from a result integrates with at least as many: the fit may
    have raised them above what the output-size rule picks.
    """
    if not isinstance(info, dict):
        return 1
    vals = info.get("substeps_per_log") or [info.get("substeps")]
    nums = [int(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            and 1 <= v <= 1024]
    return max(nums) if nums else 1


def prediction_substeps(model: Model, data: Any, p: np.ndarray, info: Any) -> int:
    """RK4 substeps for simulating a result's parameters ``p`` on ``data`` (``idkit predict``).

    The output-size rule (:func:`~idkit.identification.openloop.choose_substeps`)
    on this log, but never fewer than the fit used (:func:`fitted_substeps` of
    the result's ``info``): the fit may have raised them above that rule.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log to simulate (``time``, ``inputs``, ``hold``).
    p : ndarray
        Full parameter vector.
    info : dict
        The result's ``info`` table.
    """
    return max(choose_substeps(model, data.time, data.inputs, data.hold, p), fitted_substeps(info))
