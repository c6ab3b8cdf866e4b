"""Open-loop simulation of a :class:`~idkit.model.Model` driven by a sampled input.

The input between samples is reconstructed by :mod:`idkit.identification.inputs` (zero-order
hold, first-order hold or band-limited) together with its exact derivative,
which rate-driven plants (Bouc-Wen driven by ``du/dt``) read as ``ud``.  The
state is advanced by fixed-step RK4 built in CasADi from ``Model.f`` with
``substeps`` RK4 steps per sample interval, and the steps are chained with
``mapaccum`` so that the whole simulation is one differentiable CasADi
function of the initial state and the parameters (sensitivities by AD).

Delayed arguments of the model are replaced by their current values
(``Model.without_delays``); input delays are not modelled here.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from idkit.simulation.compile import compiled
from idkit.errors import DataError, ModelError
from idkit.identification.inputs import HOLDS, stage_values
from idkit.model import Model

__all__ = ["OpenLoop", "CompiledSensitivities", "simulate", "choose_substeps"]


def _chain(step: ca.Function, x0: ca.MX, W: ca.DM | ca.MX, params: list[ca.MX]) -> ca.MX:
    """States after each of the ``n = W.shape[1]`` applications of ``step(x, w, *params)``.

    A flat ``mapaccum`` over ``n`` samples costs CasADi about 0.7 s to build
    for ``n = 1e4``; two nested levels of about ``sqrt(n)`` each build in
    milliseconds.  The last block is padded with copies of the last stage
    column with a zero step length (``w[1] = h = 0`` leaves the state
    unchanged) and the padding is dropped.
    """
    n = int(W.shape[1])
    B = max(1, int(np.ceil(np.sqrt(n))))
    K = int(np.ceil(n / B))
    pad = K * B - n
    if pad:
        last = W[:, n - 1]
        padcol = ca.vertcat(last[0], ca.DM(0.0) if isinstance(W, ca.DM) else ca.MX(0.0), last[2:])
        W = ca.horzcat(W, ca.repmat(padcol, 1, pad))
    nx = int(x0.shape[0])
    xs = ca.MX.sym("x", nx)
    Ws = ca.MX.sym("w", int(W.shape[0]), B)
    ps = [ca.MX.sym(f"p{i}", int(q.shape[0])) for i, q in enumerate(params)]
    inner = step.mapaccum(f"{step.name()}_blk", B)
    Xb = inner(xs, Ws, *[ca.repmat(q, 1, B) for q in ps])
    blk = ca.Function(f"{step.name()}_block", [xs, Ws, *ps], [Xb[:, B - 1], Xb])
    outer = blk.mapaccum(f"{step.name()}_chain", K, [0], [0])
    _, X = outer(x0, W, *[ca.repmat(q, 1, K) for q in params])
    return X[:, :n]


_BLOCK = 256  # samples per compiled block (the generated code does not depend on the log's length)


class CompiledSensitivities:
    """Simulation and forward sensitivities of one :class:`OpenLoop`, compiled to C once.

    Built by :meth:`OpenLoop.compiled_sensitivities`.  The compiled unit is a
    *block* of ``64`` RK4 sample steps (``mapaccum`` of the augmented step);
    Python chains the blocks, feeding each block's last state to the next
    (40 calls for 10^4 samples).  The log's data (stage values, times,
    inputs) and an auxiliary vector (e.g. the fixed parameter values) are
    arguments, so the generated C depends only on the model, the substep
    count and the structure of the decision vector: one cached library
    (:mod:`idkit.simulation.compile`) serves every log, horizon and fixed value.

    Attributes
    ----------
    info : dict
        ``compiled`` (bool), ``compile_s`` (seconds spent generating and
        compiling; about 0 on a cache hit), ``cache_hit``.
    """

    def __init__(self, fns: dict[str, ca.Function], stage: np.ndarray, time: np.ndarray, inputs: np.ndarray,
                 info: dict) -> None:
        self._f = fns
        n = time.size
        K = int(np.ceil((n - 1) / _BLOCK))
        pad = K * _BLOCK - (n - 1)
        st = np.asarray(stage, float)
        if pad:
            last = st[:, -1:].copy()
            last[1] = 0.0  # zero step length: the padded steps leave the state unchanged
            st = np.hstack([st, np.repeat(last, pad, axis=1)])
        tt = np.concatenate([time[1:], np.repeat(time[-1:], pad)])[None, :]
        uu = np.vstack([inputs[1:], np.repeat(inputs[-1:], pad, axis=0)]).T if inputs.shape[1] else np.zeros((0, K * _BLOCK))
        self._blocks = [(ca.DM(st[:, k * _BLOCK:(k + 1) * _BLOCK]), ca.DM(tt[:, k * _BLOCK:(k + 1) * _BLOCK]),
                         ca.DM(uu[:, k * _BLOCK:(k + 1) * _BLOCK])) for k in range(K)]
        self._t0 = float(time[0])
        self._u0 = ca.DM(inputs[0]) if inputs.shape[1] else ca.DM(0, 1)
        self._n = n
        self.info = info

    def sensitivities(self, theta: np.ndarray, aux: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Y (ny, N), dY (ny * ntheta, N))`` at ``theta`` (layout of :meth:`OpenLoop.sensitivities`)."""
        th, ax = ca.DM(np.asarray(theta, float)), ca.DM(np.asarray(aux, float))
        xa, y0, dy0 = self._f["sens0"](th, ax, self._t0, self._u0)
        Ys, dYs = [y0], [dy0]
        blk = self._f["sens_blk"]
        for W, T, U in self._blocks:
            xa, Y, dY = blk(xa, W, T, U, th, ax)
            Ys.append(Y.full())
            dYs.append(dY.full())
        return np.hstack([np.asarray(y0)] + Ys[1:])[:, :self._n], np.hstack([np.asarray(dy0)] + dYs[1:])[:, :self._n]

    def outputs(self, theta: np.ndarray, aux: np.ndarray) -> np.ndarray:
        """Simulated outputs ``Y (ny, N)`` at ``theta`` (no sensitivities)."""
        th, ax = ca.DM(np.asarray(theta, float)), ca.DM(np.asarray(aux, float))
        x, y0 = self._f["sim0"](th, ax, self._t0, self._u0)
        Ys = [y0]
        blk = self._f["sim_blk"]
        for W, T, U in self._blocks:
            x, Y = blk(x, W, T, U, th, ax)
            Ys.append(Y.full())
        return np.hstack([np.asarray(y0)] + Ys[1:])[:, :self._n]


#: Most RK4 steps of one simulation of a log (samples x substeps): above it a fit is refused, not started.
MAX_OPENLOOP_STEPS = 10**7  # 2000 substeps on the 10,000-sample piezo log (2e7) fitted for 6 min 21 s


def _check_size(m: Model, n: int, substeps: int) -> None:
    """Refuse an integrator that the memory budget or the step cap cannot hold, before it is built (issue 21).

    The input stages (``2 * substeps + 1`` per interval, values and rates, and their stacked table) and the
    RK4 step unrolled ``substeps`` times in CasADi (four evaluations of ``f`` each, about 64 bytes a node).
    """
    from idkit.errors import BudgetError
    from idkit.simulation.budget import default_budget, format_bytes

    steps = (n - 1) * substeps
    stages = 3 * 8 * (n - 1) * (2 * substeps + 1) * max(m.nu, 1)
    try:
        nodes = int(m.f.n_nodes())
    except (AttributeError, RuntimeError):
        nodes = 1000
    graph = 4 * substeps * max(nodes, 1) * 64
    need, limit = stages + graph, default_budget()
    if steps > MAX_OPENLOOP_STEPS or need > limit:
        raise BudgetError(f"--substeps {substeps}: simulating {n} samples takes {steps:.3g} RK4 steps (at most "
                          f"{MAX_OPENLOOP_STEPS:.0e} a simulation) and about {format_bytes(need)} (input stages "
                          f"{format_bytes(stages)}, the unrolled step {format_bytes(graph)}; memory budget "
                          f"{format_bytes(limit)}); give fewer substeps (by default they are chosen by the "
                          "integration check)")


@dataclass
class OpenLoop:
    """Open-loop simulator of ``model`` over the sample times of one log.

    Parameters
    ----------
    model : Model
        Plant (delays are dropped with ``without_delays``).
    time : ndarray, shape (N,)
        Sample times.
    inputs : ndarray, shape (N, nu)
        Input samples, in the order of ``model.inputs``.
    hold : {"zoh", "foh", "bandlimited"}
        Reconstruction between samples.
    substeps : int
        RK4 steps per sample interval.
    horizon : int, optional
        Simulate only the first ``horizon`` samples (the reconstruction is
        still computed from the whole log, which matters for ``bandlimited``).

    Attributes
    ----------
    sim : casadi.Function
        ``sim(x0, p) -> Y`` with ``Y`` of shape ``(ny, N)``: the outputs at the
        sample times (``Y[:, 0] = h(t_0, x0, u_0, p)``); symbolic-friendly (call
        it with MX to get sensitivities).
    sim_states : casadi.Function
        ``sim_states(x0, p) -> X`` with ``X`` of shape ``(nx, N)``.
    """

    model: Model
    time: np.ndarray
    inputs: np.ndarray
    hold: str = "foh"
    substeps: int = 1
    horizon: int | None = None

    def __post_init__(self) -> None:
        if self.hold not in HOLDS:
            raise DataError(f"unknown hold {self.hold!r} (choose from {', '.join(HOLDS)})")
        if int(self.substeps) < 1:
            raise ModelError("substeps must be >= 1")
        self.substeps = int(self.substeps)
        m = self.model.without_delays()
        self._m = m
        t = np.asarray(self.time, dtype=float)
        u = np.asarray(self.inputs, dtype=float).reshape(t.size, m.nu)
        _check_size(m, t.size, self.substeps)  # the input stages are built on the whole log, also with a horizon
        L = 2 * self.substeps
        v, dv = stage_values(t, u, self.hold, L) if m.nu else (np.zeros((t.size - 1, L + 1, 0)),) * 2
        if self.horizon is not None and 2 <= self.horizon < t.size:
            t, u = t[:self.horizon], u[:self.horizon]
            v, dv = v[:self.horizon - 1], dv[:self.horizon - 1]
        self.time, self.inputs = t, u
        N, nu, nx = t.size, m.nu, m.nx
        # per-interval input column: [t_k, h_k, v(L+1, nu) flattened, dv flattened]
        cols = [t[:-1, None], np.diff(t)[:, None], v.reshape(N - 1, -1), dv.reshape(N - 1, -1)]
        self._stage = np.hstack(cols).T  # (nin, N-1)
        nin = self._stage.shape[0]
        f = m.f
        x = ca.SX.sym("x", nx)
        p = ca.SX.sym("p", m.np)
        w = ca.SX.sym("w", nin)
        tk, hk = w[0], w[1]
        V = ca.reshape(w[2:2 + (L + 1) * nu], nu, L + 1) if nu else ca.SX(0, L + 1)
        DV = ca.reshape(w[2 + (L + 1) * nu:], nu, L + 1) if nu else ca.SX(0, L + 1)
        d0 = ca.SX(0, 1)
        hs = hk / self.substeps
        xi = x
        for i in range(self.substeps):
            t0 = tk + i * hs
            a, b, c = 2 * i, 2 * i + 1, 2 * i + 2
            k1 = f(t0, xi, V[:, a], DV[:, a], p, d0)
            k2 = f(t0 + hs / 2, xi + hs / 2 * k1, V[:, b], DV[:, b], p, d0)
            k3 = f(t0 + hs / 2, xi + hs / 2 * k2, V[:, b], DV[:, b], p, d0)
            k4 = f(t0 + hs, xi + hs * k3, V[:, c], DV[:, c], p, d0)
            xi = xi + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        step = ca.Function("rk4_step", [x, w, p], [xi])
        self.step = step
        hmap = m.h.map(N)
        X0 = ca.MX.sym("x0", nx)
        P = ca.MX.sym("p", m.np)
        Xs = _chain(step, X0, ca.DM(self._stage), [P])
        Xall = ca.horzcat(X0, Xs)
        Y = hmap(ca.DM(t).T, Xall, ca.DM(u.T) if nu else ca.DM(0, N), ca.repmat(P, 1, N))
        self.sim = ca.Function("openloop_sim", [X0, P], [Y], ["x0", "p"], ["y"])
        self.sim_states = ca.Function("openloop_states", [X0, P], [Xall], ["x0", "p"], ["x"])

    def sensitivities(self, theta: ca.SX, p_of_theta: ca.SX, x0_of_theta: ca.SX) -> ca.Function:
        """Simulation and its exact forward sensitivities to a decision vector.

        The state is augmented with ``S = dx/dtheta`` (``nx x ntheta``) and both
        are advanced by the same RK4 step (``S+ = (dx+/dx) S + dx+/dtheta``),
        chained with ``mapaccum``: the cost is one pass over the samples.

        Parameters
        ----------
        theta : casadi.SX
            Decision-vector symbol (column).
        p_of_theta : casadi.SX
            Full parameter vector as an expression of ``theta``.
        x0_of_theta : casadi.SX
            Initial state as an expression of ``theta``.

        Returns
        -------
        casadi.Function
            ``f(theta) -> (Y, dY)`` with ``Y`` of shape ``(ny, N)`` and ``dY``
            of shape ``(ny * ntheta, N)``, column ``k`` holding
            ``vec(dy_k/dtheta)`` (column-major: ``dY[i + ny*j, k] = dy_i/dtheta_j``).
        """
        m = self._m
        nx, nth, N = m.nx, int(theta.numel()), self.n
        x = ca.SX.sym("x", nx)
        S = ca.SX.sym("S", nx, nth)
        w = ca.SX.sym("w", self._stage.shape[0])
        xn = self.step(x, w, p_of_theta)
        Sn = ca.mtimes(ca.jacobian(xn, x), S) + ca.jacobian(xn, theta)
        aug = ca.Function("rk4_sens_step", [ca.vertcat(x, ca.vec(S)), w, theta], [ca.vertcat(xn, ca.vec(Sn))])
        tt = ca.SX.sym("t")
        uu = ca.SX.sym("u", m.nu)
        y = m.h(tt, x, uu, p_of_theta)
        dy = ca.mtimes(ca.jacobian(y, x), S) + ca.jacobian(y, theta)
        out = ca.Function("out_sens", [tt, ca.vertcat(x, ca.vec(S)), uu, theta], [y, ca.vec(dy)])
        TH = ca.MX.sym("theta", nth)
        x0e = ca.Function("x0map", [theta], [x0_of_theta, ca.jacobian(x0_of_theta, theta)])
        X0, S0 = x0e(TH)
        xa0 = ca.vertcat(X0, ca.vec(S0))
        Xa = ca.horzcat(xa0, _chain(aug, xa0, ca.DM(self._stage), [TH]))
        U = ca.DM(self.inputs.T) if m.nu else ca.DM(0, N)
        Y, dY = out.map(N)(ca.DM(self.time).T, Xa, U, ca.repmat(TH, 1, N))
        return ca.Function("openloop_sens", [TH], [Y, dY], ["theta"], ["y", "dy"])

    def compiled_sensitivities(self, theta: ca.SX, aux: ca.SX, p_of_theta: ca.SX, x0_of_theta: ca.SX, *,
                               compile: bool | None = None) -> CompiledSensitivities:
        """Simulation and exact forward sensitivities as compiled functions of ``(theta, aux)``.

        Same propagation as :meth:`sensitivities` (the state augmented with
        ``S = dx/dtheta``, one RK4 pass over the samples by ``mapaccum``), but
        the log's data are inputs of the function, which is generated as C and
        compiled with ``cc -O2`` (cached).  In CasADi's virtual machine the
        augmented step costs tens of microseconds per sample for a stiff
        4-state plant with 14 decision variables; compiled, a few.

        Parameters
        ----------
        theta : casadi.SX
            Decision-vector symbol (column).
        aux : casadi.SX
            Auxiliary symbol (column) the parameter map may read (e.g. fixed
            parameter values); passed numerically at every call.
        p_of_theta : casadi.SX
            Full parameter vector as an expression of ``theta`` and ``aux``.
        x0_of_theta : casadi.SX
            Initial state as an expression of ``theta`` and ``aux``.
        compile : bool, optional
            ``False`` keeps the virtual machine; default: compile when a C
            compiler is available.

        Returns
        -------
        CompiledSensitivities
        """
        m = self._m
        nx, nth, nu = m.nx, int(theta.numel()), m.nu
        nin = self._stage.shape[0]
        B = _BLOCK
        x = ca.SX.sym("x", nx)
        S = ca.SX.sym("S", nx, nth)
        w = ca.SX.sym("w", nin)
        pth = ca.Function("p_of_theta", [theta, aux], [p_of_theta])
        psx = pth(theta, aux)
        xn = self.step(x, w, psx)
        Sn = ca.mtimes(ca.jacobian(xn, x), S) + ca.jacobian(xn, theta)
        xa = ca.vertcat(x, ca.vec(S))
        aug = ca.Function("rk4_sens_step", [xa, w, theta, aux], [ca.vertcat(xn, ca.vec(Sn))], {"cse": True})
        tt = ca.SX.sym("t")
        uu = ca.SX.sym("u", nu)
        y = m.h(tt, x, uu, psx)
        dy = ca.mtimes(ca.jacobian(y, x), S) + ca.jacobian(y, theta)
        out = ca.Function("out_sens", [tt, xa, uu, theta, aux], [y, ca.vec(dy)])
        hx = ca.Function("out", [tt, x, uu, theta, aux], [y])
        x0e, dx0e = x0_of_theta, ca.jacobian(x0_of_theta, theta)
        xa0 = ca.vertcat(x0e, ca.vec(dx0e))
        t0s = ca.SX.sym("t0")
        u0s = ca.SX.sym("u0", nu)
        y0, dy0 = out(t0s, xa0, u0s, theta, aux)
        sens0 = ca.Function("openloop_sens0", [theta, aux, t0s, u0s], [xa0, y0, dy0])
        sim0 = ca.Function("openloop_sim0", [theta, aux, t0s, u0s], [x0e, hx(t0s, x0e, u0s, theta, aux)])
        # one block of B sample steps, in MX around the SX steps
        TH = ca.MX.sym("theta", nth)
        AX = ca.MX.sym("aux", int(aux.numel()))
        W = ca.MX.sym("w", nin, B)
        T = ca.MX.sym("t", 1, B)
        U = ca.MX.sym("u", nu, B)
        XA = ca.MX.sym("xa", nx * (1 + nth))
        Xa = aug.mapaccum("rk4_sens_blk", B)(XA, W, ca.repmat(TH, 1, B), ca.repmat(AX, 1, B))
        Yb, dYb = out.map(B)(T, Xa, U, ca.repmat(TH, 1, B), ca.repmat(AX, 1, B))
        sens_blk = ca.Function("openloop_sens_blk", [XA, W, T, U, TH, AX], [Xa[:, B - 1], Yb, dYb])
        X = ca.MX.sym("x", nx)
        Pm = pth(TH, AX)
        Xb = self.step.mapaccum("rk4_blk", B)(X, W, ca.repmat(Pm, 1, B))
        Ysb = hx.map(B)(T, Xb, U, ca.repmat(TH, 1, B), ca.repmat(AX, 1, B))
        sim_blk = ca.Function("openloop_sim_blk", [X, W, T, U, TH, AX], [Xb[:, B - 1], Ysb])
        fns = {"sens0": sens0, "sim0": sim0, "sens_blk": sens_blk, "sim_blk": sim_blk}
        info = {"compiled": False, "compile_s": 0.0, "cache_hit": False}
        if compile is not False:
            cinfo = {}
            for k in ("sens_blk", "sim_blk"):
                fns[k], cinfo[k] = compiled(fns[k])
            info = {"compiled": all(bool(c["compiled"]) for c in cinfo.values()),
                    "compile_s": float(sum(float(c["compile_s"]) for c in cinfo.values())),
                    "cache_hit": all(bool(c["cache_hit"]) for c in cinfo.values())}
        U_all = self.inputs if nu else np.zeros((self.n, 0))
        return CompiledSensitivities(fns, self._stage, self.time, U_all, info)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.time.size)

    def outputs(self, p: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Simulated outputs at the sample times, shape ``(N, ny)``."""
        x0 = self._m.x0 if x0 is None else np.asarray(x0, dtype=float)
        return np.array(self.sim(x0, np.asarray(p, dtype=float))).T

    def states(self, p: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Simulated states at the sample times, shape ``(N, nx)``."""
        x0 = self._m.x0 if x0 is None else np.asarray(x0, dtype=float)
        return np.array(self.sim_states(x0, np.asarray(p, dtype=float))).T


def simulate(model: Model, time: np.ndarray, inputs: np.ndarray, *, hold: str = "foh",
             params: dict[str, float] | np.ndarray | None = None, x0: np.ndarray | None = None,
             substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Simulate ``model`` open loop; return ``(outputs (N, ny), states (N, nx))``.

    Parameters
    ----------
    model : Model
        Plant.
    time, inputs : ndarray
        Sample times ``(N,)`` and input samples ``(N, nu)``.
    hold : str
        Input reconstruction (see :mod:`idkit.identification.inputs`).
    params : dict or ndarray, optional
        Parameter values (dict overrides of the nominal, or a full vector).
    x0 : ndarray, optional
        Initial state (model default when omitted).
    substeps : int
        RK4 steps per sample interval.
    """
    if params is None or isinstance(params, dict):
        p = model.parameters.vector(params or {})
    else:
        p = np.asarray(params, dtype=float)
    ol = OpenLoop(model, np.asarray(time, float), np.asarray(inputs, float), hold, substeps)
    return ol.outputs(p, x0), ol.states(p, x0)


def choose_substeps(model: Model, time: np.ndarray, inputs: np.ndarray, hold: str, p: np.ndarray,
                    x0: np.ndarray | None = None, *, rtol: float = 1e-4, max_substeps: int = 32,
                    max_samples: int = 4000) -> int:
    """Fewest RK4 substeps (powers of two) whose outputs agree with twice as many to ``rtol``.

    The test runs on the first ``max_samples`` samples at the parameter
    vector ``p``; agreement is measured as the RMS difference relative to the
    RMS of each output (floored at 1e-12).

    Parameters
    ----------
    model : Model
        Plant.
    time, inputs : ndarray
        Sample times ``(N,)`` and input samples ``(N, nu)``.
    hold : str
        Input reconstruction.
    p : ndarray
        Full parameter vector.
    x0 : ndarray, optional
        Initial state (model default).
    rtol : float
        Required agreement.
    max_substeps : int
        Largest count tried (returned when none agrees).
    max_samples : int
        Length of the test prefix.
    """
    n = min(len(time), max_samples)
    prev = None
    s = 1
    while True:
        y = OpenLoop(model, np.asarray(time), np.asarray(inputs), hold, s, horizon=n).outputs(p, x0)
        if prev is not None and np.all(np.isfinite(y)):
            with np.errstate(over="ignore", invalid="ignore"):  # outputs near 1e300 (a huge input cell): no
                # RuntimeWarning lines before the one-line error; a non-finite err just does not agree (issue 12)
                scale = np.maximum(np.sqrt(np.mean(y**2, axis=0)), 1e-12)
                err = np.sqrt(np.mean((y - prev) ** 2, axis=0)) / scale
            if np.all(err < rtol):
                return s // 2
        if s >= max_substeps:
            return s
        prev = y
        s *= 2
