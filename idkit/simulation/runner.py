"""The closed-loop simulation runner.

:func:`simulate_run` integrates one :class:`~idkit.scenario.Run` with the
fixed-step RK4 of :mod:`idkit.simulation.integrator`.  With a C compiler the
whole run is one call of the compiled driver of :mod:`idkit.simulation.driver`
(delay histories in C, recorded rows written into a numpy buffer); without one
(or with ``compile=False``) the steps are grouped in blocks with ``mapaccum``
and run in CasADi's virtual machine, the long delays' windows built in numpy
(:class:`_History`).  Both give the same states.  The result comes back as a
:class:`SimulationResult`.

:func:`simulate_samples` runs the same closed loop over many parameter or gain
samples (one compiled call, OpenMP threads over the samples) and returns only
the metrics.
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.simulation.closedloop import ClosedLoopSystem, assemble
from idkit.simulation.driver import DriverSetup
from idkit.simulation.driver import setup as driver_setup
from idkit.errors import DesignError, ModelError
from idkit.simulation.integrator import StepLayout, build_step
from idkit.scenario import Run

__all__ = ["SimulationResult", "simulate_run", "check_run", "simulate_samples", "parameter_vector", "initial_state",
           "write_csv"]

_CARRY_BUDGET = 300_000  # carry entries x block steps per mapaccum (keeps CasADi's build time small; VM path)
INVARIANT_TOL = 1e-6  # absolute slack on a model invariant before the integration is called unreliable
_SAMPLE_CHUNK = 128  # samples per mapped call of the VM path of simulate_samples


@dataclass
class SimulationResult:
    """Trajectory and metrics of one closed-loop run.

    Attributes
    ----------
    label : str
        Run label.
    time : ndarray, shape (N,)
        Grid times ``0, h, ..., (N-1) h``.
    states : ndarray, shape (N, nz)
        Plant then controller states.
    state_names : list of str
        Column names of ``states``.
    inputs : ndarray, shape (N, nu)
        Inputs applied to the plant.
    input_names : list of str
        Column names of ``inputs``.
    outputs : ndarray, shape (N, ny)
        Plant outputs.
    output_names : list of str
        Column names of ``outputs``.
    signals : dict
        Recorded signals (errors, references, controller and plant signals).
    metrics : dict
        See :func:`simulate_run`.
    run : Run or None
        The run simulated (its units, constraints and transient label :meth:`plot`).
    """

    label: str
    time: np.ndarray
    states: np.ndarray
    state_names: list[str]
    inputs: np.ndarray
    input_names: list[str]
    outputs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    output_names: list[str] = field(default_factory=list)
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    run: Any = field(default=None, repr=False, compare=False)  # the Run simulated: units and limits of plot()

    def state(self, name: str) -> np.ndarray:
        """Trajectory of state ``name``."""
        return self.states[:, self.state_names.index(name)]

    def columns(self) -> tuple[list[str], list[np.ndarray]]:
        """Column names and arrays of the trajectory table: ``t``, states, inputs, outputs, signals.

        A name already taken (an output equal to a state, a signal equal to an input) appears once.
        """
        names: list[str] = ["t"]
        cols: list[np.ndarray] = [self.time]
        seen = {"t"}

        def add(n: str, v: np.ndarray) -> None:
            if n not in seen:
                seen.add(n)
                names.append(n)
                cols.append(v)

        for i, n in enumerate(self.state_names):
            add(n, self.states[:, i])
        for i, n in enumerate(self.input_names):
            add(n, self.inputs[:, i])
        for i, n in enumerate(self.output_names):
            add(n, self.outputs[:, i])
        for n, v in self.signals.items():
            add(n, v)
        return names, cols

    def to_pandas(self) -> Any:
        """The trajectory as a :class:`pandas.DataFrame` indexed by time."""
        import pandas as pd

        names, cols = self.columns()
        return pd.DataFrame(dict(zip(names, cols))).set_index("t")

    def to_csv(self, path: str | Path, every: int = 1) -> None:
        """Write the trajectory as CSV (atomically, :func:`write_csv`): the columns of :meth:`columns`.

        ``every``: write every ``every``-th recorded sample from t = 0, and the last one (1: all of them).
        """
        names, cols = self.columns()
        if every > 1 and len(self.time) > 1:
            idx = np.arange(0, len(self.time), every)
            if idx[-1] != len(self.time) - 1:
                idx = np.append(idx, len(self.time) - 1)
            cols = [np.asarray(c)[idx] for c in cols]
        write_csv(path, names, cols)

    def plot(self, names: Sequence[str] | None = None, ax: Any = None, run: Any = None) -> Any:
        """Plot signals or states against time.

        Parameters
        ----------
        names : sequence of str, optional
            What to draw (default: the states).
        ax : matplotlib Axes, optional
            Draw the curves on it (its Figure is returned).  Without it a Figure with one
            panel per unit is returned (:func:`idkit.reporting.plots.plot_result`).
        run : Run, optional
            The run of this result: units, plant states, limits and transient.
        """
        if ax is None:
            from idkit.reporting.plots import plot_result

            return plot_result(self, names, run=run if run is not None else self.run)
        df = self.to_pandas()
        for n in names or self.state_names:
            ax.plot(df.index, df[n], label=n)
        ax.set_xlabel("t [s]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
        return ax.figure

    def summary(self) -> str:
        """One line: samples, horizon, whether finite and reliable, tracking RMSE, violated constraints."""
        m = self.metrics
        t_end = float(self.time[-1]) if len(self.time) else 0.0
        head = f"run {self.label}: {len(self.time)} samples over {t_end:g} s"
        if not m.get("finite", True):
            return f"{head}; DIVERGED at t = {m.get('diverged_at_s')} s"
        errs = ", ".join(f"{k} RMSE {v:.4g}" for k, v in (m.get("tracking_rmse") or {}).items() if v is not None)
        viol = [c["name"] for c in m.get("constraints", []) if c.get("violated")]
        rel = "" if m.get("integration_reliable", True) else "; integration NOT reliable"
        return f"{head}; {errs or 'no tracking error'}; constraints violated: {', '.join(viol) or 'none'}{rel}"

    def __repr__(self) -> str:
        from idkit.reporting.display import short_repr

        t_end = float(self.time[-1]) if len(self.time) else 0.0
        m = self.metrics
        state = "diverged" if not m.get("finite", True) else (
            "constraint violated" if any(c.get("violated") for c in m.get("constraints", [])) else "")
        return short_repr("SimulationResult", [repr(self.label), f"{len(self.time)} samples over {t_end:g} s",
                                               f"{len(self.state_names)} states", state])

    def _repr_html_(self) -> str:
        """The summary and the first rows of the trajectory, for Jupyter."""
        from idkit.reporting.display import result_html

        return result_html(f"SimulationResult: {self.label}", self.summary(), self.to_pandas(),
                           "trajectory: .to_pandas(); figure: .plot()")


def write_csv(path: str | Path, names: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """Write equal-length columns as CSV, atomically, in one string-formatting call (no pandas).

    Numbers are written with ``%.10g`` and NaN as an empty field, as pandas'
    ``to_csv(float_format="%.10g")`` writes them; integer columns as integers.

    Parameters
    ----------
    path : str or Path
        Output file (written as ``<path>.part``, then renamed).
    names : sequence of str
        Header.
    columns : sequence of ndarray
        One array per name.
    """
    cols = [np.asarray(c) for c in columns]
    n = len(cols[0]) if cols else 0
    fmts = ["%d" if np.issubdtype(c.dtype, np.integer) else "%.10g" for c in cols]
    row = ",".join(fmts) + "\n"
    if n and cols:
        M = np.empty((n, len(cols)), dtype=object)
        for j, c in enumerate(cols):
            M[:, j] = c.tolist() if np.issubdtype(c.dtype, np.integer) else c.astype(float).tolist()
        body = (row * n) % tuple(M.ravel().tolist())
        if any(not np.issubdtype(c.dtype, np.integer) and not np.all(np.isfinite(c.astype(float))) for c in cols):
            body = body.replace("nan", "")
    else:
        body = ""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".part")
    with open(tmp, "w", newline="") as fh:
        fh.write(",".join(names) + "\n")
        fh.write(body)
    tmp.replace(p)


def parameter_vector(run: Run) -> np.ndarray:
    """Numeric ``[plant parameters; controller gains]`` with the run's overrides."""
    try:
        p = run.plant.parameters.vector(run.params)
    except KeyError as exc:
        raise DesignError(f"run {run.label}: unknown plant parameter {exc.args[0]!r}") from None
    try:
        g = run.controller.gains.vector(run.gains)
    except KeyError as exc:
        raise DesignError(f"run {run.label}: unknown gain {exc.args[0]!r}") from None
    return np.concatenate([p, g])


def initial_state(run: Run) -> np.ndarray:
    """Initial closed-loop state ``[x0; xc0]`` with the run's overrides."""
    x0 = run.plant.x0.copy()
    for k, v in run.x0.items():
        if k not in run.plant.state_names:
            raise DesignError(f"run {run.label}: unknown plant state {k!r} in x0")
        x0[run.plant.state_names.index(k)] = float(v)
    xc0 = run.controller.xc0.copy()
    for k, v in run.xc0.items():
        if k not in run.controller.state_names:
            raise DesignError(f"run {run.label}: unknown controller state {k!r} in xc0")
        xc0[run.controller.state_names.index(k)] = float(v)
    return np.concatenate([x0, xc0])


_ASSEMBLED: "OrderedDict[tuple[Any, ...], tuple[tuple[Any, ...], ClosedLoopSystem]]" = OrderedDict()


def _assemble(run: Run) -> ClosedLoopSystem:
    """:func:`assemble`, memoised per process on the run's plant, controller and error objects.

    Plants and controllers are frozen once built, so the same objects (``replace(run, gains=...)``,
    box corners, notebook loops) give the same closed loop; the entry holds them, so their ids
    stay theirs.  References and constraints enter the key by value.
    """
    key = (id(run.plant), id(run.controller), tuple((n, id(e)) for n, e in run.errors.items()),
           repr(sorted(run.references.items())), repr(run.constraints))
    hit = _ASSEMBLED.get(key)
    if hit is not None:
        _ASSEMBLED.move_to_end(key)
        return hit[1]
    cl = assemble(run)
    _ASSEMBLED[key] = ((run.plant, run.controller, tuple(run.errors.values())), cl)
    while len(_ASSEMBLED) > 16:
        _ASSEMBLED.popitem(last=False)
    return cl


def _initial_carries(cl: ClosedLoopSystem, layout: StepLayout, z0: np.ndarray, Pm: np.ndarray,
                     su: DriverSetup | None = None, transient: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Initial carries (one column per sample) and the delayed expressions' values at ``t = 0``.

    ``Pm`` holds one parameter vector per column; the history is constant at ``e(0, z0)``;
    metrics start at 0 and the carried ``transient`` at its value.
    """
    ns = Pm.shape[1]
    E0 = np.zeros((len(cl.delays), ns))
    if su is not None:
        E0 = su.initial_delays(z0, Pm)
    elif cl.delays:
        dexpr = ca.vertcat(*[d.expr for d in cl.delays])
        f = ca.Function("e0", [cl.t, cl.z, cl.P], [dexpr]).map(ns)
        E0 = np.array(f(0.0, np.tile(z0[:, None], (1, ns)), Pm)).reshape(len(cl.delays), ns)
    parts = [np.zeros((1, ns)), np.tile(z0[:, None], (1, ns))]
    for j in layout.short:
        n = layout.geometry[j][2]
        parts += [np.repeat(E0[j][None, :], n, axis=0), np.zeros((n, ns))]
    n_met = layout.n_carry - sum(p.shape[0] for p in parts)
    parts.append(np.zeros((n_met, ns)))
    C = np.vstack(parts)
    C[layout.metric_slices["transient"][0], :] = float(transient)
    return C, E0


def _block_length(layout: StepLayout, n_steps: int, dt: float, cl: ClosedLoopSystem) -> int:
    size = max(1, min(n_steps, _CARRY_BUDGET // max(layout.n_carry, 1), 5000))
    for j in layout.long:
        lo = int(math.floor(cl.delays[j].tau_min / dt + 1e-9))
        size = min(size, lo - 1)
    return max(1, size)


def _block_mx(step: ca.Function, n: int) -> ca.Function:
    acc = step.mapaccum(f"cl_acc_{n}", n)
    c_in = ca.MX.sym("carry", step.size1_in(0))
    w_in = ca.MX.sym("window", step.size1_in(1), n)
    p_in = ca.MX.sym("P", step.size1_in(2))
    c_all, rec = acc(c_in, w_in, p_in)
    return ca.Function(f"cl_block_{n}", [c_in, w_in, p_in], [c_all[:, -1], rec])


def _block_fn(step: ca.Function, n: int, use_compile: bool | None, ns: int = 1, threads: int = 1
              ) -> tuple[Any, dict[str, Any]]:
    """A block of ``n`` steps for ``ns`` samples in CasADi's virtual machine (the path without the
    compiled driver; ``use_compile`` and ``threads`` are ignored)."""
    fn = _block_mx(step, n)
    return (fn if ns == 1 else fn.map(ns, "serial")), {"compiled": False, "compile_s": 0.0}


class _History:
    """Grid history of the long delays' expressions, for ``ns`` samples.

    For every step of a block and each RK4 stage time ``s = t + c h - tau(t + c h)``
    it resolves the grid interval holding ``s`` and hands the step its end values and
    rates, the position in it and ``1 - tau'``: the step only evaluates a cubic Hermite
    polynomial.  Before ``t = 0`` the history is constant (rate 0), and the interval ending
    at ``t = 0`` uses the left-limit rate 0.
    """

    def __init__(self, cl: ClosedLoopSystem, layout: StepLayout, n_steps: int, h: float, e0: np.ndarray) -> None:
        self.layout = layout
        self.h = h
        self.pre = {j: layout.geometry[j][1] for j in layout.long}
        ns = e0.shape[1]
        self.vals = {j: np.empty((ns, self.pre[j] + n_steps + 1)) for j in layout.long}
        self.rates = {j: np.zeros((ns, self.pre[j] + n_steps + 1)) for j in layout.long}
        for j in layout.long:
            self.vals[j][:, : self.pre[j] + 1] = e0[j][:, None]  # history, and the value at t = 0
        self.tau: dict[int, ca.Function | float] = {}
        t = ca.SX.sym("t")
        for j in layout.long:
            d = cl.delays[j]
            if d.constant:
                self.tau[j] = float(d.tau)
            else:
                tau_e = ca.substitute(d.tau, cl.t, t)
                self.tau[j] = ca.Function("tau", [t], [tau_e, 1 - ca.jacobian(tau_e, t)])

    def _stage(self, j: int, times: np.ndarray, b0: int) -> np.ndarray:
        h = self.h
        d_tau = self.tau[j]
        if not isinstance(d_tau, ca.Function):
            tau = np.full_like(times, d_tau)
            fac = np.ones_like(times)
        else:
            tv, fv = d_tau.map(len(times))(times[None, :])
            tau, fac = np.array(tv).ravel(), np.array(fv).ravel()
        q = (times - tau) / h
        i = np.floor(q + 1e-9).astype(np.int64)
        th = q - i
        th[np.abs(th) < 1e-9] = 0.0
        on_grid = th == 0.0
        i[on_grid] -= 1  # a grid hit uses the interval ending there
        th[on_grid] = 1.0
        if np.any(i + 1 > max(b0 - 1, 0)):
            raise ModelError("delay history read ahead of the block (internal sizing error)")
        g0 = i + self.pre[j]
        V, R = self.vals[j], self.rates[j]
        y0, m0, y1, m1 = V[:, g0], R[:, g0], V[:, g0 + 1], R[:, g0 + 1]
        m1 = np.where((i + 1 > 0)[None, :], m1, 0.0)
        ns = V.shape[0]
        return np.stack([y0, m0, y1, m1, np.broadcast_to(th, (ns, len(th))),
                         np.broadcast_to(fac, (ns, len(fac)))], axis=1)  # (ns, 6, n)

    def window(self, b0: int, n: int) -> np.ndarray:
        """Window input of a block of ``n`` steps from step ``b0``: shape (rows, n * ns)."""
        parts = []
        k = b0 + np.arange(n)
        for j in self.layout.long:
            for c in (0.0, 0.5, 1.0):
                parts.append(self._stage(j, (k + c) * self.h, b0))
        w = np.concatenate(parts, axis=1)  # (ns, rows, n)
        return np.transpose(w, (1, 0, 2)).reshape(w.shape[1], -1)  # sample-major columns

    def store(self, b0: int, n: int, tail: np.ndarray) -> None:
        """Store the recorded values/rates (``tail``: (2 * nlong, n * ns)) of a block."""
        ns = next(iter(self.vals.values())).shape[0] if self.vals else 1
        t3 = tail.reshape(tail.shape[0], ns, n)
        for i, j in enumerate(self.layout.long):
            self.vals[j][:, self.pre[j] + b0: self.pre[j] + b0 + n] = t3[2 * i]
            self.rates[j][:, self.pre[j] + b0: self.pre[j] + b0 + n] = t3[2 * i + 1]


def _drive(step: ca.Function, layout: StepLayout, cl: ClosedLoopSystem, n_steps: int, dt: float,
           C: np.ndarray, Pm: np.ndarray, e0: np.ndarray, use_compile: bool | None, threads: int = 1,
           keep_rec: bool = True, every: int = 1) -> tuple[np.ndarray, list[np.ndarray], dict[str, Any]]:
    """Run all blocks for ``ns`` samples (columns of ``C`` and ``Pm``).

    Recorded columns are kept for steps ``k`` with ``k % every == 0`` (decimated per block, so a
    long fine-step run does not hold every step in memory).
    """
    ns = C.shape[1]
    L = _block_length(layout, n_steps, dt, cl)
    hist = _History(cl, layout, n_steps, dt, e0)
    fns: dict[int, ca.Function] = {}
    info: dict[str, Any] = {"compiled": False, "compile_s": 0.0, "block_steps": L}
    recs: list[np.ndarray] = []
    nlong = 2 * len(layout.long)
    b0 = 0
    while b0 < n_steps:
        n = min(L, n_steps - b0)
        if n not in fns:
            fns[n], ci = _block_fn(step, n, use_compile, ns, threads)
            info["compiled"] = bool(ci["compiled"])
            info["compile_s"] += float(ci["compile_s"])
        win = hist.window(b0, n) if layout.long else np.zeros((0, n * ns))
        c_next, rec = fns[n](C, win, Pm)
        C = np.array(c_next).reshape(C.shape)
        rec = np.array(rec)
        if nlong:
            hist.store(b0, n, rec[rec.shape[0] - nlong:])
        if keep_rec:
            first = (-b0) % every
            recs.append(rec[: rec.shape[0] - nlong, first::every])
        b0 += n
    return C, recs, info


def _metrics(run: Run, cl: ClosedLoopSystem, layout: StepLayout, carry: np.ndarray, n_steps: int
             ) -> dict[str, Any]:
    sl = layout.metric_slices
    sse = carry[sl["sse"][0]:sl["sse"][1]]
    emax = carry[sl["emax"][0]:sl["emax"][1]]
    energy = carry[sl["energy"][0]:sl["energy"][1]]
    zmax = carry[sl["zmax"][0]:sl["zmax"][1]]
    limmax = carry[sl["limmax"][0]:sl["limmax"][1]]
    nonfinite = int(carry[sl["nonfinite"][0]])
    first_bad = int(carry[sl["first_bad"][0]])
    diverged = nonfinite > 0 or not bool(np.all(np.isfinite(carry[1:1 + layout.nz])))

    def num(x: float) -> float | None:
        # after a divergence every maximum and integral is meaningless (NaN is skipped by fmax)
        return None if diverged or not math.isfinite(float(x)) else float(x)

    cons = []
    for i, name in enumerate(layout.limit_names):
        lim = cl.limits[name]
        mx = num(limmax[i])
        cons.append({"name": name, "limit": lim, "max": mx, "violated": bool(mx is None or not mx <= lim)})
    inv = carry[sl["invariant"][0]:sl["invariant"][1]]
    invariants = [{"name": n, "excess": float(inv[i]), "holds": bool(inv[i] <= INVARIANT_TOL)}
                  for i, (n, _) in enumerate(cl.invariants)]
    return {
        "integration_reliable": (not diverged) and all(v["holds"] for v in invariants),
        "invariants": invariants,
        "tracking_rmse": {n: num(math.sqrt(sse[i] / n_steps)) for i, n in enumerate(layout.error_names)},
        "tracking_max_after_transient": {n: num(emax[i]) for i, n in enumerate(layout.error_names)},
        "transient_s": float(run.transient),
        "control_energy": {n: num(energy[i]) for i, n in enumerate(cl.input_names)},
        "state_max_abs": {n: num(zmax[i]) for i, n in enumerate(cl.state_names)},
        "constraints": cons,
        "nonfinite_steps": nonfinite,
        "finite": not diverged,
        "diverged_at_s": (first_bad - 1) * run.dt if first_bad > 0 else None,
    }


def _delay_key(run: Run, name: str) -> str | None:
    """The design key of the plant parameter a delay is named after (``x1_tau1`` -> ``plant.tau1``), if any."""
    pars = [getattr(p, "name", p) for p in (getattr(run.plant, "parameters", None) or ())]
    match = [str(p) for p in pars if isinstance(p, str) and name.endswith("_" + p)]
    return f"plant.{max(match, key=len)}" if match else None


def check_run(run: Run, file: str | None = None) -> int:
    """Check a run's horizon, step, transient, record stride and delays; return its number of steps.

    Parameters
    ----------
    run : Run
        The closed-loop run.
    file : str, optional
        The design file, named in the errors.

    Raises
    ------
    DesignError
        A horizon that is not a positive multiple of ``dt`` (key ``simulation.dt``), a
        ``record_every`` that is not a positive integer, a transient leaving no step, or a delay
        whose pre-history would need more than ``MAX_STEPS`` points (key of the delay's parameter
        when known).
    """
    if not (math.isfinite(run.dt) and math.isfinite(run.t_final) and run.dt > 0 and run.t_final > 0):
        raise DesignError(f"run {run.label}: dt and t_final must be positive", file=file, key="simulation.dt")
    n_steps = int(round(run.t_final / run.dt))
    if n_steps < 1 or abs(n_steps * run.dt - run.t_final) > 1e-9 * max(1.0, run.t_final):
        raise DesignError(f"run {run.label}: t_final = {run.t_final} is not a multiple of dt = {run.dt}",
                          file=file, key="simulation.dt")
    every = run.record_every
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise DesignError(f"run {run.label}: record_every must be a positive integer, got {every!r}", file=file,
                          key="simulation.record_every")
    tr = run.transient
    if not (math.isfinite(tr) and tr >= 0):
        raise DesignError(f"run {run.label}: transient must be a non-negative number, got {tr!r}", file=file,
                          key="simulation.transient")
    if (n_steps - 1) * run.dt < tr - 1e-12:
        # no grid point 0 .. t_final - dt lies after the transient: the maximum after it is undefined
        raise DesignError(f"run {run.label}: transient = {tr:g} s leaves no step after it before "
                          f"t_final = {run.t_final:g} s (dt = {run.dt:g} s); use transient < t_final", file=file,
                          key="simulation.transient")
    # a delay's history holds tau_max / dt points before t = 0, as many as the steps at most MAX_STEPS (the
    # memory budget, which counts them, refuses smaller excesses): refused before anything is sized (issue 12)
    from idkit.design import MAX_STEPS

    for d in [*getattr(run.plant, "delays", ()), *getattr(run.controller, "delays", ())]:
        tmax = float(getattr(d, "tau_max", 0.0))
        if not (math.isfinite(tmax) and tmax / run.dt <= MAX_STEPS):
            raise DesignError(f"run {run.label}: delay {d.name} reaches {tmax:g} s: {tmax / run.dt:.3g} history "
                              f"points at dt = {run.dt:g} s, at most {MAX_STEPS:.0e}", file=file,
                              key=_delay_key(run, d.name))
    return n_steps


def _checked_steps(run: Run) -> int:
    """Number of steps of ``run``, after :func:`check_run`."""
    return check_run(run)


def simulate_run(run: Run, compile: bool | None = None) -> SimulationResult:
    """Simulate one closed-loop run.

    Parameters
    ----------
    run : Run
        Plant, controller, references, horizon, step and overrides.
    compile : bool or None
        ``True``/``None``: compile the block function with the C compiler when
        one is present (cached); ``False``: run in CasADi's virtual machine.

    Returns
    -------
    SimulationResult
        Trajectory on the grid ``0 .. t_final - dt`` and ``metrics`` with
        ``tracking_rmse``, ``tracking_max_after_transient`` (with
        ``transient_s``), ``control_energy`` (integral of u^2 dt per input),
        ``state_max_abs``, ``constraints`` (name, limit, max, violated),
        ``dt``, ``steps``, ``wall_s``, ``compile_s``, ``compiled``,
        ``finite`` and ``diverged_at_s``, ``invariants`` (largest excess over
        each bound the exact solution satisfies) and ``integration_reliable``.  When the run diverges (a non-finite
        state), maxima and integrals are ``None``: they would only describe the
        run up to the divergence.

    Raises
    ------
    DesignError
        A horizon that is not a positive multiple of ``dt``, a ``record_every``
        that is not a positive integer, or a transient that leaves no step of
        the grid ``0 .. t_final - dt`` after it.
    """
    t_start = time.perf_counter()
    n_steps = _checked_steps(run)
    cl = _assemble(run)
    su = driver_setup(cl, run.dt, record=True, compile=compile)
    layout = su.layout
    P = parameter_vector(run)
    z0 = initial_state(run)
    C0, E0 = _initial_carries(cl, layout, z0, P[:, None], su, run.transient)
    t_sim = time.perf_counter()
    every = int(run.record_every)
    if su.library is not None:
        C, R = su.run(C0, P[:, None], E0, n_steps, run.dt, every=every)
        recs = []
    else:  # no C compiler (or compile=False): the block runner in CasADi's virtual machine
        C, recs, info = _drive(su.step, layout, cl, n_steps, run.dt, C0, P[:, None], E0, False, every=every)
        R = None
    carry = C[:, 0]
    wall_sim = time.perf_counter() - t_sim
    compile_s = float(su.info.get("compile_s", 0.0))
    if R is None:
        R = np.hstack(recs).T if recs else np.zeros((0, len(layout.rec_names)))
    nz, nu, ny = layout.nz, len(cl.input_names), len(cl.output_names)
    sig_names = layout.rec_names[nz + nu + ny:]
    result = SimulationResult(
        label=run.label,
        time=np.arange(n_steps)[::every] * run.dt,
        states=R[:, :nz],
        state_names=list(cl.state_names),
        inputs=R[:, nz:nz + nu],
        input_names=list(cl.input_names),
        outputs=R[:, nz + nu:nz + nu + ny],
        output_names=list(cl.output_names),
        signals={n: R[:, nz + nu + ny + i] for i, n in enumerate(sig_names)},
        run=run,
    )
    met = _metrics(run, cl, layout, carry, n_steps)
    met.update({"dt": run.dt, "steps": n_steps, "wall_s": time.perf_counter() - t_start,
                "integration_s": wall_sim, "compile_s": compile_s, "compiled": su.library is not None,
                "final_state": {n: float(v) for n, v in zip(cl.state_names, carry[1:1 + nz])}})
    result.metrics = met
    return result


def simulate_samples(
    run: Run,
    params: Mapping[str, Sequence[float]] | None = None,
    gains: Mapping[str, Sequence[float]] | None = None,
    compile: bool | None = None,
    threads: int = 2,
    n: int | None = None,
) -> dict[str, Any]:
    """Run one closed loop over many parameter/gain samples; metrics only.

    Parameters
    ----------
    run : Run
        The base run; samples override its plant parameters and gains.
    params, gains : mapping name -> array of shape (N,)
        Samples (all arrays the same length N).
    compile : bool or None
        As in :func:`simulate_run`.
    threads : int
        Threads over the samples (compiled C with OpenMP; the virtual machine
        runs the samples one after another).
    n : int, optional
        Number of samples when no array is given (every sample at the run's values); with
        arrays it must equal their length.

    Returns
    -------
    dict
        ``n``, ``tracking_rmse`` / ``tracking_max_after_transient``
        (name -> array), ``control_energy`` (input -> array),
        ``state_max_abs`` (state -> array), ``constraint_max`` (signal ->
        array), ``limits``, ``finite`` (bool array), ``diverged_at_s``, ``wall_s``,
        ``compile_s``.  As in :func:`simulate_run`, the maxima and integrals of a
        sample that diverged are NaN.

    Raises
    ------
    DesignError
        Sample arrays of different or zero length, an unknown name, or a run whose
        horizon is not a multiple of its step, whose transient leaves no step, or
        whose ``record_every`` is not a positive integer.
    """
    t_start = time.perf_counter()
    params = dict(params or {})
    gains = dict(gains or {})
    lens = {len(v) for v in list(params.values()) + list(gains.values())}
    if len(lens) > 1:
        raise DesignError("all sample arrays must have the same length")
    ns = lens.pop() if lens else (1 if n is None else int(n))
    if n is not None and ns != n:
        raise DesignError(f"run {run.label}: n = {n} samples but sample arrays of length {ns}")
    if ns < 1:
        empty = sorted(k for k, v in {**params, **gains}.items() if len(v) == 0)
        raise DesignError(f"run {run.label}: zero samples (empty sample arrays: {', '.join(empty)})")
    n_steps = _checked_steps(run)
    cl = _assemble(run)
    su = driver_setup(cl, run.dt, record=False, compile=compile)
    layout = su.layout
    base = parameter_vector(run)
    pnames = run.plant.parameters.names + run.controller.gains.names
    Pm = np.tile(base[:, None], (1, ns))
    for src in (params, gains):
        for k, v in src.items():
            if k not in pnames:
                raise DesignError(f"unknown parameter or gain {k!r} in samples")
            Pm[pnames.index(k), :] = np.asarray(v, dtype=float)
    z0 = initial_state(run)
    C, E0 = _initial_carries(cl, layout, z0, Pm, su, run.transient)
    info = {"compile_s": float(su.info.get("compile_s", 0.0))}
    if su.library is not None:
        # one compiled call: OpenMP threads over the samples, each with its own history buffers
        C, _ = su.run(C, Pm, E0, n_steps, run.dt, record=False, threads=threads)
    else:  # CasADi's virtual machine, block by block, chunks of samples
        parts = []
        for a in range(0, ns, _SAMPLE_CHUNK):
            b = min(ns, a + _SAMPLE_CHUNK)
            Cp, _, _ = _drive(su.step, layout, cl, n_steps, run.dt, C[:, a:b], Pm[:, a:b], E0[:, a:b], False,
                              threads=threads, keep_rec=False)
            parts.append(Cp)
        C = np.hstack(parts)
    out: dict[str, Any] = {"n": ns}
    sl = layout.metric_slices
    finite = (C[sl["nonfinite"][0]] == 0) & np.all(np.isfinite(C[1:1 + layout.nz]), axis=0)

    def num(row: np.ndarray) -> np.ndarray:
        # as simulate_run: once a sample diverged its maxima and integrals are NaN (None there), not the
        # part before the divergence (and never the 0 of a maximum that only ever saw NaN)
        return np.where(finite, row, np.nan)

    out["tracking_rmse"] = {n: num(np.sqrt(C[sl["sse"][0] + i] / n_steps)) for i, n in enumerate(layout.error_names)}
    out["tracking_max_after_transient"] = {n: num(C[sl["emax"][0] + i]) for i, n in enumerate(layout.error_names)}
    out["control_energy"] = {n: num(C[sl["energy"][0] + i]) for i, n in enumerate(cl.input_names)}
    out["state_max_abs"] = {n: num(C[sl["zmax"][0] + i]) for i, n in enumerate(cl.state_names)}
    out["constraint_max"] = {n: num(C[sl["limmax"][0] + i]) for i, n in enumerate(layout.limit_names)}
    out["limits"] = dict(cl.limits)
    out["finite"] = finite
    out["diverged_at_s"] = np.where(C[sl["first_bad"][0]] > 0, (C[sl["first_bad"][0]] - 1) * run.dt, np.nan)
    out["wall_s"] = time.perf_counter() - t_start
    out["compile_s"] = info["compile_s"]
    return out
