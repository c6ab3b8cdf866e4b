"""Scenario of 001 (Do & Van 2020), proposed control 2: design/do2020_seat_control2.toml.

As :mod:`idkit.scenarios.do2020_control1`, with the proposed control 2
(36)-(46) and the Riccati-like equation (41).  Table 1 lists ``rho = 0.65``
and ``rho1 = rho2 = 0.65``; (53) defines ``1/rho^2 = 1/rho1^2 + 1/rho2^2``,
which Table 1's three numbers do not satisfy (``rho`` belongs to control 1).
The certification checks the identity with the table's ``rho`` (refuted) and
``0 < rho < 1`` with ``rho`` derived from (53) (``0.4596``); (41) itself
reads only ``rho1, rho2``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from idkit.certification.problem import CertificationProblem, RiccatiProblem, records_origin
from idkit.controller import Controller
from idkit.controllers.do2020 import (A_CHAIN, B_CHAIN, conditions_control2, control2, projection_condition,
                                      riccati_problem_control2)
from idkit.design import positive
from idkit.model import Model
from idkit.scenario import Run
from idkit.scenarios.do2020_control1 import (Admissible, Fuzzy, Initial, Plant, Road, Simulation, Table2, _check_roads,
                              _compared_P, _pair, _sym2, admissible_findings, checked_P, delta_phi, fuzzy_spec,
                              riccati_findings, road_runs)

__all__ = ["NAME", "Table1", "Design", "runs", "certification", "riccati_P"]

NAME = "do2020_seat_control2"


@dataclass(frozen=True)
class Table1:
    """Parameters of the proposed control 2 (Table 1), keyed by the paper's symbols."""

    tau: float = positive(0.1)
    delta: float = 0.07
    theta_plus: float = 0.08
    theta_minus: float = -0.08
    beta: float = positive(0.06)
    beta_min1: float = positive(0.65)
    beta_min2: float = positive(0.65)
    rho: float = 0.65
    rho1: float = 0.65
    rho2: float = 0.65
    K_i: tuple[float, ...] = field(default=(0.0001, 1.0), metadata={"check": _pair})
    gamma_f: float = 700.0
    gamma_g: float = 700.0
    gamma_D: float = 700.0
    gamma_beta: float = 700.0
    gamma_v: float = 700.0
    Q: tuple[tuple[float, ...], ...] = field(default=((-2.0, 0.0), (0.0, -2.0)), metadata={"check": _sym2})
    R: float = positive(0.1)


@dataclass(frozen=True)
class Design:
    """Schema of design/do2020_seat_control2.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    road: Road = field(default_factory=Road)
    table1: Table1 = field(default_factory=Table1)
    admissible: Admissible = field(default_factory=Admissible)
    table2: Table2 = field(default_factory=Table2)
    fuzzy: Fuzzy = field(default_factory=Fuzzy)
    initial: Initial = field(default_factory=Initial)
    simulation: Simulation = field(default_factory=Simulation)


def _problems(design: Design) -> tuple[RiccatiProblem, RiccatiProblem]:
    t1 = design.table1
    paper = riccati_problem_control2(t1.rho1, t1.rho2, t1.beta_min1, t1.beta_min2, t1.R, np.asarray(t1.Q, float),
                                     t1.K_i, "eq41")
    adm = riccati_problem_control2(t1.rho1, t1.rho2, t1.beta_min1, t1.beta_min2, t1.R,
                                   np.asarray(design.admissible.Q, float), t1.K_i, "eq41.admissible")
    return paper, adm


def riccati_P(design: Design) -> tuple[np.ndarray, str, list[str]]:
    """``P`` of (41) used by the runs, the setting it comes from, and the verdicts.

    Raises
    ------
    SolverError
        When neither Table 1's nor the admissible setting gives a checked ``P > 0``.
    """
    return checked_P(*_problems(design))


def runs(design: Design) -> list[Run]:
    """Proposed control 2, compared control 1 and the passive seat, on each road."""
    _check_roads(design)
    t1, fz = design.table1, design.fuzzy
    P, _, _ = riccati_P(design)
    spec = fuzzy_spec(design)

    def proposed(plant: Model) -> Controller:
        return control2(plant, P, spec=spec, K=t1.K_i, R=t1.R, beta=t1.beta, beta_min1=t1.beta_min1,
                        beta_min2=t1.beta_min2,
                        gamma={"gamma_f": t1.gamma_f, "gamma_g": t1.gamma_g, "gamma_D": t1.gamma_D,
                               "gamma_beta": t1.gamma_beta, "gamma_v": t1.gamma_v},
                        g_hat0=fz.g_hat0, g_min=fz.g_min, Delta_phi=delta_phi(t1.beta, t1.theta_plus, t1.theta_minus),
                        Delta_delta=t1.delta, bb_min=fz.bb_min, adapt_beta=fz.adapt_beta)

    return road_runs(design, "proposed2", proposed, lambda: _compared_P(design))


@records_origin(NAME)
def certification(design: Design, identified: Any = None) -> CertificationProblem:
    """Conditions of control 2 at Table 1, and the Riccati-like equation (41) (Table 1 and admissible)."""
    t1 = design.table1
    Q = np.asarray(t1.Q, float)
    point = {"K1": t1.K_i[0], "K2": t1.K_i[1], "rho": t1.rho, "rho1": t1.rho1, "rho2": t1.rho2,
             "beta_min1": t1.beta_min1, "beta_min2": t1.beta_min2, "R": t1.R,
             "Q11": Q[0, 0], "Q12": Q[0, 1], "Q22": Q[1, 1], "g_min": design.fuzzy.g_min, "m_s": design.plant.m_s}
    paper, adm = _problems(design)
    inv_rho2 = 1 / t1.rho1**2 + 1 / t1.rho2**2
    rho_derived = 1 / math.sqrt(inv_rho2)
    findings = [f"(53): 1/rho^2 = 1/rho1^2 + 1/rho2^2 = {inv_rho2:.6g} gives rho = {rho_derived:.6g}; Table 1's "
                f"rho = {t1.rho:g} does not satisfy it (it is control 1's rho). (41) reads only rho1, rho2."]
    findings += riccati_findings(paper, 2 * inv_rho2, t1.beta_min1 + t1.beta_min2, t1.R,
                                 ("2/rho1^2 + 2/rho2^2", "beta_min1 + beta_min2"))
    _, setting, verdicts = riccati_P(design)
    findings += admissible_findings(design, "(41)", setting, verdicts)
    return CertificationProblem(design=NAME, point=point, conditions=conditions_control2() + [projection_condition()],
                                box_gains=("K1", "K2", "rho1", "rho2", "beta_min1", "beta_min2", "R"),
                                riccati=[paper, adm], findings=findings,
                                extra={"A": A_CHAIN.tolist(), "B": B_CHAIN.tolist(), "rho_from_eq53": rho_derived,
                                       "M22_table1": float(paper.M[1, 1]), "run_setting": setting})
