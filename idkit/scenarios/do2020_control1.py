"""Scenario of 001 (Do & Van 2020), proposed control 1: design/do2020_seat_control1.toml.

Runs, for each road of Fig. 6 listed in ``[simulation] roads``: the proposed
control 1 (16)-(25), the compared control 1 of Table 2 (ref. [23], as far as
the text defines it, see :func:`idkit.controllers.do2020.compared_control1`)
and the passive seat (``u = 0``).  Each run reports the seat displacement as
its error ``xs`` (so ``tracking_rmse["xs"]`` is the displacement RMS and
``tracking_max_after_transient["xs"]`` with ``transient = 0`` its peak) and
``control_energy["u"]`` (integral of the applied command squared).

``P`` of (20) comes from :func:`idkit.certification.riccati.solve_riccati` and is used only
when the solver reports a real symmetric stabilising solution whose residual
is small and which is positive definite.  Table 1's ``Q = -2 I`` admits none
(proved: see :func:`riccati_findings`), so the runs use the closest admissible
setting of ``[admissible]`` (``Q = +2 I``, every other number as in Table 1)
and say so in the certification findings.

The compared control uses the same equation (20) with Table 2's numbers,
which equal Table 1's (``rho, beta_min, Q, R``), so the same ``P``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from idkit.certification.problem import CertificationProblem, RiccatiProblem, records_origin
from idkit.controller import Controller
from idkit.controllers.do2020 import (A_CHAIN, B_CHAIN, IT2FNNSpec, compared_control1, conditions_control1, control1,
                                  passive, projection_condition, riccati_problem_control1)
from idkit.design import bounded, count, positive, seed, step
from idkit.errors import DesignError, SolverError
from idkit.model import Model
from idkit.models.seat_mr import RoadSpec
from idkit.models.seat_mr import build as build_plant
from idkit.references import ReferenceSpec
from idkit.scenario import Run

__all__ = ["NAME", "Plant", "Road", "Table1", "Admissible", "Table2", "Fuzzy", "Initial", "Simulation", "Design",
           "solve_checked", "checked_P", "riccati_findings", "riccati_P", "plant_for", "fuzzy_spec", "make_run",
           "delta_phi", "road_runs", "admissible_findings", "runs", "certification"]

NAME = "do2020_seat_control1"


def _sym2(v: Any) -> str | None:
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        return "must be a 2 x 2 array of numbers"
    if a.shape != (2, 2):
        return "must be a 2 x 2 array"
    if not np.allclose(a, a.T):
        return "must be symmetric"
    return None


def _pair(v: Any) -> str | None:
    return None if len(v) == 2 else "must have 2 entries"


@dataclass(frozen=True)
class Plant:
    """Seat numbers (chosen, the paper's ref. [13] is not available) and actuator of (5)-(7), (57)-(64)."""

    m_s: float = positive(15.0)
    k_s: float = positive(10000.0)
    c_s: float = positive(200.0)
    m_1: float = positive(60.0)
    k_1: float = positive(50000.0)
    c_1: float = positive(1200.0)
    F_max: float = positive(1000.0)
    rate_term: str = "none"
    semi_active: bool = False


@dataclass(frozen=True)
class Road:
    """Seeded road generation (Fig. 6), see :class:`idkit.models.seat_mr.RoadSpec`."""

    seed: int = seed(1)
    n_events: int = count(6, 0, 10_000)
    amplitude_bump: float = positive(0.04)
    amplitude_step: float = positive(0.03)
    width_min: float = positive(0.2)
    width_max: float = positive(0.6)
    rise: float = positive(0.05)
    t_start: float = bounded(0.5, 0.0, 1e9)
    horizon: float = positive(10.0, hi=1e9)


@dataclass(frozen=True)
class Table1:
    """Parameters of the proposed control 1 (Table 1), keyed by the paper's symbols."""

    tau: float = positive(0.1)
    delta: float = 0.07
    theta_plus: float = 0.08
    theta_minus: float = -0.08
    beta: float = positive(0.06)
    beta_min: float = positive(0.65)
    rho: float = 0.65
    K_i: tuple[float, ...] = field(default=(0.0001, 1.0), metadata={"check": _pair})
    gamma_f: float = 700.0
    gamma_g: float = 700.0
    gamma_D: float = 700.0
    gamma_beta: float = 700.0
    Q: tuple[tuple[float, ...], ...] = field(default=((-2.0, 0.0), (0.0, -2.0)), metadata={"check": _sym2})
    R: float = positive(0.1)


@dataclass(frozen=True)
class Admissible:
    """The closest admissible Riccati setting run when Table 1's admits no solution."""

    Q: tuple[tuple[float, ...], ...] = field(default=((2.0, 0.0), (0.0, 2.0)), metadata={"check": _sym2})
    reason: str = ""


@dataclass(frozen=True)
class Table2:
    """Parameters of the compared control 1 (Table 2, ref. [23])."""

    tau: float = positive(0.1)
    K_i: tuple[float, ...] = field(default=(0.3, 1.0), metadata={"check": _pair})
    delta: float = 0.07
    beta: float = positive(0.06)
    beta_min: float = positive(0.65)
    theta_plus: float = 0.08
    theta_minus: float = -0.08
    rho: float = 0.65
    Q: tuple[tuple[float, ...], ...] = field(default=((-2.0, 0.0), (0.0, -2.0)), metadata={"check": _sym2})
    R: float = positive(0.1)


@dataclass(frozen=True)
class Fuzzy:
    """IT2FNN sets (the paper's centres are in its ref. [13]; these are our documented choice)."""

    centres_e1: tuple[float, ...] = bounded((-0.05, 0.0, 0.05), -1e6, 1e6, min_len=1, max_len=100)
    centres_e2: tuple[float, ...] = bounded((-0.5, 0.0, 0.5), -1e6, 1e6, min_len=1, max_len=100)
    sigma_upper: tuple[float, ...] = field(default=(0.05, 0.5), metadata={"check": _pair})
    sigma_lower: tuple[float, ...] = field(default=(0.03, 0.3), metadata={"check": _pair})
    g_hat0: float = positive(1.0 / 15.0)
    g_min: float = positive(1.0 / 75.0)
    bb_min: float = 1.0
    adapt_beta: bool = True


@dataclass(frozen=True)
class Initial:
    """Initial plant state (Section 3.2: [0.035 2.5] for the seat)."""

    xs: float = 0.035
    vs: float = 2.5
    x1: float = 0.0
    v1: float = 0.0


@dataclass(frozen=True)
class Simulation:
    """Horizon, step and which roads to run."""

    t_final: float = positive(10.0, hi=1e9)
    dt: float = step(5e-4)
    roads: tuple[str, ...] = ("bump", "step")
    passive: bool = True
    compared: bool = True


@dataclass(frozen=True)
class Design:
    """Schema of design/do2020_seat_control1.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    road: Road = field(default_factory=Road)
    table1: Table1 = field(default_factory=Table1)
    admissible: Admissible = field(default_factory=Admissible)
    table2: Table2 = field(default_factory=Table2)
    fuzzy: Fuzzy = field(default_factory=Fuzzy)
    initial: Initial = field(default_factory=Initial)
    simulation: Simulation = field(default_factory=Simulation)


# ------------------------------------------------------------------ helpers shared with control 2
def solve_checked(problem: RiccatiProblem, rtol: float = 1e-8) -> tuple[np.ndarray | None, Any, str]:
    """Solve a Riccati-like problem with idkit's solver and check the answer ourselves.

    Returns
    -------
    P, solution, verdict : (ndarray or None, RiccatiSolution, str)
        ``P`` only when the solver reports a stabilising solution, its
        relative residual is below ``rtol``, it is symmetric and positive
        definite (smallest eigenvalue, recomputed here, positive).
    """
    from idkit.certification.riccati import riccati_residual, solve_riccati

    sol = solve_riccati(problem)
    if sol.P is None or not sol.exists:
        return None, sol, f"{problem.equation}: no stabilising solution ({sol.reason})"
    P = np.asarray(sol.P, float)
    res = np.linalg.norm(riccati_residual(problem.A, problem.M, problem.Q, P))
    scale = np.linalg.norm(problem.Q) + 2 * np.linalg.norm(problem.A) * np.linalg.norm(P) \
        + np.linalg.norm(problem.M) * np.linalg.norm(P) ** 2
    lam = float(np.min(np.linalg.eigvalsh((P + P.T) / 2)))
    if not res <= rtol * scale:
        return None, sol, f"{problem.equation}: residual {res:.3g} too large"
    if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12):
        return None, sol, f"{problem.equation}: P not symmetric"
    if not lam > 0:
        return None, sol, f"{problem.equation}: stabilising P is not positive definite (lambda_min = {lam:.4g})"
    return P, sol, (f"{problem.equation}: stabilising P > 0 found, residual {res:.2e} (relative "
                    f"{res / scale:.1e}), lambda_min(P) = {lam:.4g}")


def checked_P(paper: RiccatiProblem, admissible: RiccatiProblem) -> tuple[np.ndarray, str, list[str]]:
    """The checked ``P`` of a paper's setting, or of the admissible setting when the paper's has none.

    Parameters
    ----------
    paper, admissible : RiccatiProblem
        The equation at the paper's table and at the ``[admissible]`` setting.

    Returns
    -------
    P, setting, verdicts : (ndarray, str, list of str)
        ``P`` from :func:`solve_checked`, ``"table1"`` or ``"admissible"``,
        and the verdicts of the settings tried (the paper's first).

    Raises
    ------
    SolverError
        When neither setting gives a checked ``P > 0``.
    """
    P, _, v1 = solve_checked(paper)
    if P is not None:
        return P, "table1", [v1]
    P2, _, v2 = solve_checked(admissible)
    if P2 is None:
        raise SolverError(f"{v1}; {v2}")
    return P2, "admissible", [v1, v2]


def riccati_findings(problem: RiccatiProblem, a: float, b: float, R: float, names: tuple[str, str]) -> list[str]:
    """Plain sentences on the existence of a solution of a paper's Riccati-like equation.

    Uses :func:`idkit.certification.riccati.structured_conditions` for ``M = B (a - b/R) B^T``
    and the solver's Hamiltonian eigenvalues.

    Parameters
    ----------
    problem : RiccatiProblem
        The equation, (20) or (41), at one setting.
    a, b : float
        Coefficients of ``M = B (a - b/R) B^T``: ``a = 2/rho^2`` and
        ``b = beta_min`` for (20), ``a = 2/rho1^2 + 2/rho2^2`` and
        ``b = beta_min1 + beta_min2`` for (41).
    R : float
        Control weight ``R`` of the equation.
    names : (str, str)
        How ``a`` and ``b`` are written in the statements.

    Returns
    -------
    list of str
        The structured conditions and their verdicts, the checked solver
        verdict (:func:`solve_checked`), the Hamiltonian eigenvalues on the
        imaginary axis if any, and the independent ``v = e1`` argument.
    """
    from idkit.certification.riccati import structured_conditions

    out: list[str] = []
    sc = structured_conditions(problem.A, B_CHAIN, a, b, R, problem.Q, names=names)
    out.extend(sc.statements)
    if sc.condition:
        out.append(f"{problem.equation}: condition admitting a solution: {sc.condition}")
    P, sol, verdict = solve_checked(problem)
    ev = np.asarray(sol.hamiltonian_eigenvalues)
    on_axis = [z for z in ev if abs(z.real) <= 1e-7 * max(1.0, float(np.max(np.abs(ev))))]
    out.append(verdict)
    if on_axis:
        out.append(f"{problem.equation}: the Hamiltonian has eigenvalues on the imaginary axis "
                   f"({', '.join(f'{z.real:+.3g}{z.imag:+.4g}j' for z in on_axis)}), so no stabilising solution "
                   "exists.")
    m22 = float(problem.M[1, 1])
    q11 = float(problem.Q[0, 0])
    out.append(f"{problem.equation}: independent argument: v = e1 is an eigenvector of A = [[0,1],[0,0]] at "
               "lambda = 0, so v'(A'P + PA)v = 0 for every symmetric P and the equation forces "
               f"v'(PMP + Q)v = M22 P12^2 + Q11 = 0, i.e. ({m22:.6g}) P12^2 = {-q11:.6g}. "
               + ("No real symmetric solution of any kind exists (M22 <= 0 < -Q11)." if m22 <= 0 < -q11 else
                  "This alone does not exclude a solution.")
               + " More generally, with Q < 0 no positive-definite stabilising solution exists for any "
               "rho, beta_min, R: (A+MP)'P + P(A+MP) = -Q + PMP would be > 0 when M >= 0 (so A + MP not "
               "Hurwitz), and M <= 0 is excluded above.")
    return out


def plant_for(design: Any, road: str, beta: float, theta_plus: float, theta_minus: float, delta: float,
              tau: float) -> Model:
    """The ``seat_mr`` plant for one road of a design.

    Parameters
    ----------
    design : Design
        A do2020 design (control 1 or 2); its ``[plant]`` and ``[road]`` tables are read.
    road : {"bump", "step"}
        Which road of Fig. 6.
    beta, theta_plus, theta_minus : float
        Actuator numbers of (6) (``beta``, ``theta+``, ``theta-``) set as plant parameters.
    delta : float
        Bound ``Delta_delta`` of the actuator disturbance, set as a plant parameter.
    tau : float
        Actuator time constant of (7).

    Returns
    -------
    Model
        The plant with those parameters and ``F_max`` of ``[plant]``.
    """
    pl, rd = design.plant, design.road
    spec = RoadSpec(kind=road, seed=rd.seed, t_final=rd.horizon, n_events=rd.n_events,
                    amplitude=rd.amplitude_bump if road == "bump" else rd.amplitude_step,
                    width_min=rd.width_min, width_max=rd.width_max, rise=rd.rise, t_start=rd.t_start)
    plant = build_plant(road=spec, tau=tau, rate_term=pl.rate_term, semi_active=pl.semi_active,
                        m_s=pl.m_s, k_s=pl.k_s, c_s=pl.c_s, m_1=pl.m_1, k_1=pl.k_1, c_1=pl.c_1)
    return plant.with_parameters({"beta": beta, "theta_plus": theta_plus, "theta_minus": theta_minus,
                                  "Delta_delta": delta, "F_max": pl.F_max})


def fuzzy_spec(design: Any) -> IT2FNNSpec:
    """The IT2FNN sets of a design."""
    fz = design.fuzzy
    return IT2FNNSpec(centres=(tuple(fz.centres_e1), tuple(fz.centres_e2)), sigma_upper=tuple(fz.sigma_upper),
                      sigma_lower=tuple(fz.sigma_lower))


def make_run(label: str, plant: Model, ctrl: Any, design: Any) -> Run:
    """A run with the seat displacement as its error and the Section 3.2 initial state.

    Parameters
    ----------
    label : str
        Run label.
    plant : Model
        The seat plant (from :func:`plant_for`).
    ctrl : Controller
        Its controller; a constant reference ``xd = 0`` is bound when it reads one.
    design : Design
        A do2020 design; ``[initial]`` and ``[simulation]`` are read.

    Returns
    -------
    Run
        Error ``xs``, no transient, recorded about every millisecond.
    """
    ini, sim = design.initial, design.simulation
    return Run(label=label, plant=plant, controller=ctrl,
               references={"xd": ReferenceSpec(kind="constant", offset=0.0)} if ctrl.reference_names else {},
               t_final=sim.t_final, dt=sim.dt, x0={"xs": ini.xs, "vs": ini.vs, "x1": ini.x1, "v1": ini.v1},
               errors={"xs": plant.state("xs")}, transient=0.0, record_every=max(1, int(round(1e-3 / sim.dt))))


def _check_roads(design: Any) -> None:
    for r in design.simulation.roads:
        if r not in ("bump", "step"):
            raise DesignError(f"road must be 'bump' or 'step', got {r!r}", key="simulation.roads")


def delta_phi(beta: float, theta_plus: float, theta_minus: float) -> float:
    """``Delta_phi = beta max(theta+, -theta-)``, the bound of ``|varphi(u)|`` in (6).

    Parameters
    ----------
    beta : float
        Actuator slope ``beta`` of (6).
    theta_plus, theta_minus : float
        Upper and lower dead-zone breakpoints ``theta+ > 0 > theta-``.

    Returns
    -------
    float
        ``Delta_phi``.
    """
    return beta * max(theta_plus, -theta_minus)


def road_runs(design: Any, label: str, proposed: Callable[[Model], Controller],
              compared_P: Callable[[], np.ndarray]) -> list[Run]:
    """The proposed control, compared control 1 and the passive seat, on each road of a design.

    Parameters
    ----------
    design : Design
        A do2020 design (control 1 or 2); ``[table1]`` sets the plant of the
        proposed and passive runs, ``[table2]`` the plant and gains of the
        compared control 1, ``[simulation]`` which runs are made.
    label : str
        Prefix of the proposed runs' labels (``proposed1`` or ``proposed2``).
    proposed : callable
        ``plant -> Controller`` building the proposed control for one road's plant.
    compared_P : callable
        ``() -> P`` of the compared control 1, called for each road when
        ``simulation.compared`` is set.

    Returns
    -------
    list of Run
        Per road: ``{label}_{road}``, then ``compared1_{road}`` and
        ``passive_{road}`` when enabled.
    """
    _check_roads(design)
    t1, t2, fz = design.table1, design.table2, design.fuzzy
    spec = fuzzy_spec(design)
    out: list[Run] = []
    for road in design.simulation.roads:
        plant = plant_for(design, road, t1.beta, t1.theta_plus, t1.theta_minus, t1.delta, t1.tau)
        out.append(make_run(f"{label}_{road}", plant, proposed(plant), design))
        if design.simulation.compared:
            P2 = compared_P()
            plant2 = plant_for(design, road, t2.beta, t2.theta_plus, t2.theta_minus, t2.delta, t2.tau)
            cc = compared_control1(plant2, P2, spec=spec, K=t2.K_i, R=t2.R, beta=t2.beta, theta_plus=t2.theta_plus,
                                   theta_minus=t2.theta_minus,
                                   gamma={"gamma_f": t1.gamma_f, "gamma_g": t1.gamma_g, "gamma_D": t1.gamma_D},
                                   g_hat0=fz.g_hat0, g_min=fz.g_min,
                                   Delta_phi=delta_phi(t2.beta, t2.theta_plus, t2.theta_minus), Delta_delta=t2.delta)
            out.append(make_run(f"compared1_{road}", plant2, cc, design))
        if design.simulation.passive:
            out.append(make_run(f"passive_{road}", plant, passive(plant), design))
    return out


def admissible_findings(design: Any, equation: str, setting: str, verdicts: list[str]) -> list[str]:
    """Findings on which setting of a Riccati-like equation the runs use.

    Parameters
    ----------
    design : Design
        A do2020 design; ``[admissible]`` is read.
    equation : str
        The equation's number as written in the sentence (``"(20)"`` or ``"(41)"``).
    setting, verdicts : str, list of str
        As returned by :func:`checked_P`.

    Returns
    -------
    list of str
        A sentence naming the admissible setting when the runs use it, then
        the verdicts after the paper's own.
    """
    out: list[str] = []
    if setting == "admissible":
        out.append(f"Table 1 admits no P > 0 for {equation}; the runs use the closest admissible setting: "
                   f"Q = {np.asarray(design.admissible.Q).tolist()} with every other number as in Table 1. "
                   + (design.admissible.reason or ""))
    out.extend(verdicts[1:])
    return out


# ------------------------------------------------------------------ control 1
def _problems(design: Design) -> tuple[RiccatiProblem, RiccatiProblem]:
    t1 = design.table1
    paper = riccati_problem_control1(t1.rho, t1.beta_min, t1.R, np.asarray(t1.Q, float), t1.K_i, "eq20")
    adm = riccati_problem_control1(t1.rho, t1.beta_min, t1.R, np.asarray(design.admissible.Q, float), t1.K_i,
                                   "eq20.admissible")
    return paper, adm


def riccati_P(design: Design) -> tuple[np.ndarray, str, list[str]]:
    """``P`` used by the runs, the setting it comes from, and the verdicts.

    Raises
    ------
    SolverError
        When neither Table 1's nor the admissible setting gives a checked ``P > 0``.
    """
    return checked_P(*_problems(design))


def runs(design: Design) -> list[Run]:
    """Proposed control 1, compared control 1 and the passive seat, on each road."""
    _check_roads(design)
    t1, t2, fz = design.table1, design.table2, design.fuzzy
    P, _, _ = riccati_P(design)
    spec = fuzzy_spec(design)

    def proposed(plant: Model) -> Controller:
        return control1(plant, P, spec=spec, K=t1.K_i, R=t1.R, beta=t1.beta, beta_min=t1.beta_min,
                        gamma={"gamma_f": t1.gamma_f, "gamma_g": t1.gamma_g, "gamma_D": t1.gamma_D,
                               "gamma_beta": t1.gamma_beta},
                        g_hat0=fz.g_hat0, g_min=fz.g_min, Delta_phi=delta_phi(t1.beta, t1.theta_plus, t1.theta_minus),
                        Delta_delta=t1.delta, bb_min=fz.bb_min, adapt_beta=fz.adapt_beta)

    def compared_P() -> np.ndarray:
        if np.allclose(t2.Q, t1.Q) and t2.rho == t1.rho and t2.beta_min == t1.beta_min and t2.R == t1.R:
            return P
        return _compared_P(design)

    return road_runs(design, "proposed1", proposed, compared_P)


def _compared_P(design: Any) -> np.ndarray:
    t2 = design.table2
    paper = riccati_problem_control1(t2.rho, t2.beta_min, t2.R, np.asarray(t2.Q, float), t2.K_i, "eq20.table2")
    adm = riccati_problem_control1(t2.rho, t2.beta_min, t2.R, np.asarray(design.admissible.Q, float), t2.K_i,
                                   "eq20.table2.admissible")
    return checked_P(paper, adm)[0]


@records_origin(NAME)
def certification(design: Design, identified: Any = None) -> CertificationProblem:
    """Conditions of control 1 at Table 1, and the Riccati-like equation (20) (Table 1 and admissible)."""
    t1 = design.table1
    Q = np.asarray(t1.Q, float)
    point = {"K1": t1.K_i[0], "K2": t1.K_i[1], "rho": t1.rho, "beta_min": t1.beta_min, "R": t1.R,
             "Q11": Q[0, 0], "Q12": Q[0, 1], "Q22": Q[1, 1], "g_min": design.fuzzy.g_min, "m_s": design.plant.m_s}
    paper, adm = _problems(design)
    findings = riccati_findings(paper, 2 / t1.rho**2, t1.beta_min, t1.R, ("2/rho^2", "beta_min"))
    _, setting, verdicts = riccati_P(design)
    findings.extend(admissible_findings(design, "(20)", setting, verdicts))
    findings.append("Compared control 1 (Table 2) has the same rho, beta_min, Q and R, hence the same (20).")
    t2 = design.table2
    findings.append(f"Compared control 1: K_i = {list(t2.K_i)} gives A - B K^T with eigenvalues "
                    f"{np.round(np.linalg.eigvals(A_CHAIN - B_CHAIN @ np.asarray(t2.K_i).reshape(1, 2)), 6).tolist()}.")
    return CertificationProblem(design=NAME, point=point, conditions=conditions_control1() + [projection_condition()],
                                box_gains=("K1", "K2", "rho", "beta_min", "R"), riccati=[paper, adm],
                                findings=findings,
                                extra={"A": A_CHAIN.tolist(), "B": B_CHAIN.tolist(),
                                       "M22_table1": float(paper.M[1, 1]), "run_setting": setting})
