"""Acceptance checks of an identification result ("converged" means all of them passed).

* **stationarity**: the local solver's own test (Gauss-Newton decrement below
  ``1e-8`` or a vanishing step, see :mod:`idkit.identification.lm`);
* **finite**: the final residual, Jacobian and covariance are finite (no
  non-finite trial step was ever accepted: the solver refuses them);
* **lack of fit**: for every log and measured output, the residual RMS is
  consistent with that output's noise level, ``rms(e) / sigma <= 1 + tol``
  with ``tol = max(0.05, 5 / sqrt(N))``; ``sigma`` is the noise level estimated
  from the log itself (third differences,
  :func:`~idkit.identification.estimator.estimate_noise`) or given by the user.
  Under a correct model ``rms(e)/sigma`` is 1 to within the scatter of the
  noise estimate (about ``1.6/sqrt(N)`` relative for white Gaussian noise, so
  the tolerance is about 3 of its standard deviations, and at least 5 %); a
  wrong local minimum leaves systematic error and fails it.  (The estimate assumes white measurement
  noise; coloured noise makes it low and the test strict: give ``noise=``.)
* **declared constraints** of the model (``expr > 0``, e.g. ``beta > |chi|``)
  at the estimate, and the declared bounds of fitted initial states at the
  estimated parameters;
* **determined**: no free parameter undetermined, and none pushed beyond a
  declared bound by the data.  A parameter that ends on a bound keeps its
  column in the covariance and gets the interval ``bound +- 1.96 sd`` cut to
  the bounds (a one-sided interval: it covers a truth within 1.96 sd inside
  the bound); it is accepted, with a note, unless the unconstrained
  Gauss-Newton estimate (the full step from the bound) lies more than 4 of
  its standard deviations beyond the bound: then the data refute the
  declared range (a wrong model or a wrong range), and the fit is refused.
  4 sd, not 1.96: a truth exactly on its bound (a friction that is zero, a
  lower bound of 0) puts the unconstrained estimate beyond it half the time,
  and 1.96 would refuse 2.5 % of such correct fits per parameter.

* **whiteness with a given noise level**: for an output whose noise level the
  user gave (``--noise``), residuals that fail the Ljung-Box test at
  ``p < WHITENESS_WARN_P`` reject the fit (``given_noise_whiteness``): against
  a stated level the lack-of-fit test cannot see structure (a level set high
  enough passes any fit), so the fit is not "at the noise level" and the
  verdict names the whiteness test.

Warnings (printed, stored in ``verdict.warnings``, exit code unchanged): residuals
far from white (Ljung-Box ``p < WHITENESS_WARN_P`` on any output), i.e. unmodelled
dynamics or an unmodelled disturbance.  The Gauss-Newton intervals assume white
residuals; whenever the residual analysis rejects whiteness (``p <= 0.01``) the
intervals come from the HAC sandwich covariance instead
(:mod:`idkit.identification.robust`), and the warning says so.  Under a correct model the test's
p-value is uniform, so ``p < 1e-6`` is a false alarm once in a million fits; it
is a warning and not a rejection because the lack-of-fit test already bounds the
residual size and a small coloured disturbance can leave the estimates usable.
Notes (``verdict.notes``): e.g. an initial state held at a noisy first sample.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.model import Model

__all__ = ["lack_of_fit_tolerance", "lack_of_fit", "constraint_margins", "decide", "whiteness_warnings",
           "given_noise_whiteness", "WHITENESS_WARN_P"]

#: Ljung-Box p-value below which the residuals are called "far from white" (a warning, not a rejection)
WHITENESS_WARN_P = 1e-6


def lack_of_fit_tolerance(n: int) -> float:
    """Allowed excess ``rms(e)/sigma - 1`` for ``n`` samples: ``max(0.05, 5/sqrt(n))``."""
    return max(0.05, 5.0 / math.sqrt(max(n, 1)))


def lack_of_fit(rms: Mapping[str, float], sigma: Mapping[str, float], n: int) -> dict[str, Any]:
    """Per output ratio ``rms/sigma`` and whether it passes.

    Parameters
    ----------
    rms : mapping
        Residual RMS per output.
    sigma : mapping
        Noise level per output.
    n : int
        Samples of the log.
    """
    tol = lack_of_fit_tolerance(n)
    out = {}
    for k, v in rms.items():
        ratio = float(v / sigma[k]) if sigma[k] > 0 else math.inf
        out[k] = {"rms_over_noise": ratio, "limit": 1.0 + tol, "passed": bool(ratio <= 1.0 + tol)}
    return out


def constraint_margins(model: Model, p: np.ndarray) -> dict[str, dict[str, Any]]:
    """Value of every declared constraint ``expr > 0`` at parameters ``p``."""
    out = {}
    for name, (expr, desc) in model.constraints.items():
        v = float(ca.Function("c", [model.p], [expr])(np.asarray(p, dtype=float)))
        out[name] = {"margin": v, "description": desc, "passed": bool(math.isfinite(v) and v > 0)}
    return out


def decide(*, status: str, finite: bool, lack: Sequence[tuple[str, Mapping[str, Any]]],
           constraints: Mapping[str, Mapping[str, Any]], x0_violations: Sequence[str],
           at_bound: Sequence[str], undetermined: Sequence[str]) -> dict[str, Any]:
    """Combine the checks into ``{"accepted", "reasons", "checks"}``.

    Parameters
    ----------
    status : str
        Local solver status.
    finite : bool
        Residual, Jacobian and covariance finite.
    lack : sequence
        ``(log name, lack_of_fit(...))`` per log.
    constraints : mapping
        :func:`constraint_margins` output.
    x0_violations : sequence of str
        Fitted initial states outside their declared bounds at the estimate.
    at_bound : sequence of str
        Free parameters on a bound whose unconstrained estimate lies more than 4 sd beyond it (one entry each,
        with values).
    undetermined : sequence of str
        Free parameters the data do not determine.
    """
    reasons = []
    if status != "converged":
        reasons.append(f"not stationary (solver status {status})")
    if not finite:
        reasons.append("non-finite residual, Jacobian or covariance at the estimate")
    for logname, lf in lack:
        for out, c in lf.items():
            if not c["passed"]:
                reasons.append(f"lack of fit in {out} of {logname}: residual RMS is {c['rms_over_noise']:.3g} "
                               f"times the noise level (limit {c['limit']:.3g})")
    for name, c in constraints.items():
        if not c["passed"]:
            reasons.append(f"declared constraint {name} ({c['description']}) broken: margin {c['margin']:.3g}")
    for s in x0_violations:
        reasons.append(f"initial state {s} outside its declared bounds at the estimate")
    if at_bound:
        reasons.append(f"parameters the data push beyond a declared bound (no interval): {'; '.join(at_bound)}")
    if undetermined:
        reasons.append(f"parameters not determined by the data: {', '.join(undetermined)}")
    return {"accepted": not reasons, "reasons": reasons,
            "checks": {"stationary": status == "converged", "finite": bool(finite),
                       "lack_of_fit": {k: v for k, v in lack}, "constraints": dict(constraints),
                       "x0_violations": list(x0_violations)}}


def _strongly_correlated(analyses: Sequence[Mapping[str, Any]], n_logs: int):
    """``(output, where, p, extra)`` for every output whose Ljung-Box p-value is below ``WHITENESS_WARN_P``."""
    for k, a in enumerate(analyses):
        for name, o in (a.get("outputs") or {}).items():
            w = o.get("whiteness") or {}
            pv = w.get("p_value")
            if pv is None or not (pv < WHITENESS_WARN_P):
                continue
            ac = o.get("autocorrelation") if isinstance(o.get("autocorrelation"), dict) else {}
            outside, lags = ac.get("outside"), len(ac.get("lags", [])) - 1
            extra = f", {outside}/{lags} lags outside the 99 % band" if outside is not None and lags > 0 else ""
            where = "" if n_logs == 1 else f" of log {k + 1} ({a.get('data')})"
            yield name, where, pv, extra


def given_noise_whiteness(analyses: Sequence[Mapping[str, Any]], noise: Mapping[str, float],
                          n_logs: int) -> list[str]:
    """Rejection reasons: an output whose noise level the user gave, with residuals far from white.

    The lack-of-fit test against a stated level cannot see structure in the
    residuals (a level set high enough passes any fit), so with ``--noise``
    the whiteness test decides: residuals that fail Ljung-Box at
    ``p < WHITENESS_WARN_P`` are not "at the noise level".

    Parameters
    ----------
    analyses : sequence of mapping
        Per log ``{"data": path, "outputs": {name: output_analysis(...)}}``.
    noise : mapping
        The user's ``{output: sigma}``.
    n_logs : int
        Number of logs.
    """
    return [f"whiteness test failed for {name}{where} (Ljung-Box p = {pv:.2g}{extra}) with its noise level given "
            f"(--noise {name}={noise[name]:g}): the residuals hold unmodelled structure, so the fit is not at the "
            f"stated noise level" for name, where, pv, extra in _strongly_correlated(analyses, n_logs) if name in noise]


def whiteness_warnings(analyses: Sequence[Mapping[str, Any]], n_logs: int, robust: bool = False) -> list[str]:
    """Warnings for outputs whose residuals fail the Ljung-Box test strongly (``p < WHITENESS_WARN_P``).

    Parameters
    ----------
    analyses : sequence of mapping
        Per log ``{"data": path, "outputs": {name: output_analysis(...)}}``.
    n_logs : int
        Number of logs (the log is named when there are several).
    robust : bool
        Whether the intervals come from the HAC sandwich covariance (said in the warning).
    """
    tail = ("the intervals come from the HAC sandwich covariance (info.covariance_method), which allows for it"
            if robust else "the Gauss-Newton intervals understate the uncertainty")
    return [f"residuals of {name}{where} are correlated (Ljung-Box p = {pv:.2g}{extra}): unmodelled dynamics or "
            f"disturbance; {tail}" for name, where, pv, extra in _strongly_correlated(analyses, n_logs)]
