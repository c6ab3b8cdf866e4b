"""Optimal-design criteria of a Fisher information matrix, with their exact gradients.

The information ``F`` is over the decision vector of the identification: the
``nf`` free parameters (scaled: ``log10 p`` or ``p / typical``) first, then
the fitted initial-state entries (nuisance).  The parameters' covariance is
``C = (F^{-1})_pp``, the inverse of the Schur complement
``F_pp - F_px F_xx^{-1} F_xp``.  Every criterion is minimised:

``D``
    ``-log det (F_pp - F_px F_xx^{-1} F_xp) = log det C`` (volume of the
    confidence ellipsoid);
``A``
    ``log trace C`` (sum of the scaled variances; the log only rescales);
``E``
    ``(1/q) log trace C^q`` with ``q = 8``: a smooth upper bound of
    ``log lambda_max(C) = -log lambda_min`` of the Schur complement, tight to
    ``log(nf)/q``; the reported E value is the exact ``lambda_min``.

The gradient with respect to ``F`` is returned as a symmetric matrix ``G``
(so the change of the criterion is ``sum(G * dF)``).
"""
from __future__ import annotations

import numpy as np

__all__ = ["CRITERIA", "criterion", "parameter_covariance", "min_eigenvalue"]

#: Accepted criterion names.
CRITERIA: tuple[str, ...] = ("D", "A", "E")
_Q = 8


def parameter_covariance(F: np.ndarray, nf: int) -> np.ndarray:
    """``(F^{-1})[:nf, :nf]``: the covariance of the free parameters (nuisance marginalised)."""
    return np.linalg.inv(F)[:nf, :nf]


def min_eigenvalue(F: np.ndarray, nf: int) -> float:
    """Smallest eigenvalue of the parameters' information (Schur complement of the nuisance block)."""
    return float(1.0 / np.max(np.linalg.eigvalsh(parameter_covariance(F, nf))))


def criterion(F: np.ndarray, nf: int, kind: str) -> tuple[float, np.ndarray]:
    """Value of criterion ``kind`` at ``F`` and its gradient with respect to ``F``.

    Parameters
    ----------
    F : ndarray (n, n)
        Information matrix (positive definite).
    nf : int
        Number of leading entries that are parameters (the rest nuisance).
    kind : {"D", "A", "E"}
        Criterion (module docstring).

    Returns
    -------
    value : float
        ``inf`` when ``F`` is not positive definite.
    G : ndarray (n, n)
        Gradient (zeros when the value is ``inf``).
    """
    F = 0.5 * (F + F.T)
    n = F.shape[0]
    try:
        Lc = np.linalg.cholesky(F)
    except np.linalg.LinAlgError:
        return float("inf"), np.zeros_like(F)
    Fi = np.linalg.inv(F)
    Fi = 0.5 * (Fi + Fi.T)
    if kind == "D":
        val = -2.0 * float(np.sum(np.log(np.diag(Lc))))
        G = -Fi.copy()
        if nf < n:
            Fxx = F[nf:, nf:]
            val += float(np.linalg.slogdet(Fxx)[1])
            G[nf:, nf:] += np.linalg.inv(Fxx)
        return val, 0.5 * (G + G.T)
    C = Fi[:nf, :nf]
    if kind == "A":
        tr = float(np.trace(C))
        dC = np.eye(nf) / tr
        val = float(np.log(tr))
    elif kind == "E":
        s = float(np.max(np.linalg.eigvalsh(C)))
        Cn = C / s  # scaled so that the power stays finite
        P = np.linalg.matrix_power(Cn, _Q - 1)
        tr = float(np.trace(P @ Cn))
        val = float(np.log(s) + np.log(tr) / _Q)
        dC = P / (tr * s)
    else:
        raise ValueError(f"unknown criterion {kind!r}")
    E = Fi[:, :nf]
    G = -E @ dC @ E.T
    return val, 0.5 * (G + G.T)
