"""The LMI (inequality) form of a Riccati-like equation, solved with cvxpy + CLARABEL and checked.

The Riccati inequality is

.. math::  A^T P + P A + P M P + Q \\prec 0, \\qquad P \\succ 0 .

It is a linear matrix inequality after a Schur complement where ``M`` has a
definite part:

* **form "P"** (variable ``P``), exact when ``M >= 0``: with ``M = L L^T``,
  ``[[A^T P + P A + Q, P L], [L^T P, -I]] < 0``.  When ``M`` is indefinite,
  only its positive part ``M+`` is kept: since ``P M P <= P M+ P`` the LMI is
  then a *sufficient* condition (conservative).
* **form "X"** (variable ``X = P^-1``), exact when ``Q >= 0``: multiplying the
  inequality by ``X`` on both sides gives ``X A^T + A X + M + X Q X < 0``;
  with ``Q = C^T C``, ``[[X A^T + A X + M, X C^T], [C X, -I]] < 0``.

What a verified solution proves: that the returned ``P`` (positive definite)
satisfies the strict Riccati inequality, so ``V = e^T P e`` obeys
``dV/dt <= -e^T Q e`` along any trajectory whose derivative is bounded by the
Riccati terms (the way papers use it, e.g. 001's proof of Theorem 1).

What it does not prove: that the Riccati *equation* has a solution (the
inequality is much weaker), nor stability by itself: **with ``Q < 0`` (001's
Table 1, ``Q = -2 I``) the inequality is trivially feasible, yet it bounds
nothing** -- ``dV/dt <= -e^T Q e = 2 |e|^2`` allows ``V`` to grow
exponentially.  Only ``Q > 0`` turns feasibility into a decrease of ``V``.
``bounds_nothing`` is set in that case.

The solver's status is never trusted: the result counts as feasible only if
the eigenvalues of the returned ``P`` and of the full (un-split) expression
``A^T P + P A + P M P + Q`` have the right signs in floating point, and
:func:`solve_lmi` can in addition prove it in rational arithmetic
(:func:`idkit.certification.exact.riccati_certificate`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from idkit.certification.problem import RiccatiProblem
from idkit.errors import SolverError

__all__ = ["LMIResult", "solve_lmi", "LMI_PROVES", "LMI_DOES_NOT_PROVE"]

LMI_PROVES = ("a verified LMI solution P > 0 satisfies A^T P + P A + P M P + Q < 0, so V = e^T P e has "
              "dV/dt <= -e^T Q e under the paper's bounds")
LMI_DOES_NOT_PROVE = ("it does not show that the Riccati equation has a solution, and with Q not positive definite "
                      "(e.g. Q < 0) the inequality is trivially feasible yet bounds nothing: dV/dt <= -e^T Q e "
                      "allows V to grow")


@dataclass(frozen=True)
class LMIResult:
    """Outcome of :func:`solve_lmi`.

    Attributes
    ----------
    feasible : bool
        True only when the returned ``P`` passed the independent eigenvalue
        checks (and the exact check, when requested).
    P : ndarray or None
        The Lyapunov matrix.
    form : str
        ``"P"`` or ``"X"`` (see module docstring).
    status : str
        cvxpy's status (informative only).
    min_eig_P : float
        Smallest eigenvalue of ``P``.
    max_eig_riccati : float
        Largest eigenvalue of ``A^T P + P A + P M P + Q`` (full ``M``).
    conservative : bool
        True when an indefinite ``M`` was replaced by its positive part.
    bounds_nothing : bool
        True when ``Q`` is not positive definite.
    exact : dict or None
        :func:`idkit.certification.exact.riccati_certificate` of the rounded ``P``.
    proves, does_not_prove : str
        Plain sentences.
    solve_time : float
        Wall time of the solve [s].
    """

    feasible: bool
    P: np.ndarray | None
    form: str
    status: str
    min_eig_P: float
    max_eig_riccati: float
    conservative: bool
    bounds_nothing: bool
    exact: dict[str, Any] | None = None
    proves: str = LMI_PROVES
    does_not_prove: str = LMI_DOES_NOT_PROVE
    solve_time: float = float("nan")
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"feasible": self.feasible, "P": None if self.P is None else self.P.tolist(), "form": self.form,
                "status": self.status, "min_eig_P": _f(self.min_eig_P), "max_eig_riccati": _f(self.max_eig_riccati),
                "conservative": self.conservative, "bounds_nothing": self.bounds_nothing, "exact": self.exact,
                "proves": self.proves, "does_not_prove": self.does_not_prove, "notes": list(self.notes)}


def _f(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _psd_factor(S: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """``L`` with ``L L^T`` = positive part of symmetric ``S`` (columns for positive eigenvalues only)."""
    w, V = np.linalg.eigh((S + S.T) / 2)
    keep = w > tol * max(1.0, float(np.max(np.abs(w))) if w.size else 1.0)
    return V[:, keep] * np.sqrt(w[keep])


def _eig_tol(w: np.ndarray) -> float:
    """Tolerance below which an eigenvalue of ``w``'s matrix counts as zero."""
    return 1e-12 * max(1.0, float(np.abs(w).max()))


def _lmi_constraints(V: Any, top: Any, F: np.ndarray, margin: float, p_max: float) -> list[Any]:
    """``margin I <= V <= p_max I`` and the Schur complement ``[[top, V F^T], [F V, -I]] <= -margin I``.

    ``V`` is the symmetric cvxpy variable (``X`` or ``P``), ``top`` the affine
    upper-left block and ``F`` the ``r x n`` factor of the quadratic term
    (``C`` of ``Q = C^T C`` for form "X", ``L^T`` of ``M = L L^T`` for form
    "P"); with ``r = 0`` the block is ``top`` alone.
    """
    import cvxpy as cp

    n = V.shape[0]
    if F.shape[0]:
        blk = cp.bmat([[top, V @ F.T], [F @ V, -np.eye(F.shape[0])]])
    else:
        blk = top
    k = blk.shape[0]
    return [V >> margin * np.eye(n), V << p_max * np.eye(n), (blk + blk.T) / 2 << -margin * np.eye(k)]


def solve_lmi(problem: RiccatiProblem, *, form: Literal["auto", "P", "X"] = "auto", margin: float = 1e-6,
              exact: bool = True, p_max: float = 1e8) -> LMIResult:
    """Find ``P > 0`` with ``A^T P + P A + P M P + Q < 0`` by an LMI (cvxpy, CLARABEL), and check it.

    Parameters
    ----------
    problem : RiccatiProblem
        The data ``A, M, Q``.
    form : {"auto", "P", "X"}
        ``"auto"`` picks ``"X"`` when ``Q >= 0`` (exact for any ``M``),
        otherwise ``"P"`` (exact when ``M >= 0``, else conservative).
    margin : float
        Required margin: ``P >= margin I`` and the LMI block ``<= -margin I``.
    exact : bool
        Also prove the inequality for the rounded ``P`` in rational arithmetic.
    p_max : float
        Bound ``P <= p_max I`` (resp. ``X``) keeping the problem bounded.

    Returns
    -------
    LMIResult

    Raises
    ------
    SolverError
        If cvxpy/CLARABEL fails outright (no solution returned at all).
    """
    import time

    import cvxpy as cp

    A = np.atleast_2d(np.asarray(problem.A, float))
    M = np.atleast_2d(np.asarray(problem.M, float))
    Q = np.atleast_2d(np.asarray(problem.Q, float))
    M, Q = (M + M.T) / 2, (Q + Q.T) / 2
    n = A.shape[0]
    wq = np.linalg.eigvalsh(Q)
    wm = np.linalg.eigvalsh(M)
    q_psd = bool(wq.min() >= -_eig_tol(wq))
    q_pd = bool(wq.min() > _eig_tol(wq))
    m_psd = bool(wm.min() >= -_eig_tol(wm))
    if form == "auto":
        form = "X" if q_psd else "P"
    notes: list[str] = []
    conservative = False
    t0 = time.perf_counter()
    if form == "X":
        C = _psd_factor(Q).T  # Q = C^T C
        X = cp.Variable((n, n), symmetric=True)
        prob = cp.Problem(cp.Maximize(cp.trace(X)), _lmi_constraints(X, X @ A.T + A @ X + M, C, margin, p_max))
        var = X
    else:
        if not m_psd:
            conservative = True
            notes.append("M is indefinite or negative: only its positive part is kept (P M P <= P M+ P), so the LMI "
                         "is sufficient, not necessary")
        L = _psd_factor(M)
        P = cp.Variable((n, n), symmetric=True)
        prob = cp.Problem(cp.Minimize(cp.trace(P)), _lmi_constraints(P, A.T @ P + P @ A + Q, L.T, margin, p_max))
        var = P
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:  # pragma: no cover - depends on solver install
        raise SolverError(f"CLARABEL failed on the LMI of {problem.equation}: {exc}") from exc
    dt = time.perf_counter() - t0
    status = str(prob.status)
    if var.value is None:
        return LMIResult(False, None, form, status, float("nan"), float("nan"), conservative, not q_pd,
                         notes=notes + [f"solver returned no point (status {status})"], solve_time=dt)
    V = np.asarray(var.value, float)
    V = (V + V.T) / 2
    if form == "X":
        wv = np.linalg.eigvalsh(V)
        if wv.min() <= 0:
            return LMIResult(False, None, form, status, float(wv.min()), float("nan"), conservative, not q_pd,
                             notes=notes + ["returned X is not positive definite"], solve_time=dt)
        Pm = np.linalg.inv(V)
        Pm = (Pm + Pm.T) / 2
    else:
        Pm = V
    minP = float(np.linalg.eigvalsh(Pm).min())
    Ric = A.T @ Pm + Pm @ A + Pm @ M @ Pm + Q
    maxR = float(np.linalg.eigvalsh((Ric + Ric.T) / 2).max())
    ok = minP > 0 and maxR < 0
    if not ok:
        notes.append(f"independent check failed (min eig P = {minP:.3g}, max eig of the Riccati expression = "
                     f"{maxR:.3g}; solver status {status})")
    ex = None
    if exact and ok:
        from idkit.certification.exact import riccati_certificate

        ex = riccati_certificate(A, M, Q, Pm)
        if not (ex["P_positive_definite"] and ex["strict_inequality"]["holds"]):
            ok = False
            notes.append("the rounded P does not satisfy the strict inequality exactly")
    if not q_pd:
        notes.append("Q is not positive definite: the inequality bounds nothing (dV/dt <= -e^T Q e allows growth)")
    return LMIResult(ok, Pm, form, status, minP, maxR, conservative, not q_pd, exact=ex, solve_time=dt, notes=notes)
