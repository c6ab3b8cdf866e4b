"""Covariance that survives correlated residuals: a sandwich with a Newey-West (HAC) middle term.

The Gauss-Newton covariance ``s^2 (J'J)^{-1}`` assumes white residuals.  When
the residual analysis rejects whiteness, the estimator's intervals come from
the sandwich (the covariance of an M-estimator)::

    C = (J'J)^{-1}  Omega  (J'J)^{-1},
    Omega = sum_logs [ G_0 + sum_{l=1..L} (1 - l/(L+1)) (G_l + G_l') ],
    G_l = sum_t g_t g_{t-l}',   g_t = sum_j J_{(j,t)}' r_{(j,t)}

with ``J`` and ``r`` the noise-weighted Jacobian and residual (the scores are
centred: their mean is zero at a stationary point, and the systematic
gradient of a variable on a bound is left out; ``g_t`` sums
the outputs of one sample, so their cross-correlation at every lag counts;
logs are independent, so their terms add).  The Bartlett weights keep
``Omega`` positive semi-definite (Newey and West, Econometrica 55, 1987).

The scores are first prewhitened by a VAR(1), ``g_t = A g_{t-1} + v_t``
(Andrews and Monahan, Econometrica 60, 1992: the Newey-West term of ``v`` is
recoloured, ``(I - A)^{-1} Omega_v (I - A)^{-T}``; this removes most of the
downward bias Bartlett weights have on strongly autocorrelated scores; the
singular values of ``A`` are capped at ``RHO_CAP``).  The bandwidth ``L`` is
chosen from the data, per log, by Andrews' AR(1) plug-in rule for the Bartlett
kernel (Andrews, Econometrica 59, 1991, eq. 6.4) applied to ``v``: each
component ``a`` is fitted an AR(1) ``rho_a`` (its lag-1 autocorrelation) and
innovation variance ``v_a``, and

    alpha = sum_a 4 rho_a^2 v_a^2 / ((1-rho_a)^6 (1+rho_a)^2)  /  sum_a v_a^2 / (1-rho_a)^4,
    L = ceil(1.1447 (alpha N)^(1/3)),

capped at ``N/4`` (``|rho_a|`` is capped at 0.97 so a near-unit root does not
give an infinite bandwidth; the cap is stated in the record).  For white
residuals ``rho_a ~ 0``, ``L`` is small and ``C`` is close to the
Gauss-Newton covariance.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["hac_middle", "andrews_bandwidth", "prewhitened_middle", "sandwich", "RHO_CAP"]

#: Largest |AR(1) coefficient| used by the bandwidth rule.
RHO_CAP = 0.97


def _scores(J: np.ndarray, r: np.ndarray, n_out: int, n: int) -> np.ndarray:
    """Per-sample scores ``g_t = sum_j J_(j,t)' r_(j,t)`` of one log (rows output-major), shape ``(n, p)``."""
    Jb = J.reshape(n_out, n, J.shape[1])
    rb = r.reshape(n_out, n)
    g = np.einsum("jtp,jt->tp", Jb, rb)
    return g - g.mean(axis=0)  # zero at a stationary point; a variable on a bound keeps its systematic part out


def andrews_bandwidth(g: np.ndarray) -> int:
    """Andrews' AR(1) plug-in bandwidth of the Bartlett kernel for scores ``g`` of shape ``(n, p)``.

    Parameters
    ----------
    g : ndarray (n, p)
        Score series (one column per parameter).
    """
    n = g.shape[0]
    num = den = 0.0
    for a in range(g.shape[1]):
        x = g[:, a] - float(np.mean(g[:, a]))
        x0, x1 = x[:-1], x[1:]
        d = float(x0 @ x0)
        if d <= 0:
            continue
        rho = float(np.clip((x0 @ x1) / d, -RHO_CAP, RHO_CAP))
        v = float(np.mean((x1 - rho * x0) ** 2))
        num += 4.0 * rho**2 * v**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += v**2 / (1 - rho) ** 4
    alpha = num / den if den > 0 else 0.0
    L = int(math.ceil(1.1447 * (alpha * n) ** (1.0 / 3.0))) if alpha > 0 else 0
    return int(min(max(L, 0), max(n // 4, 0)))


def hac_middle(g: np.ndarray, L: int) -> np.ndarray:
    """Newey-West middle term ``G_0 + sum_{l<=L} (1 - l/(L+1)) (G_l + G_l')`` of scores ``g`` ``(n, p)``.

    Parameters
    ----------
    g : ndarray (n, p)
        Score series.
    L : int
        Bandwidth (largest lag).
    """
    om = g.T @ g
    for lag in range(1, L + 1):
        G = g[lag:].T @ g[:-lag]
        om += (1.0 - lag / (L + 1.0)) * (G + G.T)
    return om


def prewhitened_middle(g: np.ndarray) -> tuple[np.ndarray, int, float]:
    """Middle term with VAR(1) prewhitening (Andrews and Monahan, Econometrica 60, 1992).

    ``g_t = A g_{t-1} + v_t`` by least squares (the singular values of ``A``
    capped at ``RHO_CAP``), the Newey-West term of ``v`` with its own
    bandwidth, recoloured: ``(I - A)^{-1} Omega_v (I - A)^{-T}``.

    Parameters
    ----------
    g : ndarray (n, p)
        Score series.

    Returns
    -------
    omega : ndarray (p, p)
        The middle term.
    bandwidth : int
        Bandwidth of the prewhitened scores.
    largest : float
        Largest singular value of ``A`` (after the cap).
    """
    X, Y = g[:-1], g[1:]
    At, *_ = np.linalg.lstsq(X, Y, rcond=None)  # Y ~ X A'
    U, S, Vt = np.linalg.svd(At.T)
    S = np.minimum(S, RHO_CAP)
    A = (U * S) @ Vt
    v = Y - X @ A.T
    L = andrews_bandwidth(v)
    B = np.linalg.inv(np.eye(g.shape[1]) - A)
    return B @ hac_middle(v, L) @ B.T, L, float(S.max()) if S.size else 0.0


def sandwich(J: np.ndarray, r: np.ndarray, blocks: Sequence[tuple[int, int]], bread: np.ndarray,
             free: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """The HAC sandwich covariance of the variables ``free`` and its record.

    Parameters
    ----------
    J : ndarray (m, n)
        Noise-weighted Jacobian (rows: logs one after the other, each output-major).
    r : ndarray (m,)
        Noise-weighted residual at the estimate.
    blocks : sequence of (n_out, n_samples)
        Shape of each log's block of rows.
    bread : ndarray (k, k)
        ``(J'J)^{-1}`` over the ``free`` variables (the Gauss-Newton covariance divided by ``s^2``).
    free : ndarray of bool (n,)
        The variables the covariance is for (``k`` of them).

    Returns
    -------
    cov : ndarray (k, k)
        ``bread @ Omega @ bread``.
    record : dict
        ``method``, ``kernel``, ``bandwidth`` (per log), ``bandwidth_rule``.
    """
    idx = np.flatnonzero(free)
    om = np.zeros((idx.size, idx.size))
    bands, row = [], 0
    for n_out, n in blocks:
        m = n_out * n
        g = _scores(J[row:row + m][:, idx], r[row:row + m], n_out, n)
        o, L, _ = prewhitened_middle(g)
        om += o
        bands.append(L)
        row += m
    cov = bread @ om @ bread
    cov = 0.5 * (cov + cov.T)
    return cov, {"method": "sandwich (Newey-West HAC middle term)", "kernel": "bartlett", "bandwidth": bands,
                 "prewhitening": f"VAR(1), singular values <= {RHO_CAP}",
                 "bandwidth_rule": f"Andrews (1991) AR(1) plug-in on the prewhitened scores, |rho| <= {RHO_CAP}, "
                                   f"at most N/4"}
