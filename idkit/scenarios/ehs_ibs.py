"""Scenario of 004 (integrated model-based backstepping of a pump-controlled EHS).

Design files: ``design/ehs_ibs.toml`` (chirp, 100 mm up to 0.1 Hz),
``design/ehs_ibs_sine.toml`` (20 mm, 0.5 Hz) and ``design/ehs_ibs_steps.toml``
(smooth multi-step up to 100 mm with a varying external load).  Each runs the
IBS controller (18)-(25) + (28)-(31) + (35), the tuned PID and the DBS
baseline of :mod:`idkit.controllers.ehs` on the physical plant
:mod:`idkit.models.ehs_pump` (true parameters: Section 4's identified values
unless ``[plant]`` overrides them).

The plant is built with ``input_rate=False``: the laws read ``P1, P2`` and the
``C_cpil w'`` term would make ``P1', P2'`` depend on ``u'`` (an algebraic
loop, see the model's docstring).

``[initial] start_on_reference = true`` starts the plant on the reference
(position, velocity, and the chamber pressure giving the force the motion
needs, the other chamber at 0 Pa gauge) with the observer states equal to the
measurements.  The sine starts at 63 mm/s, so from rest the loop sees a
velocity step at ``t = 0``; set it false to see that start.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import casadi as ca

from idkit.certification.problem import CertificationProblem, records_origin
from idkit.certification.conditions import FLOAT, Condition, check_point
from idkit.controllers.ehs import (DBS_GAINS, ESTIMATES, IBS_GAINS, OBSERVER_GAINS, PID_GAINS, bound_terms, conditions,
                               dbs_controller, ibs_controller, pid_controller, projection_point)
from idkit.design import bounded, count, nonnegative, one_of, positive, step
from idkit.errors import DesignError
from idkit.models.ehs_pump import IDENTIFIED, TABLE2, TABLE3_RANGES, build as build_plant, friction_tanh
from idkit.references import ReferenceSpec, reference_derivatives, reference_expression
from idkit.scenario import Run

__all__ = ["NAME", "Reference", "Load", "Gains", "Rates", "PID", "DBS", "ModelOptions", "Initial", "Simulation",
           "Certification", "Design", "plant_for", "runs", "certification", "parameter_box", "reference_bound",
           "REFERENCE_RANGE"]

NAME = "ehs_ibs"


@dataclass(frozen=True)
class Reference:
    """Desired position ``x_d(t)`` [m] (Section 4, Figs. 9, 18, 21)."""

    kind: str = one_of("chirp", "sine", "steps")
    amplitude: float = 0.1
    frequency: float = 0.0
    frequency_end: float = 0.1
    duration: float = positive(40.0, hi=1e9)
    times: tuple[float, ...] = bounded((), 0.0, 1e9, max_len=10_000)
    levels: tuple[float, ...] = bounded((), max_len=10_000)
    rise: float = positive(0.3, hi=1e9)


@dataclass(frozen=True)
class Load:
    """Extra external force ``F_d(t)`` [N] added to ``F_ext`` (smooth steps; empty: none)."""

    times: tuple[float, ...] = bounded((), 0.0, 1e9, max_len=10_000)
    levels: tuple[float, ...] = bounded((), max_len=10_000)
    rise: float = positive(0.5, hi=1e9)


@dataclass(frozen=True)
class Gains:
    """Gains of Section 4: (18)-(25) (``k2l, k3l`` are printed ``k_2t, k_3t``) and the error gains ``l2, l3`` of (28)."""

    k1: float = IBS_GAINS["k1"]
    k2: float = IBS_GAINS["k2"]
    k2s: float = IBS_GAINS["k2s"]
    k2l: float = IBS_GAINS["k2l"]
    beta2: float = IBS_GAINS["beta2"]
    k3: float = IBS_GAINS["k3"]
    k3s: float = IBS_GAINS["k3s"]
    k3l: float = IBS_GAINS["k3l"]
    beta3: float = IBS_GAINS["beta3"]
    l2: float = OBSERVER_GAINS["l2"]
    l3: float = OBSERVER_GAINS["l3"]


@dataclass(frozen=True)
class Rates:
    """Estimation rates of Section 4, eqs. (30)-(31)."""

    alpha2: float = OBSERVER_GAINS["alpha2"]
    alpha3: float = OBSERVER_GAINS["alpha3"]
    R0inv: float = OBSERVER_GAINS["R0inv"]
    R1inv: tuple[float, ...] = (OBSERVER_GAINS["R1inv_1"], OBSERVER_GAINS["R1inv_2"], OBSERVER_GAINS["R1inv_3"])
    R2inv: tuple[float, ...] = (OBSERVER_GAINS["R2inv_1"], OBSERVER_GAINS["R2inv_2"], OBSERVER_GAINS["R2inv_3"],
                                OBSERVER_GAINS["R2inv_4"])
    R3inv: float = OBSERVER_GAINS["R3inv"]
    R4inv: float = OBSERVER_GAINS["R4inv"]
    eps_gamma: float = positive(OBSERVER_GAINS["eps_gamma"])


@dataclass(frozen=True)
class PID:
    """PID baseline (Section 4) and the unit its error is taken in."""

    Kp: float = PID_GAINS["Kp"]
    Ki: float = PID_GAINS["Ki"]
    Kd: float = PID_GAINS["Kd"]
    error_scale: float = positive(1.0)


@dataclass(frozen=True)
class DBS:
    """DBS baseline gains (our choice; see :func:`idkit.controllers.ehs.dbs_controller`)."""

    c1: float = DBS_GAINS["c1"]
    c2: float = DBS_GAINS["c2"]
    c3: float = DBS_GAINS["c3"]
    gamma: float = DBS_GAINS["gamma"]
    gamma_d: float = DBS_GAINS["gamma_d"]


@dataclass(frozen=True)
class ModelOptions:
    """Constants the paper leaves open."""

    lam1: float = positive(1000.0)
    lam2: float = positive(2.0)
    omega_f: float = positive(300.0)
    k3s_times_f3: bool = True


@dataclass(frozen=True)
class Initial:
    """Initial conditions and initial estimates (default: identified values)."""

    start_on_reference: bool = True
    estimates: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Simulation:
    """Horizon, RK4 step, transient window, controllers to run."""

    t_final: float = positive(40.0, hi=1e9)
    dt: float = step(2e-4)
    transient: float = bounded(2.0, 0.0, "t_final")
    record_every: int = count(10, 1, 10**9)
    controllers: tuple[str, ...] = ("ibs", "pid", "dbs")


@dataclass(frozen=True)
class Certification:
    """Working range of the conditions (stroke from Table 2)."""

    v_max: float = positive(0.2122)
    s_inf: float = nonnegative(1.0)
    e3_inf: float = nonnegative(1000.0)


@dataclass(frozen=True)
class Design:
    """Schema of design/ehs_ibs*.toml."""

    scenario: str
    reference: Reference = field(default_factory=Reference)
    load: Load = field(default_factory=Load)
    gains: Gains = field(default_factory=Gains)
    rates: Rates = field(default_factory=Rates)
    pid: PID = field(default_factory=PID)
    dbs: DBS = field(default_factory=DBS)
    model: ModelOptions = field(default_factory=ModelOptions)
    plant: dict[str, float] = field(default_factory=dict)
    initial: Initial = field(default_factory=Initial)
    simulation: Simulation = field(default_factory=Simulation)
    certification: Certification = field(default_factory=Certification)

    def __post_init__(self) -> None:
        if len(self.rates.R1inv) != 3:
            raise ValueError("rates.R1inv needs 3 entries")
        if len(self.rates.R2inv) != 4:
            raise ValueError("rates.R2inv needs 4 entries")
        bad = [c for c in self.simulation.controllers if c not in ("ibs", "pid", "dbs")]
        if bad:
            raise ValueError(f"simulation.controllers: unknown {bad}")
        unknown = set(self.plant) - set(IDENTIFIED) - set(TABLE2)
        if unknown:
            raise ValueError(f"plant: unknown parameters {sorted(unknown)}")
        unknown = set(self.initial.estimates) - set(ESTIMATES) - {"beta_e"}
        if unknown:
            raise ValueError(f"initial.estimates: unknown {sorted(unknown)}")


def _reference(d: Design) -> ReferenceSpec:
    r = d.reference
    if r.kind == "chirp":
        return ReferenceSpec(kind="chirp", amplitude=r.amplitude, frequency=r.frequency,
                             frequency_end=r.frequency_end, duration=r.duration)
    if r.kind == "sine":
        return ReferenceSpec(kind="sine", amplitude=r.amplitude, frequency=r.frequency)
    return ReferenceSpec(kind="smooth_steps", times=r.times, levels=r.levels, rise=r.rise)


def _load(d: Design) -> ReferenceSpec | None:
    if not d.load.times:
        return None
    return ReferenceSpec(kind="smooth_steps", times=d.load.times, levels=d.load.levels, rise=d.load.rise)


def plant_for(design: Design):
    """The physical plant of the design (``input_rate=False``, optional load)."""
    m = design.model
    return build_plant("physical", lam1=m.lam1, lam2=m.lam2, input_rate=False, load=_load(design))


def _start(design: Design) -> dict[str, float]:
    """Plant state on the reference at t = 0 (see the module docstring)."""
    t = ca.SX.sym("t")
    r = ca.Function("r", [t], reference_derivatives(_reference(design), t, 2))
    xd, xd1, xd2 = (float(v) for v in r(0.0))
    p = dict(IDENTIFIED, **TABLE2)
    p.update(design.plant)
    ld = _load(design)
    Fd = float(ca.Function("F", [t], [reference_expression(ld, t)])(0.0)) if ld else 0.0
    F = p["b1"] * xd + p["b23"] * xd1 + p["b4"] * float(friction_tanh(xd1, design.model.lam2)) + Fd
    x3 = p["M"] * xd2 + F
    P1, P2 = (x3 / p["A1"], 0.0) if x3 >= 0 else (0.0, -x3 / p["A2"])
    return {"x1": xd, "x2": xd1, "p1": P1, "p2": P2, "x3": x3}


def runs(design: Design) -> list[Run]:
    """IBS, PID and DBS closed loops (those listed in ``[simulation] controllers``)."""
    plant = plant_for(design)
    m, g, rt, sim = design.model, design.gains, design.rates, design.simulation
    ref = {"xd": _reference(design)}
    x0: dict[str, float] = {}
    st = _start(design) if design.initial.start_on_reference else None
    if st is not None:
        x0 = {k: st[k] for k in ("x1", "x2", "p1", "p2")}
    out: list[Run] = []
    for name in sim.controllers:
        xc0: dict[str, float] = {}
        if name == "ibs":
            init = dict(design.initial.estimates)
            if "beta_e" in init:
                init["Xi4"] = 1.0 / init.pop("beta_e")
            ctrl = ibs_controller(plant, initial=init, lam1=m.lam1, lam2=m.lam2, omega_f=m.omega_f,
                                  k3s_times_f3=m.k3s_times_f3)
            gains = {k: getattr(g, k) for k in IBS_GAINS}
            gains.update({"alpha2": rt.alpha2, "alpha3": rt.alpha3, "R0inv": rt.R0inv, "R3inv": rt.R3inv,
                          "R4inv": rt.R4inv, "l2": g.l2, "l3": g.l3, "eps_gamma": rt.eps_gamma})
            gains.update({f"R1inv_{i + 1}": v for i, v in enumerate(rt.R1inv)})
            gains.update({f"R2inv_{i + 1}": v for i, v in enumerate(rt.R2inv)})
            if st is not None:
                xc0 = {"xh2": st["x2"], "xh3": st["x3"]}
        elif name == "pid":
            ctrl = pid_controller(plant, error_scale=design.pid.error_scale)
            gains = {"Kp": design.pid.Kp, "Ki": design.pid.Ki, "Kd": design.pid.Kd}
        else:
            ctrl = dbs_controller(plant, lam1=m.lam1, lam2=m.lam2)
            gains = {k: getattr(design.dbs, k) for k in DBS_GAINS}
        out.append(Run(
            label=name, plant=plant, controller=ctrl, references=ref, t_final=sim.t_final, dt=sim.dt,
            params=dict(design.plant), gains=gains, x0=x0, xc0=xc0,
            errors={"e": plant.state("x1") - ctrl.r[0]}, transient=sim.transient,
            record_every=sim.record_every,
        ))
    return out


def _interval(v: Any) -> tuple[float, float]:
    if isinstance(v, Mapping):
        for key in ("ci95", "range", "interval"):
            if key in v:
                lo, hi = v[key]
                return float(lo), float(hi)
        raise DesignError(f"identified entry {v!r} has no ci95/range")
    lo, hi = v
    return float(lo), float(hi)


def parameter_box(identified: Mapping[str, Any] | None = None, plant: Mapping[str, float] | None = None
                  ) -> tuple[dict[str, tuple[float, float]], list[str]]:
    """Parameter box for the conditions: Table 3, or identified ranges where given, holding the plant's values.

    Parameters
    ----------
    identified : mapping, optional
        Identified ranges ``{name: (lo, hi)}`` (or tables with ``ci95``/``range``).
    plant : mapping, optional
        The values the design's ``[plant]`` table sets; a value outside the box widens it to
        include that value (the conditions must hold for the plant the design declares).

    Returns
    -------
    (dict, list of str)
        The box ``{V10, V20, D1, beta_e: (lo, hi)}`` and notes on its source.
    """
    box = {k: TABLE3_RANGES[k] for k in ("V10", "V20", "D1", "beta_e")}
    notes: list[str] = []
    if identified is None:
        notes.append("parameter box: Table 3 ranges (beta_e from Xi_4 = 1/beta_e in [6.67e-10, 2e-8])")
    else:
        used = []
        for k in box:
            if k in identified:
                lo, hi = _interval(identified[k])
                if not 0 < lo <= hi:
                    raise DesignError(f"identified range of {k} must satisfy 0 < lo <= hi, got [{lo}, {hi}]")
                box[k] = (lo, hi)
                used.append(k)
        rest = [k for k in box if k not in used]
        notes.append(f"parameter box: identified ranges for {used or 'none'}"
                     + (f"; Table 3 for {rest}" if rest else ""))
    for k, v in (plant or {}).items():
        if k in box and not box[k][0] <= v <= box[k][1]:
            lo, hi = box[k]
            box[k] = (min(lo, v), max(hi, v))
            notes.append(f"parameter box: {k} widened from [{lo:.6g}, {hi:.6g}] to [{box[k][0]:.6g}, {box[k][1]:.6g}] "
                         f"to hold the design's plant value {k} = {v:.6g}")
    return box, notes


def _plant_ranges(identified: Mapping[str, Any] | None) -> dict[str, tuple[float, float]]:
    """Identified ranges of the estimated parameters (``assumption.projection`` checks them against Table 3)."""
    return {k: _interval(v) for k, v in (identified or {}).items() if k in TABLE3_RANGES}


def _reference_peak_speed(design: Design, samples: int = 20001) -> float:
    """``max |x_d'|`` of the design's reference sampled on ``[0, t_final]`` (a lower bound of the supremum)."""
    import numpy as np

    t = ca.SX.sym("t")
    f = ca.Function("xd1", [t], [reference_derivatives(_reference(design), t, 1)[1]])
    grid = np.linspace(0.0, design.simulation.t_final, samples)
    return float(np.max(np.abs(np.asarray(f.map(samples)(grid)).ravel())))


def reference_bound(design: Design) -> float:
    """An upper bound of ``sup_t |x_d(t)|`` over all t, from the reference's parameters (not sampled).

    ``chirp``/``sine``: ``|amplitude|`` (offset 0).  ``steps``: ``x_d`` is a sum of increments
    ``(l_i - l_(i-1)) s_i(t)`` with ``s_i`` in ``[0, 1]``; with step times in increasing order
    ``s_1 >= s_2 >= ...`` and ``x_d`` is a convex combination of 0 and the levels (bound: the largest
    ``|level|``), otherwise the sum of ``|increments|`` bounds it.

    Parameters
    ----------
    design : Design
        The validated design.

    Returns
    -------
    float
        The bound [m], compared with ``d_f/2`` by ``working_range.reference``.
    """
    r = design.reference
    if r.kind in ("chirp", "sine"):
        return abs(float(r.amplitude))
    levels = [0.0, *(float(v) for v in r.levels)]
    if all(a <= b for a, b in zip(r.times, r.times[1:])):
        return max(abs(v) for v in levels)
    return float(sum(abs(b - a) for a, b in zip(levels, levels[1:])))


def _reference_in_range(v: Mapping[str, Any], ops: Any) -> Any:
    return v["d_f"] / 2 - v["x_ref_max"]


#: The reference must stay in the working range the conditions are derived on (004, Section 2, eq. (9)).
REFERENCE_RANGE = Condition(
    "working_range.reference", "sup |x_d| <= d_f/2 (the reference stays in the working range of eq. (9))",
    _reference_in_range, False,
    "004 Section 2, eq. (9): x in [-d_f/2, d_f/2] (d_f = 0.3 m, Table 2); bound_terms bound f3, f4 and "
    "f4' over this range only; x_ref_max is an upper bound of sup|x_d| from the reference's parameters "
    "(ehs_ibs.reference_bound)", ("d_f", "x_ref_max"))


def _assumptions(design: Design, peak: float) -> tuple[list[str], list[str]]:
    """The assumptions of 004's conditions for this design, and findings on them."""
    c = design.certification
    assumptions = [
        f"|s|_inf = {c.s_inf:g} and |e3|_inf = {c.e3_inf:g} N in v2, v3 of (25) are assumed, not proved (the paper "
        f"gives k2l, k3l only; --set certification.s_inf=..., certification.e3_inf=...)",
        f"the motion stays in |x| <= d_f/2, |v| <= v_max = {c.v_max:g} m/s (the design's reference peaks at "
        f"{peak:.4g} m/s, sampled)",
    ]
    findings = []
    if c.v_max < peak:
        findings.append(f"v_max = {c.v_max:g} m/s is below the peak speed {peak:.4g} m/s of the design's own reference "
                        f"(sampled): the conditions do not cover the motion this design asks for")
    return assumptions, findings


@records_origin(NAME)
def certification(design: Design, identified: Mapping[str, Any] | None = None) -> CertificationProblem:
    """004's conditions (k3, l3, v2, v3, chamber volumes, projection ranges) over the working range and a box.

    The conditions read the design's plant: Table 2 constants (``A1, A2, d_f, K_dr``) from ``[plant]``
    when it sets them, the parameter box widened to hold every ``[plant]`` value of ``V10, V20, D1,
    beta_e`` (:func:`parameter_box`), and ``assumption.projection`` checks every estimated plant
    parameter (its identified range when given) against its projection range of (31).
    """
    box, notes = parameter_box(identified, design.plant)
    g, c = design.gains, design.certification
    pv = dict(IDENTIFIED, **TABLE2)
    pv.update(design.plant)
    point: dict[str, float] = {"k1": g.k1, "k2": g.k2, "k2l": g.k2l, "k3": g.k3, "k3l": g.k3l, "l3": g.l3,
                               "A1": pv["A1"], "A2": pv["A2"], "d_f": pv["d_f"], "K_dr": pv["K_dr"],
                               "v_max": c.v_max, "s_inf": c.s_inf, "e3_inf": c.e3_inf,
                               "x_ref_max": reference_bound(design),
                               **projection_point(pv, _plant_ranges(identified))}
    for k, (lo, hi) in box.items():
        point[f"{k}_lo"], point[f"{k}_hi"] = lo, hi
    t = bound_terms(point, FLOAT)
    k3min = t["Delta_f4dot"] / (2 * t["f3min"])
    l3min = t["Delta_f4dot"] / (2 * t["f4min"])
    peak = _reference_peak_speed(design)
    assumptions, notes2 = _assumptions(design, peak)
    findings = notes + notes2 + [
        f"working range |x| <= d_f/2 = {pv['d_f'] / 2:g} m, |v| <= v_max = {c.v_max:g} m/s "
        "(Table 1: pump max flow 16 L/min over A2), parameters over the box",
        f"f3min = {t['f3min']:.4g}, f4min = {t['f4min']:.4g}, Delta_f4dot = {t['Delta_f4dot']:.4g}: "
        f"k3 must exceed {k3min:.4g} (design {g.k3:g}), l3 must exceed {l3min:.4g} (design {g.l3:g})",
        f"v2 = k2l s_inf / k2 with the assumed |s|_inf = {c.s_inf:g}; v3 = k3l e3_inf / (k3 f3min) with the "
        f"assumed |e3|_inf = {c.e3_inf:g} N (the paper gives k2l, k3l, not v2, v3)",
    ]
    conds = conditions() + [REFERENCE_RANGE]
    for cond in conds:
        res = check_point(cond, point)
        if res.holds is False:
            findings.append(f"{cond.id} fails at the paper's numbers: margin {res.value:.4g}")
    return CertificationProblem(
        design=NAME, point=point, conditions=conds, box_gains=("k3", "l3"),
        box_limits={"k3": (0.0, 10.0), "l3": (0.0, 1e4)}, findings=findings, assumptions=assumptions,
        extra={"k3_min": k3min, "l3_min": l3min, **{k: float(v) for k, v in t.items()},
               "box": {k: list(v) for k, v in box.items()}, "reference_peak_speed_sampled": peak},
    )
