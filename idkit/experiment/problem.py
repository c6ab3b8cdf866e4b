"""The design problem: criterion and state limits of an input, averaged over parameter samples.

One :class:`DesignProblem` holds the experiment's Fisher engine
(:mod:`idkit.experiment.fisher`), the parameter points (the nominal one, or
the robust samples), the input basis and the state limits.  For a coefficient
vector ``z`` it returns ``[criterion, state-limit constraints...]`` and their
exact Jacobian: one forward pass per parameter point, one reverse pass per
point for the criterion and one per point and limited state for the limits.

A state limit ``lo <= x_j(t_k) <= hi`` at every sample is aggregated into one
smooth constraint, the Kreisselmeier-Steinhauser envelope
``KS = g_max + log(sum_k exp(rho (g_k - g_max))) / rho <= 0`` of
``g_k = |x_j(t_k) - c| / h - 1`` (``c, h``: centre and half-width of the
limit, ``rho = 100``).  ``KS >= max_k g_k``, so the aggregated constraint is
conservative; the limit is checked again at every sample of a fresh
simulation afterwards.
"""
from __future__ import annotations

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
        self._memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def information(self, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(F, X)`` of input samples ``u`` at parameters ``p``."""
        fw = self.engine.forward(u, p, self.x0)
        return fw["F"], fw["X"]

    def value(self, u: np.ndarray) -> float:
        """Average criterion of the input samples ``u`` over the parameter points."""
        return float(np.mean([criterion(self.information(u, p)[0], self.nf, self.kind)[0] for p in self.points]))

    def __call__(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v, dv/dz)`` with ``v = [criterion, KS of each limit at each point]``."""
        key = np.asarray(z, float).tobytes()
        if key in self._memo:
            return self._memo[key]
        u = self.basis.samples(z)
        Phi = self.basis.Phi
        vals, jac = [0.0], [np.zeros(Phi.shape[1])]
        for p in self.points:
            fw = self.engine.forward(u, p, self.x0)
            c, G = criterion(fw["F"], self.nf, self.kind)
            if not np.isfinite(c):
                vals[0] = 1e30
                continue
            vals[0] += c / len(self.points)
            jac[0] = jac[0] + Phi.T @ self.engine.gradient(fw, G / len(self.points))
            for lim in self.limits:
                ks, GX = _ks(fw["X"], lim)
                vals.append(ks)
                jac.append(Phi.T @ self.engine.gradient(fw, np.zeros_like(G), GX))
        out = (np.array(vals), np.vstack(jac))
        if len(self._memo) > 8:
            self._memo.clear()
        self._memo[key] = out
        return out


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
    """State limits from the model's declared ``limit`` (``|x| <= limit``) overridden by ``given``."""
    out: dict[str, tuple[float, float]] = {}
    for s in model.states:
        if s.limit is not None:
            out[s.name] = (-float(s.limit), float(s.limit))
    out.update(given)
    return [StateLimit(n, model.state_names.index(n), lo, hi) for n, (lo, hi) in out.items()]
