"""Residual analysis of a fit, as MATLAB's ``resid`` and ``compare`` give it.

Per log and per measured output, for the residual ``e = y_measured - y_simulated``:

* **fit %**: ``100 (1 - |e| / |y - mean(y)|)`` (``compare``'s normalised fit);
* **autocorrelation** ``r_e(k) = sum e_t e_{t+k} / sum e_t^2`` for lags
  ``0..max_lag`` with the 99 % band ``+-2.576 / sqrt(N)`` of a white residual,
  and the **Ljung-Box whiteness test** ``Q = N (N+2) sum_k r_e(k)^2 / (N-k)``
  against ``chi^2(max_lag)`` (white when its p-value is above 0.01);
* **cross-correlation with each input** ``r_eu(k)`` for lags
  ``-max_lag..max_lag`` with the same band (valid when the residual is white:
  the band of a sample cross-correlation of a white sequence with any
  stationary one is ``z / sqrt(N)``).  A residual correlated with past inputs
  points at unmodelled dynamics.

Over the whole fit: the **parameter correlation matrix** of the Gauss-Newton
covariance (free parameters and fitted initial states), **AIC** (MATLAB's
definition summed over the logs: ``sum_i N_i log det(E_i'E_i/N_i) + 2 d +
sum_i N_i n_i (log 2 pi + 1)``, ``d`` estimated numbers) and per-log **FPE**
``det(E'E/N) (1 + d/N) / (1 - d/N)``.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["autocorrelation", "cross_correlation", "ljung_box", "fit_percent", "output_analysis",
           "correlation_matrix", "information_criteria"]

_Z99 = 2.5758293035489004


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised sample autocorrelation ``r(0..max_lag)`` (``r(0) = 1``) of the mean-removed ``e``."""
    e = np.asarray(e, dtype=float) - float(np.mean(e))
    N = e.size
    c0 = float(e @ e)
    if c0 <= 0:
        return np.zeros(max_lag + 1)
    return np.array([float(e[:N - k] @ e[k:]) / c0 for k in range(max_lag + 1)])


def cross_correlation(e: np.ndarray, u: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised sample cross-correlation ``r_eu(k) = sum_t e_{t+k} u_t / (|e| |u|)``, ``k = -max_lag..max_lag``.

    Positive ``k``: the residual correlated with *past* inputs.
    """
    e = np.asarray(e, dtype=float) - float(np.mean(e))
    u = np.asarray(u, dtype=float) - float(np.mean(u))
    N = e.size
    den = math.sqrt(float(e @ e) * float(u @ u))
    out = np.zeros(2 * max_lag + 1)
    if den <= 0:
        return out
    for i, k in enumerate(range(-max_lag, max_lag + 1)):
        out[i] = float(e[k:] @ u[:N - k]) / den if k >= 0 else float(e[:N + k] @ u[-k:]) / den
    return out


def ljung_box(r: np.ndarray, N: int) -> tuple[float, float]:
    """Ljung-Box statistic of autocorrelations ``r(0..M)`` and its ``chi^2(M)`` p-value."""
    from scipy.stats import chi2

    M = r.size - 1
    k = np.arange(1, M + 1)
    Q = float(N * (N + 2) * np.sum(r[1:] ** 2 / (N - k)))
    return Q, float(chi2.sf(Q, M))


def fit_percent(y: np.ndarray, ysim: np.ndarray) -> float:
    """``100 (1 - |y - ysim| / |y - mean(y)|)`` (``nan`` for a constant ``y``)."""
    d = float(np.linalg.norm(y - np.mean(y)))
    return 100.0 * (1.0 - float(np.linalg.norm(y - ysim)) / d) if d > 0 else math.nan


def output_analysis(y: np.ndarray, ysim: np.ndarray, inputs: np.ndarray, input_names: Sequence[str], *,
                    max_lag: int = 25) -> dict[str, Any]:
    """Residual analysis of one output of one log (keys in the module docstring).

    Parameters
    ----------
    y, ysim : ndarray (N,)
        Measured (``nan`` where a sample is missing) and simulated output.
    inputs : ndarray (N, nu)
        The log's inputs.
    input_names : sequence of str
        Their names.
    max_lag : int
        Largest lag.
    """
    e = np.asarray(y, float) - np.asarray(ysim, float)
    ok = np.isfinite(e)
    if not np.all(ok):  # missing samples: the statistics over the samples present, the gaps at the mean error
        e = np.where(ok, e, float(np.mean(e[ok])) if np.any(ok) else 0.0)
    N = int(np.sum(ok))
    M = int(min(max_lag, max(1, N // 4)))
    r = autocorrelation(e, M)
    band = _Z99 / math.sqrt(max(N, 1))
    Q, pv = ljung_box(r, N)
    e_present = e[ok]
    out: dict[str, Any] = {
        "fit_percent": fit_percent(np.asarray(y, float)[ok], np.asarray(ysim, float)[ok]),
        "rmse": float(np.sqrt(np.mean(e_present**2))),
        "mean": float(np.mean(e_present)),
        "autocorrelation": {"lags": list(range(M + 1)), "values": [float(v) for v in r], "bound99": band,
                            "outside": int(np.sum(np.abs(r[1:]) > band))},
        "whiteness": {"test": "Ljung-Box", "Q": Q, "dof": M, "p_value": pv, "white": bool(pv > 0.01)},
        "cross_correlation": {},
    }
    for j, un in enumerate(input_names):
        x = cross_correlation(e, inputs[:, j], M)
        out["cross_correlation"][un] = {"lags": list(range(-M, M + 1)), "values": [float(v) for v in x],
                                        "bound99": band, "outside": int(np.sum(np.abs(x) > band)),
                                        "max_abs": float(np.max(np.abs(x)))}
    return out


def correlation_matrix(cov: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    """Correlation matrix of a covariance over the entries with a finite positive variance."""
    d = np.diag(cov)
    ok = [i for i in range(len(names)) if math.isfinite(d[i]) and d[i] > 0]
    C = cov[np.ix_(ok, ok)]
    s = np.sqrt(np.diag(C))
    R = C / np.outer(s, s) if ok else np.zeros((0, 0))
    return {"names": [names[i] for i in ok], "matrix": np.clip(R, -1.0, 1.0).tolist()}


def information_criteria(residuals: Sequence[np.ndarray], d: int) -> dict[str, Any]:
    """AIC over the logs and FPE per log from residual arrays ``(N_i, no_i)`` and ``d`` estimated numbers."""
    aic = 2.0 * d
    fpe = []
    for E in residuals:
        E = E[np.all(np.isfinite(E), axis=1)]  # rows with a missing sample left out
        N, no = E.shape
        S = E.T @ E / N
        sign, logdet = np.linalg.slogdet(S)
        logdet = logdet if sign > 0 else -math.inf
        aic += N * logdet + N * no * (math.log(2 * math.pi) + 1.0)
        fpe.append(float(math.exp(logdet) * (1 + d / N) / (1 - d / N)) if d < N and math.isfinite(logdet)
                   else math.nan)
    return {"aic": float(aic), "fpe": fpe, "estimated": int(d)}
