"""Batch grey-box identification by simulation (output) error.

The estimator fits the free parameters of a model to one or several logs by
a bounded Levenberg-Marquardt on the simulation error of the open-loop CasADi
simulator (:mod:`idkit.identification.openloop`), with exact sensitivities of
the whole simulation by CasADi forward AD:

* decision vector (:mod:`idkit.identification.problem`): the free parameters
  on their declared scale (``log`` -> ``log10 p``, ``lin`` -> ``p / |nominal|``),
  shared by every log, plus each log's own fitted initial-state entries;
* initial states (:mod:`idkit.identification.initial`): where an output
  measures a state, its start value is the log's first sample; ``x0=``
  gives values, ``fix_x0=``/``free_x0=``/``fit_x0=`` hold or fit each state;
  fitted entries are bounded by the model's declaration (e.g. Lemma 1 of 000
  for the Bouc-Wen state) and reported with their intervals;
* residual: measured minus simulated outputs, each output weighted by
  ``1/sigma_j`` (noise level estimated from the data, or given, re-estimated
  from the residuals after a first fit when a log has several outputs);
* global strategy (:mod:`idkit.identification.multistart`): local fits from
  the user's start and from space-filling starts, in parallel, stopped once
  several agree; the result says how many starts reached the best minimum;
* a long log whose start point fits badly is approached by horizon
  continuation (fits on the first ``N/64, N/16, N/4`` samples first);
* verdict (:mod:`idkit.identification.verdict`): ``"converged"`` only when the
  stationarity test, the lack-of-fit test (residuals at each output's noise
  level), the model's declared constraints and the finiteness checks all
  pass; otherwise ``"rejected"`` with the reasons (the CLI exits with 5);
* fitted initial states that no output measures start from a fit of the
  initial states alone on the log's first samples (``_prefit_unmeasured``);
* integration error (:mod:`idkit.identification.discretization`): at the
  estimate, the shift twice the RK4 substeps would cause, in standard
  deviations; default substeps are doubled and refitted while it exceeds 0.2.

Identifiability is checked *before* fitting: the SVD of the noise-weighted
output sensitivities to the scaled free parameters at the start point, after
projecting out what the initial states can explain.  A singular value below
``1e-7`` of the largest (structural) or below ``1`` (practical: a 1-sigma
uncertainty of that combination larger than one scaled unit) flags the
combination named by the right singular vector;
:class:`~idkit.errors.UnidentifiableError` is raised unless
``allow_unidentifiable``.

After fitting, the Gauss-Newton covariance ``s^2 (J'J)^{-1}`` gives standard
deviations and 95 % intervals (on the scaled variable, mapped back, so log
parameters get multiplicative intervals; clipped to the declared bounds); a
parameter along a direction the data do not determine gets an infinite
standard deviation (see :func:`idkit.identification.lm.covariance`).  When
the residual analysis (:mod:`idkit.identification.residuals`, in
``result.residuals``) rejects whiteness, the covariance is the HAC sandwich
of :mod:`idkit.identification.robust` instead (``info.covariance_method``).
Missing output samples (``nan``) are masked out of the cost (zero rows of the
residual and the Jacobian; ``s^2`` and the fit figures count the samples
present).  The steps of :func:`identify` are the functions below, in order:
``_setup``, ``_identifiability_at_start``, ``_continuation_stages``,
``_LocalFit`` run by ``_multistart`` from ``_start_points``, ``_polish``,
``_reweight``, ``_settle_x0_bounds``, ``_identifiability_at_estimate``,
:func:`~idkit.identification.result.build_result`, ``_refine_substeps``.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError, UnidentifiableError
from idkit.identification import shooting
from idkit.identification.arguments import (check_distinct, check_held_x0, check_noise, check_substeps,
                                            default_fixed, nonfinite_start_message, per_log, resolve_free_fixed)
from idkit.identification.dataset import Dataset, estimate_noise, make_dataset
from idkit.identification.discretization import SHIFT_WARN_SD
from idkit.identification.identifiability import identifiability, only_kind, unidentifiable_message
from idkit.identification.initial import InitialState, initial_bounds, resolve_initial_state
from idkit.identification.inputs import NYQUIST_TOLERANCE, near_nyquist_fraction
from idkit.identification.intersample import AMBIGUOUS_FACTOR
from idkit.identification.lm import covariance as _covariance  # noqa: F401  (re-exported for callers of the old layout)
from idkit.identification.lm import levenberg_marquardt as _lm
from idkit.identification.multistart import default_workers, run_starts, sobol_starts
from idkit.identification.openloop import choose_substeps
from idkit.identification.problem import ExperimentProblem, StackedProblem
from idkit.identification.result import FitState, IdentificationResult, build_result
from idkit.identification.segments import pooled_fit, segment_datasets
from idkit.identification.verdict import lack_of_fit_tolerance
from idkit.model import Model

__all__ = ["resolve_free_fixed", "Dataset", "IdentificationResult", "make_dataset", "estimate_noise", "identify",
           "identifiability", "fit_initial_state", "default_fixed", "METHODS"]

#: Estimators ``identify(method=...)`` accepts.
METHODS: tuple[str, ...] = ("lm", "multiple-shooting", "prediction")

#: Most RK4 substeps per sample the integration-error check raises the count to by itself.
_MAX_AUTO_SUBSTEPS = 32
#: Logs at least this long are approached by horizon continuation (prefixes of N/64, N/16, N/4 samples).
_CONTINUATION_MIN = 1000


@dataclass
class _Setup:
    """The resolved single-shooting problem at the start point (shared by every step of :func:`identify`)."""

    model: Model
    datasets: list[Dataset]
    free: list[str]
    fixed: dict[str, float]
    inits: list[InitialState]
    measured: list[list[str]]
    sig0: list[np.ndarray]
    subs: list[int]
    weights: list[np.ndarray]
    prob: StackedProblem
    theta: np.ndarray
    p_start: np.ndarray
    J: np.ndarray

    @property
    def nf(self) -> int:
        """Number of free parameters."""
        return len(self.free)

    @property
    def all_measured(self) -> list[str]:
        """Every output measured in some log."""
        return sorted({n for m in self.measured for n in m})


def _stack(model: Model, datasets: Sequence[Dataset], free: Sequence[str], fixed: Mapping[str, float],
           substeps: Sequence[int], inits: Sequence[InitialState], weights: Sequence[np.ndarray],
           horizons: Sequence[int | None], compile: bool | None) -> StackedProblem:
    return StackedProblem([ExperimentProblem(model, d, free, fixed, s, i, w, horizon=h, compile=compile)
                           for d, s, i, w, h in zip(datasets, substeps, inits, weights, horizons)])


def _as_datasets(data: Dataset | Sequence[Dataset], method: str, method_options: Mapping[str, Any]) -> list[Dataset]:
    """The logs as a list, and the method and its options checked."""
    datasets = [data] if isinstance(data, Dataset) else list(data)
    if not datasets:
        raise DataError("no data: give at least one log")
    if method not in METHODS:
        raise DataError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if method_options and method != "multiple-shooting":
        raise DataError(f"unknown options for method {method}: {', '.join(sorted(method_options))}")
    return datasets


def _prefit_unmeasured(model: Model, data: Dataset, init: InitialState, p: np.ndarray, substeps: int,
                       weights: np.ndarray) -> InitialState:
    """Start values of the fitted, unmeasured initial states from a fit on the log's first samples.

    A state no output measures (the piezo velocity and hysteresis state)
    would otherwise start at the model default in every start of the
    multi-start, however far the log's own start is from it (a log that
    starts at speed).  Here the fitted entries of ``init`` are fitted alone,
    with the parameters held at their start values ``p``, on the first
    ``max(50, N/64)`` samples (the first prefix of the horizon continuation),
    inside the declared initial-state bounds; the unmeasured entries take the
    result (measured ones keep their first samples).  Not compiled (a short
    prefix); skipped when there is nothing to do or the fit does not lower
    the prefix's cost.
    """
    unmeasured = np.array([src == "model default" for src in init.source]) & np.asarray(init.free, dtype=bool)
    if not np.any(unmeasured):
        return init
    n = max(50, data.time.size // 64)
    if data.time.size < 2 * n:
        return init
    fixed = dict(zip(model.parameters.names, np.asarray(p, dtype=float)))
    try:
        prob = ExperimentProblem(model, data, [], fixed, substeps, init, weights, horizon=n, compile=False)
        prob.set_x0_bounds(p)
        th0 = prob.theta0({})
        r0, _ = prob.eval(th0, False)
        th, info = _lm(prob, th0, max_iter=30)
    except (np.linalg.LinAlgError, FloatingPointError, RuntimeError):
        return init
    if not (info["status"] != "non-finite" and math.isfinite(info["cost"]) and info["cost"] < float(r0 @ r0)):
        return init
    x = prob.x0(th)
    value = np.where(unmeasured, x, init.value)
    source = [f"fit on the first {n} samples" if u else src for u, src in zip(unmeasured, init.source)]
    return InitialState(value, init.free, source)


def _at_noise_level(prob: StackedProblem, r: np.ndarray, sig0: Sequence[np.ndarray]) -> bool:
    """Whether every log's every output passes the lack-of-fit test at the stacked residual ``r``."""
    for q, B, s0 in zip(prob.parts, prob.residual_blocks(r), sig0):
        rms = q.output_rms(B)
        if not np.all(rms / s0 <= 1.0 + lack_of_fit_tolerance(q.ol.n)):
            return False
    return True


def _setup(model: Model, datasets: list[Dataset], free: list[str], fixed: dict[str, float],
           start: Mapping[str, float], inits: list[InitialState], given: Sequence[int | None],
           noise: Mapping[str, float], compile: bool | None) -> _Setup:
    """Noise levels, substeps, prefitted unmeasured initial states and the problem at the start point.

    Raises
    ------
    DataError
        A held initial state outside its bounds, a simulation that is not finite at the start point.
    """
    table = model.parameters
    measured = [[n for n in model.output_names if n in d.outputs] for d in datasets]
    sig0 = [np.array([noise[n] if n in noise else (d.noise_hint or {}).get(n) or estimate_noise(d.outputs[n])
                      for n in ms]) for d, ms in zip(datasets, measured)]
    p_start = table.vector({**fixed, **start})
    subs = [int(g) if g is not None else
            choose_substeps(model, d.time, d.inputs, d.hold, p_start, np.clip(i.value, *initial_bounds(model, p_start)))
            for d, i, g in zip(datasets, inits, given)]
    weights = [1.0 / s for s in sig0]
    inits = [_prefit_unmeasured(model, d, i, p_start, s_, w) for d, i, s_, w in zip(datasets, inits, subs, weights)]
    prob = _stack(model, datasets, free, fixed, subs, inits, weights, [None] * len(datasets), compile)
    prob.set_x0_bounds(p_start)
    theta = prob.theta0(start)
    check_held_x0(model, inits, datasets, p_start)
    r, J = prob.eval(theta, True)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise DataError(nonfinite_start_message(model, free, p_start, inits))
    return _Setup(model, datasets, free, fixed, inits, measured, sig0, subs, weights, prob, theta, p_start, J)


def _identifiability_at_start(st: _Setup, allow_unidentifiable: bool,
                              progress: Callable[[str], None] | None) -> tuple[dict[str, Any], bool]:
    """The SVD check at the start point: structural findings refuse; practical ones are checked again later.

    A practical-only finding at the start point may be an artefact of a bad
    start (the sensitivities there are not those at the minimum): fit, then
    decide at the estimate.  Returns the record and whether a practical
    finding waits for the estimate.
    """
    ident = identifiability(st.J, st.free, st.nf)
    ident_s = only_kind(ident, "structural")
    practical_at_start = bool(ident["unidentifiable"]) and not ident_s["unidentifiable"]
    if ident_s["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(unidentifiable_message(st.model, ident_s, st.all_measured), ident_s["unidentifiable"])
    if practical_at_start and progress is not None and not allow_unidentifiable:
        progress("identify: practical identifiability problem at the start point ("
                 + "; ".join(", ".join(g) for g in ident["unidentifiable"]) + "): fitting, checking again at the estimate")
    return ident, practical_at_start


def _continuation_stages(st: _Setup, compile: bool | None) -> list[StackedProblem]:
    """Horizon continuation: problems on the first N/64, N/16, N/4 samples of the long logs (built once)."""
    stages: list[StackedProblem] = []
    qual = [q.ol.n >= _CONTINUATION_MIN for q in st.prob.parts]
    if not any(qual):
        return stages
    for div in (64, 16, 4):
        hs = [q.ol.n // div if ok and q.ol.n // div >= 100 else None for q, ok in zip(st.prob.parts, qual)]
        if any(h is not None for h in hs):
            sub = _stack(st.model, st.datasets, st.free, st.fixed, st.subs, st.inits, st.weights, hs, compile)
            sub.lb, sub.ub = st.prob.lb.copy(), st.prob.ub.copy()
            stages.append(sub)
    return stages


class _LocalFit:
    """One local fit of the multi-start, ``local(theta0) -> (theta, summary)`` (a callable the forked workers run).

    The user's start goes through the continuation prefixes only when it fits
    badly; a space-filling start always does (cheap screening on short
    records before the full log) and gets 40 iterations on the whole log (the
    best start is polished afterwards).
    """

    def __init__(self, st: _Setup, stages: list[StackedProblem], max_iter: int, t_start: float) -> None:
        self.st, self.stages, self.max_iter, self.t_start = st, stages, max_iter, t_start

    def _run(self, th0: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        prob, user, max_iter = self.st.prob, self.st.theta, self.max_iter
        th = np.clip(np.asarray(th0, dtype=float), prob.lb, prob.ub)
        r0, J0 = prob.eval(th, True)
        if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(J0))):
            return th, {"cost": math.inf, "status": "non-finite start", "iterations": 0}
        its = 0
        first: tuple[np.ndarray, np.ndarray] | None = (r0, J0)
        screen = not np.array_equal(th, user) or float(r0 @ r0) / max(r0.size, 1) >= 1e4
        if self.stages and screen:
            for sub in self.stages:
                th, inf = _lm(sub, th, max_iter=min(max_iter, 30), t_start=self.t_start)
                its += inf["iterations"]
            first = None
        budget = max_iter if not screen or np.array_equal(np.asarray(th0), user) else min(max_iter, 40)
        th, inf = _lm(prob, th, max_iter=budget, t_start=self.t_start, first=first)
        its += inf["iterations"]
        cost = inf["cost"] if inf["status"] != "non-finite" else math.inf
        return th, {"cost": float(cost), "status": inf["status"], "iterations": its,
                    # not required to be stationary: a start that fits at the noise level is in the basin
                    # that matters, and the best start is polished to stationarity afterwards
                    "at_noise_level": (math.isfinite(cost) and inf["status"] != "non-finite"
                                       and _at_noise_level(prob, inf["r"], self.st.sig0))}

    def __call__(self, th0: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        try:
            return self._run(th0)
        except (np.linalg.LinAlgError, FloatingPointError, RuntimeError) as exc:  # a start that breaks the simulator
            return np.asarray(th0, dtype=float), {"cost": math.inf, "status": f"failed: {exc}", "iterations": 0}


def _start_points(st: _Setup, starts: int | None, spread: float, seed: int) -> list[np.ndarray]:
    """The user's start and the space-filling starts that keep the declared constraints."""
    n_starts = 8 if starts is None else int(starts)
    if n_starts < 1:
        raise DataError("starts must be >= 1")
    model, prob, theta, nf = st.model, st.prob, st.theta, st.nf
    cons = list(model.constraints.values())

    def feasible(thp: np.ndarray) -> bool:
        p = prob.params(np.concatenate([thp, theta[nf:]]))
        return all(float(ca.Function("c", [model.p], [e])(p)) > 0 for e, _ in cons)

    extra = sobol_starts(theta[:nf], prob.lb[:nf], prob.ub[:nf], n_starts - 1, spread=spread, seed=seed,
                         accept=feasible if cons else None) if nf else []
    return [theta] + [np.concatenate([e, theta[nf:]]) for e in extra]


def _multistart(st: _Setup, local: _LocalFit, start_list: list[np.ndarray], workers: int | None, agree: int,
                progress: Callable[[str], None] | None) -> dict[str, Any]:
    """Run the local fits, in parallel, until several agree."""
    nw = default_workers() if workers is None else max(1, int(workers))
    if progress is not None and len(start_list) > 1:
        progress(f"identify: multi-start, up to {len(start_list)} starts on {min(nw, len(start_list))} "
                 f"process(es), stopping once {agree} agree")
    t0 = _time.perf_counter()

    def report(k: int, summary: dict[str, Any]) -> None:
        if progress is None:
            return
        cost = summary.get("cost", math.inf)
        what = (f"cost {cost:.6g}" if math.isfinite(cost) else "no finite fit") + f", {summary.get('status')}"
        level = ", at the noise level" if summary.get("at_noise_level") else ""
        progress(f"identify: start {k + 1}/{len(start_list)}: {what}, {summary.get('iterations', 0)} iterations"
                 f"{level} ({_time.perf_counter() - t0:.1f} s)")

    return run_starts(local, start_list, workers=nw, agree=max(1, min(agree, len(start_list))), on_result=report)


def _polish(st: _Setup, ms: dict[str, Any], max_iter: int, progress: Callable[[str], None] | None,
            t_start: float) -> tuple[np.ndarray, dict[str, Any], int]:
    """The best start, fitted to stationarity.

    A best start that fitted at the noise level but ran out of iterations in
    a slow valley (the EHS's weakly determined initial-pressure directions)
    gets three times the budget.
    """
    best_run = next((r_ for r_ in ms["runs"] if r_["start"] == ms["best"]), None)
    crawling = bool(best_run and best_run["status"] == "max_iterations" and best_run["at_noise_level"])
    theta, info = _lm(st.prob, ms["theta"], max_iter=3 * max_iter if crawling else max_iter, progress=progress,
                      t_start=t_start)
    return theta, info, sum(r_["iterations"] for r_ in ms["runs"]) + info["iterations"]


def _reweight(st: _Setup, theta: np.ndarray, info: dict[str, Any], noise: Mapping[str, float], max_iter: int,
              progress: Callable[[str], None] | None,
              t_start: float) -> tuple[np.ndarray, dict[str, Any], int, list[np.ndarray]]:
    """Re-weight each log's outputs by their residual level (off by > 1.5x), then refine; returns the extra iterations."""
    sig = [s.copy() for s in st.sig0]
    if not (any(len(m) > 1 for m in st.measured) and info["status"] != "non-finite"):
        return theta, info, 0, sig
    changed = False
    for k, (q, B) in enumerate(zip(st.prob.parts, st.prob.residual_blocks(info["r"]))):
        if len(st.measured[k]) < 2:
            continue
        s2k = np.maximum(q.output_rms(B), 1e-12 * st.sig0[k])
        s2k = np.where([n in noise for n in st.measured[k]], st.sig0[k], s2k)
        if np.any(np.abs(np.log(s2k / st.sig0[k])) > math.log(1.5)):
            q.weights = 1.0 / s2k
            sig[k] = s2k
            changed = True
    if not changed:
        return theta, info, 0, sig
    theta, info = _lm(st.prob, theta, max_iter=max_iter, progress=progress, t_start=t_start)
    return theta, info, info["iterations"], sig


def _settle_x0_bounds(st: _Setup, theta: np.ndarray, info: dict[str, Any], max_iter: int,
                      progress: Callable[[str], None] | None,
                      t_start: float) -> tuple[np.ndarray, dict[str, Any], int]:
    """Re-evaluate the declared initial-state bounds at the estimate; refit while a state on a moving bound moves."""
    prob, nf, iters = st.prob, st.nf, 0
    for _ in range(12):
        lb_old, ub_old = prob.lb.copy(), prob.ub.copy()
        prob.set_x0_bounds(prob.params(theta))
        moved = not (np.allclose(lb_old, prob.lb, rtol=1e-9, atol=0) and np.allclose(ub_old, prob.ub, rtol=1e-9, atol=0))
        on_bound = (np.any((theta[nf:] <= lb_old[nf:] + 1e-12) | (theta[nf:] >= ub_old[nf:] - 1e-12))
                    if theta.size > nf else False)
        if not (moved and (on_bound or np.any(theta < prob.lb) or np.any(theta > prob.ub))):
            break
        theta, info = _lm(prob, np.clip(theta, prob.lb, prob.ub), max_iter=max_iter, progress=progress,
                          t_start=t_start)
        iters += info["iterations"]
    return theta, info, iters


def _identifiability_at_estimate(st: _Setup, info: dict[str, Any], ident: dict[str, Any], practical_at_start: bool,
                                 allow_unidentifiable: bool) -> dict[str, Any]:
    """The identifiability record: checked again at the estimate when the start point had a practical finding."""
    if not practical_at_start:
        ident["checked_at"] = "start point"
        return ident
    ident_est = identifiability(info["J"], st.free, st.nf) if np.all(np.isfinite(info["J"])) else ident
    ident_est["checked_at"] = "estimate"
    ident_est["start_point"] = {k: ident[k] for k in ("unidentifiable", "directions", "kinds")}
    if ident_est["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(unidentifiable_message(st.model, ident_est, st.all_measured, at="the estimate"),
                                  ident_est["unidentifiable"])
    return ident_est


def _near_threshold(datasets: Sequence[Dataset]) -> bool:
    """Whether the automatic hold rule was decided within ``AMBIGUOUS_FACTOR`` of its threshold on some log."""
    for d in datasets:
        if d.hold_reason == "user" or not d.inputs.shape[1] or d.hold not in ("bandlimited", "foh"):
            continue
        try:
            frac = float(np.max(near_nyquist_fraction(d.inputs)))
        except (ValueError, FloatingPointError):
            continue
        if NYQUIST_TOLERANCE / AMBIGUOUS_FACTOR < frac < NYQUIST_TOLERANCE * AMBIGUOUS_FACTOR:
            return True
    return False


def _check_hold(model: Model, datasets: list[Dataset], res: IdentificationResult, t_start: float,
                options: dict[str, Any], substeps: Any) -> IdentificationResult:
    """Keep the better-fitting input reconstruction when the automatic one is in doubt.

    In doubt: the intersample check (:mod:`idkit.identification.intersample`)
    finds a shift above ``SHIFT_WARN_SD`` with the other hold, or the hold rule
    was decided within a factor ``AMBIGUOUS_FACTOR`` of its threshold (so a
    factor of two in the input's energy near Nyquist does not flip the
    decision: the fit does).  Then the fit is repeated with the other hold
    from the estimate (substeps chosen again for it, unless the user gave
    them) and the one with the lower weighted cost is kept (an accepted fit
    over a rejected one).  A
    hold the user gave is kept (the check's warning stands).
    """
    rec = res.info.get("intersample")
    if not rec or any(d.hold_reason == "user" for d in datasets):
        return res
    near = _near_threshold(datasets)
    shift = rec.get("max_shift_sd")
    doubt = near or (shift is not None and shift > SHIFT_WARN_SD)
    if not (doubt and math.isfinite(rec.get("cost_alternative", math.nan)) and rec["cost_alternative"] < rec["cost"]):
        if near:
            res.info["intersample"]["decision"] = "kept: the other hold fits worse (rule near its threshold)"
        return res
    progress = options.get("progress")
    other = [replace(d, hold=a, hold_reason=f"fits better than {d.hold} (intersample check)") if a else d
             for d, a in zip(datasets, rec["alternatives"])]
    if progress is not None:
        progress(f"identify: input reconstruction in doubt; refitting with hold {', '.join(d.hold for d in other)}")
    alt = identify(model, other, start={n: res.value(n) for n in options["free"]},
                   substeps=substeps, continuation=False, starts=1, check_hold=False, **options)
    if alt.accepted != res.accepted or not alt.info.get("s2", math.inf) < res.info.get("s2", math.inf):
        # an accepted fit is kept over a rejected one; among equals, the lower weighted residual variance
        if not (alt.accepted and not res.accepted):
            res.info["intersample"]["decision"] = ("kept: the refit with the other hold fits worse"
                                                   if alt.accepted == res.accepted else
                                                   "kept: the refit with the other hold is rejected ("
                                                   + "; ".join(alt.verdict.get("reasons", [])) + ")")
            return res
    alt.info["intersample"] = {**(alt.info.get("intersample") or {}), "decision": "switched",
                               "switched_from": {"holds": [d.hold for d in datasets], "s2": res.info["s2"],
                                                 "shift_sd": rec.get("shift_sd"), "near_threshold": near}}
    for k in ("starts_tried", "starts_reached_best"):
        alt.solver[k] = res.solver[k]
    alt.solver["iterations"] += res.solver["iterations"]
    alt.solver["wall_s"] = float(_time.perf_counter() - t_start)
    alt.verdict["multistart"] = res.verdict.get("multistart")
    alt.verdict.setdefault("notes", []).append(
        f"input reconstruction: hold {', '.join(d.hold for d in other)} instead of "
        f"{', '.join(d.hold for d in datasets)} (weighted residual variance {alt.info['s2']:.6g} against "
        f"{res.info['s2']:.6g}" + ("" if res.accepted else "; the fit with the rule's hold was rejected") + ")")
    return alt


def _identify_prediction(model: Model, datasets: list[Dataset], horizon: int, t_start: float,
                         options: dict[str, Any]) -> IdentificationResult:
    """The K-step-ahead prediction-error fit: the logs cut into segments (:mod:`idkit.identification.segments`)."""
    segs = segment_datasets(datasets, horizon)
    if options.get("progress") is not None:
        options["progress"](f"identify: {horizon}-step-ahead prediction error on {len(segs)} segments of "
                            f"{horizon + 1} samples, each with its initial state fitted")
    res = identify(model, segs, method="lm", check_hold=False, **options)
    res.solver["method"] = (f"prediction error, {horizon}-step-ahead (segments of {horizon + 1} samples, each with "
                            f"its initial state fitted, no continuity), levenberg-marquardt")
    res.info["prediction"] = {"horizon": horizon, "segments": len(segs), "logs": [d.path for d in datasets]}
    res.fit["k_step"] = pooled_fit(res, horizon, len(datasets))
    res.fit["rmse"] = dict(res.fit["k_step"]["rmse"])
    sd = {n: float(np.nanstd(np.concatenate([d.outputs[n] for d in datasets if n in d.outputs])))
          for n in res.fit["rmse"]}
    res.fit["nrmse_percent"] = {n: 100.0 * v / sd[n] if sd[n] > 0 else math.nan for n, v in res.fit["rmse"].items()}
    res.info["data"] = datasets[0].path
    res.solver["wall_s"] = float(_time.perf_counter() - t_start)
    return res


def _refine_substeps(model: Model, datasets: list[Dataset], res: IdentificationResult, t_start: float,
                     options: dict[str, Any]) -> IdentificationResult:
    """Refit with twice the substeps (from the estimate, one start) while doubling them would move an estimate.

    Substeps were chosen from the outputs' size; if doubling them would move
    an estimate by more than ``SHIFT_WARN_SD`` of its standard deviations,
    every log below the cap is doubled and refitted.
    """
    progress = options.get("progress")
    history = []
    while True:
        disc = res.info.get("discretization") or {}
        shift, used = disc.get("max_shift_sd"), list(disc.get("substeps") or [])
        nxt = [min(2 * u_, _MAX_AUTO_SUBSTEPS) for u_ in used]
        if shift is None or shift <= SHIFT_WARN_SD or nxt == used:
            break
        history.append({"substeps": used, "max_shift_sd": shift, "worst": disc["worst"]})
        if progress is not None:
            progress(f"identify: integration error moves {disc['worst']} by {shift:.2g} standard deviations: "
                     f"refitting with {', '.join(map(str, nxt))} RK4 substeps per sample")
        prev = res
        res = identify(model, datasets, start={n: prev.value(n) for n in options["free"]}, substeps=nxt,
                       continuation=False, starts=1, check_hold=False, **options)
        for k in ("starts_tried", "starts_reached_best"):
            res.solver[k] = prev.solver[k]
        res.solver["iterations"] += prev.solver["iterations"]
        res.solver["wall_s"] = float(_time.perf_counter() - t_start)
        res.verdict["multistart"] = prev.verdict.get("multistart")
    if history and res.info.get("discretization") is not None:
        res.info["discretization"]["refined_from"] = history
    return res


def identify(model: Model, data: Dataset | Sequence[Dataset], *, free: Sequence[str] | None = None,
             fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
             fit_x0: bool = True, x0: Any = None, fix_x0: Sequence[str] = (), free_x0: Sequence[str] = (),
             substeps: int | None = None, allow_unidentifiable: bool = False, max_iter: int = 100,
             progress: Callable[[str], None] | None = None, continuation: bool = True,
             compile: bool | None = None, starts: int | None = None, workers: int | None = None,
             agree: int = 3, spread: float = 1.0, seed: int = 0, noise: Mapping[str, float] | None = None,
             method: str = "lm", verbose: bool = False, check_hold: bool = True, horizon: int | None = None,
             **method_options: Any) -> IdentificationResult:
    """Fit the free parameters of ``model`` to one or several logs by simulation error.

    Parameters
    ----------
    model : Model
        Plant model (nominal values are the start point unless ``start``).
    data : Dataset or sequence of Dataset
        From :func:`make_dataset`; several logs share the parameters, each has
        its own initial state, and their columns may differ.
    free : sequence of str, optional
        Parameters to estimate (default: all not in ``fixed`` nor in
        :func:`default_fixed`).
    fixed : dict, optional
        ``{name: value}`` held fixed.
    start : dict, optional
        Start values of free parameters (default: nominal).
    fit_x0 : bool
        Fit the initial states (default true; entries in ``fix_x0`` held).
    x0 : mapping or sequence, optional
        ``{state: value}`` (start value when fitted, value when held), or a
        full vector; for several logs one for all or a list with one per log.
        Unnamed states start at the log's first sample where an output
        measures them, else at the model default.
    fix_x0, free_x0 : sequence of str
        States held at their value / fitted even when ``fit_x0`` is false.
    substeps : int or list of int, optional
        RK4 steps per sample interval.  When omitted: the fewest whose outputs
        agree with twice as many (:func:`~idkit.identification.openloop.choose_substeps`),
        then doubled and refitted while doubling them would move an estimate
        by more than ``SHIFT_WARN_SD`` of its standard deviations
        (:mod:`idkit.identification.discretization`; every log below 32 is
        doubled); given (one for all logs, or one per log): used as is, with
        a warning when the check fails.
    allow_unidentifiable : bool
        Fit even when the identifiability check fails.
    max_iter : int
        Levenberg-Marquardt iterations per local fit.
    progress : callable, optional
        Called with progress lines (the stages, and one line per start of the multi-start).
    continuation : bool
        Horizon continuation for a start that fits badly on a long log.
    compile : bool, optional
        Compile the simulation and its sensitivities (default: when a C
        compiler is available; cached).
    starts : int, optional
        Multi-start: largest number of starts (default 8; 1 for a single
        local fit from ``start``).
    workers : int, optional
        Processes for the starts (default: the available cores).
    agree : int
        Stop once this many starts reached the best minimum.
    spread : float
        Half-width, in scaled units, of the box of the space-filling starts.
    seed : int
        Seed of the Sobol starts.
    noise : mapping, optional
        ``{output: sigma}`` noise levels to use instead of the estimate from the data.
    method : {"lm", "multiple-shooting", "prediction"}
        Estimator; ``"multiple-shooting"`` dispatches to
        :func:`idkit.identification.shooting.identify_multiple_shooting`;
        ``"prediction"`` fits the ``horizon``-step-ahead prediction error
        (:mod:`idkit.identification.segments`).
    horizon : int, optional
        Prediction horizon K in samples (``method="prediction"`` only).
    verbose : bool
        Also send the Levenberg-Marquardt iteration table (one line per
        iteration of the final fits) to ``progress``.
    check_hold : bool
        When the input hold was chosen automatically and is in doubt (the
        intersample check moves an estimate by more than ``SHIFT_WARN_SD``, or
        the rule was decided near its threshold), refit with the next
        admissible hold and keep the better-fitting one
        (:mod:`idkit.identification.intersample`).
    **method_options
        Passed on to the multiple-shooting estimator.

    Raises
    ------
    UnidentifiableError
        When the identifiability check fails and not ``allow_unidentifiable``.
    DataError
        Unknown parameter or state names, start values outside bounds.
    SolverError
        Non-finite simulation at the start point.
    """
    t_start = _time.perf_counter()
    datasets = _as_datasets(data, method, method_options)
    check_distinct(datasets, model)
    start = dict(start or {})
    free, fixed = resolve_free_fixed(model, free, dict(fixed or {}), start)
    noise = check_noise(model, noise)
    given = check_substeps(substeps, len(datasets))
    inits = [resolve_initial_state(model, d.outputs, values=v, fit_x0=fit_x0, fix=fix_x0, free=free_x0,
                                   where=d.path)
             for d, v in zip(datasets, per_log(x0, len(datasets), "x0"))]
    if (horizon is not None) != (method == "prediction"):
        raise DataError("method prediction needs a horizon (--horizon K), and a horizon needs --method prediction")
    if method == "prediction":
        return _identify_prediction(model, datasets, int(horizon), t_start, dict(
            free=free, fixed=fixed, start=start, fit_x0=fit_x0, x0=x0, fix_x0=fix_x0, free_x0=free_x0,
            substeps=substeps, allow_unidentifiable=allow_unidentifiable, max_iter=max_iter, progress=progress,
            continuation=continuation, compile=compile, starts=starts, workers=workers, agree=agree, spread=spread,
            seed=seed, noise=noise or None, verbose=verbose))
    if method == "multiple-shooting":
        return shooting.identify_multiple_shooting(
            model, datasets, free=free, fixed=fixed, start=start, initial_states=inits, substeps=substeps,
            allow_unidentifiable=allow_unidentifiable, progress=progress, compile=compile, noise=noise,
            **method_options)
    st = _setup(model, datasets, free, fixed, start, inits, given, noise, compile)
    ident, practical_at_start = _identifiability_at_start(st, allow_unidentifiable, progress)
    t_check = _time.perf_counter()
    local = _LocalFit(st, _continuation_stages(st, compile) if continuation else [], max_iter, t_start)
    ms = _multistart(st, local, _start_points(st, starts, spread, seed), workers, agree, progress)
    table = progress if verbose else None  # the iteration table only when asked for
    theta, info, iters = _polish(st, ms, max_iter, table, t_start)
    theta, info, more, sig = _reweight(st, theta, info, noise, max_iter, table, t_start)
    iters += more
    theta, info, more = _settle_x0_bounds(st, theta, info, max_iter, table, t_start)
    iters += more
    ident = _identifiability_at_estimate(st, info, ident, practical_at_start, allow_unidentifiable)
    res = build_result(FitState(model, datasets, st.prob, theta, info, free, ident, st.measured, st.sig0, sig,
                                st.subs, st.inits, ms, iters, t_start, t_check, fit_x0, allow_unidentifiable, noise))
    options = dict(free=free, fixed=fixed, fit_x0=fit_x0, x0=x0, fix_x0=fix_x0, free_x0=free_x0,
                   allow_unidentifiable=allow_unidentifiable, max_iter=max_iter, progress=progress, compile=compile,
                   workers=workers, noise=noise or None, verbose=verbose)
    if substeps is None:
        res = _refine_substeps(model, datasets, res, t_start, options)
    return _check_hold(model, datasets, res, t_start, options, substeps) if check_hold else res


def fit_initial_state(model: Model, data: Dataset, params: np.ndarray, *, x0: Any = None,
                      substeps: int | None = None, max_iter: int = 30) -> np.ndarray:
    """Least-squares initial state of ``model`` on ``data`` with the parameters held at ``params``.

    Used by ``idkit predict`` (logs rarely start at rest); only the initial
    state is fitted, from the log's first samples where an output measures a
    state, within the model's declared initial-state bounds.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log.
    params : ndarray
        Full parameter vector (held).
    x0 : mapping or sequence, optional
        Start values of the initial state (see :func:`identify`).
    substeps : int, optional
        RK4 substeps (automatic choice when omitted).
    max_iter : int
        Levenberg-Marquardt iterations.
    """
    names = model.parameters.names
    p = np.asarray(params, dtype=float)
    fixed = dict(zip(names, p))
    init = resolve_initial_state(model, data.outputs, values=x0, where=data.path)
    lo, hi = initial_bounds(model, p)
    measured = [n for n in model.output_names if n in data.outputs]
    sig = np.array([estimate_noise(data.outputs[n]) for n in measured])
    if substeps is None:
        substeps = choose_substeps(model, data.time, data.inputs, data.hold, p, np.clip(init.value, lo, hi))
    prob = ExperimentProblem(model, data, [], fixed, substeps, init, 1.0 / sig)
    prob.set_x0_bounds(p)
    theta, _ = _lm(prob, prob.theta0({}), max_iter=max_iter)
    return prob.x0(theta)
