"""What a scenario hands to the simulator: closed-loop runs and constraints.

A scenario module (``idkit/scenarios/<name>.py``) exposes

* ``NAME``: the value of ``scenario = "..."`` in its design files;
* ``Design``: a frozen dataclass, the schema its TOML is validated against;
* ``runs(design) -> list[Run]``: the closed loops to simulate (the paper's
  controller and its baselines);
* optionally ``certification(design, identified=None) -> CertificationProblem``
  (see :mod:`idkit.certification.problem`).

Scenario modules are imported lazily through :func:`load_scenario`: a built-in
name (:data:`SCENARIOS`), a name registered by an installed package in the
entry-point group ``idkit.scenarios``, or a scenario file
``scenario = "path/to/my_scenario.py"`` (relative to the design file; the file
runs as code, see :mod:`idkit.userfiles`).  A scenario module may also expose
``resolve_paths(data, base) -> data`` to make the relative paths of its design
files absolute (taken against the design file's folder); every loader calls it
through :func:`resolve_design_paths`.
"""
from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Mapping, NamedTuple

import casadi as ca

from idkit.controller import Controller
from idkit.errors import DesignError
from idkit.model import Model
from idkit.references import ReferenceSpec

__all__ = ["Constraint", "Run", "LoadedDesign", "SCENARIOS", "ENTRY_POINT_GROUP", "load_scenario", "load_design",
           "resolve_design_paths", "design_from_data"]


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

    def __repr__(self) -> str:  # short: no CasADi expressions (notebooks, error messages)
        return (f"Run({self.label!r}: {self.plant.name} with {self.controller.name}, {self.t_final:g} s at "
                f"dt {self.dt:g} s, errors [{', '.join(self.errors)}])")


SCENARIOS: dict[str, str] = {
    "sun2018_blf": "idkit.scenarios.sun2018",
    "li2020_piezo_sf": "idkit.scenarios.li2020_sf",
    "li2020_piezo_of": "idkit.scenarios.li2020_of",
    "do2020_seat_control1": "idkit.scenarios.do2020_control1",
    "do2020_seat_control2": "idkit.scenarios.do2020_control2",
    "teleop_bnftsmc": "idkit.scenarios.teleop",
    "ehs_ibs": "idkit.scenarios.ehs_ibs",
    "generic": "idkit.scenarios.generic",
}

ENTRY_POINT_GROUP = "idkit.scenarios"
_REQUIRED = ("NAME", "Design", "runs")


def _check_contract(mod: ModuleType, file: str) -> ModuleType:
    from idkit.userfiles import UserFileError

    missing = [n for n in _REQUIRED if not hasattr(mod, n)]
    if missing:
        raise UserFileError(f"a scenario file defines NAME, a frozen dataclass Design and runs(design); "
                            f"{', '.join(missing)} missing", file=file, line=1)
    if not dataclasses.is_dataclass(mod.Design):
        raise UserFileError("Design must be a dataclass (the schema of the design file)", file=file, line=1)
    if not callable(mod.runs):
        raise UserFileError("runs must be a function runs(design) -> list[Run]", file=file, line=1)
    return mod


def load_scenario(name: str, *, file: str | None = None) -> ModuleType:
    """The scenario module for ``scenario = name`` in a design file.

    Parameters
    ----------
    name : str
        A built-in name, an ``idkit.scenarios`` entry-point name, or a scenario
        file ``path/to/my_scenario.py`` (relative paths are taken against the
        design file's folder).
    file : str, optional
        The design file (for relative paths and error messages).

    Raises
    ------
    DesignError
        Unknown name; :class:`~idkit.userfiles.UserFileError` for a mistake in a scenario file.
    """
    if name in SCENARIOS:
        return importlib.import_module(SCENARIOS[name])
    from idkit.userfiles import load_module, looks_like_path, resolve_path

    if looks_like_path(name):
        base = Path(file).resolve().parent if file else None
        mod = load_module(name, base=base, what="scenario file")
        return _check_contract(mod, str(resolve_path(name, base)))
    from importlib.metadata import entry_points

    eps = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if name in eps:
        try:
            mod = eps[name].load()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in: one line naming it
            raise DesignError(f"entry point {name!r} ({eps[name].value}) of group {ENTRY_POINT_GROUP} does not "
                              f"load: {type(exc).__name__}: {exc}", file=file, key="scenario") from None
        return _check_contract(mod, getattr(mod, "__file__", None) or eps[name].value)
    known = sorted(set(SCENARIOS) | set(eps))
    raise DesignError(f"unknown scenario {name!r} (known: {', '.join(known)}; or a scenario file "
                      f"path/to/my_scenario.py)", file=file, key="scenario")


def resolve_design_paths(data: dict[str, Any], file: str | None) -> dict[str, Any]:
    """Make a design's relative paths absolute, taken against the design file's folder.

    The ``scenario`` value when it is a file, and whatever the scenario's own
    ``resolve_paths(data, base)`` rewrites (plant files, CSV references,
    result files).  ``data`` is not modified; a copy is returned.

    Parameters
    ----------
    data : dict
        Parsed TOML (after overrides).
    file : str or None
        The design file (None: the cwd is the base).
    """
    import copy

    from idkit.userfiles import looks_like_path

    out = copy.deepcopy(data)
    base = Path(file).resolve().parent if file else Path.cwd()
    name = out.get("scenario")
    if isinstance(name, str) and name not in SCENARIOS and looks_like_path(name):
        p = Path(name).expanduser()
        out["scenario"] = str(p if p.is_absolute() else (base / p).resolve())
    if isinstance(out.get("scenario"), str):
        mod = load_scenario(out["scenario"], file=file)
        hook = getattr(mod, "resolve_paths", None)
        if callable(hook):
            out = hook(out, base)
    return out


def design_from_data(data: dict[str, Any], file: str | None = None) -> tuple[ModuleType, object]:
    """Validate parsed design data: ``(scenario module, design)``.

    Relative paths are resolved (:func:`resolve_design_paths`); the
    ``scenario`` key is dropped when the schema has no such field, and so is the
    ``[tune]`` table of ``idkit tune`` (:mod:`idkit.tuning.spec`).

    Parameters
    ----------
    data : dict
        Parsed TOML (after overrides), with ``scenario = "..."``.
    file : str, optional
        The design file (relative paths, error messages).

    Raises
    ------
    DesignError
        Missing or unknown scenario, unknown key, wrong type or missing value.
    """
    from idkit.design import parse_design

    name = data.get("scenario")
    if not isinstance(name, str):
        raise DesignError("missing value (the design file must start with scenario = \"...\")", file=file,
                          key="scenario")
    data = resolve_design_paths(data, file)
    mod = load_scenario(data["scenario"], file=file)
    fields = {f.name for f in dataclasses.fields(mod.Design)}
    if "tune" not in fields:  # the [tune] table is read by idkit tune (idkit/tuning/spec.py), not by the scenario
        data = {k: v for k, v in data.items() if k != "tune"}
    body = data if "scenario" in fields else {k: v for k, v in data.items() if k != "scenario"}
    if "design_file" in fields and file:  # a scenario that names its design file in later messages
        body = dict(body, design_file=str(Path(file).resolve()))
    return mod, parse_design(body, mod.Design, file=file)


class LoadedDesign(NamedTuple):
    """A validated design file: ``(scenario, design)``, unpackable as a pair.

    Attributes
    ----------
    scenario : module
        The scenario module (built-in, a user file, or an installed plug-in).
    design : object
        The validated design (the scenario's frozen ``Design`` dataclass).
    """

    scenario: ModuleType
    design: object

    def runs(self) -> list[Run]:
        """The design's closed-loop runs (for :func:`idkit.simulation.runner.simulate_run`)."""
        return list(self.scenario.runs(self.design))

    def problem(self, identified: Any = None) -> Any:
        """The certification problem (for :func:`idkit.certification.certify.certify`)."""
        if not hasattr(self.scenario, "certification"):
            raise DesignError(f"scenario {getattr(self.scenario, 'NAME', '?')!r} declares no conditions to certify",
                              key="scenario")
        return self.scenario.certification(self.design, identified)

    def __repr__(self) -> str:
        return f"LoadedDesign(scenario={getattr(self.scenario, 'NAME', self.scenario.__name__)!r}, design={type(self.design).__name__})"


def load_design(path: str, overrides: list[str] | tuple[str, ...] = ()) -> LoadedDesign:
    """Read, override and validate a design file; returns ``LoadedDesign(scenario, design)``.

    ``load_design(path).runs()`` gives the runs to simulate and ``.problem()`` the
    certification problem; the result also unpacks as ``mod, design = load_design(path)``.

    Parameters
    ----------
    path : str
        The design file (TOML, data only).
    overrides : sequence of str
        ``table.key=value`` items applied before validation.

    Raises
    ------
    DesignError
        For a missing file, bad TOML, an unknown scenario, an unknown key, a
        wrong type or a missing value.
    """
    from idkit.design import apply_overrides, read_toml

    data = apply_overrides(read_toml(path), list(overrides), file=str(path))
    mod, design = design_from_data(data, str(path))
    return LoadedDesign(mod, design)
