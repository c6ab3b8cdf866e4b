"""Reconstruction of a sampled input between its samples, with exact derivatives.

Three reconstructions are offered:

``zoh`` (zero-order hold)
    ``u(t) = u_k`` on ``[t_k, t_{k+1})``, ``du/dt = 0`` inside each interval.
    Exact only for logs of a genuinely piecewise-constant input (a DAC).  The
    jumps are not seen by rate-driven plants (their ``ud`` is 0), so a
    hysteresis driven by ``du/dt`` does not move: do not use it for them.
``foh`` (first-order hold)
    Straight lines between samples; ``du/dt = (u_{k+1} - u_k) / (t_{k+1} - t_k)``.
``bandlimited``
    Periodic band-limited (trigonometric / FFT sinc) interpolation of a
    uniformly sampled log: the unique trigonometric polynomial of degree
    ``N/2`` through the samples, its Nyquist term taken as a cosine (the
    Nyquist coefficient is split evenly between ``+N/2`` and ``-N/2``).  The
    derivative is the exact derivative of that polynomial.  Exact for a
    multisine recorded over whole periods.

Default rule (:func:`choose_hold`): ``bandlimited`` when the log is uniformly
sampled and, for every input, the energy of the periodic spectrum above
0.75 of the Nyquist frequency is below ``1e-8`` of the total (mean removed).
Leakage from a non-periodic record (the jump between the last and first
sample) and inputs with content near Nyquist both fail this test, and then
``foh`` is used.  ``zoh`` is never chosen by default: the samples alone
cannot tell a piecewise-constant input, so the user says ``--hold zoh``.
On the Bouc-Wen benchmark (a periodic multisine up to 150 Hz at 750 Hz) the
rule picks ``bandlimited``, which is what the data-generating system saw.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from idkit.errors import DataError

__all__ = ["HOLDS", "Hold", "choose_hold", "evaluate", "stage_values", "bandlimited_fine",
           "near_nyquist_fraction", "NYQUIST_TOLERANCE"]

Hold = Literal["zoh", "foh", "bandlimited"]
#: Accepted reconstruction names.
HOLDS: tuple[str, ...] = ("zoh", "foh", "bandlimited")

_NYQ_BAND = 0.75
_NYQ_TOL = 1e-8
#: The automatic rule's threshold on the input energy above 0.75 Nyquist (fraction of the total).
NYQUIST_TOLERANCE = _NYQ_TOL


def _as2d(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    return u[:, None] if u.ndim == 1 else u


def _check_uniform(t: np.ndarray) -> float:
    t = np.asarray(t, dtype=float)
    d = np.diff(t)
    dt = float((t[-1] - t[0]) / (t.size - 1))
    if np.max(np.abs(d - dt)) > 1e-4 * dt:
        raise DataError("band-limited reconstruction needs uniformly sampled time; use --hold foh")
    return dt


def near_nyquist_fraction(u: np.ndarray) -> np.ndarray:
    """Fraction of each column's (mean-removed) periodic spectral energy above 0.75 Nyquist.

    Parameters
    ----------
    u : ndarray, shape (N,) or (N, nu)
        Uniformly sampled input.

    Returns
    -------
    ndarray, shape (nu,)
        Fractions in [0, 1]; 0 for a constant column.
    """
    u2 = _as2d(u)
    x = u2 - u2.mean(axis=0)
    m = np.max(np.abs(x), axis=0) if x.size else np.zeros(x.shape[1:])
    x = x / np.where(m > 0, m, 1.0)  # the fraction is scale-free: no overflow for cells near 1e300 (issue 12)
    P = np.abs(np.fft.rfft(x, axis=0)) ** 2
    nb = P.shape[0]
    k0 = int(np.ceil(_NYQ_BAND * (nb - 1)))
    tot = P.sum(axis=0)
    hi = P[k0:].sum(axis=0)
    return np.where(tot > 0, hi / np.where(tot > 0, tot, 1.0), 0.0)


def choose_hold(t: np.ndarray, u: np.ndarray) -> tuple[str, str]:
    """Pick the reconstruction for a log (rule in the module docstring).

    Returns
    -------
    hold : str
        ``"bandlimited"`` or ``"foh"``.
    reason : str
        One line saying why.
    """
    t = np.asarray(t, dtype=float)
    d = np.diff(t)
    dt = float((t[-1] - t[0]) / (t.size - 1))
    if np.max(np.abs(d - dt)) > 1e-4 * dt:
        return "foh", "non-uniform sampling"
    if _as2d(u).shape[1] == 0:
        return "foh", "no inputs"
    frac = near_nyquist_fraction(u)
    worst = float(np.max(frac))
    if worst < _NYQ_TOL:
        return "bandlimited", f"input energy above 0.75 Nyquist is {worst:.1e} of total (periodic, band-limited)"
    return "foh", f"input energy above 0.75 Nyquist is {worst:.1e} of total (not band-limited or not periodic)"


def bandlimited_fine(u: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """Band-limited interpolant and its derivative on a grid ``factor`` times finer.

    Parameters
    ----------
    u : ndarray, shape (N,) or (N, nu)
        Uniform samples, taken as one period.
    factor : int
        Points per sample interval.

    Returns
    -------
    v, dv : ndarray, shape (N*factor, nu)
        Values and derivatives *per sample interval* (multiply ``dv`` by
        ``1/dt`` for d/dt) at ``t_0 + m dt / factor``.
    """
    u2 = _as2d(u)
    N = u2.shape[0]
    M = N * factor
    X = np.fft.rfft(u2, axis=0)
    Y = np.zeros((M // 2 + 1, u2.shape[1]), dtype=complex)
    if N % 2 == 0:
        Y[: N // 2] = X[: N // 2]
        Y[N // 2] = 0.5 * X[N // 2]
    else:
        Y[: (N + 1) // 2] = X
    Y *= factor
    k = np.arange(Y.shape[0])[:, None]
    w = 2j * np.pi * k / N  # d/d(sample index)
    v = np.fft.irfft(Y, n=M, axis=0)
    dv = np.fft.irfft(Y * w, n=M, axis=0)
    return v, dv


def _bandlimited_at(t: np.ndarray, u2: np.ndarray, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dt = _check_uniform(t)
    N = u2.shape[0]
    X = np.fft.rfft(u2, axis=0)
    K = X.shape[0]
    c = np.full(K, 2.0)
    c[0] = 1.0
    if N % 2 == 0:
        c[-1] = 1.0
    tau = (np.asarray(tq, dtype=float) - t[0]) / dt  # in samples
    out = np.zeros((tau.size, u2.shape[1]))
    dout = np.zeros_like(out)
    k = np.arange(K)
    for s in range(0, tau.size, 2048):
        ph = 2 * np.pi * np.outer(tau[s:s + 2048], k) / N
        E = np.exp(1j * ph)
        # for even N the Nyquist coefficient is real, so Re(X e^{i phi}) is its cosine term
        out[s:s + 2048] = np.real((E * c) @ X) / N
        dout[s:s + 2048] = np.real((E * c * (1j * 2 * np.pi * k / N)) @ X) / N / dt
    return out, dout


def evaluate(t: np.ndarray, u: np.ndarray, tq: np.ndarray, hold: str) -> tuple[np.ndarray, np.ndarray]:
    """Reconstructed input and its time derivative at query times.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times.
    u : ndarray, shape (N,) or (N, nu)
        Samples.
    tq : ndarray, shape (M,)
        Query times in ``[t_0, t_{N-1}]``.
    hold : {"zoh", "foh", "bandlimited"}
        Reconstruction.

    Returns
    -------
    v, dv : ndarray, shape (M, nu)
    """
    t = np.asarray(t, dtype=float)
    u2 = _as2d(u)
    tq = np.atleast_1d(np.asarray(tq, dtype=float))
    if hold == "bandlimited":
        return _bandlimited_at(t, u2, tq)
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    if hold == "zoh":
        return u2[k].copy(), np.zeros((tq.size, u2.shape[1]))
    if hold == "foh":
        h = (t[k + 1] - t[k])[:, None]
        slope = (u2[k + 1] - u2[k]) / h
        return u2[k] + slope * (tq - t[k])[:, None], slope
    raise DataError(f"unknown hold {hold!r} (choose from {', '.join(HOLDS)})")


def stage_values(t: np.ndarray, u: np.ndarray, hold: str, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Input and derivative at ``points + 1`` equally spaced times in each sample interval.

    For interval ``k`` the times are ``t_k + j (t_{k+1} - t_k) / points``,
    ``j = 0..points``; the value at ``j = points`` is the left limit at
    ``t_{k+1}`` (matters for ``zoh``).  This is what a fixed-step RK4 with
    ``points / 2`` substeps per sample needs.

    Parameters
    ----------
    t : ndarray (N,)
        Sample times.
    u : ndarray (N, nu)
        Input samples.
    hold : str
        Reconstruction (``zoh``, ``foh``, ``bandlimited``).
    points : int
        Sub-intervals per sample interval.

    Returns
    -------
    v, dv : ndarray, shape (N-1, points+1, nu)
        Values and time derivatives.
    """
    t = np.asarray(t, dtype=float)
    u2 = _as2d(u)
    N, nu = u2.shape
    s = np.arange(points + 1) / points
    h = np.diff(t)
    if hold == "zoh":
        v = np.repeat(u2[:-1, None, :], points + 1, axis=1)
        return v, np.zeros_like(v)
    if hold == "foh":
        du = np.diff(u2, axis=0)
        v = u2[:-1, None, :] + du[:, None, :] * s[None, :, None]
        dv = np.repeat((du / h[:, None])[:, None, :], points + 1, axis=1)
        return v, dv
    if hold == "bandlimited":
        dt = _check_uniform(t)
        fine, dfine = bandlimited_fine(u2, points)
        idx = np.arange(N - 1)[:, None] * points + np.arange(points + 1)[None, :]
        return fine[idx], dfine[idx] / dt
    raise DataError(f"unknown hold {hold!r} (choose from {', '.join(HOLDS)})")
