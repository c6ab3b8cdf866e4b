"""The result of an identification, and the builder both estimators share.

:class:`IdentificationResult` is what :func:`idkit.identification.estimator.identify`
returns (``to_json`` gives the ``result.json`` layout).  :func:`build_result`
turns an estimator's final point (:class:`FitState`) into one, in named steps:

1. the Gauss-Newton covariance ``s^2 (J'J)^{-1}`` (:func:`idkit.identification.lm.covariance`),
   replaced, when the residual analysis rejects whiteness (Ljung-Box ``p <= 0.01`` on
   any output), by the HAC sandwich of :mod:`idkit.identification.robust` (recorded in
   ``info.covariance_method`` and ``covariance.method``);
2. the parameters' standard deviations and 95 % intervals (on the scaled
   variable, mapped back; a parameter on a bound gets ``bound +- 1.96 sd`` cut
   to the bounds, and is refused when its unconstrained estimate lies more
   than 4 sd beyond the bound);
3. the covariance in physical units of the determined parameters;
4. the initial states with their intervals and declared bounds;
5. the fit quality and the residual analysis per log;
6. the verdict (:mod:`idkit.identification.verdict`) with its warnings, the
   integration-error check (:mod:`idkit.identification.discretization`) and the
   input intersample check (:mod:`idkit.identification.intersample`, in ``info.intersample``);
7. the ``solver``, ``identifiability`` and ``info`` records.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from idkit.identification.dataset import Dataset
from idkit.identification.discretization import SHIFT_WARN_SD, discretization_shift
from idkit.identification.initial import InitialState, initial_bounds
from idkit.identification.intersample import intersample_shift
from idkit.identification.lm import covariance as gn_covariance
from idkit.identification.lm import gauss_newton_step
from idkit.identification.problem import ExperimentProblem, StackedProblem
from idkit.identification.residuals import correlation_matrix, information_criteria, output_analysis
from idkit.identification.robust import sandwich
from idkit.identification.verdict import (constraint_margins, decide, given_noise_whiteness, lack_of_fit,
                                          whiteness_warnings)
from idkit.model import Model

__all__ = ["IdentificationResult", "FitState", "build_result", "x0_names", "Z95", "Z_REFUTE"]

#: Two-sided 95 % quantile of the standard normal.
Z95 = 1.959963984540054
#: A parameter on a bound is refused when its unconstrained estimate lies more than this many sd beyond it.
Z_REFUTE = 4.0


@dataclass
class IdentificationResult:
    """What :func:`identify` found (``to_json`` gives the ``result.json`` layout).

    Attributes
    ----------
    model : str
        Model name.
    names : list of str
        All parameter names (declaration order).
    values : ndarray
        Estimated (free) and given (fixed) values.
    free : list of str
        Names of the estimated parameters.
    std, ci_low, ci_high : ndarray
        Standard deviations and 95 % intervals (``nan``/value for fixed ones).
    x0 : ndarray
        Initial state of the first log (fitted entries estimated).
    identifiability : dict
        ``singular_values``, ``condition_number``, ``unidentifiable``.
    fit : dict
        ``rmse`` and ``nrmse_percent`` per measured output.
    solver : dict
        ``status, success, iterations, wall_s`` and the convergence measures.
    info : dict
        Hold, substeps, noise levels, data file.
    covariance : dict or None
        ``{"names": [...], "matrix": [[...]], "method": ...}``: the covariance the
        intervals come from (Gauss-Newton, or the HAC sandwich when whiteness is
        rejected; ``info["covariance_method"]`` says which and why), in physical
        units (first-order map from the scaled variables), of the free parameters that
        the data determine (neither at a bound nor undetermined).
    initial_states : list of dict
        Per log: ``data`` and, per state, ``value``, ``fixed``, ``source``, ``std``, ``ci95``.
    residuals : dict
        Residual analysis (:mod:`idkit.identification.residuals`).
    verdict : dict
        ``accepted``, ``reasons``, ``checks`` (:mod:`idkit.identification.verdict`).
    """

    model: str
    names: list[str]
    values: np.ndarray
    free: list[str]
    std: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    x0: np.ndarray
    identifiability: dict[str, Any]
    fit: dict[str, Any]
    solver: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)
    covariance: dict[str, Any] | None = None
    initial_states: list[dict[str, Any]] = field(default_factory=list)
    residuals: dict[str, Any] = field(default_factory=dict)
    verdict: dict[str, Any] = field(default_factory=dict)

    @property
    def accepted(self) -> bool:
        """Whether every acceptance check passed (``solver["status"] == "converged"``)."""
        return bool(self.verdict.get("accepted", False))

    def raise_if_rejected(self) -> None:
        """Raise :class:`~idkit.errors.FitRejectedError` naming the reasons when not accepted."""
        from idkit.errors import FitRejectedError

        if not self.accepted:
            reasons = list(self.verdict.get("reasons", ["no verdict"]))
            raise FitRejectedError("fit rejected: " + "; ".join(reasons), reasons)

    def value(self, name: str) -> float:
        """Value of parameter ``name``."""
        return float(self.values[self.names.index(name)])

    def to_json(self) -> dict[str, Any]:
        """The ``result.json`` dictionary."""
        params = {}
        for i, n in enumerate(self.names):
            fixed = n not in self.free
            params[n] = {
                "value": float(self.values[i]),
                "std": None if fixed or not math.isfinite(self.std[i]) else float(self.std[i]),
                "ci95": None if fixed or not (math.isfinite(self.ci_low[i]) and math.isfinite(self.ci_high[i]))
                else [float(self.ci_low[i]), float(self.ci_high[i])],
                "fixed": fixed,
            }
        return {
            "model": self.model,
            "parameters": params,
            "identifiability": self.identifiability,
            "fit": self.fit,
            "solver": self.solver,
            "x0": [float(v) for v in self.x0],
            "info": self.info,
            "covariance": self.covariance,
            "initial_states": self.initial_states,
            "verdict": self.verdict,
            "residuals": self.residuals,
        }


@dataclass
class FitState:
    """An estimator's final point and what it was fitted with (the input of :func:`build_result`).

    Attributes
    ----------
    model : Model
        Plant.
    datasets : list of Dataset
        The logs.
    prob : StackedProblem
        The single-shooting problem (its Jacobian gives the covariance).
    theta : ndarray
        Estimate (decision vector).
    info : dict
        Local solver record at ``theta``: ``J``, ``r``, ``active``, ``status``,
        ``gn_decrement``, ``last_step``, ``rejected_nonfinite``.
    free : list of str
        Free parameters.
    ident : dict
        Identifiability record.
    measured : list of list of str
        Measured outputs per log.
    sig0, sig : list of ndarray
        Noise levels per log (estimated or given) and the weights' levels.
    subs : list of int
        RK4 substeps per log.
    inits : list of InitialState
        Resolved initial states per log.
    ms : dict
        Multi-start record (:func:`idkit.identification.multistart.run_starts`).
    iters : int
        Total iterations.
    t_start, t_check : float
        ``perf_counter`` at the start and after the set-up.
    fit_x0, allow_unidentifiable : bool
        Options recorded in ``info``.
    noise : mapping
        The user's noise levels.
    """

    model: Model
    datasets: list[Dataset]
    prob: StackedProblem
    theta: np.ndarray
    info: dict[str, Any]
    free: list[str]
    ident: dict[str, Any]
    measured: list[list[str]]
    sig0: list[np.ndarray]
    sig: list[np.ndarray]
    subs: list[int]
    inits: list[InitialState]
    ms: dict[str, Any]
    iters: int
    t_start: float
    t_check: float
    fit_x0: bool
    allow_unidentifiable: bool
    noise: Mapping[str, float]


@dataclass
class _Covariance:
    """Step 1: the covariance of the decision vector and what it says."""

    cov: np.ndarray
    undetermined: np.ndarray
    held: np.ndarray
    finite: bool
    s2: float
    nth: int
    method: dict[str, Any] = field(default_factory=lambda: {"method": "gauss-newton"})
    gn_cov: np.ndarray | None = None  # the Gauss-Newton covariance when ``cov`` is the sandwich


@dataclass
class _Intervals:
    """Step 2: per-parameter standard deviations and intervals, and the bound findings."""

    std: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    at_bound: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    undetermined: list[str] = field(default_factory=list)
    on_bound: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class _FitQuality:
    """Step 5: fit figures, residual analyses and lack-of-fit tests per log."""

    fits: list[dict[str, Any]]
    analyses: list[dict[str, Any]]
    lack: list[tuple[str, dict[str, Any]]]
    residuals: list[np.ndarray]


def x0_names(model: Model, parts: Sequence[ExperimentProblem]) -> list[str]:
    """Names of the fitted initial-state entries of the decision vector (``"x(0)"``, ``"x(0)@k"`` for several logs).

    Parameters
    ----------
    model : Model
        Plant.
    parts : sequence of ExperimentProblem
        One per log.
    """
    names = []
    for k, q in enumerate(parts):
        tag = "" if len(parts) == 1 else f"@{k + 1}"
        names += [f"{s}(0){tag}" for s, f in zip(model.state_names, q.x0_free) if f]
    return names


def _unconstrained_estimate(J: np.ndarray, r: np.ndarray, theta: np.ndarray, held: np.ndarray) -> np.ndarray:
    """``theta`` plus the full Gauss-Newton step ``-J^+ r`` over the variables not ``held`` (bounds ignored).

    For a variable on a bound this is where the local quadratic model of the
    cost has its minimum; ``nan`` entries when the step cannot be computed.
    """
    fr = ~held
    out = np.asarray(theta, dtype=float).copy()
    if not np.any(fr):
        return out
    try:
        out[fr] = out[fr] + gauss_newton_step(J[:, fr], r)
    except np.linalg.LinAlgError:
        out[fr] = math.nan
    return out


def _covariance_step(fs: FitState) -> _Covariance:
    """Gauss-Newton covariance ``s^2 (J'J)^{-1}`` of the decision vector.

    A parameter on a bound keeps its column (the others' intervals are not
    narrowed by treating it as known); fitted initial states on a bound are held.
    """
    J, r, theta = fs.info["J"], fs.info["r"], fs.theta
    nf = len(fs.free)
    finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)) and np.all(np.isfinite(theta)))
    nth = J.shape[1]
    m = fs.prob.m_valid  # the residual entries present (a missing sample is a zero row)
    s2 = float(r @ r) / max(m - nth, 1)
    held = np.asarray(fs.info["active"], dtype=bool).copy()
    held[:nf] = False
    cov, undetermined = gn_covariance(J, s2, held)
    finite = finite and bool(np.all(np.isfinite(np.diag(cov)[~held & ~undetermined])))
    return _Covariance(cov, undetermined, held, finite, s2, nth)


def _not_white(fq: "_FitQuality") -> list[str]:
    """``"output (log)"`` for every output whose residuals fail the Ljung-Box test at 1 %."""
    out = []
    for a in fq.analyses:
        for name, o in (a.get("outputs") or {}).items():
            w = o.get("whiteness") or {}
            if w.get("white") is False:
                out.append(f"{name} ({a.get('data')}, p = {w.get('p_value'):.2g})")
    return out


def _robust_covariance(fs: FitState, cv: _Covariance, fq: "_FitQuality") -> _Covariance:
    """Step 1b: when whiteness is rejected, the HAC sandwich covariance replaces the Gauss-Newton one.

    Every downstream number (intervals, the stored covariance, corners, Monte
    Carlo draws) then comes from it; the record says which was used and why.
    """
    failing = _not_white(fq)
    if not (cv.finite and failing):
        cv.method = {"method": "gauss-newton", "reason": "residuals white (Ljung-Box p > 0.01 on every output)"
                     if cv.finite else "not finite"}
        return cv
    det = ~cv.held & ~cv.undetermined
    if not np.any(det) or cv.s2 <= 0:
        return cv
    idx = np.flatnonzero(det)
    bread = cv.cov[np.ix_(idx, idx)] / cv.s2
    blocks = [(len(q.out_idx), q.ol.n) for q in fs.prob.parts]
    hac, rec = sandwich(fs.info["J"], fs.info["r"], blocks, bread, det)
    if not np.all(np.isfinite(np.diag(hac))):
        return cv
    gn_sd = np.sqrt(np.maximum(np.diag(cv.cov)[idx], 0.0))
    cov = cv.cov.copy()
    cov[np.ix_(idx, idx)] = hac
    rec["reason"] = "residuals not white: " + "; ".join(failing)
    rec["sd_ratio_to_gauss_newton"] = {i: float(math.sqrt(max(hac[k, k], 0.0)) / gn_sd[k]) if gn_sd[k] > 0
                                       else None for k, i in enumerate(idx.tolist())}
    return _Covariance(cov, cv.undetermined, cv.held, cv.finite, cv.s2, cv.nth, rec, cv.cov)


def _physical_sd(par: Any, value: float, ss: float) -> float:
    """A scaled standard deviation in the parameter's units (log scale: relative, first order)."""
    return value * math.log(10.0) * ss if par.scale == "log" else par.typical * ss


def _bound_finding(fs: FitState, cv: _Covariance, iv: _Intervals, i: int, ss: float, beyond: np.ndarray,
                   p_hat: np.ndarray) -> None:
    """A free parameter on a bound: accepted with a note, or refused when the data push it > Z_REFUTE sd beyond."""
    table, prob, theta = fs.model.parameters, fs.prob, fs.theta
    n = fs.free[i]
    k = table.index(n)
    par = table[n]
    lower = theta[i] <= prob.lb[i] + 1e-9 * max(1.0, abs(theta[i]))
    side = "lower" if lower else "upper"
    # how far the data push, in Gauss-Newton sd: the residual structure at a bound comes from the bound itself
    ss = math.sqrt(max(cv.gn_cov[i, i], 0.0)) if cv.gn_cov is not None else ss
    excess = ((prob.lb[i] - beyond[i]) if lower else (beyond[i] - prob.ub[i])) / ss if ss > 0 else math.inf
    unc = par.from_scaled(beyond[i]) if math.isfinite(beyond[i]) else math.nan
    if not (math.isfinite(excess) and excess <= Z_REFUTE):
        # the data refute the declared range: the parameter wants to be well outside it
        iv.refused.append(n)
        far = not (math.isfinite(excess) and excess < 50.0)  # the linearisation says nothing that far out
        iv.at_bound.append(f"{n} (on its {side} bound {p_hat[k]:.6g}; " + (
            "the data push it far beyond, where the linearised model does not reach)" if far else
            f"the unconstrained estimate {unc:.6g} is {excess:.3g} of its standard deviations "
            f"({_physical_sd(par, p_hat[k], ss):.3g}) beyond it)"))
        iv.lo[k] = iv.hi[k] = math.nan
    else:
        iv.on_bound.append(n)
        iv.notes.append(f"{n} is on its {side} bound {p_hat[k]:.6g} (the unconstrained estimate {unc:.6g} is "
                        f"{max(excess, 0.0):.2g} sd beyond it): its interval is the bound +- 1.96 sd, cut to "
                        f"the bounds")


def _parameter_intervals(fs: FitState, cv: _Covariance, p_hat: np.ndarray) -> _Intervals:
    """Standard deviations and 95 % intervals of the free parameters (scaled variable mapped back)."""
    table, theta, info = fs.model.parameters, fs.theta, fs.info
    nf = len(fs.free)
    beyond = (_unconstrained_estimate(info["J"], info["r"], theta, cv.held)
              if cv.finite and np.any(info["active"][:nf]) else theta)
    iv = _Intervals(np.full(len(table), np.nan), p_hat.copy(), p_hat.copy())
    for i, n in enumerate(fs.free):
        k = table.index(n)
        par = table[n]
        if cv.undetermined[i]:
            iv.undetermined.append(n)
            iv.std[k], iv.lo[k], iv.hi[k] = math.inf, par.lower, par.upper
            continue
        ss = math.sqrt(max(cv.cov[i, i], 0.0))
        iv.std[k] = p_hat[k] * math.log(10.0) * ss if par.scale == "log" else par.typical * ss
        with np.errstate(over="ignore"):
            iv.lo[k] = max(par.from_scaled(theta[i] - Z95 * ss), par.lower)
            iv.hi[k] = min(par.from_scaled(theta[i] + Z95 * ss), par.upper)
        if info["active"][i]:
            _bound_finding(fs, cv, iv, i, ss, beyond, p_hat)
    return iv


def _covariance_json(fs: FitState, cv: _Covariance, iv: _Intervals, p_hat: np.ndarray) -> dict[str, Any] | None:
    """Covariance in physical units (first-order map from the scaled variables) of the determined parameters."""
    table, free = fs.model.parameters, fs.free
    det = [i for i, n in enumerate(free) if n not in iv.refused and not cv.undetermined[i]]
    if not det:
        return None
    dpdth = np.array([p_hat[table.index(free[i])] * math.log(10.0) if table[free[i]].scale == "log"
                      else table[free[i]].typical for i in det])
    C = cv.cov[np.ix_(det, det)] * np.outer(dpdth, dpdth)
    C = 0.5 * (C + C.T)
    return {"names": [free[i] for i in det], "matrix": C.tolist(), "method": cv.method["method"]}


def _fitted_state_entry(e: dict[str, Any], fs: FitState, cv: _Covariance, j: int, value: float, lo: float,
                        hi: float) -> None:
    """Standard deviation and interval of one fitted initial-state entry (variable ``j``)."""
    if fs.info["active"][j]:
        e["at_bound"] = True
    elif not cv.undetermined[j] and math.isfinite(cv.cov[j, j]):
        sd = math.sqrt(max(cv.cov[j, j], 0.0))
        e["std"] = sd
        e["ci95"] = [float(max(value - Z95 * sd, lo)), float(min(value + Z95 * sd, hi))]


def _initial_state_rows(fs: FitState, cv: _Covariance, p_hat: np.ndarray, x0s: Sequence[np.ndarray],
                        notes: list[str]) -> tuple[list[dict[str, Any]], list[str]]:
    """Per log, each state's value, source, interval and bounds; the states outside their declared bounds."""
    model, prob = fs.model, fs.prob
    x0_lo, x0_hi = initial_bounds(model, p_hat)
    rows, viol = [], []
    single = len(prob.parts) == 1
    for k, (q, o, x0k, ini) in enumerate(zip(prob.parts, prob.offsets, x0s, fs.inits)):
        states: dict[str, Any] = {}
        j = o
        where_k = "" if single else f" of {fs.datasets[k].path}"
        for i, s in enumerate(model.state_names):
            e: dict[str, Any] = {"value": float(x0k[i]), "fixed": not bool(q.x0_free[i]), "source": ini.source[i],
                                 "std": None, "ci95": None, "bounds": [float(x0_lo[i]), float(x0_hi[i])]}
            tol = 1e-6 * max(1.0, abs(x0k[i]))  # the bound at the estimate, after the last refit
            inside = x0_lo[i] - tol <= x0k[i] <= x0_hi[i] + tol
            if q.x0_free[i]:
                _fitted_state_entry(e, fs, cv, j, float(x0k[i]), float(x0_lo[i]), float(x0_hi[i]))
                if not inside:
                    viol.append(s if single else f"{s} of {fs.datasets[k].path}")
                j += 1
            else:
                # a held value (from the log or the model default; a user's held value was checked at the start)
                if not inside:
                    viol.append(f"{s}{where_k} (held at {x0k[i]:.6g} from {ini.source[i]}; bounds "
                                f"[{x0_lo[i]:.4g}, {x0_hi[i]:.4g}])")
                if ini.source[i].startswith("log:"):
                    notes.append(f"{s}(0){where_k} is held at the first sample of {ini.source[i][4:]} "
                                 f"({x0k[i]:.6g}): that sample's measurement noise is not in the intervals "
                                 f"(fit it, or hold it at a smoothed value with --x0 {s}=VALUE)")
            states[s] = e
        rows.append({"data": fs.datasets[k].path, "states": states})
    return rows, viol


def _fit_quality(fs: FitState, finite: bool) -> _FitQuality:
    """RMSE and NRMSE per output, residual analysis and the lack-of-fit test, per log."""
    fq = _FitQuality([], [], [], [])
    for k, (q, thk, d) in enumerate(zip(fs.prob.parts, fs.prob.split(fs.theta), fs.datasets)):
        Ysim = q.simulate(thk) if finite else np.full_like(q.Ymeas, np.nan)
        rmse, nrmse, outs = {}, {}, {}
        for j, n in enumerate(fs.measured[k]):
            ok = q.valid[:, j]  # the samples present
            e = q.Ymeas[ok, j] - Ysim[ok, j]
            rmse[n] = float(np.sqrt(np.mean(e**2)))
            sd = float(np.std(q.Ymeas[ok, j]))
            nrmse[n] = float(100.0 * rmse[n] / sd) if sd > 0 else math.nan
            if finite:
                outs[n] = output_analysis(q.Ymeas[:, j], Ysim[:, j], q.ol.inputs, fs.model.input_names)
        fq.fits.append({"data": d.path, "rmse": rmse, "nrmse_percent": nrmse})
        fq.analyses.append({"data": d.path, "outputs": outs})
        label = d.path if len(fs.datasets) == 1 else f"log {k + 1} ({d.path})"
        n_present = int(np.min(q.valid.sum(axis=0))) if q.valid.size else q.ol.n
        fq.lack.append((label, lack_of_fit(rmse, dict(zip(fs.measured[k], fs.sig0[k])), n_present)))
        fq.residuals.append(q.Ymeas - Ysim)
    return fq


def _verdict(fs: FitState, cv: _Covariance, iv: _Intervals, fq: _FitQuality, p_hat: np.ndarray,
             x0_viol: list[str], names_theta: list[str]) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The acceptance checks, warnings (whiteness, integration error) and notes; the integration-error record."""
    nf = len(fs.free)
    cons = constraint_margins(fs.model, p_hat)
    verdict = decide(status=fs.info["status"], finite=cv.finite, lack=fq.lack, constraints=cons,
                     x0_violations=x0_viol, at_bound=iv.at_bound, undetermined=iv.undetermined)
    noisy = given_noise_whiteness(fq.analyses, fs.noise, len(fs.datasets)) if cv.finite else []
    if noisy:  # a stated noise level with residuals far from white: not "at the noise level"
        verdict["reasons"].extend(noisy)
        verdict["accepted"] = False
    verdict["checks"]["whiteness_with_given_noise"] = {"passed": not noisy, "tested": sorted(fs.noise)}
    verdict["multistart"] = {k: fs.ms[k] for k in ("reached_best", "tried", "stopped_early", "runs", "best")}
    verdict["warnings"] = whiteness_warnings(fq.analyses, len(fs.datasets),
                                             robust=cv.method.get("method", "").startswith("sandwich"))
    disc = (discretization_shift(fs.model, fs.prob, fs.theta, fs.info["J"], cv.cov, names_theta, cv.held, nf)
            if cv.finite else None)
    if disc is not None and disc["max_shift_sd"] is not None and disc["max_shift_sd"] > SHIFT_WARN_SD:
        verdict["warnings"].append(
            f"integration error: with twice the RK4 substeps per sample ({', '.join(map(str, disc['substeps']))} "
            f"now) the estimate of {disc['worst']} would move by {disc['max_shift_sd']:.2g} of its standard "
            f"deviations; refit with --substeps {max(disc['checked_with'])} (or more)")
    inter = (intersample_shift(fs.model, fs.prob, fs.theta, fs.info["J"], fs.info["r"], cv.cov, names_theta,
                               cv.held, nf) if cv.finite else None)
    if inter is not None and inter["max_shift_sd"] is not None and inter["max_shift_sd"] > SHIFT_WARN_SD:
        pairs = ", ".join(dict.fromkeys(f"{a} instead of {h}" for h, a in zip(inter["holds"], inter["alternatives"])
                                        if a))
        better = inter["cost_alternative"] < inter["cost"]
        verdict["warnings"].append(
            f"input intersample error: reconstructing the input with {pairs} would move the estimate of "
            f"{inter['worst']} by {inter['max_shift_sd']:.2g} of its standard deviations (the other hold fits "
            f"{'better' if better else 'worse'}: weighted cost {inter['cost_alternative']:.6g} against "
            f"{inter['cost']:.6g}); give the hold that matches how the input was generated (--hold)")
    verdict["notes"] = iv.notes
    verdict["intersample"] = inter
    return verdict, disc


def _solver_json(fs: FitState, verdict: dict[str, Any]) -> dict[str, Any]:
    """The ``solver`` record."""
    info, ms = fs.info, fs.ms
    return {"status": "converged" if verdict["accepted"] else "rejected", "success": bool(verdict["accepted"]),
            "local_status": info["status"], "iterations": int(fs.iters),
            "wall_s": float(_time.perf_counter() - fs.t_start),
            "gn_decrement": float(info["gn_decrement"]), "last_step": float(info["last_step"]),
            "rejected_nonfinite_steps": int(info.get("rejected_nonfinite", 0)),
            "starts_tried": int(ms["tried"]), "starts_reached_best": int(ms["reached_best"]),
            "reasons": verdict["reasons"],
            "method": "levenberg-marquardt (single shooting, CasADi forward AD), multi-start"}


def _identifiability_json(ident: Mapping[str, Any]) -> dict[str, Any]:
    """The ``identifiability`` record."""
    out = {k: ident[k] for k in ("singular_values", "condition_number", "unidentifiable", "directions", "kinds")}
    for key in ("checked_at", "start_point"):
        if key in ident:
            out[key] = ident[key]
    return out


def _method_json(fs: FitState, cv: _Covariance) -> dict[str, Any]:
    """The covariance record with the variables named (``sd_ratio_to_gauss_newton`` by name)."""
    rec = dict(cv.method)
    ratio = rec.pop("sd_ratio_to_gauss_newton", None)
    if ratio is not None:
        names = list(fs.free) + x0_names(fs.model, fs.prob.parts)
        rec["sd_ratio_to_gauss_newton"] = {names[i]: v for i, v in ratio.items()}
    return rec


def _info_json(fs: FitState, cv: _Covariance, iv: _Intervals, disc: dict[str, Any] | None) -> dict[str, Any]:
    """The ``info`` record: data, hold, substeps, samples, noise levels, options, timing."""
    ds, prob = fs.datasets, fs.prob
    return {"data": ds[0].path, "data_files": [d.path for d in ds], "hold": ds[0].hold,
            "hold_reason": ds[0].hold_reason, "holds": [d.hold for d in ds],
            "substeps": int(fs.subs[0]), "substeps_per_log": [int(s) for s in fs.subs],
            "samples": int(prob.parts[0].ol.n), "samples_per_log": [int(q.ol.n) for q in prob.parts],
            "noise_std": {n: float(s) for n, s in zip(fs.measured[0], fs.sig0[0])},
            "noise_given": sorted(fs.noise), "weights_std": [{n: float(s) for n, s in zip(ms_, sg)}
                                                            for ms_, sg in zip(fs.measured, fs.sig)],
            "fit_x0": bool(fs.fit_x0), "state_names": fs.model.state_names, "s2": cv.s2,
            "allow_unidentifiable": bool(fs.allow_unidentifiable), "at_bound": iv.refused,
            "on_bound": iv.on_bound,
            "undetermined": iv.undetermined, "compile": prob.parts[0].compile_info, "discretization": disc,
            "covariance_method": _method_json(fs, cv),
            "timing_s": {"setup": float(fs.t_check - fs.t_start), "fit": float(_time.perf_counter() - fs.t_check)}}


def build_result(fs: FitState) -> IdentificationResult:
    """Covariance, intervals, initial states, fit quality, residual analysis and verdict at ``fs.theta``.

    Parameters
    ----------
    fs : FitState
        The estimator's final point.

    Returns
    -------
    IdentificationResult
        The result (``solver["status"]`` is ``"converged"`` only when every check passed).
    """
    model, prob = fs.model, fs.prob
    p_hat = prob.params(fs.theta)
    x0s = prob.x0s(fs.theta)
    cv = _covariance_step(fs)
    fq = _fit_quality(fs, cv.finite)
    names_theta = list(fs.free) + x0_names(model, prob.parts)
    cv = _robust_covariance(fs, cv, fq)
    iv = _parameter_intervals(fs, cv, p_hat)
    cov_json = _covariance_json(fs, cv, iv, p_hat)
    x0_rows, x0_viol = _initial_state_rows(fs, cv, p_hat, x0s, iv.notes)
    residuals: dict[str, Any] = {"datasets": fq.analyses,
                                 "parameter_correlation": correlation_matrix(cv.cov, names_theta)}
    if cv.finite:
        residuals.update(information_criteria(fq.residuals, cv.nth))
    verdict, disc = _verdict(fs, cv, iv, fq, p_hat, x0_viol, names_theta)
    solver = _solver_json(fs, verdict)
    info_json = _info_json(fs, cv, iv, disc)
    info_json["intersample"] = verdict.pop("intersample")
    fit = {"rmse": fq.fits[0]["rmse"], "nrmse_percent": fq.fits[0]["nrmse_percent"], "per_log": fq.fits}
    return IdentificationResult(model.name, model.parameters.names, p_hat, list(fs.free), iv.std, iv.lo, iv.hi,
                                x0s[0], _identifiability_json(fs.ident), fit, solver, info_json, cov_json, x0_rows,
                                residuals, verdict)
