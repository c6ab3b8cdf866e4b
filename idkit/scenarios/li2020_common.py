"""Tables and run assembly shared by the two scenarios of Li et al. 2020, Section IV.

The state-feedback (:mod:`idkit.scenarios.li2020_sf`) and output-feedback
(:mod:`idkit.scenarios.li2020_of`) scenarios share the plant, the initial
state, the reference ``x_d = 2 sin(0.5 pi t)``, the horizon, the TDE delay and
the PID baseline; each adds its own gains.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from idkit.controller import Controller
from idkit.controllers.li2020 import pid, pid_pole_placement
from idkit.design import bounded, count, positive, step
from idkit.errors import DesignError
from idkit.model import Model
from idkit.models.piezo_boucwen import build as build_piezo
from idkit.references import ReferenceSpec
from idkit.scenario import Constraint, Run

__all__ = ["Plant", "Initial", "Reference", "Simulation", "Tde", "Pid", "Baselines", "build_plant",
           "reference_spec", "reference_values", "make_run", "pid_run", "plant_constants", "scheme_runs",
           "check_box_gains"]


def _n_check(v: float) -> str | None:
    return None if v >= 1 else "n must be >= 1 (eq. 3)"


@dataclass(frozen=True)
class Plant:
    """True plant of Section IV (eqs. 1-4); the controllers know ``mu1`` and ``u_max`` only."""

    M: float = positive(1.0)
    D: float = positive(0.15)
    F: float = positive(1.0)
    mu1: float = positive(1.0)
    mu2: float = positive(1.0)
    beta: float = positive(1.0)
    chi: float = 0.5
    n: float = field(default=2.0, metadata={"check": _n_check})
    u_max: float = positive(3.0)

    def __post_init__(self) -> None:
        if not self.beta > abs(self.chi):
            raise ValueError("plant: eq. (3) needs beta > |chi|")


@dataclass(frozen=True)
class Initial:
    """Initial plant state (Section IV: ``x(0) = 0.2``; ``x'(0)``, ``theta(0)`` not given, taken 0)."""

    x1: float = 0.2
    x2: float = 0.0
    theta: float = 0.0


@dataclass(frozen=True)
class Reference:
    """``x_d = amplitude sin(2 pi frequency t + phase)``; Section IV: ``2 sin(0.5 pi t)``."""

    amplitude: float = 2.0
    frequency: float = positive(0.25)
    phase: float = 0.0


@dataclass(frozen=True)
class Simulation:
    """Horizon, RK4 step and the transient excluded from the max-error metric."""

    t_final: float = positive(20.0, hi=1e9)
    dt: float = step(1e-3)
    transient: float = bounded(5.0, 0.0, "t_final")
    record_every: int = count(1, 1, 10**9)


@dataclass(frozen=True)
class Tde:
    """TDE delay ``h`` of (16) and further delays to run the proposed law with (Section IV, last paragraph)."""

    h: float = positive(1e-3)
    extra_h: tuple[float, ...] = bounded((), 0.0, 1e3, lo_open=True, max_len=100)


@dataclass(frozen=True)
class Pid:
    """PID baseline: three closed-loop poles at ``-pole`` on the design model ``M x'' + D x' + F x = mu1 u``."""

    pole: float = positive(4.0)
    tf: float = positive(0.005)


@dataclass(frozen=True)
class Baselines:
    """Which comparators to run besides the proposed controller."""

    pid: bool = True
    bounded_disturbance: bool = True


def build_plant(pl: Plant) -> Model:
    """The piezo model with the design's values as nominal (the truth of the runs)."""
    return build_piezo(u_max=pl.u_max, M=pl.M, D=pl.D, F=pl.F, mu1=pl.mu1, mu2=pl.mu2, beta=pl.beta, chi=pl.chi,
                       n=pl.n)


def plant_constants(pl: Plant) -> dict[str, float]:
    """Controller constants equal to the plant's: ``mu1``, ``u_max`` (known) and ``mu2`` (TDE scaling)."""
    return {"mu1": pl.mu1, "mu2": pl.mu2, "u_max": pl.u_max}


def reference_spec(ref: Reference) -> ReferenceSpec:
    """The :class:`ReferenceSpec` of ``x_d``."""
    return ReferenceSpec(kind="sine", amplitude=ref.amplitude, frequency=ref.frequency, phase=ref.phase)


def reference_values(ref: Reference) -> dict[str, float]:
    """``x_d(0), x_d'(0)`` and the suprema of ``|x_d|``, ``|x_d''|``."""
    w = 2 * math.pi * ref.frequency
    a = abs(ref.amplitude)
    return {"xd0": ref.amplitude * math.sin(ref.phase), "xd1_0": ref.amplitude * w * math.cos(ref.phase),
            "xd_sup": a, "xdd_sup": a * w**2}


def make_run(label: str, plant: Model, ctrl: Controller, design: Any, xc0: Mapping[str, float] | None = None
             ) -> Run:
    """A run of ``ctrl`` on the design's plant, reference, initial state and horizon.

    The tracking error is ``e = x1 - x_d``; the constraint ``|u| <= u_max`` is
    monitored on the applied voltage ``u = sat(v)``.

    Parameters
    ----------
    label : str
        Run label in the metrics.
    plant : Model
        The piezo model (truth).
    ctrl : Controller
        A controller of :mod:`idkit.controllers.li2020` with reference ``xd``.
    design : Design
        The scenario design (its ``simulation``, ``initial``, ``reference``, ``plant`` tables).
    xc0 : mapping, optional
        Overrides of the controller's initial states.
    """
    sim, ini = design.simulation, design.initial
    xd = ctrl.r[0]
    return Run(
        label=label, plant=plant, controller=ctrl, references={"xd": reference_spec(design.reference)},
        t_final=sim.t_final, dt=sim.dt, x0={"x1": ini.x1, "x2": ini.x2, "theta": ini.theta},
        xc0=dict(xc0 or {}), errors={"e": plant.state("x1") - xd}, transient=sim.transient,
        constraints=(Constraint("|u| <= u_max (4)", "u", design.plant.u_max),), record_every=sim.record_every,
    )


def pid_run(plant: Model, design: Any) -> Run:
    """The PID baseline (gains by :func:`pid_pole_placement` on the design's plant numbers)."""
    pl = design.plant
    g = pid_pole_placement(pl.M, pl.D, pl.F, pl.mu1, design.pid.pole)
    ctrl = pid(plant, kp=g["kp"], ki=g["ki"], kd=g["kd"], tf=design.pid.tf, u_max=pl.u_max,
               x1_initial=design.initial.x1)
    return make_run("pid", plant, ctrl, design)


def scheme_runs(design: Any, law: Callable[..., Controller], gains: Mapping[str, float],
                initial: Mapping[str, float], name: str) -> list[Run]:
    """The runs of one scheme: proposed, proposed at each extra TDE delay, and the enabled baselines.

    Parameters
    ----------
    design : Design
        The scenario design (its ``tde``, ``baselines`` and the tables read by :func:`make_run`).
    law : callable
        :func:`~idkit.controllers.li2020.state_feedback` or
        :func:`~idkit.controllers.li2020.output_feedback`.
    gains, initial : mapping
        The law's gains and initial controller states.
    name : str
        Controller name prefix for the extra delays (``<name>_h<h>``).

    Returns
    -------
    list of Run
        ``proposed`` (TDE delay ``tde.h``), ``proposed_h<h>`` for each of
        ``tde.extra_h``, ``bounded_disturbance`` (the law without TDE) and
        ``pid`` when enabled in ``[baselines]``.
    """
    plant = build_plant(design.plant)
    out = [make_run("proposed", plant, law(plant, gains=gains, initial=initial, h=design.tde.h), design)]
    for h in design.tde.extra_h:
        ctrl = law(plant, gains=gains, initial=initial, h=h, name=f"{name}_h{h:g}")
        out.append(make_run(f"proposed_h{h:g}", plant, ctrl, design))
    if design.baselines.bounded_disturbance:
        out.append(make_run("bounded_disturbance", plant, law(plant, tde=False, gains=gains, initial=initial),
                            design))
    if design.baselines.pid:
        out.append(pid_run(plant, design))
    return out


def check_box_gains(box_gains: Iterable[str], known: Iterable[str]) -> None:
    """Raise :class:`DesignError` on ``certification.box_gains`` naming a gain not in ``known``."""
    unknown = set(box_gains) - set(known)
    if unknown:
        raise DesignError(f"unknown box gains {sorted(unknown)}", key="certification.box_gains")
