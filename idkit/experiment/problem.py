"""The design problem: criterion and state limits of an input, averaged over parameter samples.

One :class:`DesignProblem` holds the experiment's Fisher engine
(:mod:`idkit.experiment.fisher`), the parameter points (the nominal one, or
the robust samples), the input basis and the state limits.  For a coefficient
vector ``z`` it returns ``[criterion, state-limit constraints...]`` and their
exact Jacobian: one forward pass per parameter point, one reverse pass per
point for the criterion and one (of the states alone) per point and limited
state for the limits.

A state limit ``lo <= x_j(t_k) <= hi`` at every sample is aggregated into one
smooth constraint, the Kreisselmeier-Steinhauser envelope
``KS = g_max + log(sum_k exp(rho (g_k - g_max))) / rho <= 0`` of
``g_k = |x_j(t_k) - c| / h - 1`` (``c, h``: centre and half-width of the
limit, ``rho = 100``).  ``KS >= max_k g_k``, so the aggregated constraint is
conservative; the limit is checked again at every sample of a fresh
simulation afterwards.
"""
from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from idkit.experiment.criteria import criterion
from idkit.experiment.fisher import FisherEngine

__all__ = ["StateLimit", "DesignProblem", "named_limits"]

_RHO = 100.0


@dataclass(frozen=True)
class StateLimit:
    """``lower <= state <= upper`` along the experiment.

    Attributes
    ----------
    state : str
        State name.
    index : int
        Its index in the model's state vector.
    lower, upper : float
        Limits.
    """

    state: str
    index: int
    lower: float
    upper: float

    def margin(self, x: np.ndarray) -> float:
        """Smallest distance of the samples ``x`` to the limits (negative: violated)."""
        return float(min(np.min(x - self.lower), np.min(self.upper - x)))


class DesignProblem:
    """Criterion and limits of an input as functions of its coefficients.

    Parameters
    ----------
    engine : FisherEngine
        Information of the experiment.
    basis : MultisineBasis or PiecewiseConstantBasis
        Input parametrisation.
    points : sequence of ndarray
        Full parameter vectors; the criterion is their average.
    x0 : ndarray
        Initial state.
    kind : str
        Criterion (``D``, ``A``, ``E``).
    limits : sequence of StateLimit
        State limits (enforced at every point).
    """

    def __init__(self, engine: FisherEngine, basis, points: Sequence[np.ndarray], x0: np.ndarray, kind: str,
                 limits: Sequence[StateLimit]) -> None:
        self.engine, self.basis = engine, basis
        self.points = [np.asarray(p, float) for p in points]
        self.x0 = np.asarray(x0, float)
        self.kind = kind
        self.limits = list(limits)
        self.nf = len(engine.free)
        self.n_constraints = len(self.limits) * len(self.points)
        self._memo: dict[bytes, list[dict]] = {}

    def information(self, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(F, X)`` of input samples ``u`` at parameters ``p``."""
        fw = self.engine.forward(u, p, self.x0)
        return fw["F"], fw["X"]

    def value(self, u: np.ndarray) -> float:
        """Average criterion of the input samples ``u`` over the parameter points."""
        return float(np.mean([criterion(self.information(u, p)[0], self.nf, self.kind)[0] for p in self.points]))

    def _passes(self, z: np.ndarray) -> list[dict]:
        key = np.asarray(z, float).tobytes()
        if key not in self._memo:
            if len(self._memo) > 4:
                self._memo.clear()
            u = self.basis.samples(z)
            self._memo[key] = [self.engine.forward(u, p, self.x0) for p in self.points]
        return self._memo[key]

    def values(self, z: np.ndarray) -> np.ndarray:
        """``[criterion, KS of each limit at each point]`` (forward passes only)."""
        vals = [0.0]
        for fw in self._passes(z):
            c, _ = criterion(fw["F"], self.nf, self.kind)
            vals[0] += (c if np.isfinite(c) else 1e30) / len(self.points)
            vals += [_ks(fw["X"], lim)[0] for lim in self.limits]
        return np.array(vals)

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`values` (one reverse pass per point and per limit)."""
        Phi = self.basis.Phi
        rows = [np.zeros(Phi.shape[1])]
        for fw in self._passes(z):
            c, G = criterion(fw["F"], self.nf, self.kind)
            if np.isfinite(c):
                rows[0] = rows[0] + Phi.T @ self.engine.gradient(fw, G / len(self.points))
            rows += [Phi.T @ self.engine.state_gradient(fw, _ks(fw["X"], lim)[1]) for lim in self.limits]
        return np.vstack(rows)


def _ks(X: np.ndarray, lim: StateLimit) -> tuple[float, np.ndarray]:
    """KS envelope of one limit along the states ``X (N, nx)`` and its seed on ``X``."""
    c = 0.5 * (lim.lower + lim.upper)
    h = 0.5 * (lim.upper - lim.lower)
    x = X[:, lim.index]
    g = np.abs(x - c) / h - 1.0
    gm = float(np.max(g))
    e = np.exp(_RHO * (g - gm))
    s = float(np.sum(e))
    GX = np.zeros_like(X)
    GX[:, lim.index] = (e / s) * np.sign(x - c) / h
    return gm + float(np.log(s)) / _RHO, GX


def named_limits(model, given: Mapping[str, tuple[float, float]]) -> list[StateLimit]:
    """State limits: the model's declared ``limit`` (``|x| <= limit``) narrowed by ``given``.

    A given limit can only narrow a declared one (a stroke or a pressure rating is physical): on a
    side where ``given`` is wider, the declared bound is kept.
    """
    out: dict[str, tuple[float, float]] = {}
    for s in model.states:
        if s.limit is not None:
            out[s.name] = (-float(s.limit), float(s.limit))
    for n, (lo, hi) in given.items():
        dlo, dhi = out.get(n, (-math.inf, math.inf))
        out[n] = (max(float(lo), dlo), min(float(hi), dhi))
    return [StateLimit(n, model.state_names.index(n), lo, hi) for n, (lo, hi) in out.items()]
