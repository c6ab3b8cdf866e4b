"""Fisher information of an experiment and its exact gradient with respect to the input samples.

The information is the one :func:`idkit.identification.estimator.identify` uses for
its Gauss-Newton covariance: the noise-weighted output sensitivities to the
decision vector of :class:`~idkit.identification.problem.ExperimentProblem`
(the free parameters on their declared scale, then the fitted initial-state
entries), ``F = sum_k sum_i (dy_ik/dtheta)(dy_ik/dtheta)^T / sigma_i^2`` over every
sample ``k`` and measured output ``i``.  The state is advanced by the
identification's own RK4 step (:attr:`idkit.identification.openloop.OpenLoop.step`,
the inputs between samples reconstructed by
:func:`idkit.identification.inputs.stage_values`) augmented with the forward
sensitivities ``S = dx/dtheta``.

The gradient of a scalar function of ``F`` and of the simulated states with
respect to the input samples is computed by reverse-mode AD through the same
chain: the chain is cut into compiled blocks of ``B`` samples (CasADi
``mapaccum``, C code cached by :mod:`idkit.simulation.compile`); the forward
pass stores each block's entry state, the reverse pass runs the blocks'
compiled adjoints from the last to the first.  The generated code depends on
the model, the substeps and the decision-vector layout only, never on the
record's length or values.
"""
from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from idkit.identification.inputs import stage_values
from idkit.identification.openloop import OpenLoop
from idkit.model import Model
from idkit.simulation.compile import compiled

__all__ = ["FisherEngine", "scaled_parameter_map"]

_B = 256  # samples per compiled block


def scaled_parameter_map(model: Model, free: Sequence[str], th: ca.SX, aux: ca.SX) -> ca.SX:
    """Full parameter vector as an expression of the scaled free parameters ``th`` and the values ``aux``.

    The scaling is the identification's (``log`` -> ``10**s``, ``lin`` -> ``s * typical``);
    parameters that are not free read their value from ``aux`` (table order).

    Parameters
    ----------
    model : Model
        Plant.
    free : sequence of str
        Free parameters (their order in ``th``).
    th, aux : casadi.SX
        Scaled free parameters; every parameter's value (table order).
    """
    pe = []
    for i, par in enumerate(model.parameters):
        if par.name in free:
            s = th[list(free).index(par.name)]
            pe.append(10.0**s if par.scale == "log" else s * par.typical)
        else:
            pe.append(aux[i])
    return ca.vertcat(*pe) if pe else ca.SX(0, 1)


class FisherEngine:
    """Information matrix ``F(u; p)`` of one experiment on a fixed time grid, and its adjoint.

    Parameters
    ----------
    model : Model
        Plant with one input.
    time : ndarray (N,)
        Uniform sample times of the experiment.
    hold : str
        Input reconstruction the identification will use (``foh`` or ``bandlimited``).
    substeps : int
        RK4 steps per sample (the identification's choice for this record).
    free : sequence of str
        Free parameters (table order).
    x0_free : ndarray of bool (nx,)
        Initial-state entries the identification fits (nuisance parameters).
    outputs : sequence of str
        Measured outputs.
    sigma : ndarray
        Noise standard deviation of each measured output.
    compile : bool, optional
        Compile the blocks (default: when a C compiler is present).
    """

    def __init__(self, model: Model, time: np.ndarray, hold: str, substeps: int, free: Sequence[str],
                 x0_free: np.ndarray, outputs: Sequence[str], sigma: np.ndarray, compile: bool | None = None) -> None:
        self.model = model.without_delays()
        self.time = np.asarray(time, float)
        self.hold, self.substeps = hold, int(substeps)
        self.free = list(free)
        self.x0_free = np.asarray(x0_free, bool)
        self.outputs = list(outputs)
        self.weights = 1.0 / np.asarray(sigma, float)
        self.n = self.time.size
        self.nth = len(self.free) + int(self.x0_free.sum())
        self._ol = OpenLoop(self.model, self.time, np.zeros((self.n, 1)), hold, self.substeps)
        self._fns = self._build(compile)

    # -- construction ------------------------------------------------------------------------------
    def _symbols(self) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        m = self.model
        th = ca.SX.sym("theta", self.nth)
        aux = ca.SX.sym("aux", m.np + m.nx)
        p = scaled_parameter_map(m, self.free, th, aux)
        xe, j = [], len(self.free)
        for i in range(m.nx):
            if self.x0_free[i]:
                xe.append(th[j])
                j += 1
            else:
                xe.append(aux[m.np + i])
        return th, aux, p, ca.vertcat(*xe)

    def _build(self, compile: bool | None) -> dict[str, ca.Function]:
        m, nth = self.model, self.nth
        th, aux, p, x0e = self._symbols()
        oi = [m.output_names.index(n) for n in self.outputs]
        nin = self._ol._stage.shape[0]
        x = ca.SX.sym("x", m.nx)
        S = ca.SX.sym("S", m.nx, nth)
        w = ca.SX.sym("w", nin)
        xn = self._ol.step(x, w, p)
        Sn = ca.mtimes(ca.jacobian(xn, x), S) + ca.jacobian(xn, th)
        xa = ca.vertcat(x, ca.vec(S))
        aug = ca.Function("ed_aug", [xa, w, th, aux], [ca.vertcat(xn, ca.vec(Sn))], {"cse": True})
        tt, uu, wt, mk = ca.SX.sym("t"), ca.SX.sym("u", m.nu), ca.SX.sym("wt", len(oi)), ca.SX.sym("mask")
        y = m.h(tt, x, uu, p)
        dy = ca.mtimes(ca.jacobian(y, x), S) + ca.jacobian(y, th)  # (ny, nth)
        D = ca.vertcat(*[wt[k] * dy[i, :] for k, i in enumerate(oi)])  # (no, nth), weighted
        finfo = ca.Function("ed_info", [tt, xa, uu, th, aux, wt, mk], [mk * ca.vec(ca.mtimes(D.T, D))], {"cse": True})
        B = _B
        XA, W = ca.MX.sym("xa", m.nx * (1 + nth)), ca.MX.sym("w", nin, B)
        T, U, MK = ca.MX.sym("t", 1, B), ca.MX.sym("u", m.nu, B), ca.MX.sym("mask", 1, B)
        TH, AX, WT = ca.MX.sym("theta", nth), ca.MX.sym("aux", m.np + m.nx), ca.MX.sym("wt", len(oi))
        Xa = aug.mapaccum("ed_aug_blk", B)(XA, W, ca.repmat(TH, 1, B), ca.repmat(AX, 1, B))
        Fk = finfo.map(B)(T, Xa, U, ca.repmat(TH, 1, B), ca.repmat(AX, 1, B), ca.repmat(WT, 1, B), MK)
        Fb = ca.reshape(ca.sum2(Fk), nth, nth) if nth else ca.MX(0, 0)
        blk = ca.Function("ed_fisher_blk", [XA, W, T, U, MK, TH, AX, WT], [Xa[:, B - 1], Xa[:m.nx, :], Fb])
        rev = blk.reverse(1)
        xa0 = ca.vertcat(x0e, ca.vec(ca.jacobian(x0e, th)))
        t0, u0 = ca.SX.sym("t0"), ca.SX.sym("u0", m.nu)
        init = ca.Function("ed_fisher0", [th, aux, t0, u0, wt], [xa0, ca.reshape(finfo(t0, xa0, u0, th, aux, wt, 1.0), nth, nth)])
        X = ca.MX.sym("x", m.nx)
        pf = ca.Function("ed_p", [th, aux], [p])
        Xs = self._ol.step.mapaccum("ed_state_acc", B)(X, W, ca.repmat(pf(TH, AX), 1, B))
        sblk = ca.Function("ed_state_blk", [X, W, TH, AX], [Xs[:, B - 1], Xs])
        fns = {"blk": blk, "rev": rev, "init": init, "init_rev": init.reverse(1), "srev": sblk.reverse(1)}
        if compile is not False:
            for k in ("blk", "rev", "srev"):
                fns[k], _ = compiled(fns[k])
        return fns

    # -- evaluation --------------------------------------------------------------------------------
    def _stages(self, u: np.ndarray) -> np.ndarray:
        """Stage columns ``(nin, K*B)`` of the input samples ``u`` (N,), padded with zero-length steps."""
        L = 2 * self.substeps
        v, dv = stage_values(self.time, u[:, None], self.hold, L)
        st = self._ol._stage.copy()
        st[2:2 + (L + 1)] = v[:, :, 0].T
        st[2 + (L + 1):] = dv[:, :, 0].T
        return st

    def _blocks(self, st: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        n1 = self.n - 1
        K = int(np.ceil(n1 / _B))
        pad = K * _B - n1
        last = st[:, -1:].copy()
        last[1] = 0.0
        stp = np.hstack([st, np.repeat(last, pad, axis=1)])
        tt = np.concatenate([self.time[1:], np.repeat(self.time[-1:], pad)])[None, :]
        uu = np.concatenate([u[1:], np.repeat(u[-1:], pad)])[None, :]
        mk = np.concatenate([np.ones(n1), np.zeros(pad)])[None, :]
        s = slice
        return [(stp[:, s(k * _B, (k + 1) * _B)], tt[:, s(k * _B, (k + 1) * _B)], uu[:, s(k * _B, (k + 1) * _B)],
                 mk[:, s(k * _B, (k + 1) * _B)]) for k in range(K)]

    def forward(self, u: np.ndarray, p: np.ndarray, x0: np.ndarray) -> dict[str, object]:
        """Information and states for input samples ``u`` at parameters ``p`` from ``x0``.

        Parameters
        ----------
        u : ndarray (N,)
            Input samples.
        p : ndarray
            Full parameter vector (physical units).
        x0 : ndarray
            Initial state.

        Returns
        -------
        dict
            ``F`` (nth, nth) information in scaled units, ``X`` (N, nx) states, and
            the stored pass (for :meth:`gradient`).
        """
        m = self.model
        u = np.asarray(u, float).ravel()
        th = np.array([m.parameters[n].to_scaled(float(p[m.parameters.index(n)])) for n in self.free]
                      + list(np.asarray(x0, float)[self.x0_free]))
        aux = np.concatenate([np.asarray(p, float), np.asarray(x0, float)])
        xa, F = self._fns["init"](th, aux, self.time[0], u[:1], self.weights)
        F = np.array(F)
        blocks = self._blocks(self._stages(u), u)
        entries, outs, Xs = [], [], [np.asarray(x0, float)[:, None]]
        for W, T, U, MK in blocks:
            entries.append(xa)
            xa, X, Fb = self._fns["blk"](xa, W, T, U, MK, th, aux, self.weights)
            outs.append((xa, X, Fb))
            Xs.append(np.array(X))
            F = F + np.array(Fb)
        X = np.hstack(Xs)[:, :self.n].T
        return {"F": 0.5 * (F + F.T), "X": X, "u": u, "th": th, "aux": aux, "entries": entries, "outs": outs, "blocks": blocks}

    def gradient(self, fw: dict[str, object], G: np.ndarray, GX: np.ndarray | None = None) -> np.ndarray:
        """Gradient with respect to the input samples of ``sum(G * F) + sum(GX * X)``.

        Parameters
        ----------
        fw : dict
            A :meth:`forward` pass.
        G : ndarray (nth, nth)
            Adjoint seed of the information matrix.
        GX : ndarray (N, nx), optional
            Adjoint seed of the states.

        Returns
        -------
        ndarray (N,)
        """
        m, L = self.model, 2 * self.substeps
        th, aux = fw["th"], fw["aux"]
        n1 = self.n - 1
        GXp = np.zeros((len(fw["blocks"]) * _B + 1, m.nx))
        if GX is not None:
            GXp[:self.n] = GX
        Gs = np.asarray(G, float)
        adj_xa = np.zeros(m.nx * (1 + self.nth))
        adj_st = np.zeros((self._ol._stage.shape[0], len(fw["blocks"]) * _B))
        adj_u = np.zeros(len(fw["blocks"]) * _B + 1)
        for k in range(len(fw["blocks"]) - 1, -1, -1):
            W, T, U, MK = fw["blocks"][k]
            xin = fw["entries"][k]
            gx = GXp[1 + k * _B:1 + (k + 1) * _B].T
            res = self._fns["rev"](xin, W, T, U, MK, th, aux, self.weights, *fw["outs"][k], adj_xa, gx, Gs)
            adj_xa = np.array(res[0]).ravel()
            adj_st[:, k * _B:(k + 1) * _B] = np.array(res[1])
            adj_u[1 + k * _B:1 + (k + 1) * _B] = np.array(res[3]).ravel()
        r0 = self._fns["init_rev"](th, aux, self.time[0], fw["u"][:1], self.weights,
                                   *self._fns["init"](th, aux, self.time[0], fw["u"][:1], self.weights), adj_xa, Gs)
        adj_u[0] += float(np.array(r0[3]).ravel()[0])
        gv = adj_st[2:2 + (L + 1), :n1].T  # (N-1, L+1)
        gd = adj_st[2 + (L + 1):, :n1].T
        return adj_u[:self.n] + self._stage_adjoint(gv, gd)

    def state_gradient(self, fw: dict[str, object], GX: np.ndarray) -> np.ndarray:
        """Gradient with respect to the input samples of ``sum(GX * X)`` (states only: a cheaper adjoint).

        Parameters
        ----------
        fw : dict
            A :meth:`forward` pass.
        GX : ndarray (N, nx)
            Adjoint seed of the states.

        Returns
        -------
        ndarray (N,)
        """
        m, L, nx = self.model, 2 * self.substeps, self.model.nx
        th, aux = fw["th"], fw["aux"]
        nb = len(fw["blocks"])
        GXp = np.zeros((nb * _B + 1, nx))
        GXp[:self.n] = GX
        adj_x = np.zeros(nx)
        adj_st = np.zeros((self._ol._stage.shape[0], nb * _B))
        for k in range(nb - 1, -1, -1):
            W = fw["blocks"][k][0]
            xin = np.array(fw["entries"][k]).ravel()[:nx]
            xend, Xb, _ = fw["outs"][k]
            res = self._fns["srev"](xin, W, th, aux, np.array(xend).ravel()[:nx], Xb, adj_x,
                                    GXp[1 + k * _B:1 + (k + 1) * _B].T)
            adj_x = np.array(res[0]).ravel()
            adj_st[:, k * _B:(k + 1) * _B] = np.array(res[1])
        n1 = self.n - 1
        return self._stage_adjoint(adj_st[2:2 + (L + 1), :n1].T, adj_st[2 + (L + 1):, :n1].T)

    def _stage_adjoint(self, gv: np.ndarray, gd: np.ndarray) -> np.ndarray:
        """Transpose of the linear map ``u -> stage values`` applied to ``(gv, gd)``.

        :func:`~idkit.identification.inputs.stage_values` is linear in the samples; its
        transpose follows the structure of the hold (``foh``: each stage value reads two
        neighbouring samples; ``bandlimited``: the periodic interpolation read backwards
        by FFT, :func:`_bl_transpose`).
        """
        L = 2 * self.substeps
        n = self.n
        if self.hold == "foh":
            s = np.arange(L + 1) / L
            h = np.diff(self.time)
            a = gv @ (1.0 - s) - gd.sum(axis=1) / h
            b = gv @ s + gd.sum(axis=1) / h
            out = np.zeros(n)
            out[:-1] += a
            out[1:] += b
            return out
        if self.hold == "bandlimited":
            return self._bandlimited_adjoint(gv, gd)
        raise ValueError(f"hold {self.hold!r} is not used by experiment design")

    def _bandlimited_adjoint(self, gv: np.ndarray, gd: np.ndarray) -> np.ndarray:
        # stage_values(bandlimited) = fine grid of the periodic interpolant at t_k + j dt / L, j = 0..L
        # (index k L + j); the adjoint scatters the seeds onto that grid and applies the transposed interpolation
        L, n = 2 * self.substeps, self.n
        dt = float((self.time[-1] - self.time[0]) / (n - 1))
        M = n * L
        idx = (np.arange(n - 1)[:, None] * L + np.arange(L + 1)[None, :]).ravel()
        fv = np.zeros(M)
        fd = np.zeros(M)
        np.add.at(fv, idx, gv.ravel())
        np.add.at(fd, idx, gd.ravel() / dt)
        # forward: u -> X = rfft(u) -> Y (zero-padded, Nyquist halved, * L) -> v = irfft(Y, M), dv = irfft(Y w, M)
        # transpose by the unit-vector identity on a real-linear map: compute through explicit linear operators
        return _bl_transpose(fv, fd, n, L)


def _bl_transpose(fv: np.ndarray, fd: np.ndarray, n: int, L: int) -> np.ndarray:
    """Transpose of ``u (n,) -> (v, dv) (n L,)`` of :func:`idkit.identification.inputs.bandlimited_fine`.

    ``v_m = sum_k c_k Re(X_k e^{2 pi i k m / M}) / n`` with ``X = rfft(u)``; so
    ``v = Re(E C D u)`` for the DFT ``D``; the transpose is evaluated with FFTs:
    ``u_j = sum_m v*_m Re(sum_k c_k e^{2 pi i k (m/L - j)/n}) / n``.
    """
    M = n * L
    K = n // 2 + 1
    k = np.arange(K)
    c = np.full(K, 2.0)
    c[0] = 1.0
    if n % 2 == 0:
        c[-1] = 1.0
    # q_k = sum_m g_m e^{2 pi i k m / M} for the value seeds, and with the factor (2 pi i k / n) for the derivative
    qv = np.conj(np.fft.fft(fv))[:K]
    qd = np.conj(np.fft.fft(fd))[:K]
    a = c * (qv + qd * (2j * np.pi * k / n)) / n
    # u_j = Re(sum_k a_k e^{-2 pi i k j / n})
    full = np.zeros(n, dtype=complex)
    full[:K] = a
    return np.real(np.fft.fft(full))
