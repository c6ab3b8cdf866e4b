"""Simulation-error least-squares problems: one log, and several logs with shared parameters.

Decision vector of one log (:class:`ExperimentProblem`): the free parameters
on their declared scale (``log`` -> ``log10 p``, ``lin`` -> ``p / |nominal|``),
then the *fitted* entries of the log's initial state (SI units).  Several
logs (:class:`StackedProblem`) share the parameter block and each brings its
own initial-state block: ``[params, x0 of log 1, x0 of log 2, ...]``; the
residual is the concatenation of the logs' residuals and the Jacobian is
block-structured.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.identification.initial import InitialState, initial_bounds
from idkit.identification.openloop import OpenLoop
from idkit.model import Model

__all__ = ["ExperimentProblem", "StackedProblem", "parameter_bounds"]


def parameter_bounds(model: Model, free: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Declared bounds of the free parameters mapped to their scaled variables."""
    lb, ub = [], []
    for n in free:
        par = model.parameters[n]
        if par.scale == "log":
            lb.append(math.log10(par.lower) if par.lower > 0 else -math.inf)
            ub.append(math.log10(par.upper) if math.isfinite(par.upper) else math.inf)
        else:
            lb.append(par.lower / par.typical)
            ub.append(par.upper / par.typical)
    return np.array(lb, dtype=float), np.array(ub, dtype=float)


class ExperimentProblem:
    """Weighted residual and Jacobian of one log as functions of its decision vector.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log (:func:`idkit.identification.estimator.make_dataset`).
    free : sequence of str
        Free parameters (in table order).
    fixed : mapping
        Values of the parameters that are not free.
    substeps : int
        RK4 steps per sample.
    init : InitialState
        Start/held initial state and which entries are fitted.
    weights : ndarray
        ``1/sigma`` per measured output.
    horizon : int, optional
        Use only the first ``horizon`` samples.
    compile : bool, optional
        Compile the simulation (default: when a C compiler is present).
    """

    def __init__(self, model: Model, data, free: Sequence[str], fixed: Mapping[str, float], substeps: int,
                 init: InitialState, weights: np.ndarray, horizon: int | None = None,
                 compile: bool | None = None) -> None:
        self.model = model
        self.data = data
        self.table = model.parameters
        self.free = list(free)
        self.init = init
        self.x0_free = np.asarray(init.free, dtype=bool)
        self.ol = OpenLoop(model, data.time, data.inputs, data.hold, substeps, horizon=horizon)
        self.out_names = [n for n in model.output_names if n in data.outputs]
        self.out_idx = [model.output_names.index(n) for n in self.out_names]
        N = self.ol.n
        self.Ymeas = np.column_stack([data.outputs[n][:N] for n in self.out_names])  # (N, no), nan = missing
        self.valid = np.isfinite(self.Ymeas)  # missing samples are masked out of the cost
        self._Yfill = np.where(self.valid, self.Ymeas, 0.0)
        self._mask = self.valid.T.astype(float)  # (no, N)
        self.m_valid = int(self.valid.sum())
        self.weights = np.asarray(weights, dtype=float)
        self.pbase = self.table.vector(fixed)
        nf, nx, npar = len(self.free), model.nx, len(self.table)
        k = int(self.x0_free.sum())
        th = ca.SX.sym("theta", nf + k)
        aux = ca.SX.sym("aux", npar + nx)  # fixed parameter values, held initial state
        pe = []
        for i, par in enumerate(self.table):
            if par.name in self.free:
                s = th[self.free.index(par.name)]
                pe.append(10.0**s if par.scale == "log" else s * par.typical)
            else:
                pe.append(aux[i])
        pvec = ca.vertcat(*pe) if pe else ca.SX(0, 1)
        xe, j = [], nf
        for i in range(nx):
            if self.x0_free[i]:
                xe.append(th[j])
                j += 1
            else:
                xe.append(aux[npar + i])
        x0e = ca.vertcat(*xe)
        self.aux = np.concatenate([self.pbase, np.asarray(init.value, dtype=float)])
        self._fast = self.ol.compiled_sensitivities(th, aux, pvec, x0e, compile=compile)
        self.compile_info = self._fast.info
        self.n_theta = nf + k
        self.m = N * len(self.out_idx)
        plb, pub = parameter_bounds(model, self.free)
        self.lb = np.concatenate([plb, np.full(k, -math.inf)])
        self.ub = np.concatenate([pub, np.full(k, math.inf)])

    @property
    def sample_weights(self) -> np.ndarray:
        """``(no, N)`` weight of every residual entry: ``1/sigma`` of its output, 0 for a missing sample."""
        return self.weights[:, None] * self._mask

    def output_rms(self, block: np.ndarray) -> np.ndarray:
        """Per output, the RMS of the unweighted residual over the samples present (``block``: ``(no, N)`` weighted)."""
        E = block / self.weights[:, None]
        n = np.maximum(self.valid.sum(axis=0), 1)
        return np.sqrt(np.sum(np.where(self.valid.T, E, 0.0) ** 2, axis=1) / n)

    @property
    def n_x0(self) -> int:
        """Number of fitted initial-state entries."""
        return int(self.x0_free.sum())

    def set_x0_bounds(self, p: np.ndarray) -> None:
        """Bound the fitted initial-state entries by the model's declaration at parameters ``p``."""
        lo, hi = initial_bounds(self.model, p)
        nf = len(self.free)
        self.lb[nf:] = lo[self.x0_free]
        self.ub[nf:] = hi[self.x0_free]

    def theta0(self, start: Mapping[str, float]) -> np.ndarray:
        """Start decision vector (parameters from ``start`` or their base values)."""
        v = [self.table[n].to_scaled(start.get(n, self.pbase[self.table.index(n)])) for n in self.free]
        v += list(np.asarray(self.init.value, dtype=float)[self.x0_free])
        return np.clip(np.array(v, dtype=float), self.lb, self.ub)

    def params(self, theta: np.ndarray) -> np.ndarray:
        """Full parameter vector at ``theta``."""
        p = self.pbase.copy()
        for i, n in enumerate(self.free):
            p[self.table.index(n)] = self.table[n].from_scaled(theta[i])
        return p

    def x0(self, theta: np.ndarray) -> np.ndarray:
        """Initial state at ``theta``."""
        x = np.asarray(self.init.value, dtype=float).copy()
        x[self.x0_free] = theta[len(self.free):]
        return x

    def eval(self, theta: np.ndarray, with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Weighted residual (output-major, length no*N) and, optionally, its Jacobian."""
        no, N, nth = len(self.out_idx), self.ol.n, self.n_theta
        W = self.sample_weights
        if not with_jac:
            Y = self._fast.outputs(theta, self.aux)[self.out_idx]
            return ((self._Yfill.T - Y) * W).ravel(), None
        Y, dY = self._fast.sensitivities(theta, self.aux)
        Y = Y[self.out_idx]
        ny = self.model.ny
        dY = np.array(dY).reshape(nth, ny, N)[:, self.out_idx, :]  # (nth, no, N)
        r = ((self._Yfill.T - Y) * W).ravel()
        J = -(dY * W[None]).reshape(nth, no * N).T
        return r, J

    def simulate(self, theta: np.ndarray) -> np.ndarray:
        """Simulated measured outputs ``(N, no)`` at ``theta`` (unweighted)."""
        return np.asarray(self._fast.outputs(theta, self.aux)[self.out_idx]).T


class StackedProblem:
    """Several logs fitted together: shared parameters, one initial-state block per log.

    Parameters
    ----------
    parts : sequence of ExperimentProblem
        One per log, all with the same free parameters.
    """

    def __init__(self, parts: Sequence[ExperimentProblem]) -> None:
        self.parts = list(parts)
        p0 = self.parts[0]
        self.free = list(p0.free)
        self.nf = len(self.free)
        self.offsets = []
        off = self.nf
        for q in self.parts:
            self.offsets.append(off)
            off += q.n_x0
        self.n_theta = off
        self.m = sum(q.m for q in self.parts)
        self.m_valid = sum(q.m_valid for q in self.parts)
        self.lb = np.concatenate([p0.lb[:self.nf]] + [q.lb[self.nf:] for q in self.parts])
        self.ub = np.concatenate([p0.ub[:self.nf]] + [q.ub[self.nf:] for q in self.parts])

    def split(self, theta: np.ndarray) -> list[np.ndarray]:
        """Each log's own decision vector."""
        th = np.asarray(theta, dtype=float)
        return [np.concatenate([th[:self.nf], th[o:o + q.n_x0]]) for q, o in zip(self.parts, self.offsets)]

    def set_x0_bounds(self, p: np.ndarray) -> None:
        """Re-evaluate the declared initial-state bounds at parameters ``p``."""
        for q, o in zip(self.parts, self.offsets):
            q.set_x0_bounds(p)
            self.lb[o:o + q.n_x0] = q.lb[self.nf:]
            self.ub[o:o + q.n_x0] = q.ub[self.nf:]

    def theta0(self, start: Mapping[str, float]) -> np.ndarray:
        """Start decision vector."""
        ths = [q.theta0(start) for q in self.parts]
        return np.concatenate([ths[0][:self.nf]] + [t[self.nf:] for t in ths])

    def params(self, theta: np.ndarray) -> np.ndarray:
        """Full parameter vector."""
        return self.parts[0].params(theta)

    def x0s(self, theta: np.ndarray) -> list[np.ndarray]:
        """Initial state of each log."""
        return [q.x0(t) for q, t in zip(self.parts, self.split(theta))]

    def eval(self, theta: np.ndarray, with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Concatenated weighted residual and block Jacobian."""
        rs, Js = [], []
        for q, t in zip(self.parts, self.split(theta)):
            r, J = q.eval(t, with_jac)
            rs.append(r)
            Js.append(J)
        r = np.concatenate(rs)
        if not with_jac:
            return r, None
        J = np.zeros((r.size, self.n_theta))
        row = 0
        for q, o, Ji in zip(self.parts, self.offsets, Js):
            J[row:row + q.m, :self.nf] = Ji[:, :self.nf]
            J[row:row + q.m, o:o + q.n_x0] = Ji[:, self.nf:]
            row += q.m
        return r, J

    def residual_blocks(self, r: np.ndarray) -> list[np.ndarray]:
        """Split a stacked residual into ``(no_i, N_i)`` arrays, one per log."""
        out, row = [], 0
        for q in self.parts:
            out.append(r[row:row + q.m].reshape(len(q.out_idx), q.ol.n))
            row += q.m
        return out
