"""Declare-once controllers that close the loop around a :class:`~idkit.model.Model`.

A controller is written with the plant's own state symbols (full state
feedback) or only with those it declares as measured; :meth:`ControllerBuilder.build`
checks structurally that the control laws use nothing else.  Gains are
parameters (name, nominal, bounds, unit) so that certification and Monte
Carlo studies vary them without restating the laws.

Reference signals are symbols here (``r, r', r''``, ...); the scenario binds
them to a concrete reference (see :mod:`idkit.references`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from idkit.errors import ModelError
from idkit.model import Delay, Model, Signal, _check_free, _check_name, _make_delay
from idkit.parameters import Parameter, ParameterTable

__all__ = ["Controller", "ControllerBuilder"]


@dataclass(frozen=True)
class Controller:
    """A locked controller (build it with :class:`ControllerBuilder`).

    Attributes
    ----------
    name : str
        Controller name.
    plant : Model
        The plant whose symbols the laws are written in.
    xc : casadi.SX
        Controller states (adaptive estimates, observer states, filters).
    g : casadi.SX
        Gain symbols, in the order of ``gains``.
    r : casadi.SX
        Reference symbols: for each declared reference, the value and its
        derivatives, in the order of ``reference_names``.
    d : casadi.SX
        Delayed-argument symbols of the controller, in the order of ``delays``.
    law : casadi.SX
        One expression per plant input, in the plant's input order.
    rhs : casadi.SX
        ``dxc/dt``.
    states : tuple of Signal
        Controller state declarations (with initial values).
    gains : ParameterTable
        Gain declarations.
    reference_names : tuple of (str, int)
        ``(name, number of derivatives)`` per reference.
    delays : tuple of Delay
        Delayed arguments (expressions of time, plant and controller states).
    measured : tuple of str or None
        Plant states the laws may use (``None``: all).
    signals : dict
        Named expressions recorded by the simulator (errors, virtual controls).
    description : str
        Paper, equations, choices.
    """

    name: str
    plant: Model
    xc: ca.SX
    g: ca.SX
    r: ca.SX
    d: ca.SX
    law: ca.SX
    rhs: ca.SX
    states: tuple[Signal, ...]
    gains: ParameterTable
    reference_names: tuple[tuple[str, int], ...]
    delays: tuple[Delay, ...] = ()
    measured: tuple[str, ...] | None = None
    signals: Mapping[str, ca.SX] = field(default_factory=dict)
    description: str = ""

    def __repr__(self) -> str:  # short: no CasADi expressions (notebooks, error messages)
        return (f"Controller({self.name!r} for {self.plant.name!r}: states [{', '.join(self.state_names)}], "
                f"gains [{', '.join(self.gains.names)}])")

    @property
    def nxc(self) -> int:
        """Number of controller states."""
        return int(self.xc.numel())

    @property
    def state_names(self) -> list[str]:
        """Controller state names."""
        return [s.name for s in self.states]

    @property
    def xc0(self) -> np.ndarray:
        """Default initial controller state."""
        return np.array([s.initial for s in self.states], dtype=float)

    def gain(self, name: str) -> ca.SX:
        """Symbol of gain ``name``."""
        return self.g[self.gains.index(name)]

    def state(self, name: str) -> ca.SX:
        """Symbol of controller state ``name``."""
        return self.xc[self.state_names.index(name)]

    def with_gains(self, values: Mapping[str, float]) -> "Controller":
        """A copy whose gain table has new nominal values."""
        return Controller(
            name=self.name, plant=self.plant, xc=self.xc, g=self.g, r=self.r, d=self.d, law=self.law,
            rhs=self.rhs, states=self.states, gains=self.gains.with_nominal(values),
            reference_names=self.reference_names, delays=self.delays, measured=self.measured,
            signals=dict(self.signals), description=self.description,
        )


class ControllerBuilder:
    """Declare a controller for ``plant``, then :meth:`build` it.

    Parameters
    ----------
    name : str
        Controller name.
    plant : Model
        The plant; use ``plant.state(...)`` symbols in the laws.
    description : str
        Paper, equations and choices.
    """

    def __init__(self, name: str, plant: Model, description: str = "") -> None:
        self.name = name
        self.plant = plant
        self.description = description
        self.t = plant.t
        self._names: set[str] = set(plant.state_names) | set(plant.input_names) | {"t"}
        self._states: list[tuple[Signal, ca.SX]] = []
        self._odes: dict[str, ca.SX] = {}
        self._gains: list[tuple[Parameter, ca.SX]] = []
        self._refs: list[tuple[str, int, list[ca.SX]]] = []
        self._delays: list[Delay] = []
        self._laws: dict[str, ca.SX] = {}
        self._signals: dict[str, ca.SX] = {}

    def state(self, name: str, *, initial: float = 0.0, unit: str = "-", description: str = "") -> ca.SX:
        """Declare a controller state and return its symbol."""
        _check_name(name, self._names)
        s = ca.SX.sym(name)
        self._states.append((Signal(name, unit, description, None, float(initial)), s))
        return s

    def ode(self, state: str, expr: ca.SX | float) -> None:
        """Set ``d(state)/dt``."""
        if state not in [sig.name for sig, _ in self._states]:
            raise ModelError(f"controller {self.name}: no state {state!r}")
        if state in self._odes:
            raise ModelError(f"controller {self.name}: ode for {state!r} given twice")
        self._odes[state] = ca.SX(expr)

    def gain(self, name: str, nominal: float, *, lower: float = -math.inf, upper: float = math.inf,
             unit: str = "-", scale: str = "lin", description: str = "") -> ca.SX:
        """Declare a gain (a :class:`~idkit.parameters.Parameter`) and return its symbol."""
        _check_name(name, self._names)
        s = ca.SX.sym(name)
        self._gains.append((Parameter(name, float(nominal), float(lower), float(upper), unit, scale, description), s))  # type: ignore[arg-type]
        return s

    def reference(self, name: str, derivatives: int = 2) -> list[ca.SX]:
        """Declare a reference; returns ``[r, r', ..., r^(derivatives)]`` symbols."""
        _check_name(name, self._names)
        syms = [ca.SX.sym(name if k == 0 else f"{name}_d{k}") for k in range(derivatives + 1)]
        self._refs.append((name, derivatives, syms))
        return syms

    def delayed(self, expr: ca.SX, tau: float | Callable[[ca.SX], ca.SX], *, name: str,
                tau_min: float | None = None, tau_max: float | None = None) -> ca.SX:
        """Declare ``expr(t - tau)`` (expr of time, plant states, controller states)."""
        _check_name(name, self._names)
        self._delays.append(_make_delay(name, expr, tau, self.t, tau_min, tau_max))
        return self._delays[-1].symbol

    def law(self, input_name: str, expr: ca.SX) -> None:
        """Set the control law for plant input ``input_name``."""
        if input_name not in self.plant.input_names:
            raise ModelError(f"controller {self.name}: plant has no input {input_name!r}")
        if input_name in self._laws:
            raise ModelError(f"controller {self.name}: law for {input_name!r} given twice")
        self._laws[input_name] = ca.SX(expr)

    def signal(self, name: str, expr: ca.SX) -> None:
        """Record a named expression (error, virtual control, estimate)."""
        _check_name(name, self._names)
        self._signals[name] = ca.SX(expr)

    def build(self, measured: Sequence[str] | None = None, delay_only: Sequence[str] = ()) -> Controller:
        """Lock the controller.

        Parameters
        ----------
        measured : sequence of str, optional
            Plant states the laws, ODEs and delayed expressions may use; any
            other plant state appearing in them raises :class:`ModelError`.
        delay_only : sequence of str
            Plant states that may appear only inside delayed expressions
            (e.g. a signal known one sample late, as in a time-delay estimate).
        """
        pl = self.plant
        missing = [n for n in pl.input_names if n not in self._laws]
        if missing:
            raise ModelError(f"controller {self.name}: no law for inputs {missing}")
        nodiff = [sig.name for sig, _ in self._states if sig.name not in self._odes]
        if nodiff:
            raise ModelError(f"controller {self.name}: no ode for states {nodiff}")
        xc = ca.vertcat(*[s for _, s in self._states]) if self._states else ca.SX(0, 1)
        g = ca.vertcat(*[s for _, s in self._gains]) if self._gains else ca.SX(0, 1)
        r = ca.vertcat(*[s for _, _, syms in self._refs for s in syms]) if self._refs else ca.SX(0, 1)
        d = ca.vertcat(*[dl.symbol for dl in self._delays]) if self._delays else ca.SX(0, 1)
        law = ca.vertcat(*[self._laws[n] for n in pl.input_names])
        rhs = ca.vertcat(*[self._odes[sig.name] for sig, _ in self._states]) if self._states else ca.SX(0, 1)
        if measured is None:
            xs = pl.x
        else:
            for m in measured:
                if m not in pl.state_names:
                    raise ModelError(f"controller {self.name}: measured {m!r} is not a plant state")
            xs = ca.vertcat(*[pl.state(m) for m in measured]) if measured else ca.SX(0, 1)
        allowed = ca.vertcat(self.t, xs, xc, g, r, d)
        _check_free(law, allowed, f"controller {self.name}: law")
        _check_free(rhs, allowed, f"controller {self.name}: ode")
        xdel = ca.vertcat(xs, *[pl.state(m) for m in delay_only]) if delay_only else xs
        for dl in self._delays:
            _check_free(dl.expr, ca.vertcat(self.t, xdel, xc, g), f"controller {self.name}: delayed {dl.name}")
        for k, e in self._signals.items():
            _check_free(e, ca.vertcat(self.t, pl.x, pl.u, xc, g, r, d), f"controller {self.name}: signal {k}")
        return Controller(
            name=self.name, plant=pl, xc=xc, g=g, r=r, d=d, law=law, rhs=rhs,
            states=tuple(sig for sig, _ in self._states),
            gains=ParameterTable(tuple(pp for pp, _ in self._gains)),
            reference_names=tuple((n, k) for n, k, _ in self._refs), delays=tuple(self._delays),
            measured=None if measured is None else tuple(measured), signals=dict(self._signals),
            description=self.description,
        )
