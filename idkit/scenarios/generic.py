"""The generic scenario: any plant, a standard controller, declared entirely in TOML.

``scenario = "generic"`` in a design file selects it::

    scenario = "generic"
    [plant]                        # built-in name, plug-in name or plant file (relative to this file)
    model = "dc_motor.py"
    params = "result.json"         # optional: identified values (``idkit identify``), mapped by name
    values = { J = 0.01 }          # optional: explicit values (win over params)
    [operating_point]              # give as many states/inputs as the plant has inputs
    states = { omega = 20.0 }      # f(x, u) = 0 is solved for the rest
    [controller]
    kind = "lqr"                   # "pid", "state_feedback" or "lqr"
    signal = "omega"               # tracked state or output
    integral = true
    q = [1.0, 0.01, 100.0]         # diagonal of Q (states, then the integral state)
    r = [0.1]
    limits = { V = [-24.0, 24.0] }
    [reference]
    kind = "step"                  # step, constant, sine, chirp, multisine or csv
    amplitude = 5.0
    time = 0.5
    [simulation]
    t_final = 3.0
    dt = 1e-3
    [[constraints]]
    signal = "V"
    limit = 24.0

What is proved by ``idkit certify`` (see :func:`certification`):

* the implemented closed loop (plant and controller together), linearised at
  the operating point, is Hurwitz: exact Routh-Hurwitz test on the rational
  matrix (:func:`idkit.certification.exact.exact_hurwitz`) and an exact
  Lyapunov certificate ``A_cl^T P + P A_cl + I = 0``, ``P > 0``;
* for LQR, the Riccati equation of the design has a stabilising solution
  ``P > 0`` (exact certificate of the rounded ``P``) and ``A - B K`` is Hurwitz;
* with identified intervals (``--params`` or ``plant.params``), the same
  closed-loop test at every corner of the 95 % box of the free parameters, each
  about its own closed-loop equilibrium.  This is a check at the corners, not
  a proof over the whole box.

Local exponential stability of the equilibrium of the nonlinear closed loop
follows from the first (Lyapunov's indirect method) when the plant has no
delays, no explicit time dependence and no input-rate terms; otherwise the
certificate says so in a SCOPE finding and covers only the delay-free,
time-frozen, rate-free linearisation.  Nothing is claimed about the region of
attraction: ``idkit simulate`` runs the nonlinear plant.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import casadi as ca
import numpy as np

from idkit.certification.problem import CertificationProblem, RiccatiProblem, records_origin
from idkit.design import one_of, positive
from idkit.errors import DesignError, SolverError
from idkit.references import ReferenceSpec, csv_reference
from idkit.scenario import Constraint, Run

__all__ = ["NAME", "PARAMS_KEY", "Plant", "OperatingPoint", "ControllerSpec", "Reference", "Simulation",
           "ConstraintSpec", "Certification", "Design", "Setup", "setup", "runs", "certification", "resolve_paths",
           "with_params"]

NAME = "generic"
PARAMS_KEY = "plant.params"
ALLOW_REJECTED_KEY = "plant.allow_rejected"
_MAX_CORNER_PARAMS = 8


@dataclass(frozen=True)
class Plant:
    """The plant: a model and where its parameter values come from."""

    model: str
    options: dict[str, Any] = field(default_factory=dict)
    params: str = ""
    values: dict[str, float] = field(default_factory=dict)
    allow_rejected: bool = False  # use a result identify rejected (``--allow-rejected``); recorded in the certificate


@dataclass(frozen=True)
class OperatingPoint:
    """Part of the operating point; ``f(x, u) = 0`` fixes the rest (:func:`idkit.controllers.library.trim`)."""

    states: dict[str, float] = field(default_factory=dict)
    inputs: dict[str, float] = field(default_factory=dict)
    guess: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerSpec:
    """A controller of :mod:`idkit.controllers.library`."""

    kind: str = one_of("lqr", "pid", "state_feedback")
    signal: str = ""
    input: str = ""
    integral: bool = True
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    tf: float = positive(0.01)
    tt: float = 0.0
    feedforward: bool = True
    gain: tuple[float, ...] = ()
    q: tuple[float, ...] = ()
    r: tuple[float, ...] = ()
    limits: dict[str, tuple[float, ...]] = field(default_factory=dict)


@dataclass(frozen=True)
class Reference:
    """The reference of the tracked signal (absolute values; ``offset`` defaults to its operating-point value)."""

    kind: str = one_of("step", "constant", "sine", "chirp", "multisine", "csv")
    offset: float | None = None
    amplitude: float = 0.0
    time: float = 0.0
    frequency: float = 1.0
    frequency_end: float = 1.0
    duration: float = 1.0
    phase: float = 0.0
    amplitudes: tuple[float, ...] = ()
    frequencies: tuple[float, ...] = ()
    phases: tuple[float, ...] = ()
    file: str = ""
    column: str = ""
    time_column: str = "t"
    scale: float = 1.0


@dataclass(frozen=True)
class Simulation:
    """Horizon, step, transient window and initial state (default: the operating point)."""

    t_final: float = positive(5.0)
    dt: float = positive(1e-3)
    transient: float = 0.0
    x0: dict[str, float] = field(default_factory=dict)
    record_every: int = 1


@dataclass(frozen=True)
class ConstraintSpec:
    """A monitored bound ``|signal| <= limit``."""

    signal: str
    limit: float = positive(1.0)
    name: str = ""


@dataclass(frozen=True)
class Certification:
    """What ``idkit certify`` checks besides the operating point."""

    corners: bool = True
    gain_box: bool = True  # search a certified box of the PID / state-feedback gains (Routh-Hurwitz conditions)


@dataclass(frozen=True)
class Design:
    """Schema of a generic design file."""

    scenario: str
    plant: Plant
    controller: ControllerSpec
    operating_point: OperatingPoint = field(default_factory=OperatingPoint)
    reference: Reference = field(default_factory=Reference)
    simulation: Simulation = field(default_factory=Simulation)
    constraints: tuple[ConstraintSpec, ...] = ()
    certification: Certification = field(default_factory=Certification)
    description: str = ""
    design_file: str = ""  # set by idkit to the design file's path (for error messages); leave it out


def resolve_paths(data: dict[str, Any], base: Path) -> dict[str, Any]:
    """Make ``plant.model`` (a file), ``plant.params`` and ``reference.file`` absolute against ``base``.

    Parameters
    ----------
    data : dict
        Parsed TOML (modified copy returned by the caller's deep copy).
    base : Path
        The design file's folder.
    """
    from idkit.models import MODELS
    from idkit.userfiles import looks_like_path, split_spec

    def absolute(p: str) -> str:
        q = Path(p).expanduser()
        return str(q if q.is_absolute() else (base / q).resolve())

    plant = data.get("plant")
    if isinstance(plant, dict):
        m = plant.get("model")
        if isinstance(m, str) and m not in MODELS and looks_like_path(m):
            path, attr = split_spec(m)
            plant["model"] = absolute(path) + ("" if attr == "build" and not m.endswith(":build") else f":{attr}")
        if isinstance(plant.get("params"), str) and plant["params"]:
            plant["params"] = absolute(plant["params"])
    ref = data.get("reference")
    if isinstance(ref, dict) and isinstance(ref.get("file"), str) and ref["file"]:
        ref["file"] = absolute(ref["file"])
    return data


@dataclass(frozen=True)
class Setup:
    """Everything derived from a generic design: plant, operating point, linearisation, controller.

    Attributes
    ----------
    model : Model
        The plant.
    values : dict
        Plant parameter values (model nominal < result.json < ``plant.values``).
    report : IdentificationReport or None
        The identification result, when ``plant.params`` is given.
    x_op, u_op : ndarray
        Operating point.
    y_op : float
        Tracked signal at the operating point.
    A, B, C : ndarray
        Plant linearisation at the operating point and the tracked signal's row.
    controller : Controller
        The implemented controller.
    xc_op : ndarray
        Controller state at the operating point.
    design_A, design_B, K, Q, R : ndarray or None
        The (augmented) system the gain was designed on and the gain (state feedback/LQR).
    signal : casadi.SX
        Tracked signal as an expression of the plant states.
    """

    model: Any
    values: dict[str, float]
    report: Any
    x_op: np.ndarray
    u_op: np.ndarray
    y_op: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    controller: Any
    xc_op: np.ndarray
    design_A: np.ndarray | None
    design_B: np.ndarray | None
    K: np.ndarray | None
    Q: np.ndarray | None
    R: np.ndarray | None
    signal: Any


def _limits(spec: ControllerSpec, model: Any) -> dict[str, tuple[float | None, float | None]]:
    out: dict[str, tuple[float | None, float | None]] = {}
    for n, v in spec.limits.items():
        if n not in model.input_names:
            raise DesignError(f"{n!r} is not an input of {model.name}", key=f"controller.limits.{n}")
        if len(v) != 2 or not v[0] < v[1]:
            raise DesignError("give [lower, upper] with lower < upper", key=f"controller.limits.{n}")
        out[n] = (float(v[0]), float(v[1]))
    return out


def _diag(v: tuple[float, ...], n: int, key: str) -> np.ndarray:
    if len(v) != n:
        raise DesignError(f"needs {n} diagonal entries, got {len(v)}", key=key)
    if any(x < 0 for x in v):
        raise DesignError("weights must not be negative", key=key)
    return np.diag(np.asarray(v, float))


def setup(design: Design) -> Setup:
    """Build the plant, solve the operating point, design the controller.

    Raises
    ------
    DesignError
        Inconsistent design (unknown names, wrong sizes, a result for another model), naming the
        design file and key.
    SolverError
        No operating point, or no stabilising LQR solution.
    """
    try:
        return _setup(design)
    except DesignError as exc:
        if exc.file is not None or not design.design_file:
            raise
        msg = str(exc)
        prefix = f"key '{exc.key}': " if exc.key else ""
        raise DesignError(msg[len(prefix):] if prefix and msg.startswith(prefix) else msg, file=design.design_file,
                          key=exc.key) from None


def _setup(design: Design) -> Setup:
    from idkit.controllers.library import lqr, pid, reference_gain, state_feedback, tracked_signal, trim
    from idkit.model import linearize
    from idkit.models import resolve_model
    from idkit.results import load_result

    pl = design.plant
    model = resolve_model(pl.model, dict(pl.options))
    values = dict(model.parameters.as_dict())
    report = None
    if pl.params:
        report = load_result(pl.params, model)
        report.check_accepted(pl.allow_rejected)
        values.update(report.values)
    for k, v in pl.values.items():
        if k not in model.parameters:
            raise DesignError(f"{k!r} is not a parameter of {model.name}", key=f"plant.values.{k}")
        values[k] = float(v)
    p = model.parameters.vector(values)
    op = design.operating_point
    try:
        x_op, u_op, _ = trim(model, p, op.states, op.inputs, op.guess)
    except SolverError as exc:  # no equilibrium there: the design's operating point is wrong (bad input)
        raise DesignError(str(exc), key="operating_point") from None
    cs = design.controller
    if not cs.signal:
        raise DesignError("missing value: the tracked state or output", key="controller.signal")
    sig = tracked_signal(model, cs.signal, p)
    sig_f = ca.Function("sig", [model.x], [sig, ca.jacobian(sig, model.x)])
    yv, cv = sig_f(x_op)
    y_op, C = float(yv), np.array(cv, float).reshape(1, -1)
    A, B, _, _ = linearize(model, x_op, u_op, p)
    lim = _limits(cs, model)
    for n, (lo, hi) in lim.items():
        uo = float(u_op[model.input_names.index(n)])
        if not (lo is None or lo < uo) or not (hi is None or uo < hi):
            raise DesignError(f"the operating point needs {n} = {uo:.6g}, not strictly inside the limits "
                              f"[{lo:g}, {hi:g}]: the loop would be saturated there", key=f"controller.limits.{n}")
    nx, nu = model.nx, model.nu
    dA = dB = K = Q = R = None
    if cs.kind == "pid":
        inp = cs.input or (model.input_names[0] if nu == 1 else "")
        if inp not in model.input_names:
            raise DesignError(f"name the input the PID drives (inputs: {', '.join(model.input_names)})",
                              key="controller.input")
        k = model.input_names.index(inp)
        others = [n for i, n in enumerate(model.input_names) if i != k and abs(u_op[i]) > 0]
        if others:
            raise DesignError(f"the PID holds the other inputs at 0, but the operating point needs {others[0]} = "
                              f"{u_op[model.input_names.index(others[0])]:g}", key="operating_point")
        lo, hi = lim.get(inp, (None, None))
        u_ff = float(u_op[k]) if cs.feedforward else 0.0
        ctrl = pid(model, signal=sig, input=inp, kp=cs.kp, ki=cs.ki, kd=cs.kd, tf=cs.tf,
                   tt=cs.tt if cs.tt > 0 else None, u_min=lo, u_max=hi, u_ff=u_ff)
        if cs.ki == 0 and abs(float(u_op[k]) - u_ff) > 0:
            raise DesignError("without integral action (ki = 0) the operating point needs feedforward = true",
                              key="controller.feedforward")
        xc_op = np.array([float(u_op[k]) - u_ff, y_op])
    else:
        nz = 1 if cs.integral else 0
        if cs.integral:
            dA = np.block([[A, np.zeros((nx, 1))], [C, np.zeros((1, 1))]])
            dB = np.vstack([B, np.zeros((1, nu))])
        else:
            dA, dB = A, B
        if cs.kind == "lqr":
            Q = _diag(cs.q, nx + nz, "controller.q")
            R = _diag(cs.r, nu, "controller.r")
            _check_stabilisable(dA, dB, design.design_file)
            K, _ = lqr(dA, dB, Q, R)
        else:
            if len(cs.gain) != nu * (nx + nz):
                raise DesignError(f"needs {nu * (nx + nz)} entries (inputs x (states"
                                  f"{' + integral' if nz else ''}), row by row)", key="controller.gain")
            K = np.asarray(cs.gain, float).reshape(nu, nx + nz)
        N = None if cs.integral else reference_gain(A, B, C, K)
        ctrl = state_feedback(model, K, x_op, u_op, signal=sig, integral=cs.integral, N=N, r_op=y_op, limits=lim,
                              tt=cs.tt if cs.tt > 0 else None)
        xc_op = np.zeros(nz)
    return Setup(model, values, report, x_op, u_op, y_op, A, B, C, ctrl, xc_op, dA, dB, K, Q, R, sig)


def _reference(design: Design, y_op: float) -> ReferenceSpec:
    r = design.reference
    off = y_op if r.offset is None else r.offset
    try:
        if r.kind == "csv":
            if not r.file or not r.column:
                raise DesignError("a csv reference needs file and column", key="reference.file")
            spec = csv_reference(r.file, r.column, time_column=r.time_column, scale=r.scale,
                                 offset=0.0 if r.offset is None else r.offset)
            return spec
        if r.kind == "step":
            return ReferenceSpec(kind="step", offset=off, amplitude=r.amplitude, step_time=r.time)
        if r.kind == "constant":
            return ReferenceSpec(kind="constant", offset=off)
        if r.kind == "sine":
            return ReferenceSpec(kind="sine", offset=off, amplitude=r.amplitude, frequency=r.frequency, phase=r.phase)
        if r.kind == "chirp":
            return ReferenceSpec(kind="chirp", offset=off, amplitude=r.amplitude, frequency=r.frequency,
                                 frequency_end=r.frequency_end, duration=r.duration)
        return ReferenceSpec(kind="multisine", offset=off, amplitudes=r.amplitudes, frequencies=r.frequencies,
                             phases=r.phases)
    except ValueError as exc:
        raise DesignError(str(exc), key="reference") from None


def _run(design: Design, s: Setup) -> Run:
    sim = design.simulation
    model = s.model
    x0 = {n: float(v) for n, v in zip(model.state_names, s.x_op)}
    for k, v in sim.x0.items():
        if k not in model.state_names:
            raise DesignError(f"{k!r} is not a state of {model.name}", key=f"simulation.x0.{k}")
        x0[k] = float(v)
    xc0 = {n: float(v) for n, v in zip(s.controller.state_names, s.xc_op)}
    if "y_filtered" in xc0:  # start the derivative filter at the initial measurement (no kick)
        f = ca.Function("y0", [model.x], [s.signal])
        xc0["y_filtered"] = float(f(np.array([x0[n] for n in model.state_names])))
    known = set(model.state_names) | set(model.input_names) | set(model.signals) | set(s.controller.signals)
    cons = []
    for i, c in enumerate(design.constraints):
        if c.signal not in known:
            raise DesignError(f"{c.signal!r} is not a state, input or signal of the closed loop",
                              key=f"constraints[{i}].signal")
        cons.append(Constraint(c.name or f"|{c.signal}| <= {c.limit:g}", c.signal, c.limit))
    return Run(label=design.controller.kind, plant=model, controller=s.controller,
               references={"r": _reference(design, s.y_op)}, t_final=sim.t_final, dt=sim.dt,
               params=dict(s.values), x0=x0, xc0=xc0, errors={"e": s.signal - s.controller.r[0]},
               transient=sim.transient, constraints=tuple(cons), record_every=sim.record_every)


def runs(design: Design) -> list[Run]:
    """The closed loop of the design's controller on the (nonlinear) plant."""
    s = setup(design)
    try:
        return [_run(design, s)]
    except DesignError as exc:
        if exc.file is not None or not design.design_file:
            raise
        prefix = f"key '{exc.key}': " if exc.key else ""
        msg = str(exc)
        raise DesignError(msg[len(prefix):] if prefix and msg.startswith(prefix) else msg, file=design.design_file,
                          key=exc.key) from None


def _equilibrium(s: Setup, params: np.ndarray, *, tol: float = 1e-9, max_iter: int = 60) -> np.ndarray | None:
    """Closed-loop equilibrium near the design operating point for other plant parameters (Newton)."""
    from idkit.controllers.library import closed_loop_jacobian

    g = s.controller.gains.nominal
    z = np.concatenate([s.x_op, s.xc_op])
    nx = s.model.nx
    for _ in range(max_iter):
        J, F = closed_loop_jacobian(s.controller, params, g, z[:nx], z[nx:], s.y_op)
        if np.max(np.abs(F)) <= tol * (1 + np.max(np.abs(z))):
            return z
        try:
            z = z + np.linalg.lstsq(J, -F, rcond=None)[0]
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(z)):
            return None
    return None


def _lyapunov(label: str, Acl: np.ndarray, text: str) -> RiccatiProblem:
    n = Acl.shape[0]
    return RiccatiProblem(label, Acl, np.zeros((n, n)), np.eye(n),
                          description=f"Lyapunov equation A_cl^T P + P A_cl + I = 0 of the linearised closed loop "
                                      f"({text}); A_cl Hurwitz iff a solution P > 0 exists",
                          closed_loop_B=np.zeros((n, 1)), closed_loop_K=np.zeros((n, 1)))


_MAX_EXACT_ORDER = 7   # exact Routh-Hurwitz / PBH rank in rationals up to this order


class _ExactOps:
    """Rational arithmetic for :func:`idkit.controllers.library.charpoly_coefficients`."""

    @staticmethod
    def const(x: Any) -> Any:
        return x


def exact_hurwitz(A: np.ndarray) -> bool | None:
    """Whether the float matrix ``A`` (taken exactly, as rationals) is Hurwitz, by Routh-Hurwitz.

    Returns None above order ``_MAX_EXACT_ORDER`` (not decided here).
    """
    from fractions import Fraction

    from idkit.controllers.library import charpoly_coefficients, hurwitz_determinants

    n = A.shape[0]
    if n == 0:
        return True
    if n > _MAX_EXACT_ORDER or not np.all(np.isfinite(A)):
        return None
    M = [[Fraction(float(v)) for v in row] for row in A]
    c = charpoly_coefficients(M, _ExactOps())
    return all(d > 0 for d in hurwitz_determinants(c))


def _rank_exact(M: list) -> int:
    """Rank of a matrix of Fractions (Gaussian elimination, exact)."""
    M = [list(r) for r in M]
    rank, cols = 0, len(M[0]) if M else 0
    for j in range(cols):
        piv = next((i for i in range(rank, len(M)) if M[i][j] != 0), None)
        if piv is None:
            continue
        M[rank], M[piv] = M[piv], M[rank]
        for i in range(len(M)):
            if i != rank and M[i][j] != 0:
                f = M[i][j] / M[rank][j]
                M[i] = [a - f * b for a, b in zip(M[i], M[rank])]
        rank += 1
    return rank


def _check_stabilisable(A: np.ndarray, B: np.ndarray, file: str, *, tol: float = 1e-9) -> None:
    """PBH test of ``(A, B)`` before the LQR design: every mode with ``Re(s) >= 0`` must be controllable.

    A mode is flagged when the smallest singular value of ``[sI - A, B]`` is below ``tol`` times the
    norm of ``[A, B]``.  For a real eigenvalue the test is repeated exactly: with ``s`` the float
    eigenvalue taken as a rational, an exact rank of ``[sI - A, B]`` below ``n`` proves that ``s`` is
    an eigenvalue and that its mode is uncontrollable (a refutation, :class:`SolverError`, exit 1);
    a numerical flag alone cannot build the design (:class:`DesignError`, exit 2).
    """
    from fractions import Fraction

    n = A.shape[0]
    scale = max(float(np.linalg.norm(np.hstack([A, B]), 2)), 1.0)
    for lam in np.linalg.eigvals(A):
        if lam.real < -tol * scale:
            continue
        M = np.hstack([lam * np.eye(n) - A, B.astype(complex)])
        smin = float(np.linalg.svd(M, compute_uv=False)[-1])
        if smin > tol * scale:
            continue
        where = f"s = {lam.real:.6g}" if abs(lam.imag) <= tol * scale else f"s = {lam.real:.6g}{lam.imag:+.6g}j"
        msg = (f"(A, B) is not stabilisable: mode at {where} is uncontrollable (PBH test of the "
               f"linearisation: smallest singular value of [sI - A, B] "
               f"{smin:.3g})")
        if abs(lam.imag) <= tol * scale and n <= _MAX_EXACT_ORDER:
            s_q = Fraction(float(lam.real))
            Mq = [[(s_q if i == j else 0) - Fraction(float(A[i, j])) for j in range(n)]
                  + [Fraction(float(b)) for b in B[i]] for i in range(n)]
            if _rank_exact(Mq) < n:
                raise SolverError(f"file {file}, key 'controller': {msg}; proved by an exact rational rank: "
                                  f"no LQR gain can stabilise this loop" if file else msg + " (proved exactly)")
        raise DesignError(msg + "; the LQR design cannot be built", key="controller")


@records_origin(NAME)
def certification(design: Design, identified: Mapping[str, tuple[float, float]] | None = None
                  ) -> CertificationProblem:
    """Exact closed-loop Hurwitz (and the LQR Riccati certificate) at the operating point and the interval corners.

    Parameters
    ----------
    design : Design
        The generic design.
    identified : mapping, optional
        95 % intervals ``{name: (lo, hi)}`` of identified parameters (``idkit certify --params``);
        default: those of ``plant.params`` when given.
    """
    from idkit.controllers.library import closed_loop_jacobian

    s = setup(design)
    model = s.model
    p = model.parameters.vector(s.values)
    g = s.controller.gains.nominal
    Acl, F = closed_loop_jacobian(s.controller, p, g, s.x_op, s.xc_op, s.y_op)
    scale = 1.0 + float(np.max(np.abs(np.concatenate([s.x_op, s.xc_op]))))
    if not np.max(np.abs(F)) <= 1e-7 * scale:
        raise SolverError(f"the operating point is not an equilibrium of the closed loop (||F|| = "
                          f"{np.max(np.abs(F)):.3g}); check the controller's feedforward")
    names = model.state_names + s.controller.state_names
    ric = [_lyapunov("closed_loop", Acl, f"states {', '.join(names)}, at the operating point")]
    findings = [
        "Operating point: " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(model.state_names, s.x_op)) + "; "
        + ", ".join(f"{n} = {v:.6g}" for n, v in zip(model.input_names, s.u_op)) + f"; {design.controller.signal} = "
        f"{s.y_op:.6g}.",
        "Closed-loop eigenvalues at the operating point (floating point): "
        + ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in np.linalg.eigvals(Acl)) + ".",
    ]
    scope = []
    if model.delays or model.input_delays:
        names_d = [d.name for d in model.delays] + [f"input {k}" for k in model.input_delays]
        scope.append(f"the plant's delays ({', '.join(names_d)}) are set to their current values, so this is the "
                     f"delay-free linearisation: stability with the delays is NOT proved")
    if ca.depends_on(model.rhs, model.t) or ca.depends_on(s.controller.law, model.t):
        scope.append("the closed loop depends on time explicitly: it is linearised with time frozen at t = 0, which "
                     "proves nothing for the time-varying loop")
    if model.uses_input_rate:
        scope.append("the plant reads the input rate du/dt: its rate-driven terms are dropped (du/dt = 0) in the "
                     "linearisation")
    if scope:
        findings.insert(0, "SCOPE: " + "; ".join(scope) + ". The certificate covers that approximation only; "
                        "simulate the loop.")
    else:
        hurwitz = exact_hurwitz(Acl)
        if hurwitz is True:
            findings.append("The linearised closed loop is Hurwitz (exact Routh-Hurwitz on the float-rounded A_cl): "
                            "local exponential stability of the equilibrium of the nonlinear closed loop follows "
                            "(Lyapunov's indirect method); nothing is claimed about the region of attraction or "
                            "about saturated operation.")
        elif hurwitz is False:
            findings.append("The linearised closed loop is NOT Hurwitz (exact Routh-Hurwitz on the float-rounded "
                            "A_cl): no stability of the equilibrium is claimed.")
        else:
            findings.append(f"Closed loop of order {Acl.shape[0]}: stability rests on the Lyapunov certificate "
                            f"below only; local exponential stability follows (Lyapunov's indirect method) only if "
                            f"that certificate holds.")
    if s.report is not None and s.report.rejection is not None:
        findings.insert(0, f"IDENTIFICATION REJECTED: the plant's values come from {s.report.path}, which "
                           f"{s.report.rejection}; used only because plant.allow_rejected = true "
                           f"(--allow-rejected). The certificate is about those values, not a validated plant.")
        extra_rej = s.report.rejection
    else:
        extra_rej = None
    extra: dict[str, Any] = {"x_op": s.x_op.tolist(), "u_op": s.u_op.tolist(), "y_op": s.y_op,
                             "A_cl": Acl.tolist(), "plant_values": dict(s.values), "scope_limits": scope}
    if extra_rej is not None:
        extra["identification_rejected"] = extra_rej
    if design.controller.kind == "lqr" and s.K is not None and s.design_A is not None:
        Rinv = np.linalg.inv(s.R)
        ric.append(RiccatiProblem("lqr", s.design_A, -s.design_B @ Rinv @ s.design_B.T, s.Q,
                                  description="LQR Riccati equation A^T P + P A - P B R^-1 B^T P + Q = 0 of the "
                                              "(integral-augmented) linearisation; K = R^-1 B^T P",
                                  closed_loop_B=s.design_B, closed_loop_K=s.K.T))
        extra["K"] = s.K.tolist()
    conds, box_gains, note = _gain_conditions(s, p)
    if note:
        findings.append(note)
    iv = dict(identified) if identified is not None else (s.report.intervals if s.report is not None else {})
    iv = {k: v for k, v in iv.items() if k in model.parameters and v[0] < v[1]}
    corners_only: list[str] = []
    if iv and design.certification.corners:
        use = list(iv)
        if len(use) > _MAX_CORNER_PARAMS:
            findings.append(f"{len(use)} identified parameters: only the first {_MAX_CORNER_PARAMS} are varied at "
                            f"the corners ({', '.join(use[:_MAX_CORNER_PARAMS])}).")
            use = use[:_MAX_CORNER_PARAMS]
        missing = 0
        for k, corner in enumerate(itertools.product(*[iv[n] for n in use])):
            vals = dict(s.values)
            vals.update(dict(zip(use, corner)))
            pc = model.parameters.vector(vals)
            z = _equilibrium(s, pc)
            if z is None:
                missing += 1
                findings.append(f"Corner {k} ({', '.join(f'{n} = {v:.6g}' for n, v in zip(use, corner))}): no "
                                f"closed-loop equilibrium found near the operating point; not checked.")
                continue
            Ac, _ = closed_loop_jacobian(s.controller, pc, g, z[:model.nx], z[model.nx:], s.y_op)
            ric.append(_lyapunov(f"closed_loop_corner{k}", Ac, ", ".join(f"{n} = {v:.6g}" for n, v in
                                                                         zip(use, corner))))
        findings.append(f"Closed loop also checked at the {2 ** len(use) - missing} corners of the 95 % intervals of "
                        f"{', '.join(use)} (each about its own equilibrium): a check at the corners, not a proof "
                        f"over the box.")
        extra["corner_parameters"] = {n: list(iv[n]) for n in use}
        corners_only = [f"the identified ranges of {', '.join(use)} are checked at their corners only, not over "
                        f"the box"]
    point = {n: float(v) for n, v in zip(s.controller.gains.names, g)}
    if conds and not design.certification.gain_box:
        box_gains = ()
        findings.append("No gain box searched (certification.gain_box = false): the Routh-Hurwitz conditions "
                        "are proved at the design gains only.")
    return CertificationProblem(design=NAME, point=point if conds else {}, conditions=conds, box_gains=box_gains,
                                riccati=ric, findings=findings, extra=extra,
                                assumptions=[_local(model, s.x_op)] + scope + corners_only)


def _local(model: Any, x_op: np.ndarray) -> str:
    """What every generic certificate rests on, for its verdict line: the linearisation at the operating point."""
    at = ", ".join(f"{n} = {v:.6g}" for n, v in zip(model.state_names, x_op))
    return (f"the linearisation at the operating point ({at}): local exponential stability of that equilibrium "
            f"only (no region of attraction, no saturation)")


_MAX_BOX_ORDER = 5   # Laplace expansion of the Hurwitz minors: fine up to 5 x 5


def _gain_conditions(s: Setup, p: np.ndarray) -> tuple[list, tuple[str, ...], str]:
    """Routh-Hurwitz conditions of the linearised closed loop as functions of the controller gains.

    The closed-loop matrix is affine in the gains of a PID or a state feedback (the operating point
    does not move with them), ``A_cl(g) = A_0 + sum_k g_k A_k``; checked numerically before use.  Its
    characteristic polynomial (Faddeev-LeVerrier) and Hurwitz minors are written once against the
    conditions' arithmetic, so the certifier proves them at the point and searches a certified box
    of the gains (for the float-rounded matrices ``A_0, A_k``).  LQR gains are computed, not chosen:
    no box for them.
    """
    from fractions import Fraction

    from idkit.certification.conditions import Condition
    from idkit.controllers.library import charpoly_coefficients, closed_loop_jacobian, hurwitz_determinants

    ctrl = s.controller
    kind = "lqr" if s.Q is not None else ("pid" if "y_filtered" in ctrl.state_names else "state_feedback")
    if kind == "lqr":
        return [], (), ""
    names = ctrl.gains.names
    g0 = ctrl.gains.nominal
    n = s.model.nx + ctrl.nxc
    if n > _MAX_BOX_ORDER:
        return [], (), f"No gain box: the closed loop has order {n} > {_MAX_BOX_ORDER}."
    pl = ctrl.plant.without_delays()
    import casadi as ca_

    rhs = ca_.substitute(ca_.substitute(pl.rhs, pl.u, ctrl.law), pl.ud, ca_.DM.zeros(pl.nu))
    xall = ca_.vertcat(pl.x, ctrl.xc)
    J = ca_.jacobian(ca_.vertcat(rhs, ctrl.rhs), xall)
    rv = []
    for _, k in ctrl.reference_names:
        rv += [s.y_op] + [0.0] * k
    dJ = ca_.Function("dJ", [pl.t, xall, pl.p, ctrl.g, ctrl.r], [ca_.jacobian(ca_.vec(J), ctrl.g)])
    z = np.concatenate([s.x_op, s.xc_op])
    D = np.array(dJ(0.0, z, p, g0, np.asarray(rv, float)), float).reshape(n, n, len(names), order="F")
    A_at_g0, _ = closed_loop_jacobian(ctrl, p, g0, s.x_op, s.xc_op, s.y_op)
    slopes = {nm: D[:, :, k] for k, nm in enumerate(names)}
    A0 = A_at_g0 - sum(g0[k] * slopes[nm] for k, nm in enumerate(names))
    rng = np.random.default_rng(0)
    for _ in range(3):  # affine in the gains?
        gr = g0 * (1 + rng.uniform(-0.5, 0.5, g0.size)) + rng.uniform(-0.1, 0.1, g0.size)
        Ar, _ = closed_loop_jacobian(ctrl, p, gr, s.x_op, s.xc_op, s.y_op)
        pred = A0 + sum(gr[k] * slopes[nm] for k, nm in enumerate(names))
        if not np.allclose(Ar, pred, rtol=1e-9, atol=1e-9 * (1 + np.max(np.abs(Ar)))):
            return [], (), "No gain box: the linearised closed loop is not affine in the gains."
    used = tuple(nm for nm in names if np.any(slopes[nm] != 0))
    A0q = [[Fraction(float(v)) for v in row] for row in A0]
    Sq = {nm: [[Fraction(float(v)) for v in row] for row in slopes[nm]] for nm in used}

    from idkit.controllers.library import GainPolynomial, PolynomialOps

    # expand once: entries A_0 + sum_k g_k A_k as polynomials in the used gains (exact rationals)
    nv = len(used)
    pops = PolynomialOps(nv)
    Ap = []
    for i in range(n):
        row = []
        for j in range(n):
            e = GainPolynomial.constant(A0q[i][j], nv)
            for k, nm in enumerate(used):
                if Sq[nm][i][j] != 0:
                    e = e + GainPolynomial.variable(k, nv) * Sq[nm][i][j]
            row.append(e)
        Ap.append(row)
    cpoly = charpoly_coefficients(Ap, pops)
    dpoly = hurwitz_determinants(cpoly)

    def coefficient(k: int):
        return lambda v, o: cpoly[k - 1].evaluate([v[nm] for nm in used], o)

    def minor(k: int):
        return lambda v, o: dpoly[k - 1].evaluate([v[nm] for nm in used], o)

    src = ("Routh-Hurwitz of det(sI - A_cl(g)), A_cl(g) = A_0 + sum_k g_k A_k the linearised closed loop "
           "(float-rounded A_0, A_k taken exactly)")
    conds = [Condition(f"hurwitz.c{k}", f"c{k} > 0 (det(sI - A_cl) = s^{n} + c1 s^{n - 1} + ... + c{n})",
                       coefficient(k), True, src, used) for k in range(1, n + 1)]
    conds += [Condition(f"hurwitz.D{k}", f"Hurwitz minor D{k} > 0", minor(k), True, src, used)
              for k in range(2, n)]
    return conds, used, (f"Gain box: the Routh-Hurwitz conditions of the linearised loop in the gains "
                         f"{', '.join(used)} (order {n}).")


def with_params(design: Design, path: str) -> Design:
    """The design with ``plant.params`` set to an identification result (``--params``)."""
    return replace(design, plant=replace(design.plant, params=str(Path(path).resolve())))
