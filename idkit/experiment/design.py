"""Optimal experiment design: the input that makes the identification's intervals smallest.

:func:`design` resolves the request (model, free parameters, noise levels,
limits), checks it, then

1. builds the experiment's Fisher information from the identification's own
   sensitivities (:mod:`idkit.experiment.fisher`), on the decision vector that
   :func:`~idkit.identification.estimator.identify` fits (free parameters on
   their declared scale, the fitted initial states as nuisance), with the
   RK4 substeps and the input reconstruction (hold) that identification will
   choose for the record;
2. makes the baselines of the same limits (random-phase multisine over the
   same band, PRBS; amplitude scaled down until the state limits hold);
3. looks for parameter combinations that no admissible input identifies: the
   information summed over the baselines and random admissible inputs is
   analysed by :func:`~idkit.identification.estimator.identifiability`; a
   structural direction there is named (:class:`~idkit.errors.UnidentifiableError`);
4. minimises the criterion (averaged over parameter samples for a robust
   design) over the input's coefficients with IPOPT
   (:mod:`idkit.experiment.optimize`), the amplitude and rate limits linear,
   the state limits aggregated (:mod:`idkit.experiment.problem`);
5. re-derives every reported number at the result: a fresh information
   matrix with the substeps identification would choose for the designed
   input, limits checked at every sample of a fresh simulation (twice the
   substeps).

The experiment starts from the model's initial state (at rest).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from idkit.errors import DataError, UnidentifiableError
from idkit.experiment.basis import (BASES, Limits, default_band, make_basis, prbs, random_phase_multisine)
from idkit.experiment.criteria import CRITERIA, criterion, min_eigenvalue, parameter_covariance
from idkit.experiment.fisher import FisherEngine
from idkit.experiment.optimize import ipopt_minimize
from idkit.experiment.problem import DesignProblem, StateLimit, named_limits
from idkit.experiment.result import Candidate, ExperimentDesign
from idkit.identification.estimator import identifiability, resolve_free_fixed
from idkit.identification.initial import resolve_initial_state
from idkit.identification.inputs import stage_values
from idkit.identification.openloop import OpenLoop, choose_substeps
from idkit.model import Model, linearize

__all__ = ["DesignRequest", "design", "slowest_time_constant", "physical_sd", "result_noise"]

_FINE = 8  # points per sample interval at which the reconstructed input is checked against its limits


class DesignRequest:
    """A checked design request (see :func:`design` for the meaning of the arguments)."""

    def __init__(self, model: Model, *, values: Mapping[str, float], free: Sequence[str] | None,
                 fixed: Mapping[str, float], noise: Mapping[str, float], duration: float, dt: float,
                 limits: Limits, state_limits: Mapping[str, tuple[float, float]], kind: str, basis: str,
                 band: tuple[float, float] | None, levels: int | None, robust: int, seed: int,
                 sample_sd: Mapping[str, float] | None) -> None:
        _check_numbers(duration, dt, limits)
        if model.nu != 1:
            raise DataError(f"model {model.name} has {model.nu} inputs; design-experiment designs one input")
        if kind not in CRITERIA:
            raise DataError(f"--criterion {kind}: choose from {', '.join(CRITERIA)}")
        if basis not in BASES:
            raise DataError(f"--basis {basis}: choose from {', '.join(BASES)}")
        if robust < 0:
            raise DataError(f"--robust samples:{robust}: must be >= 0")
        if levels is not None and not int(levels) >= 1:
            raise DataError(f"--levels {levels}: must be a positive number of levels")
        if not int(seed) >= 0:
            raise DataError(f"--seed {seed}: must be >= 0")
        self.model, self.kind, self.basis_name, self.robust, self.seed = model, kind, basis, int(robust), int(seed)
        unknown = [n for n in values if n not in model.parameters]
        if unknown:
            raise DataError(f"--params: parameters {', '.join(unknown)} are not parameters of {model.name}")
        if values:
            model = model.with_parameters({n: float(v) for n, v in values.items()})
        self.model = model
        self.free, self.fixed = resolve_free_fixed(model, free, dict(fixed), {})
        if not self.free:
            raise DataError(f"no free parameter: every parameter of {model.name} is fixed (name some with --free)")
        self.p = model.parameters.vector(self.fixed)
        self.outputs, self.sigma = _noise(model, noise)
        self.duration, self.dt, self.limits = float(duration), float(dt), limits
        n = int(round(duration / dt))
        self.time = np.arange(n) * dt
        self.band = _band(band, duration, dt)
        self.levels = int(levels) if levels else max(2, min(n, int(round(duration * 2.5 * self.band[1]))))
        self.state_limits = _state_limits(model, state_limits)
        self.x0 = model.x0.copy()
        for lim in self.state_limits:
            if not lim.lower < self.x0[lim.index] < lim.upper:
                raise DataError(f"--state-limit {lim.state}={lim.lower:g}:{lim.upper:g}: the experiment starts at "
                                f"{lim.state} = {self.x0[lim.index]:g}, outside the limits (infeasible limits)")
        init = resolve_initial_state(model, {o: np.zeros(1) for o in self.outputs})
        self.x0_free = np.asarray(init.free, bool)
        self.sample_sd = dict(sample_sd or {})
        tau = slowest_time_constant(model, self.p, self.x0, limits.center)
        if self.duration < tau:
            raise DataError(f"--duration {duration:g} s is shorter than the slowest time constant of {model.name} "
                            f"({tau:.3g} s, linearisation at the start); make the experiment longer")

    def points(self) -> list[np.ndarray]:
        """The nominal parameters, then the robust samples (log-normal in the scaled variables)."""
        pts = [self.p]
        rng = np.random.default_rng(self.seed + 7919)
        tab = self.model.parameters
        for _ in range(self.robust):
            q = self.p.copy()
            for n in self.free:
                par, i = tab[n], tab.index(n)
                sd = self.sample_sd.get(n)
                if par.scale == "log":
                    s = (sd / (abs(q[i]) * math.log(10.0))) if sd else math.log10(1.25)
                    q[i] = float(np.clip(q[i] * 10.0 ** (s * rng.standard_normal()), par.lower, par.upper))
                else:
                    s = sd if sd else 0.1 * par.typical
                    q[i] = float(np.clip(q[i] + s * rng.standard_normal(), par.lower, par.upper))
            pts.append(q)
        return pts


def result_noise(report: Any) -> dict[str, float]:
    """The noise levels ``{output: sigma}`` of a previous identification's ``info.noise_std``, checked.

    Parameters
    ----------
    report : IdentificationReport
        The ``--params`` result.

    Raises
    ------
    DataError
        ``noise_std`` is not a mapping of outputs to positive finite numbers (names the file and key).
    """
    raw = report.info.get("noise_std") or {}
    where = getattr(report, "path", None)
    if not isinstance(raw, Mapping):
        raise DataError("must map each measured output to its noise level", file=where, key="info.noise_std")
    out = {}
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise DataError(f"{v!r}: must be a positive number", file=where, key=f"info.noise_std.{k}")
        out[str(k)] = float(v)
    return out


def _check_numbers(duration: float, dt: float, limits: Limits) -> None:
    for name, v in (("--duration", duration), ("--dt", dt), ("--u-min", limits.u_min), ("--u-max", limits.u_max)):
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise DataError(f"{name} {v}: must be a finite number")
    if not (duration > 0 and dt > 0):
        raise DataError("--duration and --dt must be positive")
    if duration / dt < 64:
        raise DataError(f"--duration {duration:g} / --dt {dt:g}: fewer than 64 samples")
    if not limits.u_min < limits.u_max:
        raise DataError(f"--u-min {limits.u_min:g} >= --u-max {limits.u_max:g} (infeasible limits)")
    if limits.rate_max is not None and not (math.isfinite(limits.rate_max) and limits.rate_max > 0):
        raise DataError(f"--rate-max {limits.rate_max}: must be positive (infeasible limits)")


def _noise(model: Model, noise: Mapping[str, float]) -> tuple[list[str], np.ndarray]:
    if not noise:
        raise DataError("no noise level: give --params result.json (its noise levels) or --noise OUTPUT=SIGMA")
    for k, v in noise.items():
        if k not in model.output_names:
            raise DataError(f"--noise {k}: model {model.name} has no output {k!r} "
                            f"(outputs: {', '.join(model.output_names)})")
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"--noise {k}={v}: must be positive")
    outs = [n for n in model.output_names if n in noise]
    return outs, np.array([float(noise[n]) for n in outs])


def _band(band: tuple[float, float] | None, duration: float, dt: float) -> tuple[float, float]:
    b = default_band(duration, dt) if band is None else (float(band[0]), float(band[1]))
    if not (0 <= b[0] < b[1] <= 0.4 / dt and b[1] >= 1.0 / duration):
        raise DataError(f"--band {b[0]:g}:{b[1]:g}: needs 0 <= low < high, high between 1/duration and 0.8 Nyquist")
    T = int(round(duration / dt)) * dt  # the record's period, as in MultisineBasis
    if max(1, math.ceil(b[0] * T - 1e-9)) > math.floor(b[1] * T + 1e-9):
        raise DataError(f"--band {b[0]:g}:{b[1]:g}: holds no harmonic of the {T:g} s record "
                        f"(multiples of {1 / T:.4g} Hz); widen it")
    return b


def _state_limits(model: Model, given: Mapping[str, tuple[float, float]]) -> list[StateLimit]:
    for n, (lo, hi) in given.items():
        if n not in model.state_names:
            raise DataError(f"--state-limit {n}: model {model.name} has no state {n!r} "
                            f"(states: {', '.join(model.state_names)})")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise DataError(f"--state-limit {n}={lo}:{hi}: needs finite LO < HI (infeasible limits)")
    limits = named_limits(model, given)
    for lim in limits:
        if lim.state in given and not lim.lower < lim.upper:
            declared = next(s.limit for s in model.states if s.name == lim.state)
            raise DataError(f"--state-limit {lim.state}={given[lim.state][0]:g}:{given[lim.state][1]:g}: outside "
                            f"the model's declared |{lim.state}| <= {declared:g} (a given limit only narrows it)")
    return limits


def slowest_time_constant(model: Model, p: np.ndarray, x0: np.ndarray, u0: float) -> float:
    """Largest ``1/|lambda|`` over the linearisation's eigenvalues at the start, integrators excluded.

    Modes more than 1000 times slower than the fastest one count as
    integrators (a pure integrator such as a rate-independent hysteresis
    state at rest, or the EHS's leakage drift at -3.8e-4 1/s beside its
    925 rad/s hydraulic mode): a record sampled fast enough for the fast mode
    cannot also last for them, and identification sees them as drift.

    Parameters
    ----------
    model : Model
        Plant.
    p : ndarray
        Parameter vector.
    x0 : ndarray
        State at which to linearise.
    u0 : float
        Input at which to linearise.
    """
    A = linearize(model, x0, [u0], p)[0]
    lam = np.abs(np.linalg.eigvals(np.asarray(A, float)))
    if lam.size == 0 or not np.all(np.isfinite(lam)) or np.max(lam) == 0:
        return 0.0
    keep = lam[lam >= 1e-3 * np.max(lam)]
    return float(1.0 / np.min(keep)) if keep.size else 0.0


def physical_sd(model: Model, names: Sequence[str], p: np.ndarray, sd_scaled: np.ndarray) -> np.ndarray:
    """Standard deviations in physical units from the scaled ones (the identification's first-order map).

    Parameters
    ----------
    model : Model
        Plant.
    names : sequence of str
        Free parameters.
    p : ndarray
        Parameter vector (the point of the map).
    sd_scaled : ndarray
        Standard deviations of the scaled variables.
    """
    out = []
    for n, s in zip(names, sd_scaled):
        par = model.parameters[n]
        v = float(p[model.parameters.index(n)])
        out.append(abs(v) * math.log(10.0) * s if par.scale == "log" else par.typical * s)
    return np.array(out)


def _engine(req: DesignRequest, hold: str, substeps: int) -> FisherEngine:
    return FisherEngine(req.model, req.time, hold, substeps, req.free, req.x0_free, req.outputs, req.sigma)


def _fit_state_limits(req: DesignRequest, u: np.ndarray, hold: str, substeps: int) -> tuple[np.ndarray, float]:
    """``u`` with its variation about the centre scaled down until every state limit holds (bisection)."""
    if not req.state_limits:
        return u, 1.0
    c = req.limits.center

    def ok(f: float) -> bool:
        X = OpenLoop(req.model, req.time, (c + f * (u - c))[:, None], hold, substeps).states(req.p, req.x0)
        return np.all(np.isfinite(X)) and all(lim.margin(X[:, lim.index]) > 0 for lim in req.state_limits)

    if ok(1.0):
        return u, 1.0
    lo, hi = 0.0, 1.0
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    if lo < 1e-3:
        raise DataError("infeasible limits: no input varying about the centre of the amplitude range "
                        f"(u = {c:g}) keeps "
                        + ", ".join(f"{s.state} in [{s.lower:g}, {s.upper:g}]" for s in req.state_limits)
                        + " (even a baseline at 0.1 % amplitude leaves them); the inputs are designed about that "
                        "centre: move it with --u-min/--u-max")
    return c + lo * (u - c), lo


def _candidate(req: DesignRequest, name: str, u: np.ndarray, hold: str, substeps: int | None = None) -> Candidate:
    """Everything reported about an input, re-derived from a fresh simulation and information matrix."""
    s = substeps or choose_substeps(req.model, req.time, u[:, None], hold, req.p, req.x0)
    eng = _engine(req, hold, s)
    fw = eng.forward(u, req.p, req.x0)
    F = fw["F"]
    nf = len(req.free)
    vals = [criterion(eng.forward(u, q, req.x0)["F"], nf, req.kind)[0] for q in req.points()]
    try:
        C = parameter_covariance(F, nf)
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        emin = min_eigenvalue(F, nf)
    except np.linalg.LinAlgError:
        sd, emin = np.full(nf, np.inf), 0.0
    X = OpenLoop(req.model, req.time, u[:, None], hold, 2 * s).states(req.p, req.x0)
    return Candidate(name=name, u=u, hold=hold, substeps=s, criterion=float(np.mean(vals)),
                     sd_scaled=sd, sd=physical_sd(req.model, req.free, req.p, sd), lambda_min=emin, states=X,
                     margins=_margins(req, u, hold, s, X))


def _margins(req: DesignRequest, u: np.ndarray, hold: str, substeps: int, X: np.ndarray) -> dict[str, float]:
    v, dv = stage_values(req.time, u[:, None], hold, _FINE)
    m = {"u_min": float(np.min(v) - req.limits.u_min), "u_max": float(req.limits.u_max - np.max(v))}
    if req.limits.rate_max is not None:
        m["rate_max"] = float(req.limits.rate_max - np.max(np.abs(dv)))
    for lim in req.state_limits:
        m[f"{lim.state}_lower"] = float(np.min(X[:, lim.index]) - lim.lower)
        m[f"{lim.state}_upper"] = float(lim.upper - np.max(X[:, lim.index]))
    return m


def _structural_check(req: DesignRequest, inputs: Sequence[tuple[np.ndarray, str]]) -> dict[str, Any]:
    """Identifiability of the free parameters from the information summed over several admissible inputs."""
    nf = len(req.free)
    Fsum = 0.0
    for u, hold in inputs:
        s = choose_substeps(req.model, req.time, u[:, None], hold, req.p, req.x0)
        F = _engine(req, hold, s).forward(u, req.p, req.x0)["F"]
        if np.all(np.isfinite(F)):
            Fsum = Fsum + F
    if not isinstance(Fsum, np.ndarray):
        raise DataError(f"the predicted information of {req.model.name} is not finite under any of {len(inputs)} "
                        f"admissible inputs (the simulation diverges or overflows; check the limits and the noise "
                        f"levels {', '.join(f'{o}={s:g}' for o, s in zip(req.outputs, req.sigma))})")
    w, V = np.linalg.eigh(0.5 * (Fsum + Fsum.T))
    J = (V * np.sqrt(np.maximum(w, 0.0))).T  # J'J = the summed information
    ident = identifiability(J, req.free, nf)
    structural = [(g, d) for g, d, k in zip(ident["unidentifiable"], ident["directions"], ident["kinds"])
                  if k == "structural"]
    if structural:
        parts = []
        for grp, d in structural:
            combo = " ".join(f"{c:+.2f}*{n}" for n, c in d.items())
            par = req.model.parameters[grp[0]]
            parts.append(f"{', '.join(grp)} (moving along [{combo}] in scaled units leaves "
                         f"{', '.join(req.outputs)} unchanged; fix one, e.g. --fix {grp[0]}={par.nominal:g})")
        raise UnidentifiableError(
            f"no admissible input identifies these combinations of the free parameters of {req.model.name} "
            f"(structural, found under {len(inputs)} different admissible inputs): " + "; ".join(parts),
            [g for g, _ in structural])
    return ident


def design(req: DesignRequest, *, max_iter: int = 60, progress: Callable[[str], None] | None = None,
           bar: Any = None) -> ExperimentDesign:
    """Design the input of ``req`` (module docstring); returns the design with its baselines.

    Parameters
    ----------
    req : DesignRequest
        Checked request.
    max_iter : int
        IPOPT iterations.
    progress : callable, optional
        Called with progress lines.
    bar : tqdm-like, optional
        Progress bar, advanced once per IPOPT iteration.
    """
    if not int(max_iter) >= 1:
        raise DataError(f"--max-iter {max_iter}: must be >= 1")
    rng = np.random.default_rng(req.seed)
    basis = make_basis(req.basis_name, req.time, req.limits, req.band, req.levels)
    ms = random_phase_multisine(req.time, req.band, req.limits, rng)
    s0 = choose_substeps(req.model, req.time, ms[:, None], "bandlimited", req.p, req.x0)
    ms, f_ms = _fit_state_limits(req, ms, "bandlimited", s0)
    pr, f_pr = _fit_state_limits(req, prbs(req.time, req.band, req.limits, rng), "foh", s0)
    extra = [(_fit_state_limits(req, random_phase_multisine(req.time, req.band, req.limits, rng), "bandlimited",
                                s0)[0], "bandlimited") for _ in range(2)]
    ident = _structural_check(req, [(ms, "bandlimited"), (pr, "foh")] + extra)
    if progress:
        progress(f"design-experiment: {len(req.free)} free parameters, {basis.n} input coefficients, "
                 f"{req.time.size} samples, {s0} RK4 substeps, {1 + req.robust} parameter point(s)")
    prob = DesignProblem(_engine(req, basis.hold, s0), basis, req.points(), req.x0, req.kind, req.state_limits)
    z0 = _start(req, basis, ms if basis.hold == "bandlimited" else pr, s0)
    lbz, ubz = basis.bounds()
    A, lo, hi = basis.linear_constraints()
    sol = ipopt_minimize(prob.values, prob.jacobian, prob.n_constraints, z0, lbz, ubz, A, lo, hi, max_iter=max_iter,
                         on_iteration=(bar.update if bar is not None else None))
    z = _repair(req, basis, sol["z"], s0)
    des = _candidate(req, "designed", basis.samples(z), basis.hold)
    base = [_candidate(req, "random-phase multisine", ms, "bandlimited"), _candidate(req, "PRBS", pr, "foh")]
    return ExperimentDesign(request=req, design=des, baselines=base, solver=sol, identifiability=ident,
                            baseline_scale={"random-phase multisine": f_ms, "PRBS": f_pr})


def _start(req: DesignRequest, basis: Any, baseline: np.ndarray, substeps: int) -> np.ndarray:
    """The baseline of the basis's kind (multisine or PRBS) in the basis, slightly inside every limit."""
    z = basis.from_samples_scale(basis.project(baseline), 0.97)
    _, f = _fit_state_limits(req, basis.samples(z), basis.hold, substeps)
    return basis.from_samples_scale(z, 0.97 * f) if f < 1.0 else z


def _repair(req: DesignRequest, basis: Any, z: np.ndarray, substeps: int) -> np.ndarray:
    """Clip to the box, then scale the variation down until every sample meets every limit."""
    lb, ub = basis.bounds()
    z = np.clip(z, lb, ub)
    u = basis.samples(z)
    v, dv = stage_values(req.time, u[:, None], basis.hold, _FINE)
    c, h = req.limits.center, req.limits.half
    f = min(1.0, h / max(float(np.max(np.abs(v - c))), 1e-300))
    if req.limits.rate_max is not None:
        f = min(f, req.limits.rate_max / max(float(np.max(np.abs(dv))), 1e-300))
    if f < 1.0:
        z = basis.from_samples_scale(z, f * (1 - 1e-6))
    _, g = _fit_state_limits(req, basis.samples(z), basis.hold, 2 * substeps)
    return basis.from_samples_scale(z, g) if g < 1.0 else z
