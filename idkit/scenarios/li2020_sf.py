"""Li et al. 2020, Section IV case (i): state feedback (Theorem 1), design/li2020_piezo_sf.toml.

Runs: ``proposed`` (control law (15) with tanh (56), TDE (16), adaptive laws
(17)-(20), auxiliary system (13)), ``proposed_h<h>`` for every delay in
``[tde] extra_h`` (the paper's closing remark that ``h = 0.01`` "gives almost
identical results"), ``bounded_disturbance`` (the same law without TDE, the
ref. [18] treatment, see :mod:`idkit.controllers.li2020`) and ``pid``.  The
paper's fourth comparator, the sliding-mode controller with perturbation
estimation of its ref. [46], is not implemented.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from idkit.certification.problem import CertificationProblem, records_origin
from idkit.controllers.li2020 import remark4_conditions, state_feedback
from idkit.design import positive
from idkit.models.piezo_boucwen import theta_bound
from idkit.scenario import Run
from idkit.scenarios.li2020_common import (Baselines, Initial, Pid, Plant, Reference, Simulation, Tde, check_box_gains,
                            plant_constants, scheme_runs)

__all__ = ["NAME", "Gains", "Estimates", "Certification", "Design", "runs", "certification", "controller_gains"]

NAME = "li2020_piezo_sf"


@dataclass(frozen=True)
class Gains:
    """Section IV gains of the state-feedback scheme (paper symbols)."""

    c1: float = positive(0.4)
    c2: float = positive(17.2)
    K: float = positive(10.0)
    Kv: float = positive(1.0)
    sigma: float = positive(0.1)
    gamma_D: float = positive(0.005)
    gamma_F: float = positive(20.0)
    gamma_M: float = positive(0.2)
    gamma_B: float = positive(0.2)
    varsigma: float = positive(0.01)


@dataclass(frozen=True)
class Estimates:
    """Initial estimates and auxiliary state (Section IV)."""

    D_hat: float = 0.2
    F_hat: float = 1.2
    M_hat: float = 0.6
    B_hat: float = 1.0
    xi: float = 0.1


@dataclass(frozen=True)
class Certification:
    """Gains searched for a certified box around the design point."""

    box_gains: tuple[str, ...] = ("c1", "c2", "K", "Kv")


@dataclass(frozen=True)
class Design:
    """Schema of design/li2020_piezo_sf.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    initial: Initial = field(default_factory=Initial)
    reference: Reference = field(default_factory=Reference)
    simulation: Simulation = field(default_factory=Simulation)
    tde: Tde = field(default_factory=Tde)
    gains: Gains = field(default_factory=Gains)
    initial_estimates: Estimates = field(default_factory=Estimates)
    pid: Pid = field(default_factory=Pid)
    baselines: Baselines = field(default_factory=Baselines)
    certification: Certification = field(default_factory=Certification)


def controller_gains(design: Design) -> dict[str, float]:
    """All gains of :func:`~idkit.controllers.li2020.state_feedback` from the design."""
    g = design.gains
    return {"c1": g.c1, "c2": g.c2, "K": g.K, "Kv": g.Kv, "sigma": g.sigma, "gamma_D": g.gamma_D,
            "gamma_F": g.gamma_F, "gamma_M": g.gamma_M, "gamma_B": g.gamma_B, "varsigma": g.varsigma,
            **plant_constants(design.plant)}


def _initial(design: Design) -> dict[str, float]:
    e = design.initial_estimates
    return {"D_hat": e.D_hat, "F_hat": e.F_hat, "M_hat": e.M_hat, "B_hat": e.B_hat, "xi": e.xi}


def runs(design: Design) -> list[Run]:
    """Proposed controller first, then the extra TDE delays and the baselines."""
    return scheme_runs(design, state_feedback, controller_gains(design), _initial(design), "li2020_sf")


def _midpoint(v: object) -> float:
    """A plant value from an identified entry: the midpoint of ``(lo, hi)``, or the number itself."""
    if isinstance(v, (tuple, list)):
        return 0.5 * (float(v[0]) + float(v[1]))
    return float(v)  # type: ignore[arg-type]


@records_origin(NAME)
def certification(design: Design, identified: dict | None = None) -> CertificationProblem:
    """Remark 4 and the positivity of the gains at the design point (Theorem 1).

    ``identified`` (plant parameter values) is accepted for a uniform interface;
    Remark 4 involves no plant parameter.
    """
    point = {k: v for k, v in controller_gains(design).items() if k not in ("mu1", "mu2", "u_max")}
    check_box_gains(design.certification.box_gains, point)
    pl = design.plant
    if identified:
        pl = Plant(**{**pl.__dict__, **{k: _midpoint(v) for k, v in identified.items() if k in pl.__dict__}})
    tb = theta_bound(pl.beta, pl.chi, pl.n, design.initial.theta)
    findings = [
        "Remark 4 makes (25) negative definite only where (14) holds, i.e. |xi| >= sigma; inside the dead band "
        "|xi| < sigma of (13) xi' = 0 and the proof does not cover the cross terms z2 mu1 Delta u.",
        "With tanh(z2/varsigma) in place of sign(z2) (Remark 6) Theorem 1's asymptotic tracking becomes "
        "convergence to a residual set (0 <= |z| - z tanh(z/varsigma) <= 0.2785 varsigma).",
        f"Lemma 1: |theta| <= {tb:.6g}, so |Gamma| = mu2 |theta| <= {pl.mu2 * tb:.6g}; the TDE error bound B of (20) "
        "is far smaller (|e_d| <= mu2 h sup|theta'|).",
    ]
    return CertificationProblem(
        design=NAME, point=point, conditions=remark4_conditions(), box_gains=tuple(design.certification.box_gains),
        box_limits={g: (0.0, 1e3) for g in design.certification.box_gains}, findings=findings,
        extra={"theta_bound_lemma1": tb, "Gamma_bound": pl.mu2 * tb},
    )
