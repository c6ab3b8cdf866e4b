"""What a scenario hands to the simulator: closed-loop runs and constraints.

A scenario module (``idkit/scenarios/<name>.py``) exposes

* ``NAME``: the value of ``scenario = "..."`` in its design files;
* ``Design``: a frozen dataclass, the schema its TOML is validated against;
* ``runs(design) -> list[Run]``: the closed loops to simulate (the paper's
  controller and its baselines);
* optionally ``certification(design, identified=None) -> CertificationProblem``
  (see :mod:`idkit.certification.problem`).

Scenario modules are imported lazily by name through :func:`load_scenario`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from types import ModuleType
from typing import Mapping

import casadi as ca

from idkit.controller import Controller
from idkit.errors import DesignError
from idkit.model import Model
from idkit.references import ReferenceSpec

__all__ = ["Constraint", "Run", "SCENARIOS", "load_scenario", "load_design"]


@dataclass(frozen=True)
class Constraint:
    """A monitored bound ``|signal| <= limit``.

    ``signal`` names a plant state, a plant input, or a recorded signal.
    """

    name: str
    signal: str
    limit: float


@dataclass(frozen=True)
class Run:
    """One closed-loop simulation: a plant, a controller and a scenario.

    Attributes
    ----------
    label : str
        Name of the run in metrics (``"proposed"``, ``"pid"``...).
    plant : Model
        The plant (its nominal parameters are the truth unless overridden).
    controller : Controller
        The controller (its nominal gains are used unless overridden).
    references : mapping
        Controller reference name -> :class:`ReferenceSpec`.
    t_final, dt : float
        Horizon and fixed RK4 step [s].
    params, gains : mapping
        Overrides of plant parameters and controller gains.
    x0, xc0 : mapping
        Overrides of plant and controller initial states (history is constant
        at the initial state for t <= 0).
    errors : mapping
        Tracking errors: name -> expression of time, plant states and the
        controller's reference symbols.
    transient : float
        Time after which ``tracking_max_after_transient`` is measured.
    constraints : tuple of Constraint
        Bounds to report (violated or not).
    record_every : int
        Keep every n-th step in the trajectory.
    """

    label: str
    plant: Model
    controller: Controller
    references: Mapping[str, ReferenceSpec]
    t_final: float
    dt: float
    params: Mapping[str, float] = field(default_factory=dict)
    gains: Mapping[str, float] = field(default_factory=dict)
    x0: Mapping[str, float] = field(default_factory=dict)
    xc0: Mapping[str, float] = field(default_factory=dict)
    errors: Mapping[str, ca.SX] = field(default_factory=dict)
    transient: float = 0.0
    constraints: tuple[Constraint, ...] = ()
    record_every: int = 1


SCENARIOS: dict[str, str] = {
    "sun2018_blf": "idkit.scenarios.sun2018",
    "li2020_piezo_sf": "idkit.scenarios.li2020_sf",
    "li2020_piezo_of": "idkit.scenarios.li2020_of",
    "do2020_seat_control1": "idkit.scenarios.do2020_control1",
    "do2020_seat_control2": "idkit.scenarios.do2020_control2",
    "teleop_bnftsmc": "idkit.scenarios.teleop",
    "ehs_ibs": "idkit.scenarios.ehs_ibs",
}


def load_scenario(name: str, *, file: str | None = None) -> ModuleType:
    """Import the scenario module registered under ``name``."""
    if name not in SCENARIOS:
        raise DesignError(f"unknown scenario {name!r} (known: {', '.join(sorted(SCENARIOS))})", file=file,
                          key="scenario")
    return importlib.import_module(SCENARIOS[name])


def load_design(path: str, overrides: list[str] | tuple[str, ...] = ()) -> tuple[ModuleType, object]:
    """Read, override and validate a design file; returns ``(scenario module, design)``.

    Raises
    ------
    DesignError
        For a missing file, bad TOML, an unknown scenario, an unknown key, a
        wrong type or a missing value.
    """
    from idkit.design import apply_overrides, parse_design, read_toml

    data = apply_overrides(read_toml(path), list(overrides), file=path)
    name = data.get("scenario")
    if not isinstance(name, str):
        raise DesignError("missing value (the design file must start with scenario = \"...\")", file=path,
                          key="scenario")
    mod = load_scenario(name, file=path)
    return mod, parse_design(data, mod.Design, file=path)
