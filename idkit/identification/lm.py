"""Bounded Levenberg-Marquardt with independent convergence checks, and the Gauss-Newton covariance.

The problem object needs ``eval(theta, with_jac) -> (r, J)``, ``lb``, ``ub``
(see :mod:`idkit.identification.problem`).

* Convergence is checked here, not taken from a flag: the Gauss-Newton
  decrement ``r'J (J'J)^+ J'r / r'r`` (the share of the residual the
  linearised model could still remove) below ``1e-8``, or the decrement in
  cost units below ``1e-4 s^2`` (``s^2`` the residual variance: the
  Gauss-Newton step is then shorter than 1 % of a standard deviation in the
  covariance metric, i.e. statistically nothing is left to gain; this stops
  the crawl along a poorly determined valley such as the Bouc-Wen
  ``theta(0), x2(0)`` pair), or a scaled step below ``1e-8`` after a decrease.
* Steps: damped Gauss-Newton steps from one SVD of the column-scaled Jacobian
  per iteration (never the normal equations, which square its condition
  number); the damping falls by 10 after a step the linear model predicted
  well (gain ratio above 0.75), by 3 after a fair one, and rises by 4 after
  a refused one.  A step that crosses a bound is tried both clipped and
  re-solved with the crossing variables on their bounds; the lower cost wins.
* Only finite trial steps are tried and only finite residuals accepted: a
  step whose linear solve, candidate point, residual or Jacobian is not
  finite is rejected (the damping is raised); a Jacobian that is not finite
  at an accepted point ends the fit with status ``"non-finite"``.
"""
from __future__ import annotations

import math
import time as _time
from typing import Any, Callable

import numpy as np

__all__ = ["levenberg_marquardt", "covariance", "active_set", "colscale", "gauss_newton_step", "STRUCT_TOL"]

#: Relative singular value below which a direction is not determined by the data.
STRUCT_TOL = 1e-7


def active_set(theta: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Variables held at a bound by the gradient ``g = J'r`` of ``|r|^2 / 2`` (descent is ``-g``).

    Parameters
    ----------
    theta : ndarray
        Point.
    g : ndarray
        Gradient at ``theta``.
    lb, ub : ndarray
        Bounds.
    """
    tol = 1e-10 * np.maximum(1.0, np.abs(theta))
    return ((theta <= lb + tol) & (g > 0)) | ((theta >= ub - tol) & (g < 0))


def gauss_newton_step(J: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Undamped Gauss-Newton step ``-J^+ v`` (least squares on the column-scaled ``J``, ``rcond=1e-12``).

    Raises ``numpy.linalg.LinAlgError`` when the least-squares solve fails.
    """
    d = colscale(J)
    return -np.linalg.lstsq(J / d, v, rcond=1e-12)[0] / d


def _svd_parts(Js: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(S, V', U'r)`` of ``Js = U S V'`` (``U`` itself is not formed: ``U'r = S^-1 V' Js'r``)."""
    _, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    ur = (Vt @ (Js.T @ r)) / np.where(sv > 0, sv, 1.0)
    return sv, Vt, ur


def _damped_step(sv: np.ndarray, Vt: np.ndarray, ur: np.ndarray, lam: float) -> np.ndarray:
    """``-(Js'Js + lam I)^-1 Js'r = -V S/(S^2 + lam) U'r`` (never forms ``Js'Js``: no squared condition number)."""
    return -(Vt.T @ (sv / (sv**2 + lam) * ur))


def _bounded_step(Jall: np.ndarray, r: np.ndarray, theta: np.ndarray, d: np.ndarray, fr: np.ndarray, lam: float,
                  lb: np.ndarray, ub: np.ndarray, svd: tuple[np.ndarray, np.ndarray, np.ndarray]
                  ) -> np.ndarray:
    """Damped step over the variables ``fr`` that stays inside the bounds.

    ``Jall`` is the Jacobian scaled by the column norms ``d``; ``svd`` the
    :func:`_svd_parts` of its ``fr`` columns.  A variable the step would
    carry across a bound is moved onto it and the step of the others is
    recomputed with that move in the residual (at most once per variable).
    """
    free = fr.copy()
    delta = np.zeros_like(theta)
    moved = np.zeros_like(fr)
    parts = svd
    for _ in range(int(fr.sum()) + 1):
        idx = np.flatnonzero(free)
        if idx.size:
            delta[idx] = _damped_step(*parts, lam) / d[idx]
        cand = theta + delta
        out = free & ((cand < lb) | (cand > ub))
        if not np.any(out):
            break
        delta[out] = np.clip(cand, lb, ub)[out] - theta[out]
        free &= ~out
        moved |= out
        r_eff = r + Jall[:, moved] @ (delta[moved] * d[moved])
        parts = _svd_parts(Jall[:, free], r_eff) if np.any(free) else (np.zeros(0), np.zeros((0, 0)), np.zeros(0))
    return delta


def colscale(J: np.ndarray) -> np.ndarray:
    """Column norms of ``J`` (floored), the Jacobi scaling used by every linear solve here."""
    d = np.sqrt(np.sum(J * J, axis=0))
    return np.maximum(d, 1e-300 + 1e-14 * (np.max(d) if d.size else 0.0))


def levenberg_marquardt(prob: Any, theta: np.ndarray, *, max_iter: int,
                        progress: Callable[[str], None] | None = None, t_start: float | None = None,
                        first: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Bounded Levenberg-Marquardt on ``prob`` from ``theta``.

    Variables at a bound that the gradient pushes outward are held (active
    set) and excluded from the step and from the convergence measure; all
    linear algebra is on the Jacobi-scaled Jacobian (column norms).

    Parameters
    ----------
    prob : object
        ``eval(theta, with_jac)``, ``lb``, ``ub``.
    theta : ndarray
        Start point (inside the bounds).
    max_iter : int
        Iteration limit.
    progress : callable, optional
        Called with one line per iteration (the iteration table).
    t_start : float, optional
        ``perf_counter`` time the caller started (for the progress lines).
    first : tuple, optional
        ``(r, J)`` at ``theta`` when already evaluated.

    Returns
    -------
    theta : ndarray
        Final point.
    info : dict
        ``status`` (``converged``, ``stalled``, ``max_iterations``, ``non-finite``),
        ``iterations``, ``gn_decrement``, ``last_step``, ``cost``, ``J``, ``r``,
        ``active``, ``rejected_nonfinite`` (trial steps refused because something
        was not finite).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _lm(prob, theta, max_iter, progress, _time.perf_counter() if t_start is None else t_start, first)


def _lm(prob: Any, theta: np.ndarray, max_iter: int, progress: Callable[[str], None] | None, t_start: float,
        first: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, dict[str, Any]]:
    r, J = prob.eval(theta, True) if first is None else first
    cost = float(r @ r)
    lam = 1e-3
    status = "max_iterations"
    it = 0
    dec = math.inf
    step = math.inf
    rel = math.inf
    nonfinite = 0
    if not (math.isfinite(cost) and np.all(np.isfinite(J))):
        return theta, {"status": "non-finite", "iterations": 0, "gn_decrement": math.inf, "last_step": math.inf,
                       "cost": math.inf, "J": J, "r": r, "active": np.zeros(theta.size, dtype=bool),
                       "rejected_nonfinite": 0}
    if progress is not None:
        progress("identify: fitting (Levenberg-Marquardt, simulation error)")
        progress(f"  iter   0  cost {cost:.6e}  {_time.perf_counter() - t_start:.1f} s")
    for it in range(1, max_iter + 1):
        g = J.T @ r  # gradient of |r|^2 / 2 (J = dr/dtheta)
        act = active_set(theta, g, prob.lb, prob.ub)
        fr = ~act
        d = colscale(J)
        Js = J[:, fr] / d[fr]
        try:
            gn = np.linalg.lstsq(Js, r, rcond=1e-12)[0] if Js.shape[1] else np.zeros(0)
            dec = float(r @ (Js @ gn)) / max(cost, 1e-300) if Js.shape[1] else 0.0
        except np.linalg.LinAlgError:
            dec = math.inf
        # stationary when the Gauss-Newton step would remove less than 1e-8 of the cost, or would move the
        # estimate by less than 1 % of a standard deviation (Mahalanobis: decrement < 1e-4 s^2)
        s2 = cost / max(getattr(prob, "m_valid", r.size) - theta.size, 1)  # missing samples are zero rows
        if dec < 1e-8 or dec * cost < 1e-4 * s2 or (step < 1e-8 and it > 1):
            status = "converged"
            break
        # damped steps from one SVD of the scaled Jacobian (:func:`_svd_parts`; forming Js'Js would square the
        # condition number, 1e7 -> 1e14 for the EHS with its initial pressures)
        try:
            svd = _svd_parts(Js, r)
        except np.linalg.LinAlgError:
            status = "stalled"
            break
        improved = False
        new = None
        for _ in range(30):
            delta = np.zeros_like(theta)
            delta[fr] = _damped_step(*svd, lam) / d[fr]
            cand = np.clip(theta + delta, prob.lb, prob.ub)
            if not np.all(np.isfinite(cand)):
                nonfinite += 1
                lam *= 10
                continue
            rc, _ = prob.eval(cand, False)
            if not np.all(np.isfinite(rc)):
                nonfinite += 1
                lam *= 4
                continue
            cc = float(rc @ rc)
            if np.any(cand != theta + delta):
                # the step crossed a bound: clipping bends it off the damped direction (the fit can then crawl
                # along the bound), so the step re-solved with the crossing variables on their bounds is tried
                # too, and the lower cost taken (neither is always better: a bound that moves with the
                # parameters, Lemma 1 of 000, can favour the clipped one)
                try:
                    alt = np.clip(theta + _bounded_step(J / d, r, theta, d, fr, lam, prob.lb, prob.ub, svd), prob.lb,
                                  prob.ub)
                    ra, _ = prob.eval(alt, False)
                    ca_ = float(ra @ ra)
                    if np.all(np.isfinite(alt)) and np.all(np.isfinite(ra)) and ca_ < cc:
                        cand, rc, cc = alt, ra, ca_
                except np.linalg.LinAlgError:
                    pass
            if cc < cost:
                rn, Jn = prob.eval(cand, True)
                if not (np.all(np.isfinite(rn)) and np.all(np.isfinite(Jn))):
                    nonfinite += 1
                    lam *= 4
                    continue
                step = float(np.max(np.abs(cand - theta)))
                # gain ratio: actual over predicted decrease of the (clipped) step; a step the linear model
                # predicted well lets the damping fall fast (a factor 10), a poor one keeps it
                lin = r + Js @ ((cand - theta)[fr] * d[fr])
                rho = (cost - cc) / max(cost - float(lin @ lin), 1e-300)
                theta = cand
                lam = max(lam / (10.0 if rho > 0.75 else 3.0 if rho > 0.25 else 1.0), 1e-12)
                improved = True
                rel = (cost - cc) / max(cost, 1e-300)
                new = (rn, Jn)
                break
            lam *= 4
        if not improved:
            status = "stalled"
            break
        r, J = new
        cost = float(r @ r)
        el = _time.perf_counter() - t_start
        if progress is not None:  # the iteration table (identify sends it only when asked for, -v)
            progress(f"  iter {it:3d}  cost {cost:.6e}  lambda {lam:.1e}  step {step:.1e}  "
                     f"rel.decrease {rel:.1e}  {el:.1f} s")
        if rel < 1e-12 and step < 1e-10:
            status = "converged"
            break
    if progress is not None:
        progress(f"  {status} after {it} iterations, Gauss-Newton decrement {dec:.1e}")
    act = active_set(theta, J.T @ r, prob.lb, prob.ub)
    return theta, {"status": status, "iterations": it, "gn_decrement": dec, "last_step": step, "cost": cost,
                   "J": J, "r": r, "active": act, "rejected_nonfinite": nonfinite}


def covariance(J: np.ndarray, s2: float, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton covariance ``s2 (J'J)^{-1}`` by the SVD of the Jacobi-scaled ``J``.

    Directions with a singular value below ``1e-7`` of the largest are not
    determined by the data: instead of truncating them (a pseudo-inverse
    would report *zero* variance along them), every variable with a
    component there gets an infinite variance.  Variables held at a bound
    (``active``) are excluded and get ``nan``.  A Jacobian or ``s2`` that is
    not finite, or an SVD that does not converge, gives every free variable
    an infinite variance (and ``undetermined``) instead of an exception.

    Parameters
    ----------
    J : ndarray (m, n)
        Weighted Jacobian.
    s2 : float
        Residual variance.
    active : ndarray of bool (n,)
        Variables held at a bound.

    Returns
    -------
    cov : ndarray (n, n)
        Covariance of the variables.
    undetermined : ndarray of bool (n,)
        Variables along a direction the data do not determine.
    """
    n = J.shape[1]
    cov = np.full((n, n), np.nan)
    und = np.zeros(n, dtype=bool)
    fr = ~np.asarray(active, dtype=bool)
    if not np.any(fr):
        return cov, und
    idx = np.flatnonzero(fr)
    Jf = J[:, fr]
    if not (np.all(np.isfinite(Jf)) and math.isfinite(s2)):
        cov[np.ix_(idx, idx)] = np.inf
        und[idx] = True
        return cov, und
    d = colscale(Jf)
    try:
        _, s, Vt = np.linalg.svd(Jf / d, full_matrices=False)
    except np.linalg.LinAlgError:
        cov[np.ix_(idx, idx)] = np.inf
        und[idx] = True
        return cov, und
    ok = s > STRUCT_TOL * s[0] if s.size and s[0] > 0 else np.zeros(s.size, dtype=bool)
    V = Vt[ok].T
    C = (V / s[ok] ** 2) @ V.T * s2 / np.outer(d, d)
    bad = np.any(np.abs(Vt[~ok]) > 1e-3, axis=0) if np.any(~ok) else np.zeros(int(fr.sum()), dtype=bool)
    np.fill_diagonal(C, np.where(bad, np.inf, np.diag(C)))
    cov[np.ix_(idx, idx)] = C
    und[idx] = bad
    return cov, und
