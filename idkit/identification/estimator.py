"""Batch grey-box identification by simulation (output) error.

The estimator fits the free parameters of a model to one or several logs by
a bounded Levenberg-Marquardt on the simulation error of the open-loop CasADi
simulator (:mod:`idkit.identification.openloop`), with exact sensitivities of
the whole simulation by CasADi forward AD:

* decision vector (:mod:`idkit.identification.problem`): the free parameters
  on their declared scale (``log`` -> ``log10 p``, ``lin`` -> ``p / |nominal|``),
  shared by every log, plus each log's own fitted initial-state entries;
* initial states (:mod:`idkit.identification.initial`): where an output
  measures a state, its start value is the log's first sample; ``x0=``
  gives values, ``fix_x0=``/``free_x0=``/``fit_x0=`` hold or fit each state;
  fitted entries are bounded by the model's declaration (e.g. Lemma 1 of 000
  for the Bouc-Wen state) and reported with their intervals;
* residual: measured minus simulated outputs, each output weighted by
  ``1/sigma_j`` (noise level estimated from the data, or given, re-estimated
  from the residuals after a first fit when a log has several outputs);
* global strategy (:mod:`idkit.identification.multistart`): local fits from
  the user's start and from space-filling starts, in parallel, stopped once
  several agree; the result says how many starts reached the best minimum;
* a long log whose start point fits badly is approached by horizon
  continuation (fits on the first ``N/64, N/16, N/4`` samples first);
* verdict (:mod:`idkit.identification.verdict`): ``"converged"`` only when the
  stationarity test, the lack-of-fit test (residuals at each output's noise
  level), the model's declared constraints and the finiteness checks all
  pass; otherwise ``"rejected"`` with the reasons (the CLI exits with 5);
* fitted initial states that no output measures start from a fit of the
  initial states alone on the log's first samples (``_prefit_unmeasured``);
* integration error (:mod:`idkit.identification.discretization`): at the
  estimate, the shift twice the RK4 substeps would cause, in standard
  deviations; default substeps are doubled and refitted while it exceeds 0.2.

Identifiability is checked *before* fitting: the SVD of the noise-weighted
output sensitivities to the scaled free parameters at the start point, after
projecting out what the initial states can explain.  A singular value below
``1e-7`` of the largest (structural) or below ``1`` (practical: a 1-sigma
uncertainty of that combination larger than one scaled unit) flags the
combination named by the right singular vector;
:class:`~idkit.errors.UnidentifiableError` is raised unless
``allow_unidentifiable``.

After fitting, the Gauss-Newton covariance ``s^2 (J'J)^{-1}`` gives standard
deviations and 95 % intervals (on the scaled variable, mapped back, so log
parameters get multiplicative intervals; clipped to the declared bounds); a
parameter along a direction the data do not determine gets an infinite
standard deviation (see :func:`idkit.identification.lm.covariance`).  The
residual analysis (:mod:`idkit.identification.residuals`) is in
``result.residuals``.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import DataError, SolverError, UnidentifiableError
from idkit.identification.discretization import SHIFT_WARN_SD, discretization_shift
from idkit.identification.initial import InitialState, initial_bounds, resolve_initial_state
from idkit.identification.inputs import HOLDS, choose_hold
from idkit.identification.lm import STRUCT_TOL as _STRUCT_TOL
from idkit.identification.lm import covariance as _covariance
from idkit.identification.lm import gauss_newton_step
from idkit.identification.lm import levenberg_marquardt as _lm
from idkit.identification.logs import Log, signal_columns
from idkit.identification.multistart import default_workers, run_starts, sobol_starts
from idkit.identification.openloop import choose_substeps
from idkit.identification.problem import ExperimentProblem, StackedProblem
from idkit.identification.residuals import correlation_matrix, information_criteria, output_analysis
from idkit.identification.verdict import (constraint_margins, decide, lack_of_fit, lack_of_fit_tolerance,
                                          whiteness_warnings)
from idkit.model import Model

__all__ = ["resolve_free_fixed", "Dataset", "IdentificationResult", "make_dataset", "estimate_noise", "identify",
           "identifiability", "fit_initial_state", "default_fixed", "METHODS"]

#: Estimators ``identify(method=...)`` accepts.
METHODS: tuple[str, ...] = ("lm", "multiple-shooting")

_PRACT_TOL = 1.0
_Z95 = 1.959963984540054
#: A parameter on a bound is refused when its unconstrained estimate lies more than this many sd beyond it.
_Z_REFUTE = 4.0
#: Most RK4 substeps per sample the integration-error check raises the count to by itself.
_MAX_AUTO_SUBSTEPS = 32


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
        an unknown signal or column, clashing columns (one column read as two
        signals, or a signal that has both a column of its own name and a
        mapped column), a zero-order hold on a model driven by the input rate.
    """
    mapping = dict(mapping or {})
    used: dict[str, str] = {}
    for sig in list(model.input_names) + list(model.output_names):
        col = mapping.get(sig, sig)
        if col not in log.columns:
            continue
        if col in used:
            raise DataError(f"column read as two signals, {used[col]} and {sig} (clashing columns; "
                            f"fix the --map)", file=log.path, column=col)
        used[col] = sig
        if sig in mapping and mapping[sig] != sig and sig in log.columns:
            raise DataError(f"signal {sig} has a column of its own name and is also mapped from column "
                            f"{mapping[sig]!r} (clashing columns: rename one or drop the --map)",
                            file=log.path, column=sig)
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
    if h == "zoh" and model.nu and model.uses_input_rate:
        raise DataError(f"zero-order hold refused for model {model.name}: it is driven by the input rate du/dt, "
                        f"which a held input makes a Dirac impulse at every sample; the simulator would see "
                        f"du/dt = 0 between samples and the rate-driven states (e.g. a rate-independent "
                        f"hysteresis, which jumps at each held step) would never move. Use --hold foh or "
                        f"bandlimited", file=log.path)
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
        Initial state of the first log (fitted entries estimated).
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
    initial_states : list of dict
        Per log: ``data`` and, per state, ``value``, ``fixed``, ``source``, ``std``, ``ci95``.
    residuals : dict
        Residual analysis (:mod:`idkit.identification.residuals`).
    verdict : dict
        ``accepted``, ``reasons``, ``checks`` (:mod:`idkit.identification.verdict`).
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
    initial_states: list[dict[str, Any]] = field(default_factory=list)
    residuals: dict[str, Any] = field(default_factory=dict)
    verdict: dict[str, Any] = field(default_factory=dict)

    @property
    def accepted(self) -> bool:
        """Whether every acceptance check passed (``solver["status"] == "converged"``)."""
        return bool(self.verdict.get("accepted", False))

    def raise_if_rejected(self) -> None:
        """Raise :class:`~idkit.errors.FitRejectedError` naming the reasons when not accepted."""
        from idkit.errors import FitRejectedError

        if not self.accepted:
            reasons = list(self.verdict.get("reasons", ["no verdict"]))
            raise FitRejectedError("fit rejected: " + "; ".join(reasons), reasons)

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
            "initial_states": self.initial_states,
            "verdict": self.verdict,
            "residuals": self.residuals,
        }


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


def _unidentifiable_message(model: Model, ident: dict[str, Any], measured: Sequence[str], *,
                            at: str = "the start point") -> str:
    parts = []
    for grp, d, kind in zip(ident["unidentifiable"], ident["directions"], ident["kinds"]):
        combo = " ".join(f"{c:+.2f}*{n}" for n, c in d.items())
        first = grp[0]
        nom = model.parameters[first].nominal
        parts.append(f"{', '.join(grp)} ({kind}: moving along [{combo}] in scaled units leaves the outputs "
                     f"{'unchanged' if kind == 'structural' else 'within the noise'}; fix one, e.g. --fix {first}={nom:g})")
    return (f"free parameters of {model.name} cannot be identified from the measured outputs "
            f"{', '.join(measured)} (checked at {at}): " + "; ".join(parts)
            + ", or measure another output; --allow-unidentifiable overrides")


def _prefit_unmeasured(model: Model, data: Dataset, init: InitialState, p: np.ndarray, substeps: int,
                       weights: np.ndarray) -> InitialState:
    """Start values of the fitted, unmeasured initial states from a fit on the log's first samples.

    A state no output measures (the piezo velocity and hysteresis state)
    would otherwise start at the model default in every start of the
    multi-start, however far the log's own start is from it (a log that
    starts at speed).  Here the fitted entries of ``init`` are fitted alone,
    with the parameters held at their start values ``p``, on the first
    ``max(50, N/64)`` samples (the first prefix of the horizon continuation),
    inside the declared initial-state bounds; the unmeasured entries take the
    result (measured ones keep their first samples).  Not compiled (a short
    prefix); skipped when there is nothing to do or the fit does not lower
    the prefix's cost.
    """
    unmeasured = np.array([src == "model default" for src in init.source]) & np.asarray(init.free, dtype=bool)
    if not np.any(unmeasured):
        return init
    n = max(50, data.time.size // 64)
    if data.time.size < 2 * n:
        return init
    fixed = dict(zip(model.parameters.names, np.asarray(p, dtype=float)))
    try:
        prob = ExperimentProblem(model, data, [], fixed, substeps, init, weights, horizon=n, compile=False)
        prob.set_x0_bounds(p)
        th0 = prob.theta0({})
        r0, _ = prob.eval(th0, False)
        th, info = _lm(prob, th0, max_iter=30)
    except (np.linalg.LinAlgError, FloatingPointError, RuntimeError):
        return init
    if not (info["status"] != "non-finite" and math.isfinite(info["cost"]) and info["cost"] < float(r0 @ r0)):
        return init
    x = prob.x0(th)
    value = np.where(unmeasured, x, init.value)
    source = [f"fit on the first {n} samples" if u else src for u, src in zip(unmeasured, init.source)]
    return InitialState(value, init.free, source)


def _check_distinct(datasets: Sequence[Dataset], model: Model) -> None:
    """Refuse one experiment given twice (same samples): its noise would count as independent evidence.

    For a model that does not read the time ``t``, the same samples with
    shifted time stamps (absolute against relative time) are the same experiment too.
    """
    timed = bool(ca.depends_on(ca.vertcat(ca.vec(model.rhs), ca.vec(model.y)), model.t)) if model.nx else True
    for j, b in enumerate(datasets):
        for a in datasets[:j]:
            same = (a.time.shape == b.time.shape
                    and (np.array_equal(a.time, b.time)
                         or (not timed and np.allclose(np.diff(a.time), np.diff(b.time), rtol=1e-9, atol=0.0)))
                    and np.array_equal(a.inputs, b.inputs) and a.outputs.keys() == b.outputs.keys()
                    and all(np.array_equal(a.outputs[k], b.outputs[k]) for k in a.outputs))
            if same:
                what = f"{a.path} is given twice" if a.path == b.path else f"{a.path} and {b.path} hold the same samples"
                raise DataError(f"--data: {what}: one experiment counted twice would narrow every interval by "
                                f"sqrt(2); give each experiment once")


def _check_names(model: Model, names: Sequence[str], what: str) -> None:
    table = model.parameters
    for n in names:
        if n in table:
            continue
        if n in model.state_names:
            raise DataError(f"{what} {n}: {n!r} is a state of model {model.name}, not a parameter; give its "
                            f"initial value with --x0 {n}=VALUE (and --fix-x0 {n} to hold it)")
        raise DataError(f"unknown parameter {n!r} of model {model.name} (known: {', '.join(table.names)})")


def _per_log(value: Any, n: int, what: str) -> list[Any]:
    """A per-log option: one value for every log, or a list with one entry per log."""
    if n > 1 and isinstance(value, (list, tuple)) and len(value) == n and all(
            v is None or isinstance(v, (Mapping, list, tuple, np.ndarray)) for v in value):
        return list(value)
    return [value] * n


def _x0_names(model: Model, parts: Sequence[ExperimentProblem]) -> list[str]:
    names = []
    for k, q in enumerate(parts):
        tag = "" if len(parts) == 1 else f"@{k + 1}"
        names += [f"{s}(0){tag}" for s, f in zip(model.state_names, q.x0_free) if f]
    return names


def _stack(model: Model, datasets: Sequence[Dataset], free: Sequence[str], fixed: Mapping[str, float],
           substeps: Sequence[int], inits: Sequence[InitialState], weights: Sequence[np.ndarray],
           horizons: Sequence[int | None], compile: bool | None) -> StackedProblem:
    return StackedProblem([ExperimentProblem(model, d, free, fixed, s, i, w, horizon=h, compile=compile)
                           for d, s, i, w, h in zip(datasets, substeps, inits, weights, horizons)])



def resolve_free_fixed(model: Model, free: Sequence[str] | None, fixed: dict[str, float],
                       start: Mapping[str, float]) -> tuple[list[str], dict[str, float]]:
    """The free parameters (in declaration order) and the fixed values, checked.

    Parameters
    ----------
    model : Model
        The plant.
    free : sequence of str or None
        Parameters to estimate; ``None``: all except :func:`default_fixed` and ``fixed``.
    fixed : dict
        Values to hold (parameters neither free nor fixed are held at their nominal).
    start : mapping
        Start values of free parameters (checked against the bounds).

    Raises
    ------
    DataError
        Unknown names, a parameter both fixed and free, a value outside its bounds.
    """
    table = model.parameters
    _check_names(model, fixed, "--fix")
    _check_names(model, start, "--start")
    _check_names(model, list(free or []), "--free")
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

def identify(model: Model, data: Dataset | Sequence[Dataset], *, free: Sequence[str] | None = None,
             fixed: Mapping[str, float] | None = None, start: Mapping[str, float] | None = None,
             fit_x0: bool = True, x0: Any = None, fix_x0: Sequence[str] = (), free_x0: Sequence[str] = (),
             substeps: int | None = None, allow_unidentifiable: bool = False, max_iter: int = 100,
             progress: Callable[[str], None] | None = None, continuation: bool = True,
             compile: bool | None = None, starts: int | None = None, workers: int | None = None,
             agree: int = 3, spread: float = 1.0, seed: int = 0, noise: Mapping[str, float] | None = None,
             method: str = "lm", **method_options: Any) -> IdentificationResult:
    """Fit the free parameters of ``model`` to one or several logs by simulation error.

    Parameters
    ----------
    model : Model
        Plant model (nominal values are the start point unless ``start``).
    data : Dataset or sequence of Dataset
        From :func:`make_dataset`; several logs share the parameters, each has
        its own initial state, and their columns may differ.
    free : sequence of str, optional
        Parameters to estimate (default: all not in ``fixed`` nor in
        :func:`default_fixed`).
    fixed : dict, optional
        ``{name: value}`` held fixed.
    start : dict, optional
        Start values of free parameters (default: nominal).
    fit_x0 : bool
        Fit the initial states (default true; entries in ``fix_x0`` held).
    x0 : mapping or sequence, optional
        ``{state: value}`` (start value when fitted, value when held), or a
        full vector; for several logs one for all or a list with one per log.
        Unnamed states start at the log's first sample where an output
        measures them, else at the model default.
    fix_x0, free_x0 : sequence of str
        States held at their value / fitted even when ``fit_x0`` is false.
    substeps : int or list of int, optional
        RK4 steps per sample interval.  When omitted: the fewest whose outputs
        agree with twice as many (:func:`~idkit.identification.openloop.choose_substeps`),
        then doubled and refitted while doubling them would move an estimate
        by more than ``SHIFT_WARN_SD`` of its standard deviations
        (:mod:`idkit.identification.discretization`; every log below 32 is
        doubled); given (one for all logs, or one per log): used as is, with
        a warning when the check fails.
    allow_unidentifiable : bool
        Fit even when the identifiability check fails.
    max_iter : int
        Levenberg-Marquardt iterations per local fit.
    progress : callable, optional
        Called with progress lines.
    continuation : bool
        Horizon continuation for a start that fits badly on a long log.
    compile : bool, optional
        Compile the simulation and its sensitivities (default: when a C
        compiler is available; cached).
    starts : int, optional
        Multi-start: largest number of starts (default 8; 1 for a single
        local fit from ``start``).
    workers : int, optional
        Processes for the starts (default: the available cores).
    agree : int
        Stop once this many starts reached the best minimum.
    spread : float
        Half-width, in scaled units, of the box of the space-filling starts.
    seed : int
        Seed of the Sobol starts.
    noise : mapping, optional
        ``{output: sigma}`` noise levels to use instead of the estimate from the data.
    method : {"lm", "multiple-shooting"}
        Estimator; ``"multiple-shooting"`` dispatches to
        :func:`idkit.identification.shooting.identify_multiple_shooting`.
    **method_options
        Passed on to the multiple-shooting estimator.

    Raises
    ------
    UnidentifiableError
        When the identifiability check fails and not ``allow_unidentifiable``.
    DataError
        Unknown parameter or state names, start values outside bounds.
    SolverError
        Non-finite simulation at the start point.
    """
    t_start = _time.perf_counter()
    table = model.parameters
    datasets = [data] if isinstance(data, Dataset) else list(data)
    if not datasets:
        raise DataError("no data: give at least one log")
    if method not in METHODS:
        raise DataError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    _check_distinct(datasets, model)
    if method_options and method != "multiple-shooting":
        raise DataError(f"unknown options for method {method}: {', '.join(sorted(method_options))}")
    start = dict(start or {})
    free, fixed = resolve_free_fixed(model, free, dict(fixed or {}), start)
    noise = dict(noise or {})
    if substeps is not None:
        for v in (substeps if isinstance(substeps, (list, tuple)) else [substeps]):
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
                raise DataError(f"--substeps {v}: must be an integer >= 1")
        if isinstance(substeps, (list, tuple)) and len(substeps) != len(datasets):
            raise DataError(f"substeps: {len(substeps)} values for {len(datasets)} logs")
    for k, v in noise.items():
        if k not in model.output_names:
            raise DataError(f"--noise {k}: model {model.name} has no output {k!r}")
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"--noise {k}={v}: must be positive")
    inits = [resolve_initial_state(model, d.outputs, values=v, fit_x0=fit_x0, fix=fix_x0, free=free_x0,
                                   where=d.path)
             for d, v in zip(datasets, _per_log(x0, len(datasets), "x0"))]
    if method == "multiple-shooting":
        return _dispatch_shooting(model, datasets, free=free, fixed=fixed, start=start, inits=inits,
                                  substeps=substeps, allow_unidentifiable=allow_unidentifiable, progress=progress,
                                  compile=compile, noise=noise, **method_options)
    measured = [[n for n in model.output_names if n in d.outputs] for d in datasets]
    sig0 = [np.array([noise[n] if n in noise else estimate_noise(d.outputs[n]) for n in ms])
            for d, ms in zip(datasets, measured)]
    p_start = table.vector({**fixed, **start})
    given = (list(substeps) if isinstance(substeps, (list, tuple)) else [substeps] * len(datasets)
             if substeps is not None else [None] * len(datasets))
    subs = [int(g) if g is not None else
            choose_substeps(model, d.time, d.inputs, d.hold, p_start, np.clip(i.value, *initial_bounds(model, p_start)))
            for d, i, g in zip(datasets, inits, given)]
    weights = [1.0 / s for s in sig0]
    inits = [_prefit_unmeasured(model, d, i, p_start, s_, w) for d, i, s_, w in zip(datasets, inits, subs, weights)]
    prob = _stack(model, datasets, free, fixed, subs, inits, weights, [None] * len(datasets), compile)
    prob.set_x0_bounds(p_start)
    theta = prob.theta0(start)
    _check_held_x0(model, inits, datasets, p_start)
    r, J = prob.eval(theta, True)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        raise DataError(_nonfinite_start_message(model, free, p_start, inits))
    nf = len(free)
    ident = identifiability(J, free, nf)
    all_measured = sorted({n for m in measured for n in m})
    # structural findings refuse before the fit; a practical-only finding at the start point may be an
    # artefact of a bad start (sensitivities there are not those at the minimum): fit, then decide at the estimate
    ident_s = _only_kind(ident, "structural")
    practical_at_start = bool(ident["unidentifiable"]) and not ident_s["unidentifiable"]
    if ident_s["unidentifiable"] and not allow_unidentifiable:
        raise UnidentifiableError(_unidentifiable_message(model, ident_s, all_measured), ident_s["unidentifiable"])
    if practical_at_start and progress is not None and not allow_unidentifiable:
        progress("identify: practical identifiability problem at the start point ("
                 + "; ".join(", ".join(g) for g in ident["unidentifiable"]) + "): fitting, checking again at the estimate")
    t_check = _time.perf_counter()
    # horizon continuation stages (built once, shared by every start)
    stages: list[StackedProblem] = []
    if continuation:
        qual = [prob.parts[k].ol.n >= 1000 for k in range(len(datasets))]
        if any(qual):
            for div in (64, 16, 4):
                hs = [q.ol.n // div if ok and q.ol.n // div >= 100 else None for q, ok in zip(prob.parts, qual)]
                if any(h is not None for h in hs):
                    sub = _stack(model, datasets, free, fixed, subs, inits, weights, hs, compile)
                    sub.lb, sub.ub = prob.lb.copy(), prob.ub.copy()
                    stages.append(sub)

    def local(th0: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        try:
            th = np.clip(np.asarray(th0, dtype=float), prob.lb, prob.ub)
            r0, J0 = prob.eval(th, True)
            if not (np.all(np.isfinite(r0)) and np.all(np.isfinite(J0))):
                return th, {"cost": math.inf, "status": "non-finite start", "iterations": 0}
            its = 0
            first: tuple[np.ndarray, np.ndarray] | None = (r0, J0)
            # the user's start goes through the prefixes only when it fits badly; a space-filling start
            # always does (cheap screening on short records before the full log)
            screen = not np.array_equal(th, theta) or float(r0 @ r0) / max(r0.size, 1) >= 1e4
            if stages and screen:
                for sub in stages:
                    th, inf = _lm(sub, th, max_iter=min(max_iter, 30), t_start=t_start)
                    its += inf["iterations"]
                first = None
            # a space-filling start gets 40 iterations on the whole log: the best start is polished below
            th, inf = _lm(prob, th, max_iter=max_iter if not screen or np.array_equal(np.asarray(th0), theta)
                          else min(max_iter, 40), t_start=t_start, first=first)
            its += inf["iterations"]
            cost = inf["cost"] if inf["status"] != "non-finite" else math.inf
            return th, {"cost": float(cost), "status": inf["status"], "iterations": its,
                        # not required to be stationary: a start that fits at the noise level is in the basin
                        # that matters, and the best start is polished to stationarity below
                        "at_noise_level": (math.isfinite(cost) and inf["status"] != "non-finite"
                                           and _at_noise_level(prob, inf["r"], sig0))}
        except (np.linalg.LinAlgError, FloatingPointError, RuntimeError) as exc:  # a start that breaks the simulator
            return np.asarray(th0, dtype=float), {"cost": math.inf, "status": f"failed: {exc}", "iterations": 0}

    n_starts = 8 if starts is None else int(starts)
    if n_starts < 1:
        raise DataError("starts must be >= 1")
    cons = list(model.constraints.values())

    def feasible(thp: np.ndarray) -> bool:
        full = np.concatenate([thp, theta[nf:]])
        p = prob.params(full)
        return all(float(ca.Function("c", [model.p], [e])(p)) > 0 for e, _ in cons)

    extra = sobol_starts(theta[:nf], prob.lb[:nf], prob.ub[:nf], n_starts - 1, spread=spread, seed=seed,
                         accept=feasible if cons else None) if nf else []
    start_list = [theta] + [np.concatenate([e, theta[nf:]]) for e in extra]
    nw = default_workers() if workers is None else max(1, int(workers))
    if progress is not None and len(start_list) > 1:
        progress(f"identify: multi-start, up to {len(start_list)} starts on {min(nw, len(start_list))} "
                 f"process(es), stopping once {agree} agree")
    ms = run_starts(local, start_list, workers=nw, agree=max(1, min(agree, len(start_list))))
    theta = ms["theta"]
    # the polish: a best start that fitted at the noise level but ran out of iterations in a slow valley
    # (the EHS's weakly determined initial-pressure directions) gets three times the budget to become stationary
    best_run = next((r_ for r_ in ms["runs"] if r_["start"] == ms["best"]), None)
    crawling = bool(best_run and best_run["status"] == "max_iterations" and best_run["at_noise_level"])
    theta, info = _lm(prob, theta, max_iter=3 * max_iter if crawling else max_iter, progress=progress,
                      t_start=t_start)
    iters = sum(r_["iterations"] for r_ in ms["runs"]) + info["iterations"]
    # re-weight each log's outputs by their residual level, then refine (same compiled functions)
    sig = [s.copy() for s in sig0]
    if any(len(m) > 1 for m in measured) and info["status"] != "non-finite":
        blocks = prob.residual_blocks(info["r"])
        changed = False
        for k, (q, B) in enumerate(zip(prob.parts, blocks)):
            if len(measured[k]) < 2:
                continue
            res_out = B / q.weights[:, None]
            s2k = np.maximum(np.sqrt(np.mean(res_out**2, axis=1)), 1e-12 * sig0[k])
            s2k = np.where([n in noise for n in measured[k]], sig0[k], s2k)
            if np.any(np.abs(np.log(s2k / sig0[k])) > math.log(1.5)):
                q.weights = 1.0 / s2k
                sig[k] = s2k
                changed = True
        if changed:
            theta, info = _lm(prob, theta, max_iter=max_iter, progress=progress, t_start=t_start)
            iters += info["iterations"]
    # declared initial-state bounds depend on the parameters: re-evaluate them at the estimate
    for _ in range(12):  # a state on a bound that moves with the parameters: refit until the bound settles
        p_hat = prob.params(theta)
        lb_old, ub_old = prob.lb.copy(), prob.ub.copy()
        prob.set_x0_bounds(p_hat)
        moved = not (np.allclose(lb_old, prob.lb, rtol=1e-9, atol=0) and np.allclose(ub_old, prob.ub, rtol=1e-9, atol=0))
        on_bound = np.any((theta[nf:] <= lb_old[nf:] + 1e-12) | (theta[nf:] >= ub_old[nf:] - 1e-12)) if theta.size > nf else False
        if not (moved and (on_bound or np.any(theta < prob.lb) or np.any(theta > prob.ub))):
            break
        theta, info = _lm(prob, np.clip(theta, prob.lb, prob.ub), max_iter=max_iter, progress=progress,
                          t_start=t_start)
        iters += info["iterations"]
    if practical_at_start:
        ident_est = identifiability(info["J"], free, nf) if np.all(np.isfinite(info["J"])) else ident
        ident_est["checked_at"] = "estimate"
        ident_est["start_point"] = {k: ident[k] for k in ("unidentifiable", "directions", "kinds")}
        if ident_est["unidentifiable"] and not allow_unidentifiable:
            raise UnidentifiableError(_unidentifiable_message(model, ident_est, all_measured, at="the estimate"),
                                      ident_est["unidentifiable"])
        ident = ident_est
    else:
        ident["checked_at"] = "start point"
    res = _result(model, datasets, prob, theta, info, free, ident, measured, sig0, sig, subs, inits, ms, iters,
                  t_start, t_check, fit_x0, allow_unidentifiable, noise)
    if substeps is not None:
        return res
    # substeps were chosen from the outputs' size; if doubling them would move an estimate by more than
    # SHIFT_WARN_SD of its standard deviations, refit with twice as many (from the estimate, one start)
    history = []
    while True:
        disc = res.info.get("discretization") or {}
        shift, used = disc.get("max_shift_sd"), list(disc.get("substeps") or [])
        nxt = [min(2 * u_, _MAX_AUTO_SUBSTEPS) for u_ in used]  # every log below the cap is doubled
        if shift is None or shift <= SHIFT_WARN_SD or nxt == used:
            break
        history.append({"substeps": used, "max_shift_sd": shift, "worst": disc["worst"]})
        if progress is not None:
            progress(f"identify: integration error moves {disc['worst']} by {shift:.2g} standard deviations: "
                     f"refitting with {', '.join(map(str, nxt))} RK4 substeps per sample")
        prev = res
        res = identify(model, datasets, free=free, fixed=fixed, start={n: prev.value(n) for n in free},
                       fit_x0=fit_x0, x0=x0, fix_x0=fix_x0, free_x0=free_x0, substeps=nxt,
                       allow_unidentifiable=allow_unidentifiable, max_iter=max_iter, progress=progress,
                       continuation=False, compile=compile, starts=1, workers=workers, noise=noise or None)
        for k in ("starts_tried", "starts_reached_best"):
            res.solver[k] = prev.solver[k]
        res.solver["iterations"] += prev.solver["iterations"]
        res.solver["wall_s"] = float(_time.perf_counter() - t_start)
        res.verdict["multistart"] = prev.verdict.get("multistart")
    if history and res.info.get("discretization") is not None:
        res.info["discretization"]["refined_from"] = history
    return res


def _only_kind(ident: dict[str, Any], kind: str) -> dict[str, Any]:
    """``ident`` restricted to the flagged combinations of one kind ("structural" or "practical")."""
    keep = [i for i, k in enumerate(ident["kinds"]) if k == kind]
    out = dict(ident)
    for key in ("unidentifiable", "directions", "kinds"):
        out[key] = [ident[key][i] for i in keep]
    return out


def _check_held_x0(model: Model, inits: Sequence[InitialState], datasets: Sequence[Dataset], p: np.ndarray) -> None:
    """Refuse a user-given initial state that is held outside its declared bounds (at the start parameters)."""
    lo, hi = initial_bounds(model, p)
    for ini, d in zip(inits, datasets):
        for i, s in enumerate(model.state_names):
            if ini.free[i] or ini.source[i] != "user":
                continue
            if not (lo[i] <= ini.value[i] <= hi[i]):
                raise DataError(f"--x0 {s}={ini.value[i]:g} is held but outside the declared bounds of {s}(0), "
                                f"[{lo[i]:.4g}, {hi[i]:.4g}] at the start parameters (model {model.name}); give a "
                                f"value inside or let it be fitted", file=d.path)


def _nonfinite_start_message(model: Model, free: Sequence[str], p: np.ndarray, inits: Sequence[InitialState]) -> str:
    """One line naming the start values where the simulation is not finite."""
    table = model.parameters
    vals = ", ".join(f"{n}={p[table.index(n)]:.6g}" for n in free) or "(no free parameters)"
    x0 = ", ".join(f"{s}(0)={v:.6g}" for s, v in zip(model.state_names, inits[0].value))
    return (f"the simulation of model {model.name} is not finite at the start point ({vals}; {x0}): give start "
            f"values where the model is finite (--start NAME=VALUE), or check the initial states, hold and substeps")


def _unconstrained_estimate(J: np.ndarray, r: np.ndarray, theta: np.ndarray, held: np.ndarray) -> np.ndarray:
    """``theta`` plus the full Gauss-Newton step ``-J^+ r`` over the variables not ``held`` (bounds ignored).

    For a variable on a bound this is where the local quadratic model of the
    cost has its minimum; ``nan`` entries when the step cannot be computed.
    """
    fr = ~held
    out = np.asarray(theta, dtype=float).copy()
    if not np.any(fr):
        return out
    try:
        out[fr] = out[fr] + gauss_newton_step(J[:, fr], r)
    except np.linalg.LinAlgError:
        out[fr] = math.nan
    return out


def _at_noise_level(prob: StackedProblem, r: np.ndarray, sig0: Sequence[np.ndarray]) -> bool:
    """Whether every log's every output passes the lack-of-fit test at the stacked residual ``r``."""
    for q, B, s0 in zip(prob.parts, prob.residual_blocks(r), sig0):
        rms = np.sqrt(np.mean((B / q.weights[:, None]) ** 2, axis=1))
        if not np.all(rms / s0 <= 1.0 + lack_of_fit_tolerance(q.ol.n)):
            return False
    return True


def _dispatch_shooting(model: Model, datasets: list[Dataset], **kw: Any) -> IdentificationResult:
    """Hand the resolved problem to :func:`idkit.identification.shooting.identify_multiple_shooting`."""
    try:
        from idkit.identification import shooting
    except ImportError:
        raise DataError("method multiple-shooting is not available (idkit.identification.shooting is missing)") from None
    fn = getattr(shooting, "identify_multiple_shooting", None)
    if fn is None:
        raise DataError("method multiple-shooting is not available (no identify_multiple_shooting)")
    inits = kw.pop("inits")
    return fn(model, datasets, initial_states=inits, **kw)


def _result(model: Model, datasets: list[Dataset], prob: StackedProblem, theta: np.ndarray, info: dict[str, Any],
            free: list[str], ident: dict[str, Any], measured: list[list[str]], sig0: list[np.ndarray],
            sig: list[np.ndarray], subs: list[int], inits: list[InitialState], ms: dict[str, Any], iters: int,
            t_start: float, t_check: float, fit_x0: bool, allow_unidentifiable: bool,
            noise: Mapping[str, float]) -> IdentificationResult:
    table = model.parameters
    nf = len(free)
    J, r = info["J"], info["r"]
    p_hat = prob.params(theta)
    x0s = prob.x0s(theta)
    finite = bool(np.all(np.isfinite(r)) and np.all(np.isfinite(J)) and np.all(np.isfinite(theta)))
    m, nth = J.shape
    s2 = float(r @ r) / max(m - nth, 1)
    # a parameter on a bound keeps its column in the covariance (the others' intervals are not narrowed by
    # treating it as known); its interval is the estimate (the bound) +- 1.96 sd cut to the bounds, and it is
    # refused only when the unconstrained Gauss-Newton estimate lies more than _Z_REFUTE sd beyond the bound
    held = np.asarray(info["active"], dtype=bool).copy()
    held[:nf] = False
    cov, undetermined = _covariance(J, s2, held)
    finite = finite and bool(np.all(np.isfinite(np.diag(cov)[~held & ~undetermined])))
    beyond = _unconstrained_estimate(J, r, theta, held) if finite and np.any(info["active"][:nf]) else theta
    std = np.full(len(table), np.nan)
    lo = p_hat.copy()
    hi = p_hat.copy()
    at_bound, refused, undet, on_bound = [], [], [], []
    notes: list[str] = []
    for i, n in enumerate(free):
        k = table.index(n)
        par = table[n]
        if undetermined[i]:
            undet.append(n)
            std[k], lo[k], hi[k] = math.inf, par.lower, par.upper
            continue
        ss = math.sqrt(max(cov[i, i], 0.0))
        std[k] = p_hat[k] * math.log(10.0) * ss if par.scale == "log" else par.typical * ss
        with np.errstate(over="ignore"):
            lo[k] = max(par.from_scaled(theta[i] - _Z95 * ss), par.lower)
            hi[k] = min(par.from_scaled(theta[i] + _Z95 * ss), par.upper)
        if info["active"][i]:
            lower = theta[i] <= prob.lb[i] + 1e-9 * max(1.0, abs(theta[i]))
            side = "lower" if lower else "upper"
            excess = ((prob.lb[i] - beyond[i]) if lower else (beyond[i] - prob.ub[i])) / ss if ss > 0 else math.inf
            unc = par.from_scaled(beyond[i]) if math.isfinite(beyond[i]) else math.nan
            if not (math.isfinite(excess) and excess <= _Z_REFUTE):
                # the data refute the declared range: the parameter wants to be well outside it
                refused.append(n)
                far = not (math.isfinite(excess) and excess < 50.0)  # the linearisation says nothing that far out
                at_bound.append(f"{n} (on its {side} bound {p_hat[k]:.6g}; " + (
                    "the data push it far beyond, where the linearised model does not reach)" if far else
                    f"the unconstrained estimate {unc:.6g} is {excess:.3g} of its standard deviations "
                    f"({std[k]:.3g}) beyond it)"))
                lo[k] = hi[k] = math.nan
            else:
                on_bound.append(n)
                notes.append(f"{n} is on its {side} bound {p_hat[k]:.6g} (the unconstrained estimate {unc:.6g} is "
                             f"{max(excess, 0.0):.2g} sd beyond it): its interval is the bound +- 1.96 sd, cut to "
                             f"the bounds")
    det = [i for i, n in enumerate(free) if free[i] not in refused and not undetermined[i]]
    cov_json = None
    if det:
        dpdth = np.array([p_hat[table.index(free[i])] * math.log(10.0) if table[free[i]].scale == "log"
                          else table[free[i]].typical for i in det])
        C = cov[np.ix_(det, det)] * np.outer(dpdth, dpdth)
        C = 0.5 * (C + C.T)
        cov_json = {"names": [free[i] for i in det], "matrix": C.tolist()}
    # initial states with intervals, and the declared bounds at the estimate
    x0_lo, x0_hi = initial_bounds(model, p_hat)
    x0_rows, x0_viol = [], []
    for k, (q, o, x0k, ini) in enumerate(zip(prob.parts, prob.offsets, x0s, inits)):
        states: dict[str, Any] = {}
        j = o
        for i, s in enumerate(model.state_names):
            e: dict[str, Any] = {"value": float(x0k[i]), "fixed": not bool(q.x0_free[i]), "source": ini.source[i],
                                 "std": None, "ci95": None,
                                 "bounds": [float(x0_lo[i]), float(x0_hi[i])]}
            if q.x0_free[i]:
                if info["active"][j]:
                    e["at_bound"] = True
                elif not undetermined[j] and math.isfinite(cov[j, j]):
                    sd = math.sqrt(max(cov[j, j], 0.0))
                    e["std"] = sd
                    e["ci95"] = [float(max(x0k[i] - _Z95 * sd, x0_lo[i])), float(min(x0k[i] + _Z95 * sd, x0_hi[i]))]
                tol = 1e-6 * max(1.0, abs(x0k[i]))  # the bound at the estimate, after the last refit
                if not (x0_lo[i] - tol <= x0k[i] <= x0_hi[i] + tol):
                    x0_viol.append(s if len(prob.parts) == 1 else f"{s} of {datasets[k].path}")
                j += 1
            else:
                # a held value (from the log or the model default; a user's held value was checked at the start)
                tol = 1e-6 * max(1.0, abs(x0k[i]))
                where_k = "" if len(prob.parts) == 1 else f" of {datasets[k].path}"
                if not (x0_lo[i] - tol <= x0k[i] <= x0_hi[i] + tol):
                    x0_viol.append(f"{s}{where_k} (held at {x0k[i]:.6g} from {ini.source[i]}; bounds "
                                   f"[{x0_lo[i]:.4g}, {x0_hi[i]:.4g}])")
                if ini.source[i].startswith("log:"):
                    notes.append(f"{s}(0){where_k} is held at the first sample of {ini.source[i][4:]} "
                                 f"({x0k[i]:.6g}): that sample's measurement noise is not in the intervals "
                                 f"(fit it, or hold it at a smoothed value with --x0 {s}=VALUE)")
            states[s] = e
        x0_rows.append({"data": datasets[k].path, "states": states})
    # fit quality and residual analysis, per log
    fits, analyses, lack, resid_arrays = [], [], [], []
    for k, (q, thk, d) in enumerate(zip(prob.parts, prob.split(theta), datasets)):
        Ysim = q.simulate(thk) if finite else np.full_like(q.Ymeas, np.nan)
        rmse, nrmse, outs = {}, {}, {}
        for j, n in enumerate(measured[k]):
            e = q.Ymeas[:, j] - Ysim[:, j]
            rmse[n] = float(np.sqrt(np.mean(e**2)))
            sd = float(np.std(q.Ymeas[:, j]))
            nrmse[n] = float(100.0 * rmse[n] / sd) if sd > 0 else math.nan
            if finite:
                outs[n] = output_analysis(q.Ymeas[:, j], Ysim[:, j], q.ol.inputs, model.input_names)
        fits.append({"data": d.path, "rmse": rmse, "nrmse_percent": nrmse})
        analyses.append({"data": d.path, "outputs": outs})
        label = d.path if len(datasets) == 1 else f"log {k + 1} ({d.path})"
        lack.append((label, lack_of_fit(rmse, dict(zip(measured[k], sig0[k])), q.ol.n)))
        resid_arrays.append(q.Ymeas - Ysim)
    names_theta = list(free) + [n for n in _x0_names(model, prob.parts)]
    residuals: dict[str, Any] = {"datasets": analyses,
                                 "parameter_correlation": correlation_matrix(cov, names_theta)}
    if finite:
        residuals.update(information_criteria(resid_arrays, nth))
    cons = constraint_margins(model, p_hat)
    verdict = decide(status=info["status"], finite=finite, lack=lack, constraints=cons, x0_violations=x0_viol,
                     at_bound=at_bound, undetermined=undet)
    verdict["multistart"] = {k: ms[k] for k in ("reached_best", "tried", "stopped_early", "runs", "best")}
    verdict["warnings"] = whiteness_warnings(analyses, len(datasets))
    disc = discretization_shift(model, prob, theta, J, cov, names_theta, held, nf) if finite else None
    if disc is not None and disc["max_shift_sd"] is not None and disc["max_shift_sd"] > SHIFT_WARN_SD:
        verdict["warnings"].append(
            f"integration error: with twice the RK4 substeps per sample ({', '.join(map(str, disc['substeps']))} "
            f"now) the estimate of {disc['worst']} would move by {disc['max_shift_sd']:.2g} of its standard "
            f"deviations; refit with --substeps {max(disc['checked_with'])} (or more)")
    verdict["notes"] = notes
    wall = _time.perf_counter() - t_start
    solver = {"status": "converged" if verdict["accepted"] else "rejected", "success": bool(verdict["accepted"]),
              "local_status": info["status"], "iterations": int(iters), "wall_s": float(wall),
              "gn_decrement": float(info["gn_decrement"]), "last_step": float(info["last_step"]),
              "rejected_nonfinite_steps": int(info.get("rejected_nonfinite", 0)),
              "starts_tried": int(ms["tried"]), "starts_reached_best": int(ms["reached_best"]),
              "reasons": verdict["reasons"],
              "method": "levenberg-marquardt (single shooting, CasADi forward AD), multi-start"}
    ident_json = {k: ident[k] for k in ("singular_values", "condition_number", "unidentifiable")}
    ident_json["directions"] = ident["directions"]
    ident_json["kinds"] = ident["kinds"]
    for key in ("checked_at", "start_point"):
        if key in ident:
            ident_json[key] = ident[key]
    info_json = {"data": datasets[0].path, "data_files": [d.path for d in datasets], "hold": datasets[0].hold,
                 "hold_reason": datasets[0].hold_reason, "holds": [d.hold for d in datasets],
                 "substeps": int(subs[0]), "substeps_per_log": [int(s) for s in subs],
                 "samples": int(prob.parts[0].ol.n), "samples_per_log": [int(q.ol.n) for q in prob.parts],
                 "noise_std": {n: float(s) for n, s in zip(measured[0], sig0[0])},
                 "noise_given": sorted(noise), "weights_std": [{n: float(s) for n, s in zip(ms_, sg)}
                                                               for ms_, sg in zip(measured, sig)],
                 "fit_x0": bool(fit_x0), "state_names": model.state_names, "s2": s2,
                 "allow_unidentifiable": bool(allow_unidentifiable), "at_bound": refused,
                 "on_bound": on_bound,
                 "undetermined": undet, "compile": prob.parts[0].compile_info, "discretization": disc,
                 "timing_s": {"setup": float(t_check - t_start), "fit": float(_time.perf_counter() - t_check)}}
    fit = {"rmse": fits[0]["rmse"], "nrmse_percent": fits[0]["nrmse_percent"], "per_log": fits}
    return IdentificationResult(model.name, table.names, p_hat, list(free), std, lo, hi, x0s[0], ident_json,
                                fit, solver, info_json, cov_json, x0_rows, residuals, verdict)


def fit_initial_state(model: Model, data: Dataset, params: np.ndarray, *, x0: Any = None,
                      substeps: int | None = None, max_iter: int = 30) -> np.ndarray:
    """Least-squares initial state of ``model`` on ``data`` with the parameters held at ``params``.

    Used by ``idkit predict`` (logs rarely start at rest); only the initial
    state is fitted, from the log's first samples where an output measures a
    state, within the model's declared initial-state bounds.

    Parameters
    ----------
    model : Model
        Plant.
    data : Dataset
        The log.
    params : ndarray
        Full parameter vector (held).
    x0 : mapping or sequence, optional
        Start values of the initial state (see :func:`identify`).
    substeps : int, optional
        RK4 substeps (automatic choice when omitted).
    max_iter : int
        Levenberg-Marquardt iterations.
    """
    names = model.parameters.names
    p = np.asarray(params, dtype=float)
    fixed = dict(zip(names, p))
    init = resolve_initial_state(model, data.outputs, values=x0, where=data.path)
    lo, hi = initial_bounds(model, p)
    measured = [n for n in model.output_names if n in data.outputs]
    sig = np.array([estimate_noise(data.outputs[n]) for n in measured])
    if substeps is None:
        substeps = choose_substeps(model, data.time, data.inputs, data.hold, p, np.clip(init.value, lo, hi))
    prob = ExperimentProblem(model, data, [], fixed, substeps, init, 1.0 / sig)
    prob.set_x0_bounds(p)
    theta, _ = _lm(prob, prob.theta0({}), max_iter=max_iter)
    return prob.x0(theta)
