"""Batch grey-box identification by simulation (output) error.

The estimator is a bounded Levenberg-Marquardt on the simulation error of the
open-loop CasADi simulator (:mod:`idkit.identification.openloop`), with exact sensitivities
of the whole simulation by CasADi forward AD through ``mapaccum``:

* decision vector: the free parameters on their declared scale
  (``Parameter.scale``: ``log`` -> ``log10 p``, ``lin`` -> ``p / |nominal|``),
  plus, by default, the initial state (a nuisance: logs rarely start at rest);
* residual: measured minus simulated outputs, each output weighted by
  ``1/sigma_j`` (noise level estimated from the data, re-estimated from the
  residuals after a first fit when there are several outputs);
* bounds: the declared bounds, mapped to the scaled variables; steps are
  projected onto them;
* convergence is checked here, not taken from a flag: the Gauss-Newton
  decrement ``r'J (J'J)^+ J'r / r'r`` (the share of the residual the
  linearised model could still remove) must be below ``1e-8`` or the
  scaled step below ``1e-8``.

Identifiability is checked *before* fitting: the SVD of the noise-weighted
output sensitivities to the scaled free parameters at the start point, after
projecting out what the initial state can explain.  A singular value below
``1e-7`` of the largest (structural: a direction that leaves the outputs
unchanged) or below ``1`` (practical: a 1-sigma uncertainty of that
combination larger than one scaled unit, i.e. a decade for a log parameter or
100 % of the nominal for a linear one) flags the combination named by the
right singular vector; :class:`~idkit.errors.UnidentifiableError` is raised
unless ``allow_unidentifiable``.

After fitting, the Gauss-Newton covariance ``s^2 (J'J)^{-1}`` (``s^2`` the
weighted residual variance) gives standard deviations and 95 % intervals (on
the scaled variable, mapped back, so log parameters get multiplicative
intervals; clipped to the declared bounds).  The inverse is taken by the SVD
of the column-scaled Jacobian; a parameter with a component along a
direction of singular value below ``1e-7`` of the largest gets an *infinite*
standard deviation and its bounds as interval (a pseudo-inverse would report
zero variance there), and a parameter held at a bound by the data gets none.

Speed: the simulation and its sensitivities are compiled to C once per
model/substeps/free-set structure (:meth:`OpenLoop.compiled_sensitivities`,
cached by :mod:`idkit.simulation.compile`), and a long log whose start point fits badly
is approached by horizon continuation (fits on the first ``N/64, N/16, N/4``
samples first), which avoids the long curved single-shooting valley of an
integrating plant (the EHS position integrates the pump flow).
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.identification.logs import Log, signal_columns
from idkit.errors import DataError, SolverError, UnidentifiableError
from idkit.identification.inputs import HOLDS, choose_hold
from idkit.model import Model
from idkit.identification.openloop import OpenLoop, choose_substeps

__all__ = ["Dataset", "IdentificationResult", "make_dataset", "estimate_noise", "identify",
           "identifiability", "fit_initial_state", "default_fixed"]

_STRUCT_TOL = 1e-7
_PRACT_TOL = 1.0
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class Dataset:
    """Model-ready arrays of one log.

    Attributes
    ----------
    path : str
        Log file.
    time : ndarray (N,)
        Sample times.
    inputs : ndarray (N, nu)
        Inputs in ``model.inputs`` order.
    outputs : dict
        ``{output name: ndarray (N,)}`` for the measured model outputs.
    hold : str
        Input reconstruction.
    hold_reason : str
        Why that reconstruction (``"user"`` when given).
    """

    path: str
    time: np.ndarray
    inputs: np.ndarray
    outputs: dict[str, np.ndarray]
    hold: str
    hold_reason: str


def make_dataset(model: Model, log: Log, mapping: Mapping[str, str] | None = None,
                 hold: str | None = None) -> Dataset:
    """Map a log's columns to ``model``'s inputs and outputs.

    Every model input must have a column; at least one output must.  Outputs
    without a column are treated as unmeasured.

    Raises
    ------
    DataError
        Missing input column, no output column, unknown hold, mapping naming
        an unknown signal or column.
    """
    mapping = dict(mapping or {})
    known = set(model.input_names) | set(model.output_names)
    for sig, col in mapping.items():
        if sig not in known:
            raise DataError(f"--map {col}={sig}: model {model.name} has no input or output {sig!r} "
                            f"(inputs: {', '.join(model.input_names)}; outputs: {', '.join(model.output_names)})",
                            file=log.path)
        if col not in log.columns and col != log.time_column:
            raise DataError(f"--map {col}={sig}: no such column", file=log.path, column=col)
    ins = signal_columns(log, model.input_names, mapping)
    outs = signal_columns(log, model.output_names, mapping, optional=True)
    if not outs:
        raise DataError(f"no column for any output of model {model.name} "
                        f"(outputs: {', '.join(model.output_names)}; use --map COLUMN=output)", file=log.path)
    u = np.column_stack([ins[n] for n in model.input_names]) if model.nu else np.zeros((log.n, 0))
    if hold is None:
        h, why = choose_hold(log.time, u)
    else:
        if hold not in HOLDS:
            raise DataError(f"unknown hold {hold!r} (choose from {', '.join(HOLDS)})")
        if hold == "bandlimited" and not log.uniform:
            raise DataError("band-limited hold needs uniform sampling", file=log.path, column=log.time_column)
        h, why = hold, "user"
    return Dataset(log.path, log.time, u, outs, h, why)


def default_fixed(model: Model) -> dict[str, float]:
    """Parameters held at their nominal values when the user names no free set.

    Empty for every model except the EHS of paper 004 (``ehs_pump``, both
    forms), where the default free set is the 8 of Section 4's 10 uncertain
    parameters (Xi_0 ... Xi_4: M, b1, b23, b4, V10, V20, C_cli, C_cpil, D1,
    1/beta_e) that an open-loop log of ``x, v, P1, P2`` identifies:

    * ``A1, A2, d_f, K_dr``: Table 2's manufacturer constants (known);
    * ``C_cpil``: its flow ``C_cpil K_dr u'`` is below 1e-6 of the pump flow
      ``D1 K_dr u`` for any input the pump can follow (structurally
      unidentifiable; the model docstring says so);
    * ``b4``: the friction of (15)-(16) is ``b23 v + b4 tanh(v)`` with the
      standard ``tanh`` (lam2 = 2 s/m), and at the velocities the pump can
      reach (|v| < 0.14 m/s at 16 l/min) ``tanh(v) = v (1 - v^2/3 + ...)``
      differs from ``v`` by less than 0.7 %: only ``b23 + b4`` is determined
      (the SVD check finds the ``b23, b4`` direction at 5e-8 of the largest
      singular value on data/ehs_random.csv).  ``b4`` is held at Section 4's
      532 N and ``b23`` absorbs the rest.

    Naming ``--free`` (or ``free=``) overrides this.
    """
    if model.name in ("ehs_pump", "ehs_pump_control"):
        names = ("A1", "A2", "d_f", "K_dr", "C_cpil", "b4")
        return {n: float(model.parameters[n].nominal) for n in names if n in model.parameters}
    return {}


def estimate_noise(y: np.ndarray) -> float:
    """Noise standard deviation of a sampled signal from its third differences.

    ``median(|Delta^3 y|) / (0.6745 sqrt(20))``, floored at ``1e-9`` of the
    signal's RMS (noise-free logs).
    """
    y = np.asarray(y, dtype=float)
    d3 = np.diff(y, 3)
    s = float(np.median(np.abs(d3)) / (0.6745 * math.sqrt(20.0)))
    floor = 1e-9 * max(float(np.sqrt(np.mean(y**2))), 1e-300)
    return max(s, floor)


@dataclass
class IdentificationResult:
    """What :func:`identify` found (``to_json`` gives the ``result.json`` layout).

    Attributes
    ----------
    model : str
        Model name.
    names : list of str
        All parameter names (declaration order).
    values : ndarray
        Estimated (free) and given (fixed) values.
    free : list of str
        Names of the estimated parameters.
    std, ci_low, ci_high : ndarray
        Standard deviations and 95 % intervals (``nan``/value for fixed ones).
    x0 : ndarray
        Initial state used (estimated when ``fit_x0``).
    identifiability : dict
        ``singular_values``, ``condition_number``, ``unidentifiable``.
    fit : dict
        ``rmse`` and ``nrmse_percent`` per measured output.
    solver : dict
        ``status, success, iterations, wall_s`` and the convergence measures.
    info : dict
        Hold, substeps, noise levels, data file.
    covariance : dict or None
        ``{"names": [...], "matrix": [[...]]}``: Gauss-Newton covariance, in physical
        units (first-order map from the scaled variables), of the free parameters that
        the data determine (neither at a bound nor undetermined).
    """

    model: str
    names: list[str]
    values: np.ndarray
    free: list[str]
    std: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    x0: np.ndarray
    identifiability: dict[str, Any]
    fit: dict[str, Any]
    solver: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)
    covariance: dict[str, Any] | None = None

    def value(self, name: str) -> float:
        """Value of parameter ``name``."""
        return float(self.values[self.names.index(name)])

    def to_json(self) -> dict[str, Any]:
        """The ``result.json`` dictionary."""
        params = {}
        for i, n in enumerate(self.names):
            fixed = n not in self.free
            params[n] = {
                "value": float(self.values[i]),
                "std": None if fixed or not math.isfinite(self.std[i]) else float(self.std[i]),
                "ci95": None if fixed or not (math.isfinite(self.ci_low[i]) and math.isfinite(self.ci_high[i]))
                else [float(self.ci_low[i]), float(self.ci_high[i])],
                "fixed": fixed,
            }
        return {
            "model": self.model,
            "parameters": params,
            "identifiability": self.identifiability,
            "fit": self.fit,
            "solver": self.solver,
            "x0": [float(v) for v in self.x0],
            "info": self.info,
            "covariance": self.covariance,
        }


class _Problem:
    """Residual and Jacobian functions of the scaled decision vector."""

    def __init__(self, model: Model, data: Dataset, free: Sequence[str], fixed: Mapping[str, float],
                 substeps: int, fit_x0: bool, x0: np.ndarray, weights: np.ndarray,
                 horizon: int | None = None, compile: bool | None = None) -> None:
        self.model = model
        self.table = model.parameters
        self.free = list(free)
        self.fit_x0 = fit_x0
        self.ol = OpenLoop(model, data.time, data.inputs, data.hold, substeps, horizon=horizon)
        self.out_names = [n for n in model.output_names if n in data.outputs]
        self.out_idx = [model.output_names.index(n) for n in self.out_names]
        N = self.ol.n
        self.Ymeas = np.column_stack([data.outputs[n][:N] for n in self.out_names])  # (N, no)
        self.weights = np.asarray(weights, dtype=float)
        pfull = self.table.vector(fixed)
        self.pbase = pfull
        self.x0_default = np.asarray(x0, dtype=float)
        nf = len(self.free)
        nx = model.nx
        npar = len(self.table)
        th = ca.SX.sym("theta", nf + (nx if fit_x0 else 0))
        aux = ca.SX.sym("aux", npar + nx)  # fixed parameter values, default initial state
        pe = []
        for i, par in enumerate(self.table):
            if par.name in self.free:
                s = th[self.free.index(par.name)]
                pe.append(10.0**s if par.scale == "log" else s * par.typical)
            else:
                pe.append(aux[i])
        pvec = ca.vertcat(*pe) if pe else ca.SX(0, 1)
        x0e = th[nf:] if fit_x0 else aux[npar:]
        self.aux = np.concatenate([pfull, self.x0_default])
        self._fast = self.ol.compiled_sensitivities(th, aux, pvec, x0e, compile=compile)
        self.compile_info = self._fast.info
        self.n_theta = int(th.numel())
        self.m = N * len(self.out_idx)
        lb, ub = [], []
        for n in self.free:
            par = self.table[n]
            if par.scale == "log":
                lb.append(math.log10(par.lower))
                ub.append(math.log10(par.upper) if math.isfinite(par.upper) else math.inf)
            else:
                lb.append(par.lower / par.typical)
                ub.append(par.upper / par.typical)
        lb += [-math.inf] * (self.n_theta - nf)
        ub += [math.inf] * (self.n_theta - nf)
        self.lb, self.ub = np.array(lb), np.array(ub)

    def theta0(self, start: Mapping[str, float], x0: np.ndarray) -> np.ndarray:
        v = [self.table[n].to_scaled(start.get(n, self.pbase[self.table.index(n)])) for n in self.free]
        if self.fit_x0:
            v += list(np.asarray(x0, dtype=float))
        return np.clip(np.array(v, dtype=float), self.lb, self.ub)

    def params(self, theta: np.ndarray) -> np.ndarray:
        p = self.pbase.copy()
        for i, n in enumerate(self.free):
            p[self.table.index(n)] = self.table[n].from_scaled(theta[i])
        return p

    def x0(self, theta: np.ndarray, default: np.ndarray) -> np.ndarray:
        return np.asarray(theta[len(self.free):], dtype=float) if self.fit_x0 else default

    def eval(self, theta: np.ndarray, with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Weighted residual (output-major, length no*N) and, optionally, its Jacobian."""
        no, N, nth = len(self.out_idx), self.ol.n, self.n_theta
        W = self.weights[:, None]
        if not with_jac:
            Y = self._fast.outputs(theta, self.aux)[self.out_idx]
            return ((self.Ymeas.T - Y) * W).ravel(), None
        Y, dY = self._fast.sensitivities(theta, self.aux)
        Y = Y[self.out_idx]
        ny = self.model.ny
        dY = np.array(dY).reshape(nth, ny, N)[:, self.out_idx, :]  # (nth, no, N)
        r = ((self.Ymeas.T - Y) * W).ravel()
        J = -(dY * W[None]).reshape(nth, no * N).T
        return r, J


def identifiability(J: np.ndarray, names: Sequence[str], n_params: int) -> dict[str, Any]:
    """SVD identifiability analysis of a weighted sensitivity matrix.

    Parameters
    ----------
    J : ndarray (m, n)
        Noise-weighted sensitivities; the first ``n_params`` columns are the
        scaled free parameters, the rest nuisance (initial state), which are
        projected out first.
    names : sequence of str
        Names of the first ``n_params`` columns.
    n_params : int
        Number of parameter columns.

    Returns
    -------
    dict
        ``singular_values`` (descending), ``condition_number``,
        ``unidentifiable`` (list of name lists), ``directions`` (list of
        ``{name: component}``), ``kinds`` ("structural"/"practical").
    """
    Jp = J[:, :n_params]
    Jn = J[:, n_params:]
    if Jn.shape[1]:
        Q, _ = np.linalg.qr(Jn)
        Jp = Jp - Q @ (Q.T @ Jp)
    if n_params == 0:
        return {"singular_values": [], "condition_number": 1.0, "unidentifiable": [], "directions": [], "kinds": []}
    _, s, Vt = np.linalg.svd(Jp, full_matrices=False)
    smax = float(s[0]) if s.size else 0.0
    groups, dirs, kinds = [], [], []
    for i in range(s.size):
        structural = s[i] <= _STRUCT_TOL * smax or smax == 0.0
        practical = s[i] < _PRACT_TOL
        if not (structural or practical):
            continue
        v = Vt[i]
        v = v * np.sign(v[np.argmax(np.abs(v))])
        big = np.abs(v) >= 0.2 * np.max(np.abs(v))
        groups.append([names[j] for j in range(n_params) if big[j]])
        dirs.append({names[j]: float(round(v[j], 4)) for j in range(n_params) if big[j]})
        kinds.append("structural" if structural else "practical")
    cond = float(smax / s[-1]) if s[-1] > 0 else math.inf
    return {"singular_values": [float(x) for x in s], "condition_number": cond, "unidentifiable": groups,
            "directions": dirs, "kinds": kinds}


def _unidentifiable_message(model: Model, ident: dict[str, Any], measured: Sequence[str]) -> str:
    parts = []
    for grp, d, kind in zip(ident["unidentifiable"], ident["directions"], ident["kinds"]):
        combo = " ".join(f"{c:+.2f}*{n}" for n, c in d.items())
        first = grp[0]
        nom = model.parameters[first].nominal
        parts.append(f"{', '.join(grp)} ({kind}: moving along [{combo}] in scaled units leaves the outputs "
                     f"{'unchanged' if kind == 'structural' else 'within the noise'}; fix one, e.g. --fix {first}={nom:g})")
    return (f"free parameters of {model.name} cannot be identified from the measured outputs "
            f"{', '.join(measured)}: " + "; ".join(parts)
            + ", or measure another output; --allow-unidentifiable overrides")


def _continuation_horizons(n: int, cost_per_sample: float) -> list[int]:
    """Prefix lengths for horizon continuation.

    None when the log is short or the start point is within reach of a plain
    fit: weighted RMS residual below 100 noise levels (measured: the piezo
    benchmark start 20-30 % off is at 20 and converges in 6 iterations
    directly, continuation would triple its cost; the EHS start 20-30 % off is
    at 670 and crawls for > 100 iterations without it).  Else
    ``n/64, n/16, n/4`` samples (each >= 200).
    """
    if n < 2000 or cost_per_sample < 1e4:
        return []
    return [h for h in (n // 64, n // 16, n // 4) if h >= 200]


def _active(theta: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Variables held at a bound by the gradient ``g = J'r`` of ``|r|^2 / 2`` (descent is ``-g``)."""
    tol = 1e-10 * np.maximum(1.0, np.abs(theta))
    return ((theta <= lb + tol) & (g > 0)) | ((theta >= ub - tol) & (g < 0))


def _colscale(J: np.ndarray) -> np.ndarray:
    """Column norms of ``J`` (floored), the Jacobi scaling used by every linear solve here."""
    d = np.sqrt(np.sum(J * J, axis=0))
    return np.maximum(d, 1e-300 + 1e-14 * (np.max(d) if d.size else 0.0))


def _lm(prob: _Problem, theta: np.ndarray, *, max_iter: int, progress: Callable[[str], None] | None,
        t_start: float, first: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Bounded Levenberg-Marquardt with independent convergence checks.

    Variables at a bound that the gradient pushes outward are held (active
    set) and excluded from the step and from the convergence measure; all
    linear algebra is on the Jacobi-scaled Jacobian (column norms), so the
    initial state in SI units next to log-scaled parameters does not spoil
    the conditioning.
    """
    r, J = prob.eval(theta, True) if first is None else first
    cost = float(r @ r)
    lam = 1e-3
    status = "max_iterations"
    it = 0
    dec = math.inf
    step = math.inf
    announced = False
    rel = math.inf
    for it in range(1, max_iter + 1):
        g = J.T @ r  # gradient of |r|^2 / 2 (J = dr/dtheta)
        act = _active(theta, g, prob.lb, prob.ub)
        fr = ~act
        d = _colscale(J)
        Js = J[:, fr] / d[fr]
        # Gauss-Newton decrement over the inactive variables
        try:
            gn = np.linalg.lstsq(Js, r, rcond=1e-12)[0] if Js.shape[1] else np.zeros(0)
            dec = float(r @ (Js @ gn)) / max(cost, 1e-300) if Js.shape[1] else 0.0
        except np.linalg.LinAlgError:
            dec = math.inf
        if dec < 1e-8 or (step < 1e-8 and it > 1):
            status = "converged"
            break
        A = Js.T @ Js
        gs = Js.T @ r
        improved = False
        for _ in range(30):
            delta = np.zeros_like(theta)
            try:
                delta[fr] = -np.linalg.solve(A + lam * np.eye(A.shape[0]), gs) / d[fr]
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            cand = np.clip(theta + delta, prob.lb, prob.ub)
            rc, _ = prob.eval(cand, False)
            cc = float(rc @ rc) if np.all(np.isfinite(rc)) else math.inf
            if cc < cost:
                step = float(np.max(np.abs(cand - theta)))
                theta = cand
                lam = max(lam / 3, 1e-12)
                improved = True
                rel = (cost - cc) / max(cost, 1e-300)
                cost = cc
                break
            lam *= 4
        if not improved:
            status = "stalled"
            break
        r, J = prob.eval(theta, True)
        cost = float(r @ r)
        el = _time.perf_counter() - t_start
        if progress is not None and el > 2.0:
            if not announced:
                progress("identify: fitting (Levenberg-Marquardt, simulation error)")
                announced = True
            progress(f"  iter {it:3d}  cost {cost:.6e}  lambda {lam:.1e}  step {step:.1e}  "
                     f"rel.decrease {rel:.1e}  {el:.1f} s")
        if rel < 1e-12 and step < 1e-10:
            status = "converged"
            break
    act = _active(theta, J.T @ r, prob.lb, prob.ub)
    return theta, {"status": status, "iterations": it, "gn_decrement": dec, "last_step": step, "cost": cost,
                   "J": J, "r": r, "active": act}


def _covariance(J: np.ndarray, s2: float, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton covariance ``s2 (J'J)^{-1}`` by the SVD of the Jacobi-scaled ``J``.

    Directions with a singular value below ``1e-7`` of the largest are not
    determined by the data: instead of truncating them (a pseudo-inverse
    would report *zero* variance along them), every variable with a
    component there gets an infinite variance.  Variables held at a bound
    (``active``) are excluded and get ``nan``.  Returns ``(cov, undetermined)``.
    """
    n = J.shape[1]
    cov = np.full((n, n), np.nan)
    und = np.zeros(n, dtype=bool)
    fr = ~active
    if not np.any(fr):
        return cov, und
    d = _colscale(J[:, fr])
    _, s, Vt = np.linalg.svd(J[:, fr] / d, full_matrices=False)
    ok = s > _STRUCT_TOL * s[0]
    V = Vt[ok].T
    C = (V / s[ok] ** 2) @ V.T * s2 / np.outer(d, d)
    bad = np.any(np.abs(Vt[~ok]) > 1e-3, axis=0) if np.any(~ok) else np.zeros(int(fr.sum()), dtype=bool)
    np.fill_diagonal(C, np.where(bad, np.inf, np.diag(C)))
    idx = np.flatnonzero(fr)
    cov[np.ix_(idx, idx)] = C
    und[idx] = bad
    return cov, und


def identify(model: Model, data: Dataset, *, free: Sequence[str] | None = None,
             fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
             fit_x0: bool = True, x0: Sequence[float] | None = None, substeps: int | None = None,
             allow_unidentifiable: bool = False, max_iter: int = 100,
             progress: Callable[[str], None] | None = None, continuation: bool = True,
             compile: bool | None = None) -> IdentificationResult:
    """Fit the free parameters of ``model`` to ``data`` by simulation error.

    Parameters
    ----------
    model : Model
        Plant model (nominal values are the start point unless ``start``).
    data : Dataset
        From :func:`make_dataset`.
    free : sequence of str, optional
        Parameters to estimate (default: all not in ``fixed`` nor in
        :func:`default_fixed`).
    fixed : dict, optional
        ``{name: value}`` held fixed.
    start : dict, optional
        Start values of free parameters (default: nominal).
    fit_x0 : bool
        Estimate the initial state as well (default true).
    x0 : sequence of float, optional
        Initial state (start value when ``fit_x0``); model default otherwise.
    substeps : int, optional
        RK4 steps per sample; chosen by :func:`~idkit.identification.openloop.choose_substeps`
        when omitted.
    allow_unidentifiable : bool
        Fit even when the identifiability check fails.
    max_iter : int
        Levenberg-Marquardt iterations.
    progress : callable, optional
        Called with one line per iteration once the fit has run for 2 s.
    continuation : bool
        When the start point fits badly (weighted RMS residual above 100) on a
        long log, fit growing prefixes of the log first (``N/64, N/16, N/4``
        samples) and start the full fit from there.
    compile : bool, optional
        Compile the simulation and its sensitivities with the C compiler
        (default: when one is available; cached).

    Raises
    ------
    UnidentifiableError
        When the identifiability check fails and not ``allow_unidentifiable``.
    DataError
        Unknown parameter names, start values outside bounds.
    SolverError
        Non-finite simulation at the start point.
    """
    t_start = _time.perf_counter()
    table = model.parameters
    fixed = dict(fixed or {})
    start = dict(start or {})
    for n in list(fixed) + list(start) + list(free or []):
        if n not in table:
            raise DataError(f"unknown parameter {n!r} of model {model.name} (known: {', '.join(table.names)})")
    if free is None:
        fixed = {**default_fixed(model), **fixed}
        free = [n for n in table.names if n not in fixed]
    else:
        free = [n for n in table.names if n in set(free)]
        for n in table.names:
            if n not in free and n not in fixed:
                fixed[n] = table[n].nominal
    both = set(free) & set(fixed)
    if both:
        raise DataError(f"parameters both fixed and free: {', '.join(sorted(both))}")
    for n, v in {**start, **fixed}.items():
        par = table[n]
        if not (par.lower <= v <= par.upper):
            raise DataError(f"value {v:g} of {n} outside its bounds [{par.lower:g}, {par.upper:g}]")
    x0v = model.x0 if x0 is None else np.asarray(x0, dtype=float)
    measured = [n for n in model.output_names if n in data.outputs]
    sig = np.array([estimate_noise(data.outputs[n]) for n in measured])
    p_start = table.vector({**fixed, **start})
    if substeps is None:
        substeps = choose_substeps(model, data.time, data.inputs, data.hold, p_start, x0v)
    prob = _Problem(model, data, free, fixed, substeps, fit_x0, x0v, 1.0 / sig, compile=compile)
    theta = prob.theta0(start, x0v)
    r, J = prob.eval(theta, True)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise SolverError("simulation at the start point is not finite (check start values, hold, substeps)")
    ident = identifiability(J, free, len(free))
    if ident["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(_unidentifiable_message(model, ident, measured), ident["unidentifiable"])
    t_check = _time.perf_counter()
    horizons = _continuation_horizons(prob.ol.n, float(r @ r) / max(r.size, 1)) if continuation else []
    first = (r, J)
    for h in horizons:
        # horizon continuation: single shooting over a long record of an integrating plant (the EHS
        # position integrates the pump flow) has a long curved valley from a start 20-30 % off;
        # fits over growing prefixes of the log walk it cheaply (short records, compiled and cached)
        sub = _Problem(model, data, free, fixed, substeps, fit_x0, x0v, prob.weights, horizon=h, compile=compile)
        theta, _ = _lm(sub, theta, max_iter=min(max_iter, 15), progress=progress, t_start=t_start)
        first = None
    theta, info = _lm(prob, theta, max_iter=max_iter, progress=progress, t_start=t_start, first=first)
    iters = info["iterations"]
    if len(measured) > 1:
        # re-weight by the residual level of each output, then refine (same compiled functions)
        N = prob.ol.n
        res_out = (info["r"].reshape(len(measured), N) / prob.weights[:, None])
        sig2 = np.maximum(np.sqrt(np.mean(res_out**2, axis=1)), 1e-12 * sig)
        if np.any(np.abs(np.log(sig2 / sig)) > math.log(1.5)):
            prob.weights = 1.0 / sig2
            theta, info = _lm(prob, theta, max_iter=max_iter, progress=progress, t_start=t_start)
            iters += info["iterations"]
            sig = sig2
    J, r = info["J"], info["r"]
    p_hat = prob.params(theta)
    x0_hat = prob.x0(theta, x0v)
    m, nth = J.shape
    s2 = float(r @ r) / max(m - nth, 1)
    cov, undetermined = _covariance(J, s2, info["active"])
    std = np.full(len(table), np.nan)
    lo = p_hat.copy()
    hi = p_hat.copy()
    at_bound, undet = [], []
    for i, n in enumerate(free):
        k = table.index(n)
        par = table[n]
        if info["active"][i]:
            # held at a bound by the data: no Gauss-Newton interval
            at_bound.append(n)
            std[k], lo[k], hi[k] = math.nan, math.nan, math.nan
            continue
        if undetermined[i]:
            undet.append(n)
            std[k], lo[k], hi[k] = math.inf, par.lower, par.upper
            continue
        ss = math.sqrt(max(cov[i, i], 0.0))
        if par.scale == "log":
            std[k] = p_hat[k] * math.log(10.0) * ss
        else:
            std[k] = par.typical * ss
        # the interval is clipped to the declared bounds (values outside them are excluded a priori)
        with np.errstate(over="ignore"):
            lo[k] = max(par.from_scaled(theta[i] - _Z95 * ss), par.lower)
            hi[k] = min(par.from_scaled(theta[i] + _Z95 * ss), par.upper)
    # covariance in physical units of the determined free parameters: dp/dtheta is
    # p ln 10 (log scale) or the nominal magnitude (lin scale)
    det = [i for i, n in enumerate(free) if not info["active"][i] and not undetermined[i]]
    cov_json = None
    if det:
        dpdth = np.array([p_hat[table.index(free[i])] * math.log(10.0) if table[free[i]].scale == "log"
                          else table[free[i]].typical for i in det])
        C = cov[np.ix_(det, det)] * np.outer(dpdth, dpdth)
        C = 0.5 * (C + C.T)
        cov_json = {"names": [free[i] for i in det], "matrix": C.tolist()}
    # final fit quality on the unweighted outputs
    Ysim = prob.ol.outputs(p_hat, x0_hat)[:, prob.out_idx]
    rmse, nrmse = {}, {}
    for j, n in enumerate(measured):
        e = prob.Ymeas[:, j] - Ysim[:, j]
        rmse[n] = float(np.sqrt(np.mean(e**2)))
        sd = float(np.std(prob.Ymeas[:, j]))
        nrmse[n] = float(100.0 * rmse[n] / sd) if sd > 0 else math.nan
    wall = _time.perf_counter() - t_start
    success = (info["status"] == "converged" and not at_bound and not undet
               and bool(np.all(np.isfinite(std[[table.index(n) for n in free]]))))
    solver = {"status": info["status"], "success": bool(success), "iterations": int(iters), "wall_s": float(wall),
              "gn_decrement": float(info["gn_decrement"]), "last_step": float(info["last_step"]),
              "method": "levenberg-marquardt (single shooting, CasADi forward AD)"}
    ident_json = {k: ident[k] for k in ("singular_values", "condition_number", "unidentifiable")}
    ident_json["directions"] = ident["directions"]
    ident_json["kinds"] = ident["kinds"]
    info_json = {"data": data.path, "hold": data.hold, "hold_reason": data.hold_reason, "substeps": int(substeps),
                 "samples": int(prob.ol.n), "noise_std": {n: float(s) for n, s in zip(measured, sig)},
                 "fit_x0": bool(fit_x0), "state_names": model.state_names, "s2": s2,
                 "allow_unidentifiable": bool(allow_unidentifiable), "at_bound": at_bound,
                 "undetermined": undet, "compile": prob.compile_info,
                 "timing_s": {"setup": float(t_check - t_start), "fit": float(_time.perf_counter() - t_check)}}
    return IdentificationResult(model.name, table.names, p_hat, list(free), std, lo, hi, x0_hat, ident_json,
                                {"rmse": rmse, "nrmse_percent": nrmse}, solver, info_json, cov_json)


def fit_initial_state(model: Model, data: Dataset, params: np.ndarray, *, x0: Sequence[float] | None = None,
                      substeps: int | None = None, max_iter: int = 30) -> np.ndarray:
    """Least-squares initial state of ``model`` on ``data`` with the parameters held at ``params``.

    Used by ``idkit predict`` (logs rarely start at rest); only ``nx`` numbers are fitted.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log.
    params : ndarray
        Full parameter vector (held).
    x0 : sequence of float, optional
        Start value of the initial state (model default).
    substeps : int, optional
        RK4 substeps (automatic choice when omitted).
    max_iter : int
        Levenberg-Marquardt iterations.
    """
    x0v = model.x0 if x0 is None else np.asarray(x0, dtype=float)
    names = model.parameters.names
    fixed = dict(zip(names, np.asarray(params, dtype=float)))
    measured = [n for n in model.output_names if n in data.outputs]
    sig = np.array([estimate_noise(data.outputs[n]) for n in measured])
    if substeps is None:
        substeps = choose_substeps(model, data.time, data.inputs, data.hold, np.asarray(params, float), x0v)
    prob = _Problem(model, data, [], fixed, substeps, True, x0v, 1.0 / sig)
    theta, _ = _lm(prob, prob.theta0({}, x0v), max_iter=max_iter, progress=None, t_start=_time.perf_counter())
    return prob.x0(theta, x0v)
