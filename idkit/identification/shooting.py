"""Multiple-shooting grey-box identification: a CasADi NLP solved with IPOPT.

Signature (stable; ``idkit identify --method multiple-shooting`` calls it)::

    identify_multiple_shooting(model, data, *, free=None, fixed=None, start=None,
                               fit_x0=True, x0=None, substeps=None,
                               allow_unidentifiable=False, max_iter=200,
                               nodes_every=None, tol=1e-10,
                               progress=None, compile=None) -> IdentificationResult

``data`` is one :class:`~idkit.identification.estimator.Dataset` or a list of
them (several experiments: the parameters are shared, each log has its own
initial state and its own noise levels; logs may measure different outputs).
The other keywords mean what they mean for
:func:`~idkit.identification.estimator.identify`.

The NLP (Bock's multiple shooting for ODE parameter estimation):

* decision variables: the free parameters on their declared scale (the
  ``Parameter.to_scaled`` / ``from_scaled`` maps of the model's
  :class:`~idkit.parameters.ParameterTable`, bounds mapped the same way), and
  the state at shooting nodes every ``nodes_every`` samples of each log
  (node 0 is the initial state; held when ``fit_x0`` is false), each state
  divided by a scale (the RMS of its initial guess);
* continuity constraints: the state integrated over a segment from one node
  minus the next node, divided by the same scale, equals zero;
* objective: half the mean square of the noise-weighted output error
  ``(y_meas - y) / sigma`` over all samples of all logs, with ``sigma`` as
  :func:`~idkit.identification.estimator.identify` estimates it (third
  differences, then re-estimated from the residuals after a first fit when a
  log has several outputs and a level is off by more than a factor 1.5).

The integration is the open-loop simulator's (:class:`OpenLoop.step
<idkit.identification.openloop.OpenLoop>`: the same RK4 step, substeps and
input reconstruction), so this estimator and the Levenberg-Marquardt one fit
the same discrete model; the dynamics come from ``Model.f``/``Model.h``.

Initial guess of the nodes: a state that an output measures directly (the
output expression *is* the state) starts at the measured sample; the others
at a single-shooting simulation at the start parameters.

IPOPT's return status is recorded but not trusted.  The fit is called
``converged`` only when, at the returned point,

1. the continuity defects are closed: the largest scaled defect is below
   ``1e-6`` and a single-shooting simulation from the fitted initial states
   reproduces the multiple-shooting outputs to within ``1e-3`` of the noise
   level (defects a chaotic or unstable plant would amplify are caught here);
2. it is stationary for the single-shooting output error: the Gauss-Newton
   decrement ``r'J (J'J)^+ J'r / r'r`` of the single-shooting Jacobian
   (:class:`idkit.identification.estimator._Problem`, free variables away
   from active bounds) is below ``1e-8``, the test of the LM estimator.

Otherwise ``solver["status"]`` is ``"not_converged"`` and
``solver["reasons"]`` names what failed.  Standard deviations and 95 %
intervals come from the same Gauss-Newton covariance as the LM estimator
(``_covariance`` on the single-shooting Jacobian, same clipping and mapping
to physical units), so the intervals of both estimators are comparable.
"""
from __future__ import annotations

import math
import time as _time
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError, SolverError, UnidentifiableError
from idkit.identification.estimator import (
    Dataset, IdentificationResult, _active, _colscale, _covariance, _Problem, _unidentifiable_message,
    default_fixed, estimate_noise, identifiability,
)
from idkit.identification.openloop import OpenLoop, choose_substeps
from idkit.model import Model

__all__ = ["identify_multiple_shooting", "measured_state_map"]

_Z95 = 1.959963984540054
_DEFECT_TOL = 1e-6      # largest continuity defect, in units of each state's scale
_GAP_TOL = 1e-3         # single- vs multiple-shooting outputs, in noise levels
_DECREMENT_TOL = 1e-8   # Gauss-Newton decrement (the LM estimator's convergence test)


def measured_state_map(model: Model) -> dict[str, str]:
    """``{output name: state name}`` for outputs whose expression is a state itself.

    Parameters
    ----------
    model : Model
        Plant.

    Returns
    -------
    dict
        Outputs that measure a state directly (e.g. ``x -> x1`` for the piezo).
    """
    out = {}
    for i, on in enumerate(model.output_names):
        for j, sn in enumerate(model.state_names):
            if ca.is_equal(model.y[i], model.x[j]):
                out[on] = sn
                break
    return out


class _Experiment:
    """One log in the NLP: its simulator, nodes, measurements and weights."""

    def __init__(self, model: Model, data: Dataset, substeps: int, k: int) -> None:
        self.data = data
        self.ol = OpenLoop(model, data.time, data.inputs, data.hold, substeps)
        self.out_names = [n for n in model.output_names if n in data.outputs]
        self.out_idx = [model.output_names.index(n) for n in self.out_names]
        self.N = self.ol.n
        self.Ymeas = np.column_stack([data.outputs[n][:self.N] for n in self.out_names]).T  # (no, N)
        self.sig = np.array([estimate_noise(data.outputs[n]) for n in self.out_names])
        self.k = max(1, min(int(k), self.N - 1))
        self.K = int(math.ceil((self.N - 1) / self.k))  # segments = nodes
        self.nodes = np.arange(self.K) * self.k


def _segment_function(model: Model, ol: OpenLoop, k: int) -> ca.Function:
    """``seg(x, W (nin, k), T (1, k), U (nu, k), p) -> (x_end, Y (ny, k))``: ``k`` RK4 sample steps of ``ol``."""
    m = model.without_delays()
    nx, nu, npar = m.nx, m.nu, m.np
    nin = int(ol._stage.shape[0])  # the stage columns OpenLoop.step reads (same layout by construction)
    x = ca.SX.sym("x", nx)
    W = ca.SX.sym("W", nin, k)
    T = ca.SX.sym("T", 1, k)
    U = ca.SX.sym("U", nu, k)
    p = ca.SX.sym("p", npar)
    xi = x
    ys = []
    for i in range(k):
        xi = ol.step(xi, W[:, i], p)
        ys.append(m.h(T[0, i], xi, U[:, i], p))
    return ca.Function("ms_segment", [x, W, T, U, p], [xi, ca.horzcat(*ys)])


def _padded(e: _Experiment) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stage columns, times, inputs of samples ``1 .. K k`` (padded with zero-length steps) and a sample mask."""
    st = np.asarray(e.ol._stage, dtype=float)  # (nin, N-1): column j integrates sample j -> j+1
    n = st.shape[1]
    tot = e.K * e.k
    pad = tot - n
    tt = e.ol.time[1:]
    uu = e.ol.inputs[1:]
    if pad:
        last = st[:, -1:].copy()
        last[1] = 0.0  # zero step length leaves the state unchanged
        st = np.hstack([st, np.repeat(last, pad, axis=1)])
        tt = np.concatenate([tt, np.repeat(tt[-1:], pad)])
        uu = np.vstack([uu, np.repeat(uu[-1:], pad, axis=0)])
    mask = np.arange(tot) < n
    return st, tt[None, :], uu.T, mask


def _check_names(model: Model, free: Sequence[str] | None, fixed: dict[str, float],
                 start: dict[str, float]) -> tuple[list[str], dict[str, float]]:
    """Free set and fixed values exactly as :func:`identify` resolves them."""
    table = model.parameters
    for n in list(fixed) + list(start) + list(free or []):
        if n not in table:
            raise DataError(f"unknown parameter {n!r} of model {model.name} (known: {', '.join(table.names)})")
    if free is None:
        fixed = {**default_fixed(model), **fixed}
        free_l = [n for n in table.names if n not in fixed]
    else:
        free_l = [n for n in table.names if n in set(free)]
        for n in table.names:
            if n not in free_l and n not in fixed:
                fixed[n] = table[n].nominal
    both = set(free_l) & set(fixed)
    if both:
        raise DataError(f"parameters both fixed and free: {', '.join(sorted(both))}")
    for n, v in {**start, **fixed}.items():
        par = table[n]
        if not (par.lower <= v <= par.upper):
            raise DataError(f"value {v:g} of {n} outside its bounds [{par.lower:g}, {par.upper:g}]")
    return free_l, fixed


def _x0_list(model: Model, x0: Sequence[float] | Sequence[Sequence[float]] | None, n: int) -> list[np.ndarray]:
    """One initial state (start value) per log: ``x0`` shared, or one row per log, or the model default."""
    if x0 is None:
        return [model.x0.copy() for _ in range(n)]
    a = np.asarray(x0, dtype=float)
    if a.ndim == 1:
        if a.size != model.nx:
            raise DataError(f"x0 has {a.size} entries, model {model.name} has {model.nx} states")
        return [a.copy() for _ in range(n)]
    if a.shape != (n, model.nx):
        raise DataError(f"x0 must have {model.nx} entries or one row of {model.nx} per log ({n} logs)")
    return [row.copy() for row in a]


def _stacked(probs: list[_Problem], theta: np.ndarray, x0s: list[np.ndarray], nf: int,
             with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Single-shooting residual and Jacobian of all logs, columns ``[params | x0 of log 1 | x0 of log 2 ...]``."""
    rs, Js = [], []
    nx = x0s[0].size
    fit_x0 = probs[0].fit_x0
    ncol = nf + (nx * len(probs) if fit_x0 else 0)
    for i, (pr, x0) in enumerate(zip(probs, x0s)):
        th = np.concatenate([theta, x0]) if fit_x0 else theta
        r, J = pr.eval(th, with_jac)
        rs.append(r)
        if with_jac:
            Jf = np.zeros((r.size, ncol))
            Jf[:, :nf] = J[:, :nf]
            if fit_x0:
                Jf[:, nf + i * nx: nf + (i + 1) * nx] = J[:, nf:]
            Js.append(Jf)
    return np.concatenate(rs), (np.vstack(Js) if with_jac else None)


def _decrement(J: np.ndarray, r: np.ndarray, active: np.ndarray) -> float:
    """Gauss-Newton decrement ``r'J (J'J)^+ J'r / r'r`` over the variables not held at a bound."""
    fr = ~active
    if not np.any(fr):
        return 0.0
    d = _colscale(J)
    Js = J[:, fr] / d[fr]
    gn = np.linalg.lstsq(Js, r, rcond=1e-12)[0]
    return float(r @ (Js @ gn)) / max(float(r @ r), 1e-300)


def identify_multiple_shooting(
    model: Model, data: Dataset | Sequence[Dataset], *, free: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
    fit_x0: bool = True, x0: Sequence[float] | Sequence[Sequence[float]] | None = None,
    substeps: int | None = None, allow_unidentifiable: bool = False, max_iter: int = 200,
    nodes_every: int | None = None, tol: float = 1e-10, progress: Callable[[str], None] | None = None,
    compile: bool | None = None,
) -> IdentificationResult:
    """Fit the free parameters of ``model`` to one or several logs by multiple shooting (IPOPT).

    Parameters
    ----------
    model : Model
        Plant model (nominal values are the start point unless ``start``).
    data : Dataset or list of Dataset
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
        Estimate each log's initial state (default true); else it is held at ``x0``.
    x0 : sequence, optional
        Initial state (one for all logs, or one row per log): the held value
        when not ``fit_x0``; model default when omitted.  With ``fit_x0`` the
        node-0 guess is the log's first samples for measured states and
        ``x0`` (or the default) for the others.
    substeps : int, optional
        RK4 steps per sample (automatic choice on the first log, as ``identify``).
    allow_unidentifiable : bool
        Fit even when the identifiability check at the start point fails.
    max_iter : int
        IPOPT iterations (per solve; a re-weighting solve may follow).
    nodes_every : int, optional
        Samples per shooting segment (default: about 100 segments per log,
        at least 10 samples each).
    tol : float
        IPOPT's ``tol`` (scaled NLP error) and ``constr_viol_tol``.
    progress : callable, optional
        Called with a line before and after each IPOPT solve.
    compile : bool, optional
        Compile the single-shooting sensitivities used by the checks and the
        covariance (as ``identify``).

    Returns
    -------
    IdentificationResult
        ``solver`` holds ``status`` (``converged`` only when the checks of
        the module docstring pass), ``success``, ``reasons``, ``iterations``,
        ``ipopt_status``, ``max_defect``, ``ss_gap``, ``gn_decrement``.

    Raises
    ------
    UnidentifiableError
        When the identifiability check fails and not ``allow_unidentifiable``.
    DataError
        Unknown parameter names, start values outside bounds, bad ``x0``, no data.
    SolverError
        Non-finite simulation at the start point.
    """
    t_start = _time.perf_counter()
    datasets = [data] if isinstance(data, Dataset) else list(data)
    if not datasets:
        raise DataError("no data: give at least one log")
    table = model.parameters
    m = model.without_delays()
    free_l, fixed_d = _check_names(model, free, dict(fixed or {}), dict(start or {}))
    start_d = dict(start or {})
    nf = len(free_l)
    x0_start = _x0_list(model, x0, len(datasets))
    p_start = table.vector({**fixed_d, **start_d})
    if substeps is None:
        d0 = datasets[0]
        substeps = choose_substeps(model, d0.time, d0.inputs, d0.hold, p_start, x0_start[0])
    substeps = int(substeps)
    exps = []
    for ds in datasets:
        n = ds.time.size
        k = nodes_every if nodes_every is not None else max(10, int(math.ceil((n - 1) / 100)))
        if int(k) < 1:
            raise DataError(f"nodes_every must be >= 1, got {k}")
        exps.append(_Experiment(model, ds, substeps, int(k)))
    meas_map = measured_state_map(model)

    # --- initial guesses: measured states from the log, the rest from a simulation at the start ---------
    x0_guess, X_guess = [], []
    for e, xs in zip(exps, x0_start):
        xg = xs.copy()
        if fit_x0:
            for on, sn in meas_map.items():
                if on in e.data.outputs:
                    xg[model.state_names.index(sn)] = float(e.data.outputs[on][0])
        X = e.ol.states(p_start, xg)  # (N, nx)
        if not np.all(np.isfinite(X)):
            raise SolverError(f"simulation at the start point is not finite ({e.data.path}; check start values, "
                              "hold, substeps)")
        for on, sn in meas_map.items():
            if on in e.data.outputs:
                X[:, model.state_names.index(sn)] = e.data.outputs[on][:e.N]
        x0_guess.append(xg)
        X_guess.append(X)

    # --- single-shooting problems (identifiability before the fit, checks and covariance after) -----------
    probs = [_Problem(model, e.data, free_l, fixed_d, substeps, fit_x0, xg, 1.0 / e.sig, compile=compile)
             for e, xg in zip(exps, x0_guess)]
    theta0 = probs[0].theta0(start_d, x0_guess[0])[:nf]
    lb, ub = probs[0].lb[:nf], probs[0].ub[:nf]
    r, J = _stacked(probs, theta0, x0_guess, nf, True)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise SolverError("simulation at the start point is not finite (check start values, hold, substeps)")
    measured_all = sorted({n for e in exps for n in e.out_names}, key=model.output_names.index)
    ident = identifiability(J, free_l, nf)
    if ident["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(_unidentifiable_message(model, ident, measured_all), ident["unidentifiable"])
    t_check = _time.perf_counter()

    # --- the NLP ------------------------------------------------------------------------------------------
    th = ca.MX.sym("theta", nf)
    pe = []
    for i, par in enumerate(table):
        pe.append(par.from_scaled(th[free_l.index(par.name)]) if par.name in free_l else ca.MX(fixed_d[par.name]))
    pvec = ca.vertcat(*pe)
    zs, g_parts, lbz, ubz, z0 = [th], [], [lb], [ub], [theta0]
    res_parts, wsyms, wvals, scales = [], [], [], []
    m_total = sum(e.N * len(e.out_idx) for e in exps)
    for ie, (e, X) in enumerate(zip(exps, X_guess)):
        nx = m.nx
        sx = np.sqrt(np.mean(X[e.nodes] ** 2, axis=0))
        sx = np.where(np.isfinite(sx) & (sx > 0), sx, 1.0)
        sx = np.maximum(sx, 1e-9 * max(float(np.max(sx)), 1e-300))
        scales.append(sx)
        Z = ca.MX.sym(f"z{ie}", nx, e.K)
        S = ca.diag(ca.DM(sx)) @ Z
        zs.append(ca.vec(Z))
        zg = (X[e.nodes] / sx).T
        if fit_x0:
            lbz.append(np.full(nx * e.K, -np.inf))
            ubz.append(np.full(nx * e.K, np.inf))
        else:
            zg[:, 0] = x0_guess[ie] / sx
            lo = np.full((nx, e.K), -np.inf)
            hi = np.full((nx, e.K), np.inf)
            lo[:, 0] = hi[:, 0] = zg[:, 0]
            lbz.append(lo.T.ravel())
            ubz.append(hi.T.ravel())
        z0.append(zg.T.ravel())  # column-major vec of (nx, K)
        seg = _segment_function(model, e.ol, e.k).map(e.K)
        st, tt, uu, mask = _padded(e)
        Xend, Y = seg(S, ca.DM(st), ca.DM(tt), ca.DM(uu), ca.repmat(pvec, 1, e.K))
        if e.K > 1:
            g_parts.append(ca.vec((Xend[:, :e.K - 1] - S[:, 1:]) / ca.repmat(ca.DM(sx), 1, e.K - 1)))
        y0 = m.h(float(e.ol.time[0]), S[:, 0], ca.DM(e.ol.inputs[0]), pvec)
        keep = np.flatnonzero(mask)
        Ysim = ca.horzcat(y0[e.out_idx], Y[e.out_idx, :][:, keep.tolist()])
        w = ca.MX.sym(f"w{ie}", len(e.out_idx))
        wsyms.append(w)
        wvals.append(1.0 / e.sig)
        res_parts.append(ca.vec(ca.repmat(w, 1, e.N) * (ca.DM(e.Ymeas) - Ysim)))
    z = ca.vertcat(*zs)
    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    wall_sym = ca.vertcat(*wsyms)
    res = ca.vertcat(*res_parts)
    f = 0.5 * ca.sumsqr(res) / m_total
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": tol, "ipopt.constr_viol_tol": tol,
            "ipopt.max_iter": int(max_iter), "ipopt.mu_strategy": "adaptive", "ipopt.sb": "yes"}
    solver = ca.nlpsol("ms_nlp", "ipopt", {"x": z, "f": f, "g": g, "p": wall_sym}, opts)
    defect_fn = ca.Function("ms_defect", [z], [g])
    split_nodes = []
    off = nf
    for e in exps:
        split_nodes.append((off, e.K))
        off += m.nx * e.K
    lbz_v = np.concatenate(lbz)
    ubz_v = np.concatenate(ubz)
    zk = np.concatenate(z0)
    ng = int(g.numel())

    def solve(zinit: np.ndarray, wv: list[np.ndarray]) -> tuple[np.ndarray, dict[str, Any]]:
        if progress is not None:
            progress(f"identify: multiple shooting, IPOPT on {zinit.size} variables, {ng} continuity constraints")
        sol = solver(x0=zinit, lbx=lbz_v, ubx=ubz_v, lbg=np.zeros(ng), ubg=np.zeros(ng),
                     p=np.concatenate(wv))
        st = solver.stats()
        out = np.asarray(sol["x"]).ravel()
        if progress is not None:
            progress(f"  IPOPT: {st.get('return_status')} after {st.get('iter_count')} iterations")
        return out, {"ipopt_status": str(st.get("return_status")), "ipopt_success": bool(st.get("success")),
                     "iterations": int(st.get("iter_count", 0))}

    def x0_of(zv: np.ndarray) -> list[np.ndarray]:
        return [zv[o:o + m.nx] * sx for (o, _), sx in zip(split_nodes, scales)]

    zk, sinfo = solve(zk, wvals)
    iters = sinfo["iterations"]
    sig_list = [e.sig.copy() for e in exps]
    # re-weight by each output's residual level when a log has several outputs (as identify)
    if any(len(e.out_idx) > 1 for e in exps) and np.all(np.isfinite(zk)):
        rr, _ = _stacked(probs, zk[:nf], x0_of(zk), nf, False)
        changed = False
        off_r = 0
        for i, e in enumerate(exps):
            no = len(e.out_idx)
            blk = rr[off_r:off_r + no * e.N].reshape(no, e.N) * e.sig[:, None]
            off_r += no * e.N
            if no > 1:
                s2o = np.maximum(np.sqrt(np.mean(blk**2, axis=1)), 1e-12 * e.sig)
                if np.any(np.abs(np.log(s2o / e.sig)) > math.log(1.5)):
                    sig_list[i] = s2o
                    changed = True
        if changed:
            for pr, sg in zip(probs, sig_list):
                pr.weights = 1.0 / sg
            wvals = [1.0 / sg for sg in sig_list]
            zk, sinfo = solve(zk, wvals)
            iters += sinfo["iterations"]

    # --- independent checks at the returned point ----------------------------------------------------------
    theta = zk[:nf]
    x0_hat = x0_of(zk)
    reasons = []
    finite = bool(np.all(np.isfinite(zk)))
    max_defect = math.inf
    gap = math.inf
    dec = math.inf
    if finite:
        gv = np.asarray(defect_fn(zk)).ravel()
        max_defect = float(np.max(np.abs(gv))) if gv.size else 0.0
    r, J = _stacked(probs, theta, x0_hat, nf, True) if finite else (None, None)
    if r is not None and np.all(np.isfinite(r)) and np.all(np.isfinite(J)):
        # multiple-shooting residual at the same point (evaluated from the NLP's own expression)
        res_fn = ca.Function("ms_res", [z, wall_sym], [res])
        r_ms = np.asarray(res_fn(zk, np.concatenate(wvals))).ravel()
        # the single-shooting residual is output-major per log; the NLP's is sample-major: compare per log
        gap = 0.0
        off_s = off_m = 0
        for e in exps:
            no = len(e.out_idx)
            a = r[off_s:off_s + no * e.N].reshape(no, e.N)
            b = r_ms[off_m:off_m + no * e.N].reshape(e.N, no).T
            gap = max(gap, float(np.max(np.abs(a - b))))
            off_s += no * e.N
            off_m += no * e.N
        thfull = np.concatenate([theta] + (x0_hat if fit_x0 else []))
        lbf = np.concatenate([lb] + ([np.full(m.nx, -np.inf)] * len(exps) if fit_x0 else []))
        ubf = np.concatenate([ub] + ([np.full(m.nx, np.inf)] * len(exps) if fit_x0 else []))
        active = _active(thfull, J.T @ r, lbf, ubf)
        try:
            dec = _decrement(J, r, active)
        except np.linalg.LinAlgError:
            dec = math.inf
    else:
        active = np.zeros(nf + (m.nx * len(exps) if fit_x0 else 0), dtype=bool)
        reasons.append("non-finite point or simulation at the returned point")
    if not max_defect < _DEFECT_TOL:
        reasons.append(f"continuity defects not closed (largest {max_defect:.2e} of the state scale, "
                       f"tolerance {_DEFECT_TOL:g})")
    if not gap < _GAP_TOL:
        reasons.append(f"single-shooting simulation from the fitted initial state departs from the shooting "
                       f"trajectory by {gap:.2e} noise levels (tolerance {_GAP_TOL:g})")
    if not dec < _DECREMENT_TOL:
        reasons.append(f"not stationary: Gauss-Newton decrement {dec:.2e} (tolerance {_DECREMENT_TOL:g})")
    if not sinfo["ipopt_success"]:
        reasons.append(f"IPOPT stopped with {sinfo['ipopt_status']}")
    status = "converged" if not reasons else "not_converged"

    # --- covariance and intervals: the LM estimator's Gauss-Newton covariance ---------------------------------
    p_hat = probs[0].params(theta) if finite else p_start.copy()
    std = np.full(len(table), np.nan)
    lo = p_hat.copy()
    hi = p_hat.copy()
    at_bound, undet = [], []
    cov_json = None
    s2 = math.nan
    if r is not None and np.all(np.isfinite(r)) and np.all(np.isfinite(J)):
        mres, nth = J.shape
        s2 = float(r @ r) / max(mres - nth, 1)
        cov, undetermined = _covariance(J, s2, active)
        for i, n in enumerate(free_l):
            kk = table.index(n)
            par = table[n]
            if active[i]:
                at_bound.append(n)
                std[kk], lo[kk], hi[kk] = math.nan, math.nan, math.nan
                continue
            if undetermined[i]:
                undet.append(n)
                std[kk], lo[kk], hi[kk] = math.inf, par.lower, par.upper
                continue
            ss = math.sqrt(max(cov[i, i], 0.0))
            std[kk] = p_hat[kk] * math.log(10.0) * ss if par.scale == "log" else par.typical * ss
            with np.errstate(over="ignore"):
                lo[kk] = max(par.from_scaled(theta[i] - _Z95 * ss), par.lower)
                hi[kk] = min(par.from_scaled(theta[i] + _Z95 * ss), par.upper)
        det = [i for i in range(nf) if not active[i] and not undetermined[i]]
        if det:
            dpdth = np.array([p_hat[table.index(free_l[i])] * math.log(10.0) if table[free_l[i]].scale == "log"
                              else table[free_l[i]].typical for i in det])
            C = cov[np.ix_(det, det)] * np.outer(dpdth, dpdth)
            cov_json = {"names": [free_l[i] for i in det], "matrix": (0.5 * (C + C.T)).tolist()}
    if at_bound:
        reasons.append(f"held at a bound: {', '.join(at_bound)}")
    if undet:
        reasons.append(f"undetermined: {', '.join(undet)}")
    success = status == "converged" and not at_bound and not undet and bool(
        np.all(np.isfinite(std[[table.index(n) for n in free_l]])))

    # --- fit quality (single-shooting outputs from the fitted initial states, unweighted) ---------------------
    rmse, nrmse, per = {}, {}, []
    sq = {n: [0.0, 0, []] for n in measured_all}
    for e, xh in zip(exps, x0_hat):
        Ysim = e.ol.outputs(p_hat, xh)[:, e.out_idx].T if finite else np.full_like(e.Ymeas, np.nan)
        d = {}
        for j, n in enumerate(e.out_names):
            err = e.Ymeas[j] - Ysim[j]
            d[n] = float(np.sqrt(np.mean(err**2)))
            sq[n][0] += float(np.sum(err**2))
            sq[n][1] += err.size
            sq[n][2].append(e.Ymeas[j])
        per.append({"data": e.data.path, "rmse": d})
    for n, (s, c, ys) in sq.items():
        rmse[n] = math.sqrt(s / c) if c else math.nan
        sd = float(np.std(np.concatenate(ys)))
        nrmse[n] = 100.0 * rmse[n] / sd if sd > 0 else math.nan
    fit = {"rmse": rmse, "nrmse_percent": nrmse}
    if len(exps) > 1:
        fit["per_dataset"] = per
    wall = _time.perf_counter() - t_start
    solver_json = {"status": status, "success": bool(success), "reasons": reasons, "iterations": int(iters),
                   "wall_s": float(wall), "gn_decrement": float(dec), "max_defect": float(max_defect),
                   "ss_gap": float(gap), "ipopt_status": sinfo["ipopt_status"],
                   "method": "multiple shooting (CasADi NLP, IPOPT, exact Hessian)"}
    ident_json = {k: ident[k] for k in ("singular_values", "condition_number", "unidentifiable", "directions",
                                        "kinds")}
    info_json = {"data": [e.data.path for e in exps] if len(exps) > 1 else exps[0].data.path,
                 "hold": exps[0].data.hold if len(exps) == 1 else [e.data.hold for e in exps],
                 "hold_reason": exps[0].data.hold_reason if len(exps) == 1 else [e.data.hold_reason for e in exps],
                 "substeps": substeps, "samples": int(sum(e.N for e in exps)),
                 "noise_std": ({n: float(s) for n, s in zip(exps[0].out_names, sig_list[0])} if len(exps) == 1
                               else [{n: float(s) for n, s in zip(e.out_names, sg)} for e, sg in zip(exps, sig_list)]),
                 "fit_x0": bool(fit_x0), "state_names": model.state_names, "s2": s2,
                 "allow_unidentifiable": bool(allow_unidentifiable), "at_bound": at_bound, "undetermined": undet,
                 "nodes_every": [e.k for e in exps] if len(exps) > 1 else exps[0].k,
                 "shooting_nodes": int(sum(e.K for e in exps)),
                 "x0_per_dataset": [[float(v) for v in xh] for xh in x0_hat],
                 "compile": probs[0].compile_info,
                 "timing_s": {"setup": float(t_check - t_start), "fit": float(_time.perf_counter() - t_check)}}
    return IdentificationResult(model.name, table.names, p_hat, list(free_l), std, lo, hi, x0_hat[0], ident_json,
                                fit, solver_json, info_json, cov_json)
