"""Closed-loop identification with a known controller: the loop as one model to fit.

A log recorded under feedback holds the reference the controller tracked,
the plant's outputs and the actuator signal the controller sent.  Fitting
the plant alone, open loop, from the logged actuator signal fails for a
marginally stable or unstable plant (a double integrator drifts from any
error).  With the controller known, the loop is simulated instead: the
reference is the input, the controller closes the loop on the simulated
plant, and the logged actuator signal is one more output to fit::

    states   [x; xc]           plant states, then the controller's
    inputs   r                 the controller's references (value, then each declared derivative, ``r_d1``...)
    dynamics x' = f(t, x, law(t, x, xc, r, g), p),   xc' = fc(t, x, xc, r, g)
    outputs  [h(t, x, law, p); law]   the plant's outputs, then one output per plant input (its name)

The gains ``g`` are numbers (the controller's nominal gains, or given); the
free parameters are the plant's.  :func:`closed_loop_model` builds this
:class:`~idkit.model.Model` from a plant and a
:class:`~idkit.controller.Controller` (the plant is declared once; the
closed loop consumes it); :func:`load_controller` reads a controller file
``path/to/ctrl.py[:factory]`` whose factory takes the plant
(``def controller(plant): ... return ControllerBuilder(...).build()``).

Not supported (refused with a message): delayed arguments in the plant or the
controller, and plants driven by the input rate (``du/dt`` of a law would need
the references' derivatives beyond those logged).
"""
from __future__ import annotations

from typing import Any, Mapping

import casadi as ca
import numpy as np

from idkit.controller import Controller
from idkit.errors import DataError
from idkit.model import Model, Signal

__all__ = ["closed_loop_model", "load_controller", "controller_state_names"]


def _reference_inputs(ctrl: Controller) -> list[Signal]:
    sigs = []
    for name, nd in ctrl.reference_names:
        sigs.append(Signal(name, description=f"reference {name} of controller {ctrl.name}"))
        sigs += [Signal(f"{name}_d{k}", description=f"derivative {k} of reference {name}") for k in range(1, nd + 1)]
    return sigs


def closed_loop_model(plant: Model, controller: Controller, gains: Mapping[str, float] | None = None) -> Model:
    """The loop of ``plant`` and ``controller`` as one model: reference in, plant outputs and actuator out.

    Parameters
    ----------
    plant : Model
        The plant (its parameters are the loop's parameters).
    controller : Controller
        Built for ``plant`` (its laws use the plant's state symbols).
    gains : mapping, optional
        Gain values (default: the controller's nominal gains).

    Raises
    ------
    DataError
        Delays, an input-rate-driven plant, a controller for another plant,
        an unknown gain, or an output name that clashes with an input name.
    """
    if controller.plant is not plant and controller.plant.name != plant.name:
        raise DataError(f"controller {controller.name} is for plant {controller.plant.name}, not {plant.name}")
    if plant.delays or controller.delays or plant.input_delays:
        raise DataError(f"closed-loop identification of {plant.name} with {controller.name}: delayed arguments are "
                        "not supported")
    if plant.uses_input_rate:
        raise DataError(f"closed-loop identification of {plant.name}: the plant is driven by the input rate du/dt, "
                        "which the closed loop cannot provide from the logged references (not supported)")
    gv = dict(gains or {})
    for n in gv:
        if n not in controller.gains:
            raise DataError(f"--gains {n}: controller {controller.name} has no gain {n!r} (gains: "
                            f"{', '.join(controller.gains.names)})")
    g = controller.gains.vector(gv) if len(controller.gains) else np.zeros(0)
    law = ca.substitute(controller.law, controller.g, ca.DM(g)) if g.size else controller.law
    crhs = ca.substitute(controller.rhs, controller.g, ca.DM(g)) if g.size else controller.rhs
    if controller.plant is not plant:  # the same declaration built twice: the laws use the other copy's symbols
        cp = controller.plant
        old = ca.vertcat(cp.t, cp.x, cp.p)
        new = ca.vertcat(plant.t, plant.x, plant.p)
        law, crhs = ca.substitute(law, old, new), ca.substitute(crhs, old, new)
    rhs = ca.vertcat(ca.substitute(plant.rhs, plant.u, law), crhs)
    y = ca.vertcat(ca.substitute(plant.y, plant.u, law), law)
    clash = set(plant.output_names) & set(plant.input_names)
    if clash:
        raise DataError(f"plant {plant.name}: {', '.join(sorted(clash))} is both an input and an output")
    r = controller.r if controller.r.numel() else ca.SX(0, 1)
    outputs = tuple(plant.outputs) + tuple(Signal(s.name, s.unit, f"actuator signal {s.name} sent by "
                                                  f"{controller.name}") for s in plant.inputs)
    return Model(
        name=f"{plant.name}_with_{controller.name}", t=plant.t, x=ca.vertcat(plant.x, controller.xc), u=r,
        ud=ca.SX.sym("r_rate", r.numel()) if r.numel() else ca.SX(0, 1), p=plant.p, d=ca.SX(0, 1), rhs=rhs, y=y,
        states=tuple(plant.states) + tuple(controller.states), inputs=tuple(_reference_inputs(controller)),
        outputs=outputs, parameters=plant.parameters, signals={},
        description=f"closed loop of {plant.name} and {controller.name} (gains "
                    + ", ".join(f"{n}={v:g}" for n, v in zip(controller.gains.names, g)) + ")",
        invariants=dict(plant.invariants), initial_bounds=dict(plant.initial_bounds),
        constraints=dict(plant.constraints))


def controller_state_names(controller: Controller) -> list[str]:
    """The controller's state names (held at their initial values by default in a closed-loop fit).

    Parameters
    ----------
    controller : Controller
        The controller.
    """
    return [s.name for s in controller.states]


def load_controller(spec: str, plant: Model) -> Controller:
    """The controller of a controller file ``path/to/ctrl.py[:factory]`` (factory default ``controller``).

    Parameters
    ----------
    spec : str
        File and optional factory name; the factory is called with ``plant=``.
    plant : Model
        The plant.

    Raises
    ------
    DataError
        The factory does not return a :class:`~idkit.controller.Controller`.
    """
    from idkit.userfiles import call_factory, load_module, split_spec

    path, name = split_spec(spec, default="controller")
    mod = load_module(path, what="controller file")
    factory: Any = getattr(mod, name, None)
    if not callable(factory):
        raise DataError(f"controller file has no function {name}(plant) (give path.py:factory)", file=path)
    ctrl = call_factory(factory, {"plant": plant}, file=path, name=name)
    if not isinstance(ctrl, Controller):
        raise DataError(f"{name}(plant) returned a {type(ctrl).__name__}, not a Controller "
                        f"(end it with ControllerBuilder(...).build())", file=path)
    return ctrl
