"""LMI synthesis of a state-feedback gain with a decay-rate certificate (a starting point for ``idkit tune``).

For the (integral-augmented) linearisation ``x' = A x + B u`` of a generic state-feedback or LQR
design, find ``X > 0`` and ``Y`` with

    ``A X + X A^T - B Y - Y^T B^T + 2 alpha X < 0``,   ``I <= X <= x_max I``,

minimising ``||Y||_F`` (cvxpy, CLARABEL); then ``K = Y X^-1`` makes ``A - B K + alpha I`` Hurwitz, i.e.
every closed-loop eigenvalue has real part below ``-alpha``.  The solver's answer is not trusted:
the gain is re-checked exactly as the Riccati certificates are, by certifying the Lyapunov
equation ``(A - B K + alpha I)^T P + P (A - B K + alpha I) + I = 0`` with
:func:`idkit.certification.certify.certify` (exact rational residual, exact ``P > 0``, exact
Routh-Hurwitz of the matrix).  ``[tune] start = "lmi"`` (with ``lmi_decay``) starts the search there.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from idkit.errors import SolverError

__all__ = ["lmi_state_feedback"]


def _solve(A: np.ndarray, B: np.ndarray, decay: float, x_max: float, margin: float) -> tuple[Any, Any, str]:
    import cvxpy as cp

    n, m = B.shape
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    L = A @ X + X @ A.T - B @ Y - Y.T @ B.T + 2 * decay * X
    cons = [X >> np.eye(n), X << x_max * np.eye(n), 0.5 * (L + L.T) << -margin * np.eye(n)]
    prob = cp.Problem(cp.Minimize(cp.norm(Y, "fro")), cons)
    try:
        prob.solve(solver="CLARABEL")
    except cp.error.SolverError as exc:
        raise SolverError(f"LMI synthesis: CLARABEL failed ({exc})") from None
    return X.value, Y.value, str(prob.status)


def lmi_state_feedback(A: np.ndarray, B: np.ndarray, decay: float, *, x_max: float = 1e4,
                       margin: float = 1e-6) -> tuple[np.ndarray, dict[str, Any]]:
    """A gain ``K`` (``u = -K x``) with every eigenvalue of ``A - B K`` left of ``-decay``, certified exactly.

    Parameters
    ----------
    A, B : ndarray
        The (augmented) linearisation the gain is designed on.
    decay : float
        The decay rate ``alpha >= 0``.
    x_max : float
        Bound on ``X`` (keeps the gain finite).
    margin : float
        Strictness margin of the LMIs.

    Returns
    -------
    (ndarray, dict)
        ``K`` and ``info``: solver status, eigenvalues of ``A - B K``, the certificate's verdict and
        the sentence of its Lyapunov entry.

    Raises
    ------
    SolverError
        The LMI has no solution found, or the gain fails its exact re-check.
    """
    from idkit.certification.certify import certify
    from idkit.certification.problem import CertificationProblem, RiccatiProblem

    A, B = np.atleast_2d(np.asarray(A, float)), np.atleast_2d(np.asarray(B, float))
    Xv, Yv, status = _solve(A, B, float(decay), x_max, margin)
    if Xv is None or Yv is None or not (np.all(np.isfinite(Xv)) and np.all(np.isfinite(Yv))):
        raise SolverError(f"LMI synthesis: no solution for decay rate {decay:g} (solver status {status})")
    K = np.linalg.solve(Xv.T, Yv.T).T  # Y X^-1
    n = A.shape[0]
    shifted = A - B @ K + float(decay) * np.eye(n)
    rp = RiccatiProblem("lmi_decay", shifted, np.zeros((n, n)), np.eye(n),
                        description=f"Lyapunov equation of A - B K + {decay:g} I for the LMI gain")
    cert = certify(CertificationProblem(design="lmi_synthesis", point={}, conditions=[], riccati=[rp]), box=False,
                   lmi=False)
    if cert["verdict"] != "certified":
        raise SolverError(f"LMI synthesis: the gain's decay rate {decay:g} is not certified exactly "
                          f"({'; '.join(cert['findings'])[:200]})")
    return K, {"solver_status": status, "eigenvalues": [[float(z.real), float(z.imag)]
                                                        for z in np.linalg.eigvals(A - B @ K)],
               "verdict": cert["verdict"], "decay": float(decay)}
