"""Riccati-like equations ``A^T P + P A + P M P + Q = 0`` solved and checked.

``M`` is symmetric and may be indefinite (paper 001's "Riccati-like"
equations (20) and (41) have ``M = B (2/rho^2 I - beta_min R^-1) B^T``).

The solver works on the Hamiltonian

.. math::  H = \\begin{bmatrix} A & M \\\\ -Q & -A^T \\end{bmatrix},

for which ``H [I; P] = [I; P] (A + M P)`` holds exactly when ``P`` solves the
equation.  The stabilising solution (``A + M P`` Hurwitz) is ``P = X2 X1^-1``
where the columns of ``[X1; X2]`` span the stable invariant subspace of ``H``.

Route (:func:`solve_riccati`): exact power-of-two scaling and symplectic
balancing of ``H`` (as SLICOT's SB02 routines do), ordered real Schur form
(the ``n`` eigenvalues with the smallest real parts first), ``P`` from the
stable subspace, then Newton (Kleinman) refinement with exact line search.

Nothing the factorisation returns is trusted.  The result is reported as a
solution only if the relative residual
``||R||_F / (||A^T P||_F + ||P A||_F + ||P M P||_F + ||Q||_F)`` is at most
``rtol`` (1e-10) and ``A + M P`` is Hurwitz.  "No stabilising solution exists"
is claimed only with an exact proof (an eigenvalue of ``H`` on the imaginary
axis, :func:`idkit.certification.exact.hamiltonian_axis_proof`); any other
failure is reported as inconclusive.  The imaginary-axis suspicion is
scale-invariant: a closed-loop eigenvalue with ``-Re lam <= imag_tol |lam|``
sends the case to the exact test.  Definiteness of ``P`` is reported
separately (:mod:`idkit.certification.exact` proves it in rational arithmetic).

The CAREX collection (Benner, Laub & Mehrmann 1995) is a test
(``tests/test_carex.py``): 19 of 20 examples are solved to a relative
residual <= 1e-10; carex 11 (``eps = 0``) is refused with the exact proof
(its symmetric solution gives a closed loop with eigenvalues ``+-i``).

:func:`structured_conditions` states, for ``M = B (a I - b R^-1) B^T``, what
can be proved about existence from the signs of ``M`` and ``Q``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from idkit.certification.problem import RiccatiProblem
from idkit.errors import ModelError

__all__ = ["RiccatiSolution", "solve_riccati", "riccati_residual", "StructuredConditions", "structured_conditions",
           "hinf_norm", "matrix_sign"]

_EPS = float(np.finfo(float).eps)
_EXACT_ALWAYS_N = 12  # solve_riccati runs the exact imaginary-axis test unconditionally up to this n


@dataclass(frozen=True)
class RiccatiSolution:
    """Outcome of :func:`solve_riccati`, with every independent check.

    Attributes
    ----------
    P : ndarray or None
        The stabilising solution (symmetrised), or None when none was found.
    exists : bool
        True only when a real symmetric stabilising solution was found and
        passed every check (residual, symmetry, closed-loop spectrum).
    symmetric : bool
        The returned ``P`` is exactly symmetric (it is symmetrised, and every
        Newton step is symmetric); False when no ``P`` is returned.  The
        asymmetry of the unrefined Schur solution is ``schur_asymmetry``.
    positive_definite : bool
        Smallest eigenvalue of ``P`` positive (floating point; see
        :func:`idkit.certification.exact.exact_positive_definite` for the proof).
    stabilizing : bool
        ``A + M P`` Hurwitz.
    residual : float
        Frobenius norm of ``A^T P + P A + P M P + Q`` (nan without ``P``).
    relative_residual : float
        ``||R||_F / (||A^T P||_F + ||P A||_F + ||P M P||_F + ||Q||_F)`` with
        ``R = A^T P + P A + P M P + Q``: the residual against the size of the
        terms that cancel in it (about ``eps`` for an exact solution rounded to
        floats, whatever the scaling of the data).
    hamiltonian_eigenvalues : ndarray
        Eigenvalues of ``H``.
    closed_loop_eigenvalues : ndarray or None
        Eigenvalues of ``A + M P``.
    reason : str
        Plain sentence: why no solution, or "solution found".
    min_eigenvalue : float
        Smallest eigenvalue of ``P`` (nan without ``P``).
    x1_condition : float
        1-norm condition number of ``X1`` in the scaled, balanced coordinates, as
        estimated by LAPACK's dgecon from the LU factors (inf when singular).
    status : str
        ``"solved"`` (``exists`` True), ``"no_solution"`` (proved exactly: the
        Hamiltonian has an eigenvalue on the imaginary axis) or
        ``"inconclusive"`` (a float check failed; nothing is claimed).
    axis_proof : dict or None
        Summary of :func:`idkit.certification.exact.hamiltonian_axis_proof`
        (``on_axis``, ``roots_nonpositive``, ``method``) when the solver ran it.
    closed_loop_margin : float
        ``min -Re(lam) / |lam|`` over the eigenvalues of ``A + M P``
        (scale-invariant; nan without ``P``).
    newton_steps : int
        Newton steps kept after the Schur solution.
    schur_asymmetry : float
        ``||P - P^T||_F / ||P||_F`` of the Schur solution before symmetrisation
        (scaled coordinates).
    scaling : dict
        ``s`` and the range of ``D`` used (see :func:`solve_riccati`).
    near_axis : bool
        ``closed_loop_margin <= imag_tol``: a float computation cannot tell this
        closed loop from one with an eigenvalue on the axis; ``axis_proof``
        (None when ``n`` exceeded ``exact_max_n``) then decides.
    forward_error_estimate : float
        ``||dP||_F / ||P||_F`` of one further Newton correction
        ``(A + M P)^T dP + dP (A + M P) = -R`` (not applied): the first-order
        forward error.  It is large when the closed loop is close to the axis
        even if the residual is tiny (nan without ``P``).
    """

    P: np.ndarray | None
    exists: bool
    symmetric: bool
    positive_definite: bool
    stabilizing: bool
    residual: float
    relative_residual: float
    hamiltonian_eigenvalues: np.ndarray
    closed_loop_eigenvalues: np.ndarray | None
    reason: str
    min_eigenvalue: float = float("nan")
    x1_condition: float = float("inf")
    status: str = "inconclusive"
    axis_proof: dict[str, Any] | None = None
    closed_loop_margin: float = float("nan")
    newton_steps: int = 0
    schur_asymmetry: float = float("nan")
    scaling: dict[str, float] = field(default_factory=dict)
    forward_error_estimate: float = float("nan")
    near_axis: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (complex eigenvalues as ``[re, im]`` pairs)."""

        def cplx(v: np.ndarray | None) -> list[list[float]] | None:
            if v is None:
                return None
            return [[float(np.real(z)), float(np.imag(z))] for z in v]

        return {"P": None if self.P is None else self.P.tolist(), "exists": self.exists, "symmetric": self.symmetric,
                "positive_definite": self.positive_definite, "stabilizing": self.stabilizing,
                "residual": _finite(self.residual), "relative_residual": _finite(self.relative_residual),
                "min_eigenvalue": _finite(self.min_eigenvalue), "x1_condition": _finite(self.x1_condition),
                "hamiltonian_eigenvalues": cplx(self.hamiltonian_eigenvalues),
                "closed_loop_eigenvalues": cplx(self.closed_loop_eigenvalues), "reason": self.reason,
                "status": self.status, "axis_proof": None if self.axis_proof is None else dict(self.axis_proof),
                "closed_loop_margin": _finite(self.closed_loop_margin), "newton_steps": int(self.newton_steps),
                "schur_asymmetry": _finite(self.schur_asymmetry),
                "scaling": {k: float(v) for k, v in self.scaling.items()},
                "forward_error_estimate": _finite(self.forward_error_estimate), "near_axis": bool(self.near_axis)}


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _as_problem_arrays(problem: RiccatiProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = np.atleast_2d(np.asarray(problem.A, dtype=float))
    M = np.atleast_2d(np.asarray(problem.M, dtype=float))
    Q = np.atleast_2d(np.asarray(problem.Q, dtype=float))
    n = A.shape[0]
    for name, X in (("A", A), ("M", M), ("Q", Q)):
        if X.shape != (n, n):
            raise ModelError(f"Riccati problem {problem.equation!r}: {name} has shape {X.shape}, expected ({n}, {n})")
        if not np.all(np.isfinite(X)):
            raise ModelError(f"Riccati problem {problem.equation!r}: {name} has non-finite entries")
    for name, X in (("M", M), ("Q", Q)):
        if np.linalg.norm(X - X.T) > 1e-12 * max(1.0, np.linalg.norm(X)):
            raise ModelError(f"Riccati problem {problem.equation!r}: {name} is not symmetric")
    return A, (M + M.T) / 2, (Q + Q.T) / 2


def riccati_residual(A: np.ndarray, M: np.ndarray, Q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The residual matrix ``A^T P + P A + P M P + Q`` (floating point)."""
    return A.T @ P + P @ A + P @ M @ P + Q


def solve_riccati(problem: RiccatiProblem, *, imag_tol: float = 1e-6, cond_max: float = 1e14,
                  rtol: float = 1e-10, refine: int = 30, exact_max_n: int = 40) -> RiccatiSolution:
    """Solve ``A^T P + P A + P M P + Q = 0`` for the stabilising solution, and check it.

    Route: scale and balance the Hamiltonian, ordered real Schur form (one
    unordered factorisation, whose eigenvalues are the reported spectrum of
    ``H``, reordered by LAPACK's dtrsen), ``P`` from the stable invariant
    subspace (one LU factorisation of ``X1`` for the solve and the condition
    estimate), Newton (Kleinman) refinement with exact line search (the Schur
    form of the closed loop at the final ``P`` also gives its eigenvalues and
    the forward error estimate), then independent checks of the result.

    Parameters
    ----------
    problem : RiccatiProblem
        ``A``, ``M`` (symmetric, possibly indefinite) and ``Q`` (symmetric).
    imag_tol : float
        A closed-loop eigenvalue ``lam`` of ``A + M P`` with
        ``-Re lam <= imag_tol * |lam|`` counts as *near* the imaginary axis
        (a scale-invariant test, flagged ``near_axis``); for ``n <= exact_max_n``
        the exact imaginary-axis test of
        :func:`idkit.certification.exact.hamiltonian_axis_proof` then decides
        (an axis eigenvalue turns the answer into ``"no_solution"``); for larger
        ``n`` the solution is kept and ``reason`` says whether the sign argument
        (``M <= 0 <= Q``: axis eigenvalues of ``H`` are eigenvalues of ``A``)
        excludes the axis or that it is not excluded.  A defective imaginary
        eigenvalue of ``H`` is computed with errors of order ``sqrt(eps)``,
        hence the default well above ``sqrt(eps) ~ 1.5e-8``.
    cond_max : float
        ``X1`` with a larger condition number (in the balanced coordinates) is
        treated as singular: the stable subspace is then numerically not a graph.
    rtol : float
        Largest accepted relative residual (defined in :class:`RiccatiSolution`).
    refine : int
        Largest number of Newton steps
        ``(A + M P)^T dP + dP (A + M P) = -Res``, ``P <- P + t dP`` with ``t``
        minimising ``||(1 - t) Res + t^2 dP M dP||_F`` on ``[0, 2]``; a step is
        kept only if it lowers the recomputed residual.
    exact_max_n : int
        Largest ``n`` for which the exact imaginary-axis test is run inside the
        solver when the float route fails or the closed loop is near the axis
        (it is always run for ``n <= 12``, where it costs milliseconds; about
        0.2-0.9 s at ``n = 40``).  Above it the test is skipped and ``reason``
        says so ("exact imaginary-axis test skipped: n = N above the exact limit
        exact_max_n = 40"); a refusal then stays ``"inconclusive"``, never
        ``"no_solution"``.

    Returns
    -------
    RiccatiSolution
        ``status`` is ``"solved"`` (``exists`` True) only if every check passes;
        ``"no_solution"`` only with an exact proof (``H`` has an eigenvalue on the
        imaginary axis, so no stabilising solution exists); otherwise
        ``"inconclusive"`` and ``reason`` says which float check failed.  A
        solution that passes the checks but is not positive definite is
        returned with ``exists=True`` and ``positive_definite=False``.

    Notes
    -----
    Scaling (as in SLICOT's SB02 routines and scipy's ``balanced`` option, done
    here with powers of two so that it is exact): ``P = s D^-1 Pt D^-1`` with
    ``At = D^-1 A D``, ``Mt = s D^-1 M D^-1``, ``Qt = D Q D / s``; then
    ``Ric_t(Pt) = D Ric(P) D / s`` and ``At + Mt Pt = D^-1 (A + M P) D``.  The
    scalar ``s ~ sqrt(||Q|| / ||M||)`` equalises the off-diagonal blocks of
    ``H``; ``D`` is the symplectic part (``diag(D, D^-1)``) of a diagonal
    balancing of ``H``.

    Only the stabilising solution is sought.  It is unique; if ``H`` has
    imaginary-axis eigenvalues none exists (the closed-loop spectrum is the
    stable half of the spectrum of ``H``), although non-stabilising real
    solutions may still exist.  A float solution that passes every check
    solves the equation to working precision; for ill-conditioned problems
    (closed loop very close to the axis) its forward error can be much
    larger than the residual.
    """
    A, M, Q = _as_problem_arrays(problem)
    n = A.shape[0]
    s, d = _scaling(A, M, Q)
    At = (A * d[None, :]) / d[:, None]
    Mt = s * M / np.outer(d, d)
    Qt = Q * np.outer(d, d) / s
    Ht = np.block([[At, Mt], [-Qt, -At.T]])  # similar to H: same spectrum, computed more accurately
    v = _Verdict(A, M, Q, imag_tol, exact_max_n, {"s": s, "D_min": float(d.min()), "D_max": float(d.max())})
    if n <= min(_EXACT_ALWAYS_N, exact_max_n):
        v.axis_proof()
    try:
        _, Z, v.heig, sdim = _ordered_schur(Ht, n)
    except (np.linalg.LinAlgError, ValueError) as exc:
        v.heig = _eigvals_or_nan(Ht)
        return v.refused(f"the ordered Schur form failed ({exc})")
    if sdim != n:
        rel = float(np.min(np.abs(v.heig.real) / np.maximum(np.abs(v.heig), 1e-300)))
        return v.refused(f"the computed stable subspace of the Hamiltonian has dimension {sdim}, not {n} "
                         f"(smallest |Re lam| / |lam| over its eigenvalues: {rel:.2g}; eigenvalues on or within "
                         f"rounding error of the imaginary axis)")
    Pt, cond = _graph(Z, n)
    if Pt is None or not cond <= cond_max:
        return v.refused(f"the stable subspace is numerically not a graph: X1 is singular or ill-conditioned "
                         f"(condition number {cond:.3g} > {cond_max:.0g})", cond=cond)
    asym = float(np.linalg.norm(Pt - Pt.T)) / max(float(np.linalg.norm(Pt)), 1e-300)
    Pt = (Pt + Pt.T) / 2
    if not np.all(np.isfinite(Pt)):
        return v.refused("the computed P has non-finite entries", cond=cond, asym=asym)
    Pt, steps, cl, fwd = _newton(At, Mt, Qt, Pt, refine, target=rtol / 2)
    return _checked(v, A, M, Q, Pt, s, d, cl, rtol=rtol, cond=cond, asym=asym, steps=steps, fwd=fwd,
                    Acl_t=At + Mt @ Pt)


def _checked(v: "_Verdict", A: np.ndarray, M: np.ndarray, Q: np.ndarray, Pt: np.ndarray, s: float, d: np.ndarray,
             cl: np.ndarray | None, *, rtol: float, Acl_t: np.ndarray, **kw: Any) -> RiccatiSolution:
    """The independent checks of a candidate ``Pt`` (scaled coordinates): residual, closed loop, near-axis test."""
    P = s * Pt / np.outer(d, d)
    P = (P + P.T) / 2
    if not np.all(np.isfinite(P)):
        return v.refused("the computed P has non-finite entries", **kw)
    res, rres = _residuals(A, M, Q, P)[1:]
    if cl is None:  # the Schur form of the closed loop failed inside Newton: eigenvalues on their own
        cl = _eigvals_or_nan(Acl_t)
    floor = 10 * _EPS * float(np.linalg.norm(Acl_t))  # Frobenius >= 2-norm: the stricter floor
    stab = bool(np.all(cl.real < -floor))
    margin = float(np.min(-cl.real / np.maximum(np.abs(cl), 1e-300)))
    mineig = float(np.linalg.eigvalsh(P)[0])
    pd = bool(mineig > 0)
    kw = dict(kw, P=P, pd=pd, stab=stab, res=res, rres=rres, cl=cl, mineig=mineig, margin=margin)
    if not rres <= rtol:
        return v.refused(f"the residual is too large (relative {rres:.2g} > {rtol:.0g}, absolute {res:.3g}) "
                         f"after {kw.get('steps', 0)} Newton step(s)", **kw)
    if not stab:
        return v.refused(f"A + M P is not Hurwitz (largest real part {cl.real.max():.3g}, floor {floor:.2g})", **kw)
    note = ""
    if margin <= v.imag_tol:
        ax = v.axis_proof()
        if ax is None and (why_not := _sign_axis_exclusion(A, M, Q)) is not None:
            note = (f" to working precision; closed loop within {margin:.2g} (relative) of the imaginary axis; "
                    f"{v.skipped()}, but {why_not}")
        elif ax is None:
            note = (f" to working precision; closed loop within {margin:.2g} (relative) of the imaginary axis and "
                    f"{v.skipped()}, so an imaginary-axis eigenvalue of H (and then no stabilising solution) is not "
                    f"excluded")
        elif ax["on_axis"]:
            return v.refused("A + M P is Hurwitz only to working precision", **kw)
        else:
            note = (f"; closed loop within {margin:.2g} (relative) of the imaginary axis, but the Hamiltonian has "
                    f"no eigenvalue on it (proved exactly)")
    kw.pop("P")
    return v.solution(P, exists=True, status="solved", reason="stabilising solution found" +
                      ("" if pd else " (not positive definite)") + note, **kw)


class _Verdict:
    """What :func:`solve_riccati` knows about one problem, and the two ways of reporting it."""

    def __init__(self, A: np.ndarray, M: np.ndarray, Q: np.ndarray, imag_tol: float, exact_max_n: int,
                 scaling: dict[str, float]) -> None:
        self.A, self.M, self.Q, self.n = A, M, Q, A.shape[0]
        self.imag_tol, self.exact_max_n, self.scaling = imag_tol, exact_max_n, scaling
        self.heig: np.ndarray = np.full(2 * self.n, np.nan + 0j)
        self.axis: dict[str, Any] | None = None

    def skipped(self) -> str:
        """The sentence saying that the exact test was not run and why."""
        return (f"exact imaginary-axis test skipped: n = {self.n} above the exact limit exact_max_n = "
                f"{self.exact_max_n}")

    def axis_proof(self) -> dict[str, Any] | None:
        """Summary of the exact imaginary-axis test (run once, for ``n <= exact_max_n`` only; else None)."""
        if self.axis is None and self.n <= self.exact_max_n:
            from idkit.certification.exact import hamiltonian_axis_proof

            full = hamiltonian_axis_proof(self.A, self.M, self.Q)
            self.axis = {"on_axis": bool(full["on_axis"]), "roots_nonpositive": int(full["roots_nonpositive"]),
                         "method": full["method"]}
        return self.axis

    def refused(self, why: str, **kw: Any) -> RiccatiSolution:
        """No solution: ``"no_solution"`` with the exact proof of an axis eigenvalue, else ``"inconclusive"``."""
        ax = self.axis_proof()
        if ax is not None and ax["on_axis"]:
            h = self.heig
            z = h[np.argsort(np.abs(h.real) / np.maximum(np.abs(h), 1e-300))][:4]
            shown = ", ".join(f"{w.real:+.3g}{w.imag:+.3g}j" for w in z)
            reason = (f"the Hamiltonian has eigenvalues on the imaginary axis (proved exactly: {ax['roots_nonpositive']} "
                      f"distinct root(s) of q(s^2) = det(sI - H) on s^2 <= 0; nearest computed: {shown}), so no "
                      f"stabilising solution exists")
            if kw.get("P") is not None:
                reason += f" (the float candidate, {why}, solves a nearby problem only)"
            kw = {k: val for k, val in kw.items() if k not in ("P", "cl")}
            return self.solution(None, exists=False, status="no_solution", reason=reason, **kw)
        tail = ("the Hamiltonian has no eigenvalue on the imaginary axis (proved exactly), so the failure is "
                "numerical or the stable subspace is not a graph" if ax is not None else
                f"{self.skipped()}, so the verdict stays inconclusive")
        return self.solution(kw.pop("P", None), exists=False, status="inconclusive",
                             reason=f"inconclusive: {why}; {tail}", **kw)

    def solution(self, P: np.ndarray | None, *, exists: bool, status: str, reason: str, **kw: Any) -> RiccatiSolution:
        """The :class:`RiccatiSolution` from the collected checks."""
        nan = float("nan")
        return RiccatiSolution(P=P, exists=exists, symmetric=P is not None, positive_definite=kw.get("pd", False),
                               stabilizing=kw.get("stab", False), residual=kw.get("res", nan),
                               relative_residual=kw.get("rres", nan), hamiltonian_eigenvalues=self.heig,
                               closed_loop_eigenvalues=kw.get("cl"), reason=reason,
                               min_eigenvalue=kw.get("mineig", nan), x1_condition=kw.get("cond", float("inf")),
                               status=status, axis_proof=self.axis, closed_loop_margin=kw.get("margin", nan),
                               newton_steps=kw.get("steps", 0), schur_asymmetry=kw.get("asym", nan),
                               scaling=self.scaling, forward_error_estimate=kw.get("fwd", nan),
                               near_axis=bool(kw.get("margin", 1.0) <= self.imag_tol))


def _eigvals_or_nan(X: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.eigvals(X)
    except (np.linalg.LinAlgError, ValueError):
        return np.full(X.shape[0], np.nan + 0j)


def _no_select(re: float, im: float) -> int:
    return 0


def _real_schur(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T, U, eigenvalues)`` with ``X = U T U^T`` (LAPACK dgees, no ordering); eigenvalues read off ``T``."""
    work = sla.lapack.dgees(_no_select, X, lwork=-1)[-2]  # workspace query: the default minimum is unblocked
    T, _, wr, wi, U, _, info = sla.lapack.dgees(_no_select, X, lwork=max(int(work[0]), 3 * X.shape[0], 1))
    if info != 0:
        raise np.linalg.LinAlgError(f"LAPACK dgees did not converge (info {info})")
    return T, U, wr + 1j * wi


def _graph(Z: np.ndarray, n: int) -> tuple[np.ndarray | None, float]:
    """``(X2 X1^-1, condition number of X1)`` for the stable basis ``Z[:, :n] = [X1; X2]`` (None, inf if singular).

    One LU factorisation of ``X1`` serves both: LAPACK's dgecon estimates the
    1-norm condition number from it, dgetrs solves ``X1^T Pt^T = X2^T``.
    """
    X1, X2 = Z[:n, :n], Z[n:, :n]
    lu, piv, info = sla.lapack.dgetrf(X1)
    if info != 0 or not np.all(np.isfinite(lu)):
        return None, float("inf")
    rcond, info = sla.lapack.dgecon(lu, float(np.linalg.norm(X1, 1)), norm="1")
    if info != 0 or not rcond > 0:
        return None, float("inf")
    Y, info = sla.lapack.dgetrs(lu, piv, np.ascontiguousarray(X2.T), trans=1)
    return (Y.T if info == 0 else None), float(1.0 / rcond)


def _ordered_schur(Ht: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Real Schur form of ``Ht`` with its ``n`` leftmost eigenvalues first: ``(T, Z, eigenvalues, sdim)``.

    One unordered Schur factorisation (its eigenvalues are the Hamiltonian's
    spectrum, no separate eigenvalue call), then LAPACK's dtrsen moves the
    eigenvalues left of the midpoint between the n-th and (n+1)-th real parts
    to the top (those in the open left half plane if that midpoint is not
    defined).  ``sdim`` is the number moved; when it is not ``n`` nothing is
    reordered and the caller refuses.
    """
    T, Z, w = _real_schur(Ht)
    re = np.sort(w.real)
    thr = 0.5 * (re[n - 1] + re[n]) if re[n - 1] < re[n] else 0.0
    select = w.real < thr
    if int(select.sum()) != n and thr != 0.0:
        select = w.real < 0
    sdim = int(select.sum())
    if sdim != n:
        return T, Z, w, sdim
    sel = select.astype(np.int32)
    lwork, liwork, _ = sla.lapack.dtrsen_lwork(sel, T, job="N")
    Ts, Zs, _, _, m, _, _, info = sla.lapack.dtrsen(sel, T, Z, job="N", lwork=max(int(lwork), 1),
                                                    liwork=max(int(liwork), 1))
    if info != 0:
        raise np.linalg.LinAlgError("LAPACK dtrsen could not reorder the Schur form (eigenvalues too close)")
    return Ts, Zs, w, int(m)


def _sign_axis_exclusion(A: np.ndarray, M: np.ndarray, Q: np.ndarray) -> str | None:
    """Float evidence that ``H`` has no imaginary eigenvalue, from the signs of ``M`` and ``Q``; None if it fails.

    If ``H (x, y) = i w (x, y)`` then ``y* M y = x* Q x`` (from the two block rows).
    With ``M <= 0 <= Q`` (or ``M >= 0 >= Q``) both sides vanish, so ``M y = 0``,
    ``Q x = 0``, ``A x = i w x`` and ``A^T y = -i w y``: every imaginary
    eigenvalue of ``H`` is an eigenvalue of ``A``.  It is excluded when every
    eigenvalue of (balanced) ``A`` has ``|Re lam|`` above its first-order error
    bound ``10 n eps kappa(lam) ||A||``.  The signs of ``M`` and ``Q`` are float
    tests, so this is evidence, not a proof.
    """
    n = A.shape[0]

    def sign(X: np.ndarray) -> int:
        w = np.linalg.eigvalsh(X)
        t = 10 * n * _EPS * max(float(np.max(np.abs(w))), 1e-300)
        return 0 if np.all(np.abs(w) <= t) else (1 if w[0] >= -t else (-1 if w[-1] <= t else 2))

    sm, sq = sign(M), sign(Q)
    if 2 in (sm, sq) or sm * sq > 0:
        return None
    Ab = sla.matrix_balance(A, permute=False)[0]
    w, vl, vr = sla.eig(Ab, left=True, right=True)
    dots = np.abs(np.sum(vl.conj() * vr, axis=0))
    kappa = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0) / np.maximum(dots, 1e-300)
    bound = 10 * n * _EPS * kappa * float(np.linalg.norm(Ab, 2))
    if not np.all(np.abs(w.real) > bound):
        return None
    return ("with M and Q of opposite semidefinite signs every imaginary eigenvalue of H would be one of A, and "
            f"every eigenvalue of A is off the axis by more than its error bound (float evidence, not a proof)")


def _pow2(x: float) -> float:
    return float(2.0 ** int(np.round(np.log2(x)))) if np.isfinite(x) and x > 0 else 1.0


def _scaling(A: np.ndarray, M: np.ndarray, Q: np.ndarray) -> tuple[float, np.ndarray]:
    """``(s, d)``: scalar ``s`` and symplectic diagonal ``D = diag(d)``, all powers of two (exact scaling)."""
    n = A.shape[0]
    nm, nq = float(np.linalg.norm(M, 1)), float(np.linalg.norm(Q, 1))
    s = _pow2(np.sqrt(nq / nm)) if nm > 0 and nq > 0 else 1.0
    Hs = np.block([[A, s * M], [-Q / s, -A.T]])
    try:
        _, (scale, _) = sla.matrix_balance(np.abs(Hs), permute=False, separate=True)
    except (np.linalg.LinAlgError, ValueError):
        return s, np.ones(n)
    # balancing is H -> S^-1 H S with S = diag(s1, s2); the symplectic part is diag(D, D^-1), D = sqrt(s1 / s2)
    e = 0.5 * (np.log2(scale[:n]) - np.log2(scale[n:]))
    d = 2.0 ** np.round(e)
    return s, d


def _residuals(A: np.ndarray, M: np.ndarray, Q: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(R, ||R||_F, ||R||_F / (||A^T P||_F + ||P A||_F + ||P M P||_F + ||Q||_F))``, ``R = A^T P + P A + P M P + Q``.

    ``P`` must be exactly symmetric (every caller symmetrises it first).
    """
    AtP = A.T @ P  # P is exactly symmetric here, so P A = (A^T P)^T and ||P A||_F = ||A^T P||_F
    PMP = P @ M @ P
    R = AtP + AtP.T + PMP + Q
    r = float(np.linalg.norm(R))
    den = float(2 * np.linalg.norm(AtP) + np.linalg.norm(PMP) + np.linalg.norm(Q))
    return R, r, (r / den if den > 0 else (0.0 if r == 0 else float("inf")))


def _line_search(R: np.ndarray, V: np.ndarray) -> float:
    """``t`` in ``[0, 2]`` minimising ``f(t) = ||(1 - t) R + t^2 V||_F^2`` (Benner & Byers' exact line search)."""
    a, b, c = float(np.sum(R * R)), float(np.sum(R * V)), float(np.sum(V * V))
    # f(t) = a (1-t)^2 + 2 b (1-t) t^2 + c t^4;  f'(t) = -2a(1-t) + 2b(2t - 3t^2) + 4c t^3
    roots = np.roots([4 * c, -6 * b, 4 * b + 2 * a, -2 * a]) if c > 0 or b != 0 else np.array([1.0])
    cand = [1.0, 0.0, 2.0] + [float(r.real) for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and 0 <= r.real <= 2]

    def f(t: float) -> float:
        return a * (1 - t) ** 2 + 2 * b * (1 - t) * t * t + c * t**4

    return min(cand, key=f)


def _lyapunov_schur(T: np.ndarray, U: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``Y = U^T X U`` where ``F X + X F^T = C``, ``F = U T U^T`` in real Schur form (LAPACK dtrsyl).

    ``X = U Y U^T`` and ``||X||_F = ||Y||_F`` (``U`` orthogonal), so the size of
    the solution is known before it is transformed back.
    """
    Y, scale, info = sla.lapack.dtrsyl(T, T, U.T @ C @ U, tranb="T")
    if info < 0:
        raise ValueError(f"LAPACK dtrsyl: illegal argument {-info}")
    if info == 1:  # eigenvalues of F and -F nearly collide: the solve used perturbed values
        raise np.linalg.LinAlgError("the closed loop has eigenvalues lam, mu with lam + mu nearly 0")
    return Y / scale


def _newton(A: np.ndarray, M: np.ndarray, Q: np.ndarray, P: np.ndarray, steps: int,
            target: float = 0.0) -> tuple[np.ndarray, int, np.ndarray | None, float]:
    """Newton (Kleinman) steps with exact line search; each kept only if it lowers the recomputed residual.

    The iteration stops after a kept step that lowered the relative residual by
    less than 10 % or, once it is at most ``target``, by less than a factor 4
    (the rounding floor is reached: a further step costs a Schur form and
    changes the residual in its last digits).

    Each step solves ``(A + M P)^T dP + dP (A + M P) = -R`` through one real
    Schur form of the closed loop.  The Schur form at the returned ``P`` also
    gives the eigenvalues of ``A + M P`` and the next correction ``dP`` (not
    applied), whose size ``||dP||_F / ||P||_F`` is the first-order forward
    error estimate.

    Returns
    -------
    tuple
        ``(P, steps kept, eigenvalues of A + M P or None, forward error estimate or nan)``; None and nan
        when the Schur form or the Lyapunov solve at the returned ``P`` failed.
    """
    R, _, best = _residuals(A, M, Q, P)
    done, cap = 0, steps
    while True:
        try:
            T, U, cl = _real_schur((A + M @ P).T)
        except (np.linalg.LinAlgError, ValueError):
            return P, done, None, float("nan")
        try:
            Y = _lyapunov_schur(T, U, -R)
        except (np.linalg.LinAlgError, ValueError):
            return P, done, cl, float("nan")
        pn = float(np.linalg.norm(P))
        fwd = float(np.linalg.norm(Y)) / pn if pn > 0 and np.all(np.isfinite(Y)) else float("nan")
        if done >= cap or best <= 4 * _EPS or not np.isfinite(fwd):
            return P, done, cl, fwd
        dP = U @ Y @ U.T
        dP = (dP + dP.T) / 2
        t = _line_search(R, dP @ M @ dP)
        if t == 0.0:
            return P, done, cl, fwd
        Pn = P + t * dP
        Pn = (Pn + Pn.T) / 2
        Rn, _, rn = _residuals(A, M, Q, Pn)
        if not rn < best:
            return P, done, cl, fwd
        if not rn < 0.9 * best or (rn <= target and not rn < 0.25 * best):
            cap = done + 1  # kept, but converging no further: one more Schur form at the new P, then stop
        P, R, best, done = Pn, Rn, rn, done + 1


def matrix_sign(X: np.ndarray, tol: float = 1e-12) -> str:
    """Definiteness class of a symmetric matrix.

    Returns one of ``"zero"``, ``"pd"``, ``"psd"``, ``"nd"``, ``"nsd"``,
    ``"indefinite"`` (eigenvalues within ``tol * max|eig|`` of 0 count as 0).
    """
    w = np.linalg.eigvalsh((np.asarray(X, float) + np.asarray(X, float).T) / 2)
    big = float(np.max(np.abs(w))) if w.size else 0.0
    if big == 0.0:
        return "zero"
    t = tol * big
    pos, neg, zero = np.sum(w > t), np.sum(w < -t), np.sum(np.abs(w) <= t)
    if neg == 0:
        return "pd" if zero == 0 else "psd"
    if pos == 0:
        return "nd" if zero == 0 else "nsd"
    return "indefinite"


def hinf_norm(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, rtol: float = 1e-8) -> float:
    """H-infinity norm of ``C (sI - A)^-1 B`` (A Hurwitz), by Hamiltonian bisection.

    ``||G||_inf < g`` iff ``[[A, B B^T / g^2], [-C^T C, -A^T]]`` has no
    imaginary-axis eigenvalue (bounded real lemma, D = 0).

    Parameters
    ----------
    A : ndarray
        n x n state matrix.
    B : ndarray
        Input matrix (reshaped to n rows).
    C : ndarray
        Output matrix (reshaped to n columns).
    rtol : float
        Relative width of the final bisection bracket.

    Returns
    -------
    float
        The upper end of the bracket (within ``rtol`` of the norm), or inf
        when ``A`` is not Hurwitz.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    C = np.asarray(C, float).reshape(-1, A.shape[0])
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return float("inf")
    # lower bound from a frequency sweep, upper bound by doubling
    ws = np.concatenate([[0.0], np.logspace(-4, 4, 200)])
    lo = max(float(np.linalg.norm(C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B), 2)) for w in ws)
    lo = max(lo, 1e-300)

    def below(g: float) -> bool:
        H = np.block([[A, B @ B.T / g ** 2], [-C.T @ C, -A.T]])
        e = np.linalg.eigvals(H)
        return not np.any(np.abs(e.real) <= 1e-9 * max(1.0, np.linalg.norm(H, 2)))

    hi = 2 * lo
    while not below(hi):
        hi *= 2
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if below(mid):
            hi = mid
        else:
            lo = mid
    return hi


@dataclass(frozen=True)
class StructuredConditions:
    """What is provable about ``A^T P + P A + P M P + Q = 0`` with ``M = B N B^T``, ``N = a I - b R^-1``.

    Attributes
    ----------
    N_eigenvalues : list of float
        Eigenvalues of ``N`` (for scalar input, the single coefficient ``a - b/R``).
    M_sign, Q_sign : str
        Definiteness classes (see :func:`matrix_sign`).
    admits_pd_solution : bool or None
        True: a stabilising positive-definite solution is proved to exist;
        False: proved that no positive-definite solution of any kind exists
        (or no stabilising one, see ``statements``); None: no proof either way
        from these sufficient conditions (the solver still decides numerically).
    statements : list of str
        Plain sentences: the theorem applied and the scalar condition.
    condition : str
        The condition on the scalars that admits a solution.
    hinf : float or None
        ``||Q^{1/2} (sI - A)^-1 B N^{1/2}||_inf`` in the ``M >= 0``, ``Q > 0`` case.
    """

    N_eigenvalues: list[float]
    M_sign: str
    Q_sign: str
    admits_pd_solution: bool | None
    statements: list[str] = field(default_factory=list)
    condition: str = ""
    hinf: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"N_eigenvalues": self.N_eigenvalues, "M_sign": self.M_sign, "Q_sign": self.Q_sign,
                "admits_pd_solution": self.admits_pd_solution, "statements": list(self.statements),
                "condition": self.condition, "hinf": self.hinf}


def _stabilizable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol:
            rank = np.linalg.matrix_rank(np.hstack([A - lam * np.eye(n), B]), tol=tol * max(1.0, np.linalg.norm(A)))
            if rank < n:
                return False
    return True


def structured_conditions(A: np.ndarray, B: np.ndarray, a: float, b: float, R: np.ndarray | float,
                          Q: np.ndarray, *, names: tuple[str, str] = ("a", "b")) -> StructuredConditions:
    """State the provable existence conditions for ``M = B (a I - b R^-1) B^T``.

    For paper 001, ``a = 2/rho^2`` and ``b = beta_min`` (eq. 20).

    Parameters
    ----------
    A, B : ndarray
        ``n x n`` and ``n x m``.
    a, b : float
        The scalars of ``N = a I - b R^-1``.
    R : ndarray or float
        ``m x m`` symmetric positive definite weight.
    Q : ndarray
        Symmetric ``n x n``.
    names : tuple of str
        How to print ``a`` and ``b`` in the condition (e.g. ``("2/rho^2", "beta_min")``).

    Returns
    -------
    StructuredConditions

    Notes
    -----
    Facts used (each proved in the docstring of the test that checks it):

    1. Eigenvector identity: if ``P > 0`` solves the equation and
       ``A v = lam v`` then ``2 Re(lam) v* P v = -v* (Q + P M P) v``.  Hence
       ``Q > 0, M >= 0`` force every eigenvalue of ``A`` into ``Re < 0``, and
       ``Q < 0, M <= 0`` force every eigenvalue of ``A`` into ``Re > 0``.
    2. A stabilising solution satisfies
       ``A_c^T P + P A_c = -(Q - P M P)`` with ``A_c = A + M P`` Hurwitz, so
       ``P = int_0^inf e^{A_c^T t} (Q - P M P) e^{A_c t} dt``: with
       ``Q > 0, M <= 0`` it is positive definite, with ``Q < 0, M >= 0`` it is
       negative definite.
    3. (Zhou, Doyle & Glover, Robust and Optimal Control, Thm 13.7) If ``M``
       is semidefinite, ``(A, M)`` stabilisable and ``H`` has no imaginary
       eigenvalue, the stabilising solution exists; with ``M <= 0`` and
       ``Q >= 0``, ``(A, B)`` stabilisable and ``(Q, A)`` detectable it
       exists (standard LQR case).
    4. Bounded real lemma: with ``M = B N B^T >= 0``, ``Q = C^T C > 0``, a
       stabilising solution exists iff ``A`` is Hurwitz and
       ``||C (sI - A)^-1 B N^{1/2}||_inf < 1``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    B = np.asarray(B, float).reshape(n, -1)
    m = B.shape[1]
    Rm = np.atleast_2d(np.asarray(R, float))
    if Rm.shape == (1, 1) and m > 1:
        Rm = Rm[0, 0] * np.eye(m)
    Q = np.atleast_2d(np.asarray(Q, float))
    N = a * np.eye(m) - b * np.linalg.inv(Rm)
    N = (N + N.T) / 2
    M = B @ N @ B.T
    nev = [float(x) for x in np.linalg.eigvalsh(N)]
    ms, qs = matrix_sign(M), matrix_sign(Q)
    sa, sb = (f"({x})" if any(ch in x for ch in " +-") else x for x in names)
    eigA = np.linalg.eigvals(A)
    st: list[str] = []
    admits: bool | None = None
    hinf = None
    if m == 1:
        r = float(Rm[0, 0])
        coef = f"{sa} - {sb}/R = {a:.6g} - {b:.6g}/{r:.6g} = {nev[0]:.6g}"
        negcond = f"{sb}/R >= {sa} (i.e. {b:.6g}/{r:.6g} >= {a:.6g})"
    else:
        coef = f"eigenvalues of {sa} I - {sb} R^-1: {', '.join(f'{x:.6g}' for x in nev)}"
        negcond = f"{sa} I - {sb} R^-1 <= 0"
    st.append(f"M = B N B^T with N = {coef}, so M is {_SIGN_WORDS[ms]}; Q is {_SIGN_WORDS[qs]}.")
    stab = _stabilizable(A, M)
    if ms in ("nsd", "nd", "zero") and qs in ("pd",):
        if stab:
            admits = True
            st.append("With M <= 0, Q > 0 and (A, B) stabilisable, the stabilising solution exists and is positive "
                      "definite (LQR case; P = int e^{A_c^T t}(Q - P M P) e^{A_c t} dt > 0).")
        else:
            admits = False if ms == "zero" and np.max(eigA.real) >= 0 else None
            st.append("(A, B) is not stabilisable, so the LQR existence theorem does not apply.")
        condition = f"{negcond}, with Q > 0 and (A, B) stabilisable"
    elif qs in ("nd",) and ms in ("nsd", "nd", "zero"):
        if np.all(eigA.real > 0):
            admits = None
            st.append("Q < 0 and M <= 0: a positive-definite solution requires every eigenvalue of A to have positive "
                      "real part, which holds here; no further conclusion.")
        else:
            admits = False
            worst = eigA[np.argmin(eigA.real)]
            st.append(f"Q < 0 and M <= 0: any positive-definite solution would give A^T P + P A = -Q - P M P > 0, "
                      f"forcing every eigenvalue of A into Re > 0; A has the eigenvalue {worst.real:.3g}"
                      f"{worst.imag:+.3g}j, so no positive-definite solution exists.")
        condition = "Q > 0 is needed (with " + negcond + ") for a positive-definite stabilising solution"
    elif qs in ("nd", "nsd") and ms in ("psd", "pd"):
        admits = False
        st.append("Q <= 0 and M >= 0: any stabilising solution satisfies P = int e^{A_c^T t}(Q - P M P) e^{A_c t} dt "
                  "<= 0, so no positive-definite stabilising solution exists.")
        condition = f"Q > 0 and either {negcond} or an H-infinity bound"
    elif qs == "pd" and ms in ("psd", "pd"):
        if np.max(eigA.real) >= 0:
            admits = False
            st.append("Q > 0 and M >= 0: a positive-definite solution forces A to be Hurwitz "
                      f"(A^T P + P A = -Q - P M P < 0); A has an eigenvalue with real part {np.max(eigA.real):.3g}.")
        else:
            wN, VN = np.linalg.eigh(N)
            Nh = VN @ np.diag(np.sqrt(np.clip(wN, 0, None))) @ VN.T
            wQ, VQ = np.linalg.eigh(Q)
            C = VQ @ np.diag(np.sqrt(wQ)) @ VQ.T
            hinf = hinf_norm(A, B @ Nh, C)
            admits = bool(hinf < 1.0)
            st.append(f"Q > 0, M >= 0, A Hurwitz: by the bounded real lemma a stabilising solution exists iff "
                      f"||Q^1/2 (sI - A)^-1 B N^1/2||_inf < 1; it is {hinf:.6g}.")
        condition = f"{negcond} (LQR case), or A Hurwitz and ||Q^1/2 (sI-A)^-1 B N^1/2||_inf < 1 (H-infinity case)"
    else:
        condition = f"{negcond} with Q > 0 and (A, B) stabilisable is sufficient"
        st.append("No sign-based theorem applies to this combination; the Hamiltonian solver decides numerically.")
    return StructuredConditions(N_eigenvalues=nev, M_sign=ms, Q_sign=qs, admits_pd_solution=admits, statements=st,
                                condition=condition, hinf=hinf)


_SIGN_WORDS = {"zero": "zero", "pd": "positive definite", "psd": "positive semidefinite (singular)",
               "nd": "negative definite", "nsd": "negative semidefinite (singular)", "indefinite": "indefinite"}
