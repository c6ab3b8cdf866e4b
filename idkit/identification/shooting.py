"""Multiple-shooting grey-box identification: a CasADi NLP solved with IPOPT.

Signature (stable; ``identify(..., method="multiple-shooting")`` and
``idkit identify --method multiple-shooting`` call it)::

    identify_multiple_shooting(model, data, *, free=None, fixed=None, start=None,
                               fit_x0=True, x0=None, fix_x0=(), free_x0=(),
                               substeps=None, allow_unidentifiable=False, max_iter=200,
                               progress=None, compile=None, noise=None,
                               nodes_every=None, hessian="gauss-newton", tol=1e-10,
                               initial_states=None) -> IdentificationResult

``data`` is one :class:`~idkit.identification.estimator.Dataset` or a list of
them (several experiments: parameters shared, each log with its own initial
state and noise levels; logs may measure different outputs).  The keywords up
to ``noise`` mean what they mean for
:func:`~idkit.identification.estimator.identify` (initial states resolved by
:func:`~idkit.identification.initial.resolve_initial_state`); the last three
are this estimator's own, and ``initial_states`` takes initial states already
resolved (as :func:`identify` resolves them) instead of ``x0``/``fix_x0``/``free_x0``.

The NLP (Bock's multiple shooting for ODE parameter estimation):

* decision variables: the free parameters on their declared scale (the
  ``Parameter.from_scaled`` map of the model's
  :class:`~idkit.parameters.ParameterTable`, bounds from
  :func:`~idkit.identification.problem.parameter_bounds`), and the state at
  shooting nodes every ``nodes_every`` samples of each log, each state
  divided by a scale (the RMS of its initial guess at the nodes).  Node 0 is
  the log's initial state: held entries are fixed, fitted entries obey the
  model's declared initial-state bounds as constraints in the parameters
  (e.g. Lemma 1 of 000 for the piezo ``theta(0)``);
* continuity constraints: the state integrated over a segment from one node,
  minus the next node, divided by the same scale, is zero;
* objective: half the mean square of the noise-weighted output error
  ``(y_meas - y) / sigma`` over all samples of all logs, with ``sigma`` as
  :func:`~idkit.identification.estimator.identify` sets it (third differences
  or ``noise``; re-estimated from the residuals after a first solve when a log
  has several outputs and a level is off by more than a factor 1.5);
* Hessian: ``"gauss-newton"`` (default; ``J_r' J_r`` of the weighted
  residuals, the constraint curvature left out, as in Bock's generalised
  Gauss-Newton) or ``"exact"`` (CasADi's exact Hessian of the Lagrangian,
  slower to build and to evaluate on long logs).

The integration is the open-loop simulator's (:attr:`OpenLoop.step
<idkit.identification.openloop.OpenLoop>`: the same RK4 step, substeps and
input reconstruction), so both estimators fit the same discrete model; the
dynamics come from ``Model.f``/``Model.h`` through it.

The NLP's derivatives (gradient, constraint Jacobian, Hessian) are generated as
C and compiled once per structure (model step and outputs, free set and
scales, log lengths, nodes, Hessian kind), cached by
:func:`idkit.simulation.compile.cached_library_from_sources` under a key of
the serialized step function: no code is generated on a cache hit.  The log's
numbers (samples, weights, fixed values, state scales) are parameters of the
NLP, not constants of the code.  ``compile=False`` keeps CasADi's virtual
machine.

Initial guess of the nodes: a state that an output measures directly starts
at the measured samples, the others at a single-shooting simulation at the
start parameters from the resolved initial state.

IPOPT's return status is recorded but not trusted.  The fit is called
``converged`` only when, at the returned point,

1. the continuity defects are closed: the largest scaled defect is below
   ``1e-6`` and a single-shooting simulation from the fitted initial states
   reproduces the multiple-shooting outputs to within ``1e-3`` of the noise
   level (defects that an unstable plant would amplify are caught here);
2. it is stationary for the single-shooting output error: the Gauss-Newton
   decrement ``r'J (J'J)^+ J'r / r'r`` of the single-shooting Jacobian
   (:class:`~idkit.identification.problem.StackedProblem`, variables held at a
   bound excluded) is below ``1e-8``, the test of the LM estimator.  A fitted
   initial state on its declared bound is held there (reported ``at_bound``,
   no interval); when the bound depends on the parameters the test and the
   covariance are taken on the bound, ``x0 = b(p)`` (``_reduce_on_bounds``);

and the acceptance checks of the LM estimator pass (lack of fit, declared
constraints, initial-state bounds, intervals; :mod:`idkit.identification.verdict`),
which are applied by the same code (the estimator's result builder).
Otherwise ``solver["status"]`` is ``"rejected"`` and ``solver["reasons"]``
names what failed.  Intervals come from the same Gauss-Newton covariance as
the LM estimator's (single-shooting Jacobian at the solution), so the
intervals of both estimators are comparable.
"""
from __future__ import annotations

import math
import time as _time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError, SolverError, UnidentifiableError
from idkit.identification.arguments import check_noise, nonfinite_start_message, per_log, resolve_free_fixed
from idkit.identification.dataset import Dataset, estimate_noise
from idkit.identification.identifiability import identifiability, unidentifiable_message
from idkit.identification.initial import InitialState, initial_bounds, measured_states, resolve_initial_state
from idkit.identification.lm import active_set, colscale
from idkit.identification.openloop import OpenLoop, choose_substeps
from idkit.identification.problem import ExperimentProblem, StackedProblem, parameter_bounds
from idkit.identification.result import FitState, IdentificationResult, build_result
from idkit.model import Model
from idkit.simulation.compile import cached_library_from_sources

__all__ = ["identify_multiple_shooting", "HESSIANS"]

#: Accepted ``hessian`` choices.
HESSIANS: tuple[str, ...] = ("gauss-newton", "exact")

_DEFECT_TOL = 1e-6      # largest continuity defect, in units of each state's scale
_GAP_TOL = 1e-3         # single- vs multiple-shooting outputs, in noise levels
_DECREMENT_TOL = 1e-8   # Gauss-Newton decrement (the LM estimator's convergence test)
_CODE_VERSION = "ms-nlp-1"  # bump when the NLP's formulation changes (part of the compiled-code cache key)


class _Log:
    """One log in the NLP: simulator, segments, measurements."""

    def __init__(self, model: Model, data: Dataset, substeps: int, k: int) -> None:
        self.data = data
        self.ol = OpenLoop(model, data.time, data.inputs, data.hold, substeps)
        self.out_names = [n for n in model.output_names if n in data.outputs]
        self.out_idx = [model.output_names.index(n) for n in self.out_names]
        self.N = self.ol.n
        self.Ymeas = np.vstack([np.asarray(data.outputs[n][:self.N], dtype=float) for n in self.out_names])
        self.k = max(1, min(int(k), self.N - 1))
        self.K = int(math.ceil((self.N - 1) / self.k))  # segments = nodes
        self.nodes = np.arange(self.K) * self.k

    def padded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Stage columns, times and inputs of samples ``1 .. K k`` (padded with zero-length steps), sample mask."""
        # OpenLoop.step reads one stage column per sample interval ([t_k, h_k, input values, rates]);
        # column j integrates sample j -> j+1
        st = np.asarray(self.ol._stage, dtype=float)
        n = st.shape[1]
        pad = self.K * self.k - n
        tt = self.ol.time[1:]
        uu = self.ol.inputs[1:]
        if pad:
            last = st[:, -1:].copy()
            last[1] = 0.0  # zero step length: the padded steps leave the state unchanged
            st = np.hstack([st, np.repeat(last, pad, axis=1)])
            tt = np.concatenate([tt, np.repeat(tt[-1:], pad)])
            uu = np.vstack([uu, np.repeat(uu[-1:], pad, axis=0)])
        return st, tt[None, :], uu.T, np.arange(self.K * self.k) < n


def _segment(model: Model, ol: OpenLoop, k: int) -> ca.Function:
    """``seg(x, W (nin, k), T (1, k), U (nu, k), p) -> (x_end, Y (ny, k))``: ``k`` sample steps of ``ol.step``."""
    m = model.without_delays()
    nin = int(ol._stage.shape[0])
    x = ca.MX.sym("x", m.nx)
    W = ca.MX.sym("W", nin, k)
    T = ca.MX.sym("T", 1, k)
    U = ca.MX.sym("U", m.nu, k)
    p = ca.MX.sym("p", m.np)
    X = ol.step.mapaccum("ms_steps", k)(x, W, ca.repmat(p, 1, k))
    Y = m.h.map(k)(T, X, U, ca.repmat(p, 1, k))
    return ca.Function("ms_segment", [x, W, T, U, p], [X[:, k - 1], Y])


def _reduce_on_bounds(model: Model, prob: StackedProblem, theta: np.ndarray, J: np.ndarray,
                      scales: list[np.ndarray], free: list[str], fixed: Mapping[str, float]
                      ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Single-shooting Jacobian with fitted initial states that sit on a declared bound held there.

    A state within ``1e-6`` of its scale from a bound is held (as the LM
    estimator holds variables at a bound: no interval, excluded from the
    stationarity test and the covariance).  When the bound is an expression of
    the parameters (Lemma 1 of 000), moving the parameters moves the state
    along it, ``x0 = b(p)``: its column is folded into the parameter columns,
    ``J_p + J_x0 db/dtheta``, so the stationarity test and the covariance are
    those of the problem on the bound.  Returns ``(J, held, names)``.
    """
    J = np.array(J, dtype=float, copy=True)
    held = np.zeros(theta.size, dtype=bool)
    names: list[str] = []
    nf = len(free)
    p_hat = prob.params(theta)
    lo, hi = initial_bounds(model, p_hat)
    for ie, (q, o, sx, th) in enumerate(zip(prob.parts, prob.offsets, scales, prob.split(theta))):
        x0v = q.x0(th)
        col = o
        for i, s_name in enumerate(model.state_names):
            if not q.x0_free[i]:
                continue
            for side, b in ((0, lo[i]), (1, hi[i])):
                if not (math.isfinite(b) and abs(x0v[i] - b) < 1e-6 * sx[i]):
                    continue
                held[col] = True
                names.append(s_name if len(prob.parts) == 1 else f"{s_name} of log {ie + 1}")
                expr = model.initial_bounds[s_name][side]
                if nf and ca.depends_on(expr, model.p):
                    t = ca.SX.sym("t", nf)
                    pv = ca.vertcat(*[par.from_scaled(t[free.index(par.name)]) if par.name in free
                                      else ca.SX(float(fixed[par.name])) for par in model.parameters])
                    db = ca.Function("db", [t], [ca.jacobian(ca.substitute(expr, model.p, pv), t)])
                    J[:, :nf] += np.outer(J[:, col], np.asarray(db(theta[:nf])).ravel())
                break
            col += 1
    return J, held, names


def _decrement(J: np.ndarray, r: np.ndarray, active: np.ndarray) -> float:
    """Gauss-Newton decrement ``r'J (J'J)^+ J'r / r'r`` over the variables not held at a bound."""
    fr = ~active
    if not np.any(fr):
        return 0.0
    d = colscale(J)
    Js = J[:, fr] / d[fr]
    gn = np.linalg.lstsq(Js, r, rcond=1e-12)[0]
    return float(r @ (Js @ gn)) / max(float(r @ r), 1e-300)


def identify_multiple_shooting(
    model: Model, data: Dataset | Sequence[Dataset], *, free: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
    fit_x0: bool = True, x0: Any = None, fix_x0: Sequence[str] = (), free_x0: Sequence[str] = (),
    substeps: int | None = None, allow_unidentifiable: bool = False, max_iter: int = 200,
    progress: Callable[[str], None] | None = None, compile: bool | None = None,
    noise: Mapping[str, float] | None = None, nodes_every: int | None = None, hessian: str = "gauss-newton",
    tol: float = 1e-10, initial_states: Sequence[InitialState] | None = None,
) -> IdentificationResult:
    """Fit the free parameters of ``model`` to one or several logs by multiple shooting (IPOPT).

    Parameters
    ----------
    model : Model
        Plant model (nominal values are the start point unless ``start``).
    data : Dataset or sequence of Dataset
        From :func:`~idkit.identification.estimator.make_dataset`; several logs
        share the parameters and each has its own initial state.
    free : sequence of str, optional
        Parameters to estimate (default: all not in ``fixed`` nor in
        :func:`~idkit.identification.estimator.default_fixed`).
    fixed : dict, optional
        ``{name: value}`` held fixed.
    start : dict, optional
        Start values of free parameters (default: nominal).
    fit_x0 : bool
        Fit the initial states (default true; entries in ``fix_x0`` held).
    x0 : mapping or sequence, optional
        ``{state: value}`` or a full vector; for several logs one for all or a
        list with one per log (as :func:`identify`).
    fix_x0, free_x0 : sequence of str
        States held at their value / fitted even when ``fit_x0`` is false.
    substeps : int, optional
        RK4 steps per sample (chosen per log as :func:`identify` does when omitted).
    allow_unidentifiable : bool
        Fit even when the identifiability check at the start point fails.
    max_iter : int
        IPOPT iterations per solve (a re-weighting solve may follow).
    progress : callable, optional
        Called with a line before and after each IPOPT solve.
    compile : bool, optional
        Compile the NLP's derivatives (cached per structure) and the
        single-shooting sensitivities of the checks (default: when a C
        compiler is available); ``False`` keeps CasADi's virtual machine.
    noise : mapping, optional
        ``{output: sigma}`` instead of the estimate from the data.
    nodes_every : int, optional
        Samples per shooting segment (default: about 100 segments per log, at
        least 10 samples each).
    hessian : {"gauss-newton", "exact"}
        Hessian of the Lagrangian given to IPOPT.
    tol : float
        IPOPT's ``tol`` and ``constr_viol_tol``.
    initial_states : sequence of InitialState, optional
        Initial states already resolved by
        :func:`~idkit.identification.initial.resolve_initial_state` (one per
        log, e.g. by :func:`identify`); then ``fit_x0``, ``x0``, ``fix_x0``
        and ``free_x0`` are not used.

    Returns
    -------
    IdentificationResult
        As :func:`identify` returns it; ``solver`` also holds ``ipopt_status``,
        ``max_defect``, ``ss_gap`` and ``nodes``.

    Raises
    ------
    UnidentifiableError
        When the identifiability check fails and not ``allow_unidentifiable``.
    DataError
        Unknown parameter or state names, values outside bounds, bad options.
    SolverError
        Non-finite simulation at the start point.
    """
    t_start = _time.perf_counter()
    datasets = [data] if isinstance(data, Dataset) else list(data)
    if not datasets:
        raise DataError("no data: give at least one log")
    for d in datasets:
        if any(not np.all(np.isfinite(y)) for y in d.outputs.values()):
            raise DataError("missing samples (nan) in the outputs: method multiple-shooting needs every sample "
                            "(use --method lm, which masks them out of the cost, or trim the log)", file=d.path)
    if hessian not in HESSIANS:
        raise DataError(f"unknown hessian {hessian!r} (choose from {', '.join(HESSIANS)})")
    if nodes_every is not None and int(nodes_every) < 1:
        raise DataError(f"nodes_every must be >= 1, got {nodes_every}")
    table = model.parameters
    m = model.without_delays()
    nx = m.nx
    start_d = dict(start or {})
    free_l, fixed_d = resolve_free_fixed(model, free, dict(fixed or {}), start_d)
    nf = len(free_l)
    noise = check_noise(model, noise)
    if initial_states is not None:
        inits = list(initial_states)
        if len(inits) != len(datasets) or not all(isinstance(i, InitialState) for i in inits):
            raise DataError(f"initial_states: give one InitialState per log ({len(datasets)} logs)")
    else:
        inits = [resolve_initial_state(model, d.outputs, values=v, fit_x0=fit_x0, fix=fix_x0, free=free_x0,
                                       where=d.path)
                 for d, v in zip(datasets, per_log(x0, len(datasets), "x0"))]
    p_start = table.vector({**fixed_d, **start_d})
    lo0, hi0 = initial_bounds(model, p_start)
    subs = [int(substeps) if substeps is not None else
            choose_substeps(model, d.time, d.inputs, d.hold, p_start, np.clip(i.value, lo0, hi0))
            for d, i in zip(datasets, inits)]
    measured = [[n for n in model.output_names if n in d.outputs] for d in datasets]
    sig0 = [np.array([noise[n] if n in noise else estimate_noise(d.outputs[n]) for n in ms])
            for d, ms in zip(datasets, measured)]
    logs = []
    for d, s in zip(datasets, subs):
        k = nodes_every if nodes_every is not None else max(10, int(math.ceil((d.time.size - 1) / 100)))
        logs.append(_Log(model, d, s, int(k)))

    # --- single shooting: identifiability before the fit, checks and covariance after -----------------------
    prob = StackedProblem([ExperimentProblem(model, d, free_l, fixed_d, s, i, 1.0 / sg, compile=compile)
                           for d, s, i, sg in zip(datasets, subs, inits, sig0)])
    prob.set_x0_bounds(p_start)
    theta_ss = prob.theta0(start_d)
    r, J = prob.eval(theta_ss, True)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise DataError(nonfinite_start_message(model, free_l, p_start, inits))
    ident = identifiability(J, free_l, nf)
    if ident["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(unidentifiable_message(model, ident, sorted({n for q in measured for n in q})),
                                  ident["unidentifiable"])
    t_check = _time.perf_counter()

    # --- initial guess of the nodes -------------------------------------------------------------------------
    meas = measured_states(model)  # {state: output}
    X_guess = []
    for lg, q, th in zip(logs, prob.parts, prob.split(theta_ss)):
        X = lg.ol.states(p_start, q.x0(th))  # (N, nx)
        if not np.all(np.isfinite(X)):
            raise SolverError(f"simulation at the start point is not finite ({lg.data.path})")
        for s, o in meas.items():
            if o in lg.data.outputs:
                X[:, model.state_names.index(s)] = np.asarray(lg.data.outputs[o][:lg.N], dtype=float)
        X[0] = q.x0(th)  # node 0 starts at the resolved initial state (held entries are held)
        X_guess.append(X)

    # --- the NLP --------------------------------------------------------------------------------------------
    # Everything that is data (fixed parameter values, state scales, weights, the log's samples) is a
    # parameter of the NLP, so the generated code depends only on the structure and is compiled once
    # (cached by idkit.simulation.compile) for every log of the same length.
    th = ca.MX.sym("theta", nf)
    pfix = ca.MX.sym("pfix", len(table))
    pvec = ca.vertcat(*[par.from_scaled(th[free_l.index(par.name)]) if par.name in free_l else pfix[i]
                        for i, par in enumerate(table)])
    psyms: list[ca.MX] = [pfix]
    pvals: list[np.ndarray] = [table.vector(fixed_d)]
    w_slots: list[int] = []  # index in pvals of each log's weights
    plb, pub = parameter_bounds(model, free_l)
    theta0 = theta_ss[:nf]
    zs, lbz, ubz, z0 = [th], [plb], [pub], [theta0]
    g_cont, g_bnd, res_parts, scales, node_off = [], [], [], [], []
    # declared initial-state bounds: constants become variable bounds of node 0, expressions of the
    # parameters become constraints; infinite sides are dropped
    const_b: list[tuple[int, int, float]] = []   # (state index, side 0 lower / 1 upper, value)
    expr_b: list[tuple[int, int, ca.Function]] = []
    for s_name, sides in model.initial_bounds.items():
        i = model.state_names.index(s_name)
        for side, e in enumerate(sides):
            fn = ca.Function("x0_bound", [model.p], [e])
            v0 = float(fn(p_start))
            if not math.isfinite(v0):
                continue
            if ca.depends_on(e, model.p):
                expr_b.append((i, side, fn))
            else:
                const_b.append((i, side, v0))
    off = nf
    for ie, (lg, q, X) in enumerate(zip(logs, prob.parts, X_guess)):
        sx = np.sqrt(np.mean(X[lg.nodes] ** 2, axis=0))
        sx = np.where(np.isfinite(sx) & (sx > 0), sx, 1.0)
        sx = np.maximum(sx, 1e-9 * float(np.max(sx)))
        scales.append(sx)
        st, tt, uu, mask = lg.padded()
        sxs, w = ca.MX.sym(f"sx{ie}", nx), ca.MX.sym(f"w{ie}", len(lg.out_idx))
        t0s, u0s = ca.MX.sym(f"t0{ie}"), ca.MX.sym(f"u0{ie}", m.nu)
        Wd, Td = ca.MX.sym(f"W{ie}", *st.shape), ca.MX.sym(f"T{ie}", *tt.shape)
        Ud, Ym = ca.MX.sym(f"U{ie}", *uu.shape), ca.MX.sym(f"Y{ie}", *lg.Ymeas.shape)
        psyms += [sxs, w, t0s, u0s, ca.vec(Wd), ca.vec(Td), ca.vec(Ud), ca.vec(Ym)]
        w_slots.append(len(pvals) + 1)
        pvals += [sx, 1.0 / sig0[ie], np.array([lg.ol.time[0]]), np.asarray(lg.ol.inputs[0], float),
                  st.T.ravel(), tt.T.ravel(), uu.T.ravel(), lg.Ymeas.T.ravel()]
        Z = ca.MX.sym(f"z{ie}", nx, lg.K)
        S = Z * ca.repmat(sxs, 1, lg.K)
        zs.append(ca.vec(Z))
        zg = (X[lg.nodes] / sx).T  # (nx, K)
        lo = np.full((nx, lg.K), -np.inf)
        hi = np.full((nx, lg.K), np.inf)
        held = ~q.x0_free
        for i, side, v in const_b:
            if q.x0_free[i]:
                (lo if side == 0 else hi)[i, 0] = v / sx[i]
        zg[q.x0_free, 0] = np.clip(zg[:, 0], lo[:, 0], hi[:, 0])[q.x0_free]
        lo[held, 0] = hi[held, 0] = zg[held, 0]
        lbz.append(lo.T.ravel())
        ubz.append(hi.T.ravel())
        z0.append(zg.T.ravel())  # column-major vec of (nx, K)
        node_off.append(off)
        off += nx * lg.K
        seg = _segment(model, lg.ol, lg.k).map(lg.K)
        Xend, Y = seg(S, Wd, Td, Ud, ca.repmat(pvec, 1, lg.K))
        if lg.K > 1:
            g_cont.append(ca.vec((Xend[:, :lg.K - 1] - S[:, 1:]) / ca.repmat(sxs, 1, lg.K - 1)))
        for i, side, fn in expr_b:
            if q.x0_free[i]:
                b = fn(pvec)
                g_bnd.append((S[i, 0] - b) / sxs[i] if side == 0 else (b - S[i, 0]) / sxs[i])
        y0 = m.h(t0s, S[:, 0], u0s, pvec)
        keep = np.flatnonzero(mask).tolist()
        Ysim = ca.horzcat(y0[lg.out_idx], Y[lg.out_idx, :][:, keep])
        # output-major, as ExperimentProblem.eval orders its residual
        res_parts.append(ca.vec(((Ym - Ysim) * ca.repmat(w, 1, lg.N)).T))
    z = ca.vertcat(*zs)
    n_cont = int(sum(int(gc.numel()) for gc in g_cont))
    g = ca.vertcat(*(g_cont + g_bnd)) if (g_cont or g_bnd) else ca.MX(0, 1)
    ng = int(g.numel())
    lbg = np.zeros(ng)
    ubg = np.concatenate([np.zeros(n_cont), np.full(ng - n_cont, np.inf)])
    wsym = ca.vertcat(*psyms)
    res = ca.vertcat(*res_parts)
    m_total = int(res.numel())
    f = 0.5 * ca.sumsqr(res) / m_total
    opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": float(tol),
                            "ipopt.constr_viol_tol": float(tol), "ipopt.max_iter": int(max_iter),
                            "ipopt.mu_strategy": "adaptive", "show_eval_warnings": False}
    t_build = _time.perf_counter()
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ng)

    def derivatives() -> dict[str, ca.Function]:
        if hessian == "gauss-newton":
            Jr = ca.jacobian(res, z)
            H = lam_f * ca.mtimes(Jr.T, Jr) / m_total
        else:
            H = ca.hessian(lam_f * f + ca.dot(lam_g, g), z)[0]
        return {"grad_f": ca.Function("ms_grad_f", [z, wsym], [f, ca.gradient(f, z)], ["x", "p"], ["f", "grad_f_x"]),
                "jac_g": ca.Function("ms_jac_g", [z, wsym], [g, ca.jacobian(g, z)], ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("ms_hess_l", [z, wsym, lam_f, lam_g], [ca.triu(H)],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])}

    fns, cinfo = None, {"compiled": False, "compile_s": 0.0, "cache_hit": False}
    if compile is not False:
        # key: what the generated code is a function of (the RK4 step, the output map, the declared
        # initial-state bounds, the scaled-parameter map and the NLP's layout); no code is generated on a hit
        key = b"".join([_CODE_VERSION.encode(), m.h.serialize().encode()]
                       + [lg.ol.step.serialize().encode() for lg in logs]
                       + [fn.serialize().encode() for _, _, fn in expr_b]
                       + [repr((hessian, free_l, [(table[n].scale, table[n].typical) for n in free_l], len(table),
                                [(lg.k, lg.K, lg.N, lg.out_idx, q.x0_free.tolist()) for lg, q in zip(logs, prob.parts)],
                                [(i, sd) for i, sd, _ in expr_b])).encode()])

        def write_sources(folder: Path) -> list[str]:
            cg = ca.CodeGenerator("ms_nlp.c")
            for fn in derivatives().values():
                cg.add(fn)
            cg.generate(str(folder) + "/")
            return ["ms_nlp.c"]

        t_c = _time.perf_counter()
        lib, hit = cached_library_from_sources("ms_nlp", key, write_sources, ("-O1",))
        if lib is not None:
            fns = {k_: ca.external(nm, str(lib)) for k_, nm in
                   (("grad_f", "ms_grad_f"), ("jac_g", "ms_jac_g"), ("hess_lag", "ms_hess_l"))}
            cinfo = {"compiled": True, "compile_s": float(_time.perf_counter() - t_c), "cache_hit": bool(hit)}
    if fns is None:
        fns = derivatives()
    opts.update(fns)
    solver = ca.nlpsol("ms_nlp", "ipopt", {"x": z, "f": f, "g": g, "p": wsym}, opts)
    t_build = _time.perf_counter() - t_build
    aux_fn = ca.Function("ms_aux", [z, wsym], [g, res])

    def pvalue(weights: list[np.ndarray]) -> np.ndarray:
        vals = list(pvals)
        for slot, wv_ in zip(w_slots, weights):
            vals[slot] = np.asarray(wv_, dtype=float)
        return np.concatenate(vals)
    lbz_v, ubz_v = np.concatenate(lbz), np.concatenate(ubz)

    def solve(zinit: np.ndarray, wv: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        if progress is not None:
            progress(f"identify: multiple shooting, IPOPT on {zinit.size} variables, {n_cont} continuity "
                     f"constraints ({sum(lg.K for lg in logs)} nodes), {hessian} Hessian")
        try:
            sol = solver(x0=zinit, lbx=lbz_v, ubx=ubz_v, lbg=lbg, ubg=ubg, p=wv)
        except RuntimeError as exc:  # an evaluation error inside IPOPT: report it as a failed solve
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            return np.full(zinit.size, np.nan), {"ipopt_status": f"error: {msg}", "ipopt_success": False,
                                                 "iterations": 0, "timing": {}}
        st = solver.stats()
        if progress is not None:
            progress(f"  IPOPT: {st.get('return_status')} after {st.get('iter_count')} iterations")
        return np.asarray(sol["x"]).ravel(), {
            "ipopt_status": str(st.get("return_status")), "ipopt_success": bool(st.get("success")),
            "iterations": int(st.get("iter_count", 0)),
            "timing": {k[7:]: float(v) for k, v in st.items() if k.startswith("t_wall_")}}

    def theta_of(zv: np.ndarray) -> np.ndarray:
        """Single-shooting decision vector: parameters, then the fitted node-0 entries of each log."""
        parts = [zv[:nf]]
        for o, sx, q in zip(node_off, scales, prob.parts):
            parts.append((zv[o:o + nx] * sx)[q.x0_free])
        return np.concatenate(parts)

    zk, sinfo = solve(np.concatenate(z0), pvalue([1.0 / s for s in sig0]))
    iters = sinfo["iterations"]
    solves = [sinfo]
    sig = [s.copy() for s in sig0]
    if any(len(q) > 1 for q in measured) and np.all(np.isfinite(zk)):
        # re-weight each log's outputs by their residual level, then solve again (as identify does)
        rr, _ = prob.eval(theta_of(zk), False)
        changed = False
        for k, (q, B) in enumerate(zip(prob.parts, prob.residual_blocks(rr))):
            if len(measured[k]) < 2 or not np.all(np.isfinite(B)):
                continue
            s2k = np.maximum(np.sqrt(np.mean((B / q.weights[:, None]) ** 2, axis=1)), 1e-12 * sig0[k])
            s2k = np.where([n in noise for n in measured[k]], sig0[k], s2k)
            if np.any(np.abs(np.log(s2k / sig0[k])) > math.log(1.5)):
                q.weights = 1.0 / s2k
                sig[k] = s2k
                changed = True
        if changed:
            zk, sinfo = solve(zk, pvalue([1.0 / s for s in sig]))
            iters += sinfo["iterations"]
            solves.append(sinfo)

    # --- independent checks at the returned point -------------------------------------------------------------
    wv = pvalue([1.0 / s for s in sig])
    finite = bool(np.all(np.isfinite(zk)))
    theta = theta_of(zk) if finite else theta_ss.copy()
    p_hat = prob.params(theta)
    prob.set_x0_bounds(p_hat)
    ms_reasons: list[str] = [] if finite else [
        f"IPOPT returned no finite point ({sinfo['ipopt_status']}); the values reported are the start values"]
    max_defect = gap = dec = math.inf
    x0_at_bound: list[str] = []
    r, J = prob.eval(theta, True)
    if finite and np.all(np.isfinite(r)) and np.all(np.isfinite(J)):
        gv, r_ms = (np.asarray(a).ravel() for a in aux_fn(zk, wv))
        cont = gv[:n_cont]
        max_defect = float(np.max(np.abs(cont))) if cont.size else 0.0
        gap = float(np.max(np.abs(r - r_ms)))  # both weighted, output-major per log: in noise levels
        J, held, x0_at_bound = _reduce_on_bounds(model, prob, theta, J, scales, free_l, fixed_d)
        active = active_set(theta, J.T @ r, prob.lb, prob.ub) | held
        try:
            dec = _decrement(J, r, active)
        except np.linalg.LinAlgError:
            dec = math.inf
    else:
        active = np.zeros(theta.size, dtype=bool)
        ms_reasons.append("non-finite point or simulation at the point IPOPT returned")
    if not max_defect < _DEFECT_TOL:
        ms_reasons.append(f"continuity defects not closed (largest {max_defect:.2e} of the state scale, "
                          f"tolerance {_DEFECT_TOL:g})")
    if not gap < _GAP_TOL:
        ms_reasons.append(f"a single-shooting simulation from the fitted initial state departs from the "
                          f"shooting trajectory by {gap:.2e} noise levels (tolerance {_GAP_TOL:g})")
    if not dec < _DECREMENT_TOL:
        ms_reasons.append(f"not stationary: Gauss-Newton decrement {dec:.2e} of the single-shooting error "
                          f"(tolerance {_DECREMENT_TOL:g})")
    status = "converged" if not ms_reasons else "not_converged"
    info = {"status": status, "J": J, "r": r, "active": active, "gn_decrement": dec, "last_step": math.nan,
            "rejected_nonfinite": 0}
    ms = {"reached_best": 1, "tried": 1, "stopped_early": False, "best": 0,
          "runs": [{"start": 0, "cost": float(r @ r) if np.all(np.isfinite(r)) else None, "status": status,
                    "iterations": int(iters), "same_minimum": True}]}
    # the LM estimator's result builder: covariance, intervals, initial states, residual analysis, verdict
    result = build_result(FitState(model, datasets, prob, theta, info, free_l, ident, measured, sig0, sig, subs,
                                   inits, ms, iters, t_start, t_check, fit_x0, allow_unidentifiable, noise))
    reasons = [x for x in result.verdict.get("reasons", []) if not x.startswith("not stationary (solver status")]
    reasons = ms_reasons + reasons
    result.verdict["accepted"] = not reasons
    result.verdict["reasons"] = reasons
    result.verdict["checks"]["stationary"] = bool(dec < _DECREMENT_TOL)
    result.verdict["checks"]["multiple_shooting"] = {"max_defect": max_defect, "ss_gap": gap, "gn_decrement": dec,
                                                     "defect_tol": _DEFECT_TOL, "gap_tol": _GAP_TOL,
                                                     "ipopt_status": sinfo["ipopt_status"]}
    result.verdict.pop("multistart", None)
    result.solver.update({
        "status": "converged" if not reasons else "rejected", "success": not reasons, "local_status": status,
        "reasons": reasons, "iterations": int(iters), "gn_decrement": float(dec), "max_defect": float(max_defect),
        "ss_gap": float(gap), "ipopt_status": sinfo["ipopt_status"], "ipopt_success": sinfo["ipopt_success"],
        "nodes": int(sum(lg.K for lg in logs)), "nodes_every": [lg.k for lg in logs], "x0_at_bound": x0_at_bound,
        "wall_s": float(_time.perf_counter() - t_start),
        "method": f"multiple shooting (CasADi NLP, IPOPT, {hessian} Hessian)"})
    for key in ("starts_tried", "starts_reached_best", "last_step"):
        result.solver.pop(key, None)
    result.info["compile_nlp"] = cinfo
    result.info["timing_s"]["nlp_build"] = float(t_build)
    result.info["timing_s"]["ipopt"] = [s_["timing"] for s_ in solves]
    return result
