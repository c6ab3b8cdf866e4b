"""Declare-once plant models.

A :class:`Model` is built once with a :class:`ModelBuilder` and then locked.
It holds CasADi ``SX`` symbols for time, states, inputs, input rates,
parameters and delayed arguments, and the right-hand side and outputs as
expressions of them.  Identification, certification and simulation all read
this one object; nobody restates the dynamics.

Example
-------
>>> b = ModelBuilder("decay")
>>> x = b.state("x", unit="m")
>>> u = b.input("u", unit="N")
>>> a = b.parameter("a", 2.0, lower=0.0, unit="1/s")
>>> b.ode("x", -a * x + u)
>>> b.output("y", x)
>>> m = b.build()
>>> m.nx, m.nu, m.np
(1, 1, 1)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import ModelError
from idkit.parameters import Parameter, ParameterTable

__all__ = ["Signal", "Delay", "Model", "ModelBuilder", "linearize"]


@dataclass(frozen=True)
class Signal:
    """A named scalar signal (state, input or output).

    Attributes
    ----------
    name : str
        Identifier.
    unit : str
        SI unit.
    description : str
        What it is, with the paper's equation.
    limit : float or None
        Symmetric constraint ``|signal| <= limit`` to be monitored by the
        simulator (e.g. the state constraints of 002 eq. 2).
    initial : float
        Default initial value (states only).
    """

    name: str
    unit: str = "-"
    description: str = ""
    limit: float | None = None
    initial: float = 0.0


@dataclass(frozen=True)
class Delay:
    """A delayed argument ``expr(t - tau(t))``.

    Attributes
    ----------
    name : str
        Identifier of the delayed value (e.g. ``"x1_tau1"``).
    symbol : casadi.SX
        Scalar symbol standing for the delayed value inside expressions.
    expr : casadi.SX
        Scalar expression, of the owning object's time and states only, whose
        past value is read.
    tau : float or casadi.SX
        Delay: a constant, or an expression of the time symbol only.
    tau_max, tau_min : float
        Bounds on ``tau`` over the horizon (equal for constant delays); the
        simulator sizes its history buffer with ``tau_max``.
    """

    name: str
    symbol: ca.SX
    expr: ca.SX
    tau: float | ca.SX
    tau_min: float
    tau_max: float

    @property
    def constant(self) -> bool:
        """Whether the delay is a constant."""
        return not isinstance(self.tau, ca.SX)


def _check_name(name: str, taken: set[str]) -> None:
    if not name.isidentifier():
        raise ModelError(f"{name!r} is not an identifier")
    if name in taken:
        raise ModelError(f"name {name!r} declared twice")
    taken.add(name)


@dataclass(frozen=True)
class Model:
    """A locked plant model (build it with :class:`ModelBuilder`).

    Attributes
    ----------
    name : str
        Model name (as used on the command line).
    t : casadi.SX
        Time symbol.
    x, u, ud, p, d : casadi.SX
        Column vectors of state, input, input-rate, parameter and delayed
        argument symbols.  ``ud`` is only present in the right-hand side when
        the model declared an input-rate term (Bouc-Wen driven by the input).
    rhs : casadi.SX
        ``dx/dt`` as an expression of ``t, x, u, ud, p, d``.
    y : casadi.SX
        Outputs as an expression of ``t, x, u, p``.
    states, inputs, outputs : tuple of Signal
        Declarations, in vector order.
    parameters : ParameterTable
        Parameter declarations, in the order of ``p``.
    delays : tuple of Delay
        Delayed arguments, in the order of ``d``.
    input_delays : dict
        ``{input name: tau}`` for inputs the plant receives late (001).
    signals : dict
        Extra named expressions of ``t, x, u, ud, p`` worth recording.
    description : str
        Paper, equations, and every modelling choice made.
    invariants : dict
        ``name -> (expr, bound)``: ``|expr| <= bound`` holds for the exact solution
        (e.g. Lemma 1 of 000 for the Bouc-Wen state); a simulation that breaks one is
        numerically unreliable, and the simulator says so.
    initial_bounds : dict
        ``state name -> (lower, upper)``: bounds on the state at the start of a log
        (expressions of the parameters or numbers), used when an initial state is
        fitted (e.g. Lemma 1 of 000 for the Bouc-Wen state).
    constraints : dict
        ``name -> (expr, description)``: the model's declared parameter constraints
        ``expr > 0`` (e.g. ``beta - |chi|`` for Bouc-Wen); an identification result
        that breaks one is rejected.
    """

    name: str
    t: ca.SX
    x: ca.SX
    u: ca.SX
    ud: ca.SX
    p: ca.SX
    d: ca.SX
    rhs: ca.SX
    y: ca.SX
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    parameters: ParameterTable
    delays: tuple[Delay, ...] = ()
    input_delays: Mapping[str, float] = field(default_factory=dict)
    signals: Mapping[str, ca.SX] = field(default_factory=dict)
    description: str = ""
    invariants: Mapping[str, tuple[ca.SX, ca.SX]] = field(default_factory=dict)
    initial_bounds: Mapping[str, tuple[ca.SX, ca.SX]] = field(default_factory=dict)
    constraints: Mapping[str, tuple[ca.SX, str]] = field(default_factory=dict)

    # -- sizes and names -------------------------------------------------
    def __repr__(self) -> str:
        return (f"Model({self.name!r}: states [{', '.join(self.state_names)}], "
                f"inputs [{', '.join(self.input_names)}], outputs [{', '.join(self.output_names)}], "
                f"{len(self.parameters)} parameters, {len(self.delays)} delays)")

    @property
    def nx(self) -> int:
        """Number of states."""
        return int(self.x.numel())

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return int(self.u.numel())

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return int(self.y.numel())

    @property
    def np(self) -> int:
        """Number of parameters."""
        return int(self.p.numel())

    @property
    def state_names(self) -> list[str]:
        """State names in vector order."""
        return [s.name for s in self.states]

    @property
    def input_names(self) -> list[str]:
        """Input names in vector order."""
        return [s.name for s in self.inputs]

    @property
    def output_names(self) -> list[str]:
        """Output names in vector order."""
        return [s.name for s in self.outputs]

    @property
    def x0(self) -> np.ndarray:
        """Default initial state."""
        return np.array([s.initial for s in self.states], dtype=float)

    @property
    def uses_input_rate(self) -> bool:
        """Whether the right-hand side depends on the input rate ``ud``."""
        return bool(ca.depends_on(self.rhs, self.ud))

    def state(self, name: str) -> ca.SX:
        """Symbol of state ``name``."""
        return self.x[self.state_names.index(name)]

    def input(self, name: str) -> ca.SX:
        """Symbol of input ``name``."""
        return self.u[self.input_names.index(name)]

    def param(self, name: str) -> ca.SX:
        """Symbol of parameter ``name``."""
        return self.p[self.parameters.index(name)]

    # -- derived functions ----------------------------------------------
    @property
    def f(self) -> ca.Function:
        """``f(t, x, u, ud, p, d) -> dx/dt`` as a CasADi Function."""
        return ca.Function(
            f"{self.name}_f", [self.t, self.x, self.u, self.ud, self.p, self.d], [self.rhs],
            ["t", "x", "u", "ud", "p", "d"], ["xdot"],
        )

    @property
    def h(self) -> ca.Function:
        """``h(t, x, u, p) -> y`` as a CasADi Function."""
        return ca.Function(
            f"{self.name}_h", [self.t, self.x, self.u, self.p], [self.y], ["t", "x", "u", "p"], ["y"]
        )

    def without_delays(self) -> "Model":
        """The same model with each delayed argument replaced by its current value.

        Useful for identification and for checking a delay-free limit.
        """
        if not self.delays:
            return self
        rhs = ca.substitute(self.rhs, self.d, ca.vertcat(*[dl.expr for dl in self.delays]))
        return Model(
            name=self.name, t=self.t, x=self.x, u=self.u, ud=self.ud, p=self.p, d=ca.SX(0, 1), rhs=rhs,
            y=self.y, states=self.states, inputs=self.inputs, outputs=self.outputs,
            parameters=self.parameters, delays=(), input_delays=dict(self.input_delays),
            signals=dict(self.signals), description=self.description, invariants=dict(self.invariants),
            initial_bounds=dict(self.initial_bounds), constraints=dict(self.constraints),
        )

    def with_parameters(self, values: Mapping[str, float]) -> "Model":
        """A copy whose parameter table has new nominal values."""
        return Model(
            name=self.name, t=self.t, x=self.x, u=self.u, ud=self.ud, p=self.p, d=self.d, rhs=self.rhs,
            y=self.y, states=self.states, inputs=self.inputs, outputs=self.outputs,
            parameters=self.parameters.with_nominal(values), delays=self.delays,
            input_delays=dict(self.input_delays), signals=dict(self.signals), description=self.description,
            invariants=dict(self.invariants), initial_bounds=dict(self.initial_bounds),
            constraints=dict(self.constraints),
        )

    def to_statespace(self, x0: Sequence[float] | None = None, u0: Sequence[float] | None = None,
                      params: Mapping[str, float] | None = None, t0: float = 0.0) -> "Any":
        """The linearisation at ``(x0, u0)`` as a python-control ``StateSpace`` (optional extra ``control``).

        Parameters
        ----------
        x0 : sequence of float, optional
            State (default: the model's initial state).
        u0 : sequence of float, optional
            Input (default: 0).
        params : mapping, optional
            Parameter values by name (default: the nominal values).
        t0 : float
            Time at which to evaluate.

        Returns
        -------
        control.StateSpace
            ``dx' = A dx + B du``, ``dy = C dx + D du`` with the model's state, input and output names.

        Raises
        ------
        ModelError
            When python-control is not installed (``pip install 'idkit[control]'``).
        """
        try:
            import control
        except ImportError:
            raise ModelError("to_statespace needs python-control: pip install 'idkit[control]' (or 'control')") from None
        x = self.x0 if x0 is None else np.asarray(x0, float)
        u = np.zeros(self.nu) if u0 is None else np.asarray(u0, float)
        A, B, C, D = linearize(self, x, u, self.parameters.vector(params), t0)
        return control.ss(A, B, C, D, states=self.state_names, inputs=self.input_names, outputs=self.output_names,
                          name=self.name)


def linearize(
    model: Model,
    x0: Sequence[float],
    u0: Sequence[float],
    p: Sequence[float] | None = None,
    t0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians ``(A, B, C, D)`` of a delay-free model at ``(x0, u0)``.

    Delayed arguments are set to their current values (``without_delays``);
    input-rate terms are evaluated at ``ud = 0``.

    Parameters
    ----------
    model : Model
        The plant.
    x0 : sequence of float
        State at which to linearise, in ``model.state_names`` order.
    u0 : sequence of float
        Input at which to linearise, in ``model.input_names`` order.
    p : sequence of float, optional
        Parameter vector in the parameter table's order (default: the nominal values).
    t0 : float
        Time at which to evaluate (for time-varying models).

    Returns
    -------
    A, B, C, D : ndarray
        ``df/dx, df/du, dh/dx, dh/du``.
    """
    m = model.without_delays()
    pv = m.parameters.nominal if p is None else np.asarray(p, dtype=float)
    jac = ca.Function(
        "lin", [m.t, m.x, m.u, m.ud, m.p],
        [ca.jacobian(m.rhs, m.x), ca.jacobian(m.rhs, m.u), ca.jacobian(m.y, m.x), ca.jacobian(m.y, m.u)],
    )
    out = jac(t0, np.asarray(x0, float), np.asarray(u0, float), np.zeros(m.nu), pv)
    return tuple(np.array(o, dtype=float) for o in out)  # type: ignore[return-value]


class ModelBuilder:
    """Declare a plant step by step, then :meth:`build` a locked :class:`Model`.

    Parameters
    ----------
    name : str
        Model name.
    description : str
        Paper, equations and modelling choices (shown in docs and results).
    """

    def __init__(self, name: str, description: str = "") -> None:
        self.name = name
        self.description = description
        self.t = ca.SX.sym("t")
        self._names: set[str] = {"t"}
        self._states: list[tuple[Signal, ca.SX]] = []
        self._inputs: list[tuple[Signal, ca.SX, ca.SX]] = []
        self._outputs: list[tuple[Signal, ca.SX]] = []
        self._params: list[tuple[Parameter, ca.SX]] = []
        self._delays: list[Delay] = []
        self._odes: dict[str, ca.SX] = {}
        self._input_delays: dict[str, float] = {}
        self._signals: dict[str, ca.SX] = {}
        self._invariants: dict[str, tuple[ca.SX, ca.SX]] = {}
        self._initial_bounds: dict[str, tuple[ca.SX, ca.SX]] = {}
        self._constraints: dict[str, tuple[ca.SX, str]] = {}
        self._built = False

    # declarations -------------------------------------------------------
    def state(self, name: str, *, unit: str = "-", description: str = "", limit: float | None = None,
              initial: float = 0.0) -> ca.SX:
        """Declare a state and return its symbol."""
        _check_name(name, self._names)
        s = ca.SX.sym(name)
        self._states.append((Signal(name, unit, description, limit, initial), s))
        return s

    def input(self, name: str, *, unit: str = "-", description: str = "", limit: float | None = None,
              delay: float | None = None) -> ca.SX:
        """Declare an input and return its symbol.

        ``delay`` declares that the plant receives this input ``delay`` seconds
        after the controller issues it (an actuator/input delay).
        """
        _check_name(name, self._names)
        s = ca.SX.sym(name)
        sd = ca.SX.sym(f"{name}_dot")
        self._inputs.append((Signal(name, unit, description, limit), s, sd))
        if delay is not None:
            if not delay > 0:
                raise ModelError(f"input {name}: delay must be positive")
            self._input_delays[name] = float(delay)
        return s

    def input_rate(self, name: str) -> ca.SX:
        """Symbol of the time derivative of input ``name`` (for rate-driven blocks)."""
        for sig, _, sd in self._inputs:
            if sig.name == name:
                return sd
        raise ModelError(f"input_rate: no input {name!r}")

    def parameter(self, name: str, nominal: float, *, lower: float = -math.inf, upper: float = math.inf,
                  unit: str = "-", scale: str = "lin", description: str = "") -> ca.SX:
        """Declare a parameter (see :class:`~idkit.parameters.Parameter`) and return its symbol."""
        _check_name(name, self._names)
        s = ca.SX.sym(name)
        self._params.append((Parameter(name, float(nominal), float(lower), float(upper), unit, scale, description), s))  # type: ignore[arg-type]
        return s

    def delayed(self, expr: ca.SX | str, tau: float | Callable[[ca.SX], ca.SX], *, name: str | None = None,
                tau_min: float | None = None, tau_max: float | None = None) -> ca.SX:
        """Declare a delayed argument and return the symbol standing for ``expr(t - tau)``.

        Parameters
        ----------
        expr : casadi.SX or str
            Expression of time and states, or a state name.
        tau : float or callable
            Constant delay, or ``tau(t)`` returning an SX expression of time.
        tau_min, tau_max : float
            Required for time-varying delays: bounds of ``tau(t)``.
        """
        if isinstance(expr, str):
            sname = expr
            expr = self._state_symbol(expr)
            name = name or f"{sname}_delayed"
        name = name or f"delayed_{len(self._delays)}"
        _check_name(name, self._names)
        self._delays.append(_make_delay(name, expr, tau, self.t, tau_min, tau_max))
        return self._delays[-1].symbol

    def ode(self, state: str, expr: ca.SX | float) -> None:
        """Set the right-hand side of ``state``."""
        self._state_symbol(state)
        if state in self._odes:
            raise ModelError(f"ode for {state!r} given twice")
        self._odes[state] = ca.SX(expr)

    def output(self, name: str, expr: ca.SX, *, unit: str = "-", description: str = "",
               limit: float | None = None) -> None:
        """Declare an output as an expression of time, states, inputs and parameters."""
        _check_name(name, self._names)
        self._outputs.append((Signal(name, unit, description, limit), ca.SX(expr)))

    def signal(self, name: str, expr: ca.SX) -> None:
        """Record an extra named expression (e.g. the hysteresis output w)."""
        _check_name(name, self._names)
        self._signals[name] = ca.SX(expr)

    def invariant(self, name: str, expr: ca.SX, bound: ca.SX | float) -> None:
        """Declare that the exact solution satisfies ``|expr| <= bound``.

        Parameters
        ----------
        name : str
            Identifier, e.g. ``"lemma1_theta"``.
        expr : casadi.SX
            Expression of time, states and parameters.
        bound : casadi.SX or float
            Bound, an expression of parameters (or a number).
        """
        _check_name(name, self._names)
        self._invariants[name] = (ca.SX(expr), ca.SX(bound))

    def initial_bounds(self, state: str, lower: ca.SX | float, upper: ca.SX | float) -> None:
        """Declare bounds on the value of ``state`` at the start of a log.

        Parameters
        ----------
        state : str
            A declared state.
        lower, upper : casadi.SX or float
            Bounds, numbers or expressions of the parameters only (evaluated at
            the parameter values of the fit).
        """
        self._state_symbol(state)
        if state in self._initial_bounds:
            raise ModelError(f"initial bounds of {state!r} given twice")
        self._initial_bounds[state] = (ca.SX(lower), ca.SX(upper))

    def constraint(self, name: str, expr: ca.SX, description: str = "") -> None:
        """Declare a parameter constraint ``expr > 0`` (e.g. ``beta - |chi|`` of Bouc-Wen).

        Parameters
        ----------
        name : str
            Identifier, e.g. ``"beta_gt_abs_chi"``.
        expr : casadi.SX
            Expression of the parameters only.
        description : str
            The condition as the paper writes it, with its equation.
        """
        _check_name(name, self._names)
        self._constraints[name] = (ca.SX(expr), description)

    def _state_symbol(self, name: str) -> ca.SX:
        for sig, s in self._states:
            if sig.name == name:
                return s
        raise ModelError(f"no state named {name!r}")

    # locking ------------------------------------------------------------
    def build(self) -> Model:
        """Check completeness and return the locked :class:`Model`."""
        if self._built:
            raise ModelError(f"model {self.name} already built")
        missing = [sig.name for sig, _ in self._states if sig.name not in self._odes]
        if missing:
            raise ModelError(f"model {self.name}: no ode for states {missing}")
        x = ca.vertcat(*[s for _, s in self._states])
        u = ca.vertcat(*[s for _, s, _ in self._inputs]) if self._inputs else ca.SX(0, 1)
        ud = ca.vertcat(*[s for _, _, s in self._inputs]) if self._inputs else ca.SX(0, 1)
        p = ca.vertcat(*[s for _, s in self._params]) if self._params else ca.SX(0, 1)
        d = ca.vertcat(*[dl.symbol for dl in self._delays]) if self._delays else ca.SX(0, 1)
        rhs = ca.vertcat(*[self._odes[sig.name] for sig, _ in self._states])
        y = ca.vertcat(*[e for _, e in self._outputs]) if self._outputs else ca.SX(0, 1)
        allowed = ca.vertcat(self.t, x, u, ud, p, d)
        _check_free(rhs, allowed, f"model {self.name}: right-hand side")
        _check_free(y, ca.vertcat(self.t, x, u, p), f"model {self.name}: outputs")
        for dl in self._delays:
            _check_free(dl.expr, ca.vertcat(self.t, x, p), f"model {self.name}: delayed {dl.name}")
        for sname, (lo, hi) in self._initial_bounds.items():
            _check_free(ca.vertcat(lo, hi), p, f"model {self.name}: initial bounds of {sname}")
        for cname, (ce, _) in self._constraints.items():
            _check_free(ce, p, f"model {self.name}: constraint {cname}")
        self._built = True
        table = ParameterTable(tuple(pp for pp, _ in self._params))
        return Model(
            name=self.name, t=self.t, x=x, u=u, ud=ud, p=p, d=d, rhs=rhs, y=y,
            states=tuple(sig for sig, _ in self._states), inputs=tuple(sig for sig, _, _ in self._inputs),
            outputs=tuple(sig for sig, _ in self._outputs), parameters=table, delays=tuple(self._delays),
            input_delays=dict(self._input_delays), signals=dict(self._signals), description=self.description,
            invariants=dict(self._invariants), initial_bounds=dict(self._initial_bounds),
            constraints=dict(self._constraints),
        )


def _make_delay(name: str, expr: ca.SX, tau: float | Callable[[ca.SX], ca.SX], t: ca.SX,
                tau_min: float | None, tau_max: float | None) -> Delay:
    expr = ca.SX(expr)
    if expr.numel() != 1:
        raise ModelError(f"delayed {name}: expression must be scalar")
    if callable(tau):
        if tau_min is None or tau_max is None:
            raise ModelError(f"delayed {name}: a time-varying delay needs tau_min and tau_max")
        tau_expr = ca.SX(tau(t))
        _check_free(tau_expr, t, f"delayed {name}: tau")
        if not 0 < tau_min <= tau_max:
            raise ModelError(f"delayed {name}: need 0 < tau_min <= tau_max")
        return Delay(name, ca.SX.sym(name), expr, tau_expr, float(tau_min), float(tau_max))
    tau_f = float(tau)
    if not tau_f > 0:
        raise ModelError(f"delayed {name}: delay must be positive")
    return Delay(name, ca.SX.sym(name), expr, tau_f, tau_f, tau_f)


def _check_free(expr: ca.SX, allowed: ca.SX, what: str) -> None:
    """Raise when ``expr`` contains symbols that are not in ``allowed``."""
    f = ca.Function("chk", [allowed], [expr], {"allow_free": True})
    if f.has_free():
        raise ModelError(f"{what} uses undeclared symbols: {f.get_free()}")
