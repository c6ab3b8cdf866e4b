"""Scenario of 002 (Sun et al. 2018), Section 4: design/sun2018_blf.toml."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from idkit.certification.problem import CertificationProblem, records_origin
from idkit.design import bounded, nonnegative, positive, step
from idkit.controllers.sun2018 import build_controller, conditions
from idkit.models.strict_feedback import build as build_plant
from idkit.references import ReferenceSpec
from idkit.scenario import Run

__all__ = ["NAME", "Plant", "Gains", "Initial", "Reference", "Fuzzy", "Simulation", "Bounds", "Design", "runs",
           "certification"]

NAME = "sun2018_blf"


@dataclass(frozen=True)
class Plant:
    """Plant numbers of eq. (34) and Section 4."""

    theta1: float = 0.1
    theta2: float = 0.2
    d_amp: float = 0.2
    tau1: float = positive(1.0)
    tau2: float = positive(2.0)
    kc1: float = positive(1.5)
    kc2: float = positive(1.5)


@dataclass(frozen=True)
class Gains:
    """Design parameters of Section 4."""

    # k_1 "a positive gain constant" (Section 3, below (8)), k_2 > 0 "a design parameter" (below (18)); gamma > 0
    # so that b = min{k_i pi / k_bi^2, gamma / 2} of (33) is positive (Theorem 1)
    k1: float = positive(2.0)
    k2: float = positive(2.0)
    kb1: float = positive(1.0)
    kb2: float = positive(1.0)
    a1: float = positive(1.0)
    a2: float = positive(1.0)
    gamma: float = positive(1.0)


@dataclass(frozen=True)
class Initial:
    """Initial values (history constant at these for t <= 0)."""

    x1: float = 0.6
    x2: float = -0.2
    theta_hat: float = 0.1


@dataclass(frozen=True)
class Reference:
    """``y_r = amplitude cos(omega t)``."""

    amplitude: float = 0.5
    omega: float = 2.0


@dataclass(frozen=True)
class Fuzzy:
    """Fuzzy basis (left open by the paper)."""

    centres: tuple[float, ...] = bounded((-1.5, -0.75, 0.0, 0.75, 1.5), -1e6, 1e6, min_len=1, max_len=1000)
    # the paper leaves the basis open; a numerical floor: width**2 underflows to 0 below about 1e-154 (a 0/0 in
    # the normalised basis), and below 1e-6 every basis vanishes between centres spaced O(1) apart
    width: float = bounded(1.0, 1e-6, 1e6)


@dataclass(frozen=True)
class Simulation:
    """Horizon, step and transient window."""

    t_final: float = positive(20.0, hi=1e9)
    dt: float = step(1e-3)
    transient: float = bounded(5.0, 0.0, "t_final")


@dataclass(frozen=True)
class Bounds:
    """Unknown constants of (33) taken at their most favourable values for the bound."""

    a21: float = 1.0
    a22: float = 1.0
    # eps_i: "for any given eps_i > 0" (Lemma 1 before (9), (19)), an approximation-error bound; 0 is its most
    # favourable limit. Theta bounds ||Phi||^2 (the adaptive law's target): not negative either
    eps1: float = nonnegative(0.0)
    eps2: float = nonnegative(0.0)
    Theta: float = nonnegative(0.0)


@dataclass(frozen=True)
class Design:
    """Schema of design/sun2018_blf.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    gains: Gains = field(default_factory=Gains)
    initial: Initial = field(default_factory=Initial)
    reference: Reference = field(default_factory=Reference)
    fuzzy: Fuzzy = field(default_factory=Fuzzy)
    simulation: Simulation = field(default_factory=Simulation)
    bounds: Bounds = field(default_factory=Bounds)


def _run(design: Design) -> Run:
    pl = design.plant
    plant = build_plant(tau1=pl.tau1, tau2=pl.tau2, kc1=pl.kc1, kc2=pl.kc2)
    ctrl = build_controller(plant, design.fuzzy.centres, design.fuzzy.width)
    ref = ReferenceSpec(kind="cosine", amplitude=design.reference.amplitude,
                        frequency=design.reference.omega / (2 * math.pi))
    g = design.gains
    sim = design.simulation
    return Run(
        label="blf", plant=plant, controller=ctrl, references={"yr": ref}, t_final=sim.t_final, dt=sim.dt,
        params={"theta1": pl.theta1, "theta2": pl.theta2, "d_amp": pl.d_amp},
        gains={"k1": g.k1, "k2": g.k2, "kb1": g.kb1, "kb2": g.kb2, "a1": g.a1, "a2": g.a2, "gamma": g.gamma},
        x0={"x1": design.initial.x1, "x2": design.initial.x2}, xc0={"theta_hat": design.initial.theta_hat},
        errors={"e": plant.state("x1") - ctrl.r[0]}, transient=sim.transient,
    )


def runs(design: Design) -> list[Run]:
    """The paper's closed loop (the paper compares with no other controller)."""
    from idkit.errors import DesignError

    from idkit.design import MAX_STEPS

    for k in ("tau1", "tau2"):  # the history keeps tau / dt points before t = 0: sized before it runs (issue 12)
        tau = getattr(design.plant, k)
        if tau / design.simulation.dt > MAX_STEPS:
            raise DesignError(f"delay {tau:g} s needs {tau / design.simulation.dt:.3g} history points at "
                              f"simulation.dt = {design.simulation.dt:g} s, at most {MAX_STEPS:.0e}", key=f"plant.{k}")
    return [_run(design)]


@records_origin(NAME)
def certification(design: Design, identified: dict | None = None) -> CertificationProblem:
    """Theorem 1's conditions at the design point; ``x*_10`` measured on the design's simulation."""
    from idkit.simulation.runner import simulate_run

    run = _run(design)
    res = simulate_run(run)
    alpha_max = float(np.max(np.abs(res.signals["alpha1"])))
    z2_0 = float(res.signals["z2"][0])
    g, pl, bd = design.gains, design.plant, design.bounds
    point = {"k1": g.k1, "k2": g.k2, "kb1": g.kb1, "kb2": g.kb2, "a1": g.a1, "a2": g.a2, "gamma": g.gamma,
             "a21": bd.a21, "a22": bd.a22, "eps1": bd.eps1, "eps2": bd.eps2, "Theta": bd.Theta,
             "z1_0": design.initial.x1 - design.reference.amplitude, "z2_0": z2_0,
             "kc1": pl.kc1, "kc2": pl.kc2, "y0": abs(design.reference.amplitude), "alpha1_max": alpha_max}
    bmin = min(g.k1 * math.pi / g.kb1**2, g.k2 * math.pi / g.kb2**2, g.gamma / 2)
    findings = [
        f"x*_10 = max|alpha1| measured on the {design.simulation.t_final:g} s simulation: {alpha_max:.4f} "
        f"(Theorem 1 needs k_b2 <= k_c2 - x*_10 = {pl.kc2 - alpha_max:.4f}; the design has k_b2 = {g.kb2:g}).",
        f"b of (33) = {bmin:.4f}; with the unknown constants at their most favourable values "
        f"(eps_i = 0, Theta = 0, a21 = {bd.a21:g}, a22 = {bd.a22:g}) the bound sqrt(2c/b) is "
        f"{math.sqrt(2 * (g.a1**2 + (bd.a21**2 + bd.a22**2 + g.a2**2) / 2) / bmin):.4f}.",
    ]
    return CertificationProblem(design=NAME, point=point, conditions=conditions(), box_gains=("k1", "k2", "gamma"),
                                box_limits={"k1": (0.0, 20.0), "k2": (0.0, 20.0), "gamma": (0.0, 20.0)},
                                findings=findings, extra={"alpha1_max": alpha_max, "z2_0": z2_0},
                                assumptions=_assumptions(design, alpha_max))


def _assumptions(design: Design, alpha_max: float) -> list[str]:
    """What Theorem 1's conditions here assume rather than prove (stated on the verdict line).

    The constants of c in (33) are not derived from the plant: the approximation errors eps_i and
    Theta bound fuzzy approximations of functions that contain the plant's theta_i, d_i (Assumption 1's
    mu_i) and delays, and a21, a22 are the Young constants of (14), (17) whose smallness those functions
    pay for; ``x*_10`` (``blf.kb2``) is measured on one simulated run, not bounded.
    """
    bd, pl = design.bounds, design.plant
    return [
        f"the unknown constants of (33) take the design's [bounds] values eps1 = {bd.eps1:g}, eps2 = {bd.eps2:g}, "
        f"Theta = {bd.Theta:g}, a21 = {bd.a21:g}, a22 = {bd.a22:g} (not derived from the plant's theta1 = "
        f"{pl.theta1:g}, theta2 = {pl.theta2:g}, d_amp = {pl.d_amp:g}, tau1 = {pl.tau1:g} s, tau2 = {pl.tau2:g} s; "
        f"eps_i = Theta = 0 is the most favourable value, so sqrt(2c/b) is a lower bound of the theorem's bound)",
        f"x*_10 = max|alpha1| = {alpha_max:.4f} is measured on one {design.simulation.t_final:g} s simulated run, "
        f"not bounded (blf.kb2)" if math.isfinite(alpha_max) else
        f"x*_10 = max|alpha1| is not finite on the {design.simulation.t_final:g} s simulated run (it diverged): "
        f"blf.kb2 is not decided",
    ]
