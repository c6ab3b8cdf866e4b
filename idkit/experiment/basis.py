"""Input parametrisations of a designed experiment and the baseline inputs of the same limits.

``multisine``
    ``u(t) = c + sum_k a_k cos(2 pi k t / T) + b_k sin(2 pi k t / T)`` over
    the harmonics ``k`` of the record length ``T = N dt`` inside the band;
    periodic and band-limited, so the identification reconstructs it exactly
    (``bandlimited`` hold, :mod:`idkit.identification.inputs`).  The
    amplitude and rate limits are linear constraints on ``(a, b)`` at 16
    points per period of the highest harmonic (checked again at every point
    of the reconstruction afterwards, and the variation scaled down if a peak
    between grid points exceeds them).
``piecewise-constant``
    ``levels`` values held on equal intervals, played sample by sample (the
    identification reconstructs it with the first-order hold, so a switch
    takes one sample: the rate limit bounds the jump to ``rate_max dt``).

Baselines (same amplitude and rate limits; the state limits are met by
scaling the amplitude down): a random-phase multisine with a flat amplitude
spectrum over the same band, and a maximum-length PRBS with a clock period
of ``0.4 / f_hi`` (its spectrum is flat within 3 dB up to ``f_hi``),
slew-rate limited.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["BASES", "Limits", "MultisineBasis", "PiecewiseConstantBasis", "make_basis", "random_phase_multisine",
           "prbs", "default_band"]

#: Grid points per period of the highest harmonic at which the multisine's limits are constraints.
GRID_POINTS = 16
#: Accepted basis names.
BASES: tuple[str, ...] = ("multisine", "piecewise-constant")


@dataclass(frozen=True)
class Limits:
    """Amplitude and rate limits of the input.

    Attributes
    ----------
    u_min, u_max : float
        Amplitude limits.
    rate_max : float or None
        Largest ``|du/dt|``.
    """

    u_min: float
    u_max: float
    rate_max: float | None = None

    @property
    def center(self) -> float:
        """Mid-range value."""
        return 0.5 * (self.u_min + self.u_max)

    @property
    def half(self) -> float:
        """Half range."""
        return 0.5 * (self.u_max - self.u_min)


def default_band(duration: float, dt: float) -> tuple[float, float]:
    """``(1/T, min(50/T, 0.1 Nyquist))``: at most 50 harmonics, well below the Nyquist frequency."""
    return 1.0 / duration, min(50.0 / duration, 0.05 / dt)


class MultisineBasis:
    """Harmonics of the record inside a band (module docstring).

    Parameters
    ----------
    time : ndarray (N,)
        Sample times ``k dt``.
    band : (float, float)
        Lowest and highest frequency [Hz].
    limits : Limits
        Amplitude and rate limits.
    """

    hold = "bandlimited"

    def __init__(self, time: np.ndarray, band: tuple[float, float], limits: Limits) -> None:
        self.time = np.asarray(time, float)
        n = self.time.size
        dt = float(self.time[1] - self.time[0])
        self.period = n * dt
        self.k = np.arange(max(1, math.ceil(band[0] * self.period - 1e-9)), math.floor(band[1] * self.period + 1e-9) + 1)
        self.limits = limits
        self.omega = 2 * np.pi * self.k / self.period
        self.Phi = self._phi(self.time)
        self.dPhi = self._dphi(self.time)
        self.n = 2 * self.k.size
        step = max(1, int(1.0 / (GRID_POINTS * band[1] * dt)))
        self.grid = np.arange(0, n, step)

    def _phi(self, t: np.ndarray) -> np.ndarray:
        a = np.outer(t, self.omega)
        return np.hstack([np.cos(a), np.sin(a)])

    def _dphi(self, t: np.ndarray) -> np.ndarray:
        a = np.outer(t, self.omega)
        return np.hstack([-np.sin(a) * self.omega, np.cos(a) * self.omega])

    def samples(self, z: np.ndarray) -> np.ndarray:
        """Input samples ``(N,)``."""
        return self.limits.center + self.Phi @ np.asarray(z, float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box bounds of the coefficients."""
        h = self.limits.half
        return np.full(self.n, -h), np.full(self.n, h)

    def linear_constraints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, lo, hi)``: amplitude and rate limits, ``lo <= A z <= hi``, on the grid."""
        tg = self.time[self.grid]
        h, r = self.limits.half, self.limits.rate_max
        rows, lo, hi = [self._phi(tg)], [np.full(tg.size, -h)], [np.full(tg.size, h)]
        if r is not None:
            rows.append(self._dphi(tg))
            lo.append(np.full(tg.size, -r))
            hi.append(np.full(tg.size, r))
        return np.vstack(rows), np.concatenate(lo), np.concatenate(hi)

    def from_samples_scale(self, z: np.ndarray, factor: float) -> np.ndarray:
        """Coefficients of the same input with its variation about the centre scaled by ``factor``."""
        return np.asarray(z, float) * factor

    def project(self, u: np.ndarray) -> np.ndarray:
        """Least-squares coefficients of the samples ``u`` (exact for a multisine of this basis)."""
        return np.linalg.lstsq(self.Phi, np.asarray(u, float) - self.limits.center, rcond=None)[0]

    def start(self, rng: np.random.Generator) -> np.ndarray:
        """Coefficients of a random-phase multisine that meets the limits on the grid."""
        ph = rng.uniform(0, 2 * np.pi, self.k.size)
        z = np.concatenate([np.cos(ph), -np.sin(ph)])
        s = float(np.max(np.abs(self.Phi @ z)) / self.limits.half)
        if self.limits.rate_max is not None:
            s = max(s, float(np.max(np.abs(self.dPhi @ z)) / self.limits.rate_max))
        s = 1.0 / s  # the limits are symmetric about the centre
        return z * 0.9 * s


class PiecewiseConstantBasis:
    """``levels`` values held on equal intervals (module docstring).

    Parameters
    ----------
    time : ndarray (N,)
        Sample times.
    levels : int
        Number of intervals.
    limits : Limits
        Amplitude and rate limits.
    """

    hold = "foh"

    def __init__(self, time: np.ndarray, levels: int, limits: Limits) -> None:
        self.time = np.asarray(time, float)
        n = self.time.size
        self.n = int(min(levels, n))
        self.index = np.minimum((np.arange(n) * self.n) // n, self.n - 1)
        self.Phi = np.zeros((n, self.n))
        self.Phi[np.arange(n), self.index] = 1.0
        self.limits = limits
        self.dt = float(self.time[1] - self.time[0])

    def samples(self, z: np.ndarray) -> np.ndarray:
        """Input samples ``(N,)``."""
        return np.asarray(z, float)[self.index]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box bounds of the levels (the amplitude limits)."""
        return np.full(self.n, self.limits.u_min), np.full(self.n, self.limits.u_max)

    def linear_constraints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rate limit on the jumps between consecutive levels (one sample each)."""
        if self.limits.rate_max is None or self.n < 2:
            return np.zeros((0, self.n)), np.zeros(0), np.zeros(0)
        A = np.zeros((self.n - 1, self.n))
        A[np.arange(self.n - 1), np.arange(self.n - 1)] = -1.0
        A[np.arange(self.n - 1), np.arange(1, self.n)] = 1.0
        r = self.limits.rate_max * self.dt
        return A, np.full(self.n - 1, -r), np.full(self.n - 1, r)


    def from_samples_scale(self, z: np.ndarray, factor: float) -> np.ndarray:
        """Levels with their variation about the centre scaled by ``factor``."""
        c = self.limits.center
        return c + (np.asarray(z, float) - c) * factor

    def project(self, u: np.ndarray) -> np.ndarray:
        """Mean of the samples ``u`` over each level, clipped to the limits (exact for a PRBS on these levels)."""
        u = np.asarray(u, float)
        z = np.bincount(self.index, weights=u, minlength=self.n) / np.maximum(np.bincount(self.index, minlength=self.n), 1)
        z = np.clip(z, self.limits.u_min, self.limits.u_max)
        if self.limits.rate_max is not None:
            r = self.limits.rate_max * self.dt
            for i in range(1, self.n):
                z[i] = np.clip(z[i], z[i - 1] - r, z[i - 1] + r)
        return z

    def start(self, rng: np.random.Generator) -> np.ndarray:
        """Random levels inside the amplitude limits that meet the rate limit."""
        z = self.limits.center + self.limits.half * rng.uniform(-0.9, 0.9, self.n)
        if self.limits.rate_max is not None:
            r = 0.95 * self.limits.rate_max * self.dt
            for i in range(1, self.n):
                z[i] = np.clip(z[i], z[i - 1] - r, z[i - 1] + r)
        return z


def make_basis(name: str, time: np.ndarray, limits: Limits, band: tuple[float, float], levels: int
               ) -> MultisineBasis | PiecewiseConstantBasis:
    """The basis ``name`` on ``time``.

    Parameters
    ----------
    name : str
        One of :data:`BASES`.
    time : ndarray
        Sample times.
    limits : Limits
        Amplitude and rate limits.
    band : (float, float)
        Band of the multisine [Hz].
    levels : int
        Levels of the piecewise-constant input.
    """
    if name == "multisine":
        return MultisineBasis(time, band, limits)
    return PiecewiseConstantBasis(time, levels, limits)


def random_phase_multisine(time: np.ndarray, band: tuple[float, float], limits: Limits,
                           rng: np.random.Generator) -> np.ndarray:
    """Flat-spectrum random-phase multisine over ``band``, scaled to the amplitude and rate limits.

    Parameters
    ----------
    time : ndarray
        Sample times.
    band : (float, float)
        Band [Hz].
    limits : Limits
        Amplitude and rate limits.
    rng : numpy.random.Generator
        Source of the phases.
    """
    b = MultisineBasis(time, band, limits)
    return b.samples(b.start(rng) / 0.9)


def prbs(time: np.ndarray, band: tuple[float, float], limits: Limits, rng: np.random.Generator) -> np.ndarray:
    """Maximum-length PRBS between the amplitude limits, clock ``0.4 / f_hi``, slew-rate limited.

    Parameters
    ----------
    time : ndarray
        Sample times.
    band : (float, float)
        Band [Hz] (its upper end sets the clock).
    limits : Limits
        Amplitude and rate limits.
    rng : numpy.random.Generator
        Source of the register's start state.
    """
    n = time.size
    dt = float(time[1] - time[0])
    clock = max(1, int(round(0.4 / band[1] / dt)))
    nbits, taps = 10, (10, 7)  # x^10 + x^7 + 1: period 1023
    state = int(rng.integers(1, 2**nbits))
    bits = []
    for _ in range(n // clock + 1):
        b = ((state >> (taps[0] - 1)) ^ (state >> (taps[1] - 1))) & 1
        state = ((state << 1) | b) & (2**nbits - 1)
        bits.append(b)
    u = np.where(np.repeat(bits, clock)[:n] > 0, limits.u_max, limits.u_min).astype(float)
    if limits.rate_max is not None:
        r = limits.rate_max * dt
        for i in range(1, n):
            u[i] = np.clip(u[i], u[i - 1] - r, u[i - 1] + r)
    return u
