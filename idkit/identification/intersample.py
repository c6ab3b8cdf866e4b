"""Does the input reconstruction between samples move the estimate?

A log holds the input at its samples only; the simulator needs it between
them (:mod:`idkit.identification.inputs`: ``zoh``, ``foh``, ``bandlimited``).
When the data cannot tell which reconstruction is right, the choice is part
of the model error.  At the estimate, the outputs are simulated again with
the *next admissible hold* of each log (``bandlimited`` <-> ``foh``, ``zoh``
-> ``foh``; ``bandlimited`` only for uniform sampling, ``zoh`` never for a
model driven by the input rate), and the Gauss-Newton refit that the
difference would cause, ``delta = -J^+ r_alt`` from the stationary point, is
expressed in standard deviations of each fitted variable, as the
integration-error check does (:mod:`idkit.identification.discretization`).
The record also holds the weighted cost with the current hold and the
linearised cost of the refit with the other, so the estimator can keep the
better-fitting reconstruction (:func:`idkit.identification.estimator.identify`).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from idkit.identification.lm import gauss_newton_step
from idkit.identification.openloop import OpenLoop
from idkit.identification.problem import StackedProblem
from idkit.model import Model

__all__ = ["next_hold", "intersample_shift", "AMBIGUOUS_FACTOR"]

#: The automatic hold rule is "near its threshold" within this factor either side (then the fit decides).
AMBIGUOUS_FACTOR = 10.0


def _uniform(t: np.ndarray) -> bool:
    d = np.diff(np.asarray(t, dtype=float))
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    return bool(np.max(np.abs(d - dt)) <= 1e-4 * dt)


def next_hold(model: Model, hold: str, time: np.ndarray) -> str | None:
    """The reconstruction the check compares ``hold`` with (``None`` when there is none).

    Parameters
    ----------
    model : Model
        Plant (a rate-driven one never gets ``zoh``).
    hold : str
        Current reconstruction.
    time : ndarray
        Sample times (``bandlimited`` needs them uniform).
    """
    if not model.nu:
        return None
    if hold == "bandlimited":
        return "foh"
    if hold == "zoh":
        return "foh"
    return "bandlimited" if _uniform(time) else None


def intersample_shift(model: Model, prob: StackedProblem, theta: np.ndarray, J: np.ndarray, r: np.ndarray,
                      cov: np.ndarray, names: Sequence[str], held: np.ndarray, n_params: int) -> dict[str, Any] | None:
    """Shift of each fitted variable, in its standard deviations, with the next admissible hold of every log.

    Parameters
    ----------
    model : Model
        Plant.
    prob : StackedProblem
        The fitted problem (logs, weights, substeps, holds).
    theta : ndarray
        Estimate (scaled decision vector).
    J, r : ndarray
        Weighted Jacobian and residual at ``theta``.
    cov : ndarray
        Covariance of ``theta`` (scaled).
    names : sequence of str
        Name of each entry of ``theta``.
    held : ndarray of bool
        Entries held at a bound.
    n_params : int
        The first ``n_params`` entries are parameters.

    Returns
    -------
    dict or None
        ``holds``, ``alternatives`` (per log), ``shift_sd``, ``max_shift_sd``,
        ``worst``, ``cost`` and ``cost_alternative`` (linearised refit);
        ``None`` when no log has an admissible alternative.
    """
    alts = [next_hold(model, q.data.hold, q.data.time) for q in prob.parts]
    if all(a is None for a in alts):
        return None
    p = prob.params(theta)
    blocks = []
    for q, thk, x0k, alt in zip(prob.parts, prob.split(theta), prob.x0s(theta), alts):
        if alt is None:
            blocks.append(np.zeros(q.m))
            continue
        other = OpenLoop(model, q.data.time, q.data.inputs, alt, q.ol.substeps, horizon=q.ol.n)
        Ya = np.asarray(other.outputs(p, x0k), dtype=float)[:, q.out_idx]
        blocks.append(((q.simulate(thk) - Ya) * q.sample_weights.T).T.ravel())  # output-major, as r
    d = np.concatenate(blocks)  # r_alt - r, in noise levels
    r_alt = r + d
    fr = ~np.asarray(held, dtype=bool)
    shift = np.full(theta.size, math.nan)
    cost_alt = math.nan
    if np.all(np.isfinite(r_alt)) and np.all(np.isfinite(J[:, fr])) and np.any(fr):
        step = gauss_newton_step(J[:, fr], r_alt)
        sd = np.sqrt(np.maximum(np.diag(cov)[fr], 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            shift[fr] = np.where(np.isfinite(sd) & (sd > 0), np.abs(step) / sd, math.nan)
        cost_alt = float(np.sum((r_alt + J[:, fr] @ step) ** 2))
    finite = {n: float(s) for n, s in zip(names, shift) if math.isfinite(s)}
    pars = {n: finite[n] for n in list(names)[:n_params] if n in finite}
    worst = max(pars, key=pars.get) if pars else None
    return {"holds": [q.data.hold for q in prob.parts], "alternatives": alts, "shift_sd": finite,
            "max_shift_sd": pars[worst] if worst else None, "worst": worst, "cost": float(r @ r),
            "cost_alternative": cost_alt}

