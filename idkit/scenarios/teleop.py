"""Scenario of 003 (bilateral teleoperation, BNFTSMC-RBFNN), Section 4: design/teleop_bnftsmc.toml.

Runs
    ``bnftsmc``: the proposed master (32)-(48) and slave (8)-(23) controllers;
    ``pd`` (baseline, optional): the same references and surfaces with the RBFNN, the
    adaptive switching term and the fast-terminal term removed (``gamma = varrho = 0``,
    ``alpha_hat = 0``, ``lambda = 0``), i.e. the delayed-reference PD law
    ``tau = e + K (e' + Lambda e) -/+ tau_e/tau_h`` on each side.
Errors (the paper's Figs. 4-5)
    ``e_m = q_mr - q_m`` (33) and ``e_s = q_sr - q_s`` (8), per joint; the coordination
    errors ``q_s - q_m(t - d)`` and ``q_m - q_s(t - d)`` are recorded as signals.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from idkit.design import bounded, count, nonnegative, positive, step
from idkit.certification.problem import CertificationProblem, records_origin
from idkit.certification.conditions import FLOAT
from idkit.controllers import teleop as ctl
from idkit.models.teleop_2dof import build as build_plant
from idkit.scenario import Run

__all__ = ["NAME", "Plant", "Gains", "Impedance", "RBF", "Initial", "Simulation", "Baseline", "Bounds",
           "Design", "runs", "certification", "gain_values", "condition_point"]

NAME = "teleop_bnftsmc"


def _pair(v: tuple[float, ...]) -> str | None:
    return None if len(v) == 2 else "needs two values (one per joint)"


def _pair_pos(v: tuple[float, ...]) -> str | None:
    return _pair(v) or (None if all(x > 0 for x in v) else "values must be positive")


def _triple(v: tuple[float, ...]) -> str | None:
    return None if len(v) == 3 else "needs three values (i = 0, 1, 2)"


def _vec(default: tuple[float, ...], check: Any = _pair) -> Any:
    return field(default=default, metadata={"check": check})


@dataclass(frozen=True)
class Plant:
    """Arms (ours; the paper cites ref. [30]), dead-zones (ours), Section 4's torques."""

    m_m: tuple[float, ...] = _vec((1.0, 1.0), _pair_pos)
    l_m: tuple[float, ...] = _vec((0.5, 0.5), _pair_pos)
    m_s: tuple[float, ...] = _vec((1.0, 1.0), _pair_pos)
    l_s: tuple[float, ...] = _vec((0.5, 0.5), _pair_pos)
    g: float = nonnegative(9.81)
    dz_r0: float = nonnegative(0.3)
    dz_r1: float = nonnegative(0.05)
    dz_l0: float = nonnegative(0.25)
    dz_l1: float = nonnegative(0.05)
    dz_w: float = nonnegative(1.0)
    delta_amp: float = nonnegative(0.5)
    delta_w: float = nonnegative(2.0)
    h_amp: float = nonnegative(5.0)
    p_e: float = nonnegative(1.0)
    q_e: float = 1.5


@dataclass(frozen=True)
class Gains:
    """Section 4's controller parameters, keyed by the paper's symbols (diagonals as pairs)."""

    Lambda_s: tuple[float, ...] = _vec((90.0, 90.0))
    Lambda_m: tuple[float, ...] = _vec((100.0, 100.0))
    lambda_s: tuple[float, ...] = _vec((1.0, 1.0))
    lambda_m: tuple[float, ...] = _vec((1.0, 1.0))
    K_s: tuple[float, ...] = _vec((19.0, 19.0))
    K_m: tuple[float, ...] = _vec((22.0, 23.0))
    C_s: tuple[float, ...] | None = None
    C_m: tuple[float, ...] | None = None
    sigma_s: float = 0.5
    omega_s: float = 1.5
    sigma_m: float = 0.5
    omega_m: float = 1.5
    epsilon: float = positive(0.01)
    rho_s: float | None = None
    eta_s: float | None = None
    rho_m: float | None = None
    eta_m: float | None = None
    gamma_s: float = 0.05
    gamma_m: float = 0.05
    mu: float = 1e-4
    varrho_s: tuple[float, ...] = _vec((0.01, 0.01, 0.01), _triple)
    varrho_m: tuple[float, ...] = _vec((0.01, 0.01, 0.01), _triple)
    tau_f: float = positive(0.002)


@dataclass(frozen=True)
class Impedance:
    """Master reference impedance model (32): ``P_r q'' + Q_r q' + G_r q = tau_h - tau_e(t - d)``."""

    P_r: tuple[float, ...] = _vec((1.0, 1.0), _pair_pos)
    Q_r: tuple[float, ...] = _vec((0.0, 0.0))
    G_r: tuple[float, ...] = _vec((4.0, 4.0))


@dataclass(frozen=True)
class RBF:
    """RBFNN (6)-(7): node count, centres, width and input."""

    nodes: int = count(5, 1, 1000)
    c: tuple[float, ...] = bounded((-4.0, -2.0, 0.0, 2.0, 4.0), -1e6, 1e6, min_len=1, max_len=1000)
    v: float = positive(2.0)
    input: str = field(default="q_dq", metadata={"check": lambda s: None if s in ("q_dq", "e_de")
                                                  else "must be 'q_dq' or 'e_de'"})

    def __post_init__(self) -> None:
        if self.nodes != len(self.c):
            raise ValueError(f"rbf.nodes = {self.nodes} but rbf.c has {len(self.c)} centres")


@dataclass(frozen=True)
class Initial:
    """Section 4: ``q_i(0) = dq_i(0) = [0.1, 0.1]``; adaptive estimates 0.01."""

    q: tuple[float, ...] = _vec((0.1, 0.1))
    dq: tuple[float, ...] = _vec((0.1, 0.1))
    alpha_hat: float = 0.01


@dataclass(frozen=True)
class Simulation:
    """Horizon, RK4 step, transient window, recording stride."""

    t_final: float = positive(20.0, hi=1e9)
    dt: float = step(5e-4)
    transient: float = bounded(2.0, 0.0, "t_final")
    record_every: int = count(10, 1, 10**9)


@dataclass(frozen=True)
class Baseline:
    """Optional PD baseline (see module docstring)."""

    pd: bool = True


@dataclass(frozen=True)
class Bounds:
    """Unknown constants of Assumption 1 and (6) for the rates and sets (29)-(31)/(54)-(56)."""

    alpha_s: tuple[float, ...] = _vec((0.5, 0.0, 0.0), _triple)
    alpha_m: tuple[float, ...] = _vec((0.5, 0.0, 0.0), _triple)
    W_s_norm: float = 0.0
    W_m_norm: float = 0.0
    claim: float = positive(1e-5)
    claim_check: bool = False


@dataclass(frozen=True)
class Design:
    """Schema of design/teleop_bnftsmc.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    gains: Gains = field(default_factory=Gains)
    impedance: Impedance = field(default_factory=Impedance)
    rbf: RBF = field(default_factory=RBF)
    initial: Initial = field(default_factory=Initial)
    simulation: Simulation = field(default_factory=Simulation)
    baseline: Baseline = field(default_factory=Baseline)
    bounds: Bounds = field(default_factory=Bounds)


def _plant_params(design: Design) -> dict[str, float]:
    p = design.plant
    out: dict[str, float] = {}
    for side, ms, ls in (("m", p.m_m, p.l_m), ("s", p.m_s, p.l_s)):
        for j in (0, 1):
            out[f"m_{side}{j + 1}"] = ms[j]
            out[f"l_{side}{j + 1}"] = ls[j]
    for k in ("g", "dz_r0", "dz_r1", "dz_l0", "dz_l1", "dz_w", "delta_amp", "delta_w", "h_amp", "p_e", "q_e"):
        out[k] = float(getattr(p, k))
    return out


def gain_values(design: Design) -> dict[str, float]:
    """Controller gain values of the design (``rho, eta`` from (10)/(35) unless given)."""
    g, im = design.gains, design.impedance
    out: dict[str, float] = {}
    for side in ("s", "m"):
        for j in (0, 1):
            for sym in ("Lambda", "lambda", "K"):
                out[f"{sym}_{side}{j + 1}"] = getattr(g, f"{sym}_{side}")[j]
        sg, om = getattr(g, f"sigma_{side}"), getattr(g, f"omega_{side}")
        out[f"sigma_{side}"], out[f"omega_{side}"], out[f"epsilon_{side}"] = sg, om, g.epsilon
        rho, eta = (math.nan, math.nan)
        if om != 1 and g.epsilon > 0:
            rho, eta = ctl.nftsmc_coefficients(sg, om, g.epsilon)
        r_given, e_given = getattr(g, f"rho_{side}"), getattr(g, f"eta_{side}")
        out[f"rho_{side}"] = rho if r_given is None else r_given
        out[f"eta_{side}"] = eta if e_given is None else e_given
        out[f"v_{side}"] = design.rbf.v
        out[f"gamma_{side}"] = getattr(g, f"gamma_{side}")
        for i in range(3):
            out[f"varrho_{side}{i}"] = getattr(g, f"varrho_{side}")[i]
    out["mu"], out["tau_f"] = g.mu, g.tau_f
    for j in (0, 1):
        out[f"P_r{j + 1}"], out[f"Q_r{j + 1}"], out[f"G_r{j + 1}"] = im.P_r[j], im.Q_r[j], im.G_r[j]
    # the controller's copies of the measured torques' data (equal to the plant's)
    out["p_e"], out["q_e"], out["h_amp"] = design.plant.p_e, design.plant.q_e, design.plant.h_amp
    return out


def _runs(design: Design) -> list[Run]:
    plant = build_plant()
    ctrl = ctl.build(plant, centres=design.rbf.c, nn_input=design.rbf.input, alpha0=design.initial.alpha_hat)
    gains = gain_values(design)
    ini, sim = design.initial, design.simulation
    x0: dict[str, float] = {}
    for side in ("m", "s"):
        for j in (0, 1):
            x0[f"q_{side}{j + 1}"] = ini.q[j]
            x0[f"dq_{side}{j + 1}"] = ini.dq[j]
    # references start at the arms' initial state (e(0) = 0 on the master; the slave filter
    # starts at rest at q_m(0), the history of q_m for t <= 0)
    xc0 = {f"q_sr{j + 1}": ini.q[j] for j in (0, 1)}
    xc0.update({f"dq_sr{j + 1}": 0.0 for j in (0, 1)})
    xc0.update({f"q_mr{j + 1}": ini.q[j] for j in (0, 1)})
    xc0.update({f"dq_mr{j + 1}": ini.dq[j] for j in (0, 1)})
    errors = {}
    for side in ("m", "s"):
        for j in (1, 2):
            errors[f"e_{side}{j}"] = ctrl.state(f"q_{side}r{j}") - plant.state(f"q_{side}{j}")
    common = dict(plant=plant, controller=ctrl, references={}, t_final=sim.t_final, dt=sim.dt,
                  params=_plant_params(design), x0=x0, errors=errors, transient=sim.transient,
                  record_every=sim.record_every)
    out = [Run(label="bnftsmc", gains=gains, xc0=xc0, **common)]
    if design.baseline.pd:
        g_pd = dict(gains)
        for side in ("s", "m"):
            g_pd[f"gamma_{side}"] = 0.0
            for i in range(3):
                g_pd[f"varrho_{side}{i}"] = 0.0
            for j in (1, 2):
                g_pd[f"lambda_{side}{j}"] = 0.0
        xc_pd = dict(xc0)
        xc_pd.update({n: 0.0 for n in ctrl.state_names if n.startswith("alpha_")})
        out.append(Run(label="pd", gains=g_pd, xc0=xc_pd, **common))
    return out


def runs(design: Design) -> list[Run]:
    """The proposed BNFTSMC-RBFNN loop and, if enabled, the PD baseline."""
    return _runs(design)


def condition_point(design: Design) -> dict[str, float]:
    """Every value the conditions read, at the design point."""
    v = gain_values(design)
    g, b = design.gains, design.bounds
    for side in ("s", "m"):
        C = getattr(g, f"C_{side}") or getattr(g, f"Lambda_{side}")
        for j in (0, 1):
            v[f"C_{side}{j + 1}"] = C[j]
        for i in range(3):
            v[f"alpha_{side}{i}"] = getattr(b, f"alpha_{side}")[i]
        v[f"W_{side}_norm"] = getattr(b, f"W_{side}_norm")
    v.update({k: val for k, val in _plant_params(design).items() if k[:2] in ("m_", "l_")})
    return v


@records_origin(NAME)
def certification(design: Design, identified: dict | None = None) -> CertificationProblem:
    """Conditions of (9)-(31) and (34)-(56) at the design point; rates and ultimate sets as figures."""
    from idkit.certification.conditions import Condition

    point = condition_point(design)
    conds = ctl.conditions("s") + ctl.conditions("m")
    extra: dict[str, Any] = {}
    findings = [
        "C_s, C_m of (13)/(38) are not given in Section 4; the proof's step (14) holds with any C <= Lambda "
        "(because e beta(e) >= 0), and the design uses C = Lambda unless gains.C_s/C_m are set.",
        "The paper's rho_m of (35) is printed with epsilon^(sigma_s - 1); sigma_m is used.",
        "(44) prints -tau_e in the master law; the derivation (41)-(42) gives -tau_h, which is used.",
        "b_1 of (29)/(54) is printed as min(2||C||, 2||K||, mu alpha_0, mu alpha_1, mu alpha_2); the "
        "Lyapunov function (24)/(49) gives min(2 min C, 2 min K / lambda_max(P), mu gamma, mu varrho_i): "
        "the adaptation rates varrho, not the unknown bounds alpha, and the term mu gamma are what the "
        "Young inequalities leave. b_2 is mu (||W||^2 + sum alpha^2)/2 (the slave's printed b_s2 lacks mu, "
        "the master's b_m2 lacks ||W_m||^2).",
    ]
    for side, word, eqs in (("s", "slave", ("29", "31")), ("m", "master", ("54", "56"))):
        rb = ctl.rates_and_bounds(point, side, FLOAT)
        extra[f"b_{side}1"] = rb["b1"]
        extra[f"b_{side}2"] = rb["b2"]
        extra[f"b_{side}1_as_printed"] = rb["b1_paper"]
        extra[f"b_{side}2_as_printed"] = rb["b2_paper"]
        extra[f"ultimate_radius_e_{side}"] = rb["radius"]
        findings.append(
            f"{word}: re-derived rate b_{side}1 = {rb['b1']:.3g} 1/s (time constant {1 / rb['b1']:.3g} s) and "
            f"b_{side}2 = {rb['b2']:.3g} with the most favourable unknowns (||W|| = "
            f"{point[f'W_{side}_norm']:g}, alpha = {getattr(design.bounds, f'alpha_{side}')}, alpha_0 at least "
            f"sup|Delta|): the set ({eqs[1]}) only bounds |e_{side}| by sqrt(2 b_2/b_1) = {rb['radius']:.3g} rad, "
            f"{rb['radius'] / design.bounds.claim:.2g} times the claimed {design.bounds.claim:g}; the theorem "
            f"cannot explain Section 4's accuracy. As printed, b_{side}1 = {rb['b1_paper']:.3g} and "
            f"b_{side}2 = {rb['b2_paper']:.3g}.")
    if design.bounds.claim_check:
        claim = design.bounds.claim
        for side, eq in (("s", "eq31"), ("m", "eq56")):
            conds.append(Condition(
                f"{eq}.radius_below_claim", f"sqrt(2 b_{side}2 / b_{side}1) < {claim:g} (Section 4's claim)",
                (lambda s: lambda v, ops: ops.const(repr(claim)) - ctl.rates_and_bounds(v, s, ops)["radius"])(side),
                True, "ultimate set (31)/(56) against the claimed error order", tuple(point)))
    box = ("K_s1", "K_s2", "K_m1", "K_m2")
    limits = {k: (0.0, 1e4) for k in box}
    assumptions, notes = _assumptions(design)
    return CertificationProblem(design=NAME, point=point, conditions=conds, box_gains=box, box_limits=limits,
                                findings=findings + notes, extra=extra, assumptions=assumptions)


def _assumptions(design: Design) -> tuple[list[str], list[str]]:
    """The unknown bounds ``eq31/eq56.radius_below_claim`` rests on (stated on the verdict line), and findings.

    Only those conditions read ``||W||`` and ``alpha`` (Assumption 1); they are not derived from the
    plant.  ``alpha_0`` bounds at least ``sup|Delta|``, the plant's disturbance amplitude ``delta_amp``.
    """
    b, amp = design.bounds, design.plant.delta_amp
    if not b.claim_check:
        return [], []
    fmt = ", ".join
    text = (f"Assumption 1's unknown bounds take the design's [bounds] values ||W_s|| = {b.W_s_norm:g}, alpha_s = "
            f"({fmt(f'{a:g}' for a in b.alpha_s)}), ||W_m|| = {b.W_m_norm:g}, alpha_m = "
            f"({fmt(f'{a:g}' for a in b.alpha_m)}) in the radii of (31), (56) (not derived from the plant; "
            f"alpha_0 >= sup|Delta| >= delta_amp = {amp:g} N m at least)")
    notes = [f"{side}: alpha_{side}0 = {getattr(b, f'alpha_{side}')[0]:g} is below the plant's disturbance amplitude "
             f"delta_amp = {amp:g} N m, so it does not bound |Delta|: the radius is understated"
             for side in ("s", "m") if getattr(b, f"alpha_{side}")[0] < amp]
    return [text], notes
