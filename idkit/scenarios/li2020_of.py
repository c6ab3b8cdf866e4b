"""Li et al. 2020, Section IV case (ii): output feedback (Theorem 2), design/li2020_piezo_of.toml.

Runs: ``proposed`` (high-gain observer (26)-(29), law (33) with tanh, TDE
(16), laws (34)-(37), auxiliary system (38); only ``x1`` measured),
``proposed_h<h>`` for ``[tde] extra_h``, ``bounded_disturbance`` (the same
without TDE) and ``pid``.

Certification: Remark 5 at the design point with ``beta = (eps l2)^2`` from
``[certification] beta``; the largest ``beta`` (and ``eps l2``) for which every
Remark 5 condition holds; ``kappa_1``, ``C_1`` (53)-(54) and the radius of
Omega (55); optionally (``measure = true``) the observer error
``sup |x2_hat - x2|`` after the transient measured on the proposed run, which
is what ``sqrt(beta)`` has to bound.
"""
from __future__ import annotations

import math
from decimal import ROUND_CEILING, Decimal
from dataclasses import dataclass, field

import numpy as np

from idkit.errors import DesignError
from idkit.certification.problem import CertificationProblem, records_origin
from idkit.certification.conditions import FLOAT
from idkit.controllers.li2020 import largest_admissible, omega_radius, output_feedback, remark5_conditions
from idkit.design import nonnegative, one_of, positive
from idkit.scenario import Run
from idkit.scenarios.li2020_common import (Baselines, Initial, Pid, Plant, Reference, Simulation, Tde, check_box_gains,
                            plant_constants, reference_values, scheme_runs)

__all__ = ["NAME", "Gains", "Observer", "Estimates", "Certification", "Design", "runs", "certification",
           "controller_gains"]

NAME = "li2020_piezo_of"


@dataclass(frozen=True)
class Gains:
    """Section IV gains of the output-feedback scheme (paper symbols; ``varsigma`` is the paper's zeta)."""

    c1: float = positive(10.0)
    c21: float = positive(0.4)
    d1: float = positive(1.0)
    Kv1: float = positive(1.0)
    K1: float = positive(10.0)
    sigma1: float = positive(0.01)
    gamma_D1: float = positive(0.001)
    gamma_F1: float = positive(1e-5)
    gamma_M1: float = positive(0.001)
    gamma_B1: float = positive(0.01)
    sigma_D: float = positive(35.0)
    sigma_F: float = positive(2.1)
    sigma_M: float = positive(145.0)
    sigma_B: float = positive(2.0)
    varsigma: float = positive(0.1)


@dataclass(frozen=True)
class Observer:
    """High-gain observer (28)-(29): ``eps`` (Section IV) and ``lambda1`` (not given by the paper)."""

    eps: float = positive(0.0197)
    lambda1: float = positive(1.0)


@dataclass(frozen=True)
class Estimates:
    """Initial estimates, auxiliary state and observer states."""

    D_hat: float = 0.2
    F_hat: float = 1.3
    M_hat: float = 0.6
    B_hat: float = 0.8
    xi1: float = 0.02
    omega1: float = 0.2
    omega2: float = 0.0


@dataclass(frozen=True)
class Certification:
    """Unknown constants of Remark 5 / (54), the certified-box search and the observer measurement.

    ``beta_source``: ``"a_priori"`` certifies at ``beta`` (the design's estimate); ``"measured"`` at the
    square of ``sup |x2_hat - x2|`` after the transient measured on the proposed run (needs ``measure``).
    """

    beta: float = nonnegative(0.0095)
    B: float = nonnegative(0.01)
    box_gains: tuple[str, ...] = ("c1", "c21", "d1", "Kv1", "K1", "sigma_D", "sigma_F", "sigma_M", "sigma_B")
    measure: bool = True
    beta_source: str = one_of("a_priori", "measured")


@dataclass(frozen=True)
class Design:
    """Schema of design/li2020_piezo_of.toml."""

    scenario: str
    plant: Plant = field(default_factory=Plant)
    initial: Initial = field(default_factory=Initial)
    reference: Reference = field(default_factory=Reference)
    simulation: Simulation = field(default_factory=Simulation)
    tde: Tde = field(default_factory=Tde)
    gains: Gains = field(default_factory=Gains)
    observer: Observer = field(default_factory=Observer)
    initial_estimates: Estimates = field(default_factory=Estimates)
    pid: Pid = field(default_factory=Pid)
    baselines: Baselines = field(default_factory=Baselines)
    certification: Certification = field(default_factory=Certification)


def controller_gains(design: Design) -> dict[str, float]:
    """All gains of :func:`~idkit.controllers.li2020.output_feedback` from the design."""
    return {**design.gains.__dict__, "eps": design.observer.eps, "lambda1": design.observer.lambda1,
            **plant_constants(design.plant)}


def _initial(design: Design) -> dict[str, float]:
    return dict(design.initial_estimates.__dict__)


def runs(design: Design) -> list[Run]:
    """Proposed controller first, then the extra TDE delays and the baselines."""
    return scheme_runs(design, output_feedback, controller_gains(design), _initial(design), "li2020_of")


def _observer_error(design: Design) -> dict[str, float]:
    """``sup |x2_hat - x2|`` and ``sup |z1|`` after the transient, and ``sup |e_d|``, on the proposed run."""
    from idkit.simulation.runner import simulate_run

    res = simulate_run(runs(design)[0])
    after = res.time >= design.simulation.transient
    if not after.any():
        raise DesignError(f"simulation.t_final = {design.simulation.t_final:g} s ends before the observer transient "
                          f"(simulation.transient = {design.simulation.transient:g} s): nothing to measure",
                          key="simulation.transient")
    xt = float(np.max(np.abs(res.signals["x2_tilde"][after])))
    return {"x2_tilde_sup_after_transient": xt, "beta_measured": xt**2,
            "z1_sup_after_transient": float(np.max(np.abs(res.signals["e"][after]))),
            "e_d_sup_after_transient": float(np.max(np.abs(res.signals["e_d"][after]))),
            "x2_tilde_sup": float(np.max(np.abs(res.signals["x2_tilde"])))}


def _midpoint(v: object) -> float:
    """A plant value from an identified entry: the midpoint of ``(lo, hi)``, or the number itself."""
    if isinstance(v, (tuple, list)):
        return 0.5 * (float(v[0]) + float(v[1]))
    return float(v)  # type: ignore[arg-type]


@records_origin(NAME)
def certification(design: Design, identified: dict | None = None) -> CertificationProblem:
    """Remark 5 at the design point, the largest admissible ``beta``, and Omega of (55).

    Parameters
    ----------
    design : Design
        The design.
    identified : dict, optional
        Plant parameter values (``M, D, F, mu1``) replacing the design's in
        ``kappa_1`` and ``C_1`` (e.g. from ``idkit identify``).
    """
    g = controller_gains(design)
    cert = design.certification
    check_box_gains(cert.box_gains, g)
    plant_vals = {"M": design.plant.M, "D": design.plant.D, "F": design.plant.F, "mu1": design.plant.mu1}
    plant_vals.update({k: _midpoint(v) for k, v in (identified or {}).items() if k in plant_vals})
    ref = reference_values(design.reference)
    ini, est = design.initial, design.initial_estimates
    z1_0 = ini.x1 - ref["xd0"]
    z2_0 = ini.x2 - ref["xd1_0"] + design.gains.c1 * z1_0  # z2 = x2 - xd' - alpha1, alpha1 = -c1 z1
    gains_only = {k: v for k, v in g.items() if k not in ("mu1", "mu2", "u_max")}
    if cert.beta_source == "measured" and not cert.measure:
        raise DesignError("beta_source = \"measured\" needs measure = true (the observer error is measured on the "
                          "proposed run)", key="certification.beta_source")
    meas = _observer_error(design) if cert.measure else None
    beta = _round_up(meas["beta_measured"]) if cert.beta_source == "measured" and meas is not None else cert.beta
    point = {**gains_only, "beta": beta, **plant_vals, "B": cert.B, "xd_sup": ref["xd_sup"],
             "xdd_sup": ref["xdd_sup"], "z1_0": z1_0, "z2_0": z2_0, "xi1_0": est.xi1, "D_hat0": est.D_hat,
             "F_hat0": est.F_hat, "M_hat0": est.M_hat, "B_hat0": est.B_hat}
    conds = remark5_conditions()
    adm = largest_admissible(conds, point, "beta")
    # Remark 5's printed first condition, c1 - beta/2 - c1^2 beta/2^2 - c1 beta/2 > 0, for comparison
    c1 = design.gains.c1
    printed_a = c1 / (0.5 + c1**2 / 4 + c1 / 2)
    om = {k: float(v) for k, v in omega_radius(point, FLOAT).items()}
    eps = design.observer.eps
    extra: dict = {
        "beta_max": adm["sup"], "beta_max_ball": [adm["lower"], adm["upper"]], "beta_binding": adm["binding"],
        "beta_limits": adm["limits"], "beta_conditions_failing": adm["failing"],
        "eps_l2_max": math.sqrt(adm["sup"]) if adm["admissible"] else 0.0,
        "l2_max": math.sqrt(adm["sup"]) / eps if adm["admissible"] else 0.0,
        "beta_limit_remark5a_as_printed": printed_a,
        "beta_design": cert.beta, "B_design": cert.B,
        "beta_a_priori_estimate": (design.observer.lambda1 * eps * ref["xdd_sup"]) ** 2,
        "omega55": om, "z1_0": z1_0, "z2_0": z2_0,
    }
    findings = [
        f"Largest admissible beta = (eps l2)^2: {adm['sup']:.6g} (binding: {adm['binding']}), i.e. "
        f"eps l2 < {extra['eps_l2_max']:.6g}, l2 < {extra['l2_max']:.6g} at eps = {eps:g}."
        if adm["admissible"] else
        f"No beta >= 0 satisfies Remark 5 at these gains (failing: {', '.join(adm['failing'])}).",
        f"kappa_1 = {om['kappa1']:.4g} and C_1 = {om['C1']:.4g} at beta = {beta:.6g}, B = {cert.B:g} "
        f"(53)-(54); Omega of (55) has radius sqrt(Z) = {om['radius']:.4g} (V_2(0) = {om['V2_0']:.4g}; "
        f"limit of the comparison bound sqrt(2 C_1/kappa_1) = {om['radius_asymptotic']:.4g}), against "
        f"sup|x_d| = {ref['xd_sup']:g}.",
        "Remark 5's first condition prints c1^2 beta/2^2; the proof ((48), (52), (53)) has c1^2 beta/2, which is "
        f"used (limit on beta {adm['limits'].get('remark5.a', float('nan')):.6g}; as printed {printed_a:.6g}).",
        "(53) prints the last kappa_1 entry as 2 gamma_M1 (sigma_B - 1); V_1 of (39) weighs B~ with gamma_B1, "
        "which is used. In (51) the bound of -(sigma_B/2 - 1/2)(B - B~)^2 by -(sigma_B/2 - 1/2)(2B^2 + 2B~^2) "
        "has the wrong direction; the correct (B - B~)^2 >= B~^2/2 - B^2 keeps sigma_B > 1 but changes the "
        "B~ entry of kappa_1 to gamma_B1 (sigma_B - 1)/2 and the B^2 term of C_1 to (sigma_B - 1/2) B^2.",
    ]
    if meas is not None:
        extra.update(meas)
        ok = adm["admissible"] and meas["beta_measured"] < adm["sup"]
        findings.append(
            f"Measured on the proposed run: sup|x2_hat - x2| after {design.simulation.transient:g} s = "
            f"{meas['x2_tilde_sup_after_transient']:.4g} (beta = {meas['beta_measured']:.4g}, "
            f"{'below' if ok else 'not below'} the largest admissible {adm['sup']:.4g}); over the whole run "
            f"{meas['x2_tilde_sup']:.4g}; sup|z1| after the transient {meas['z1_sup_after_transient']:.4g}.")
    return CertificationProblem(design=NAME, point=point, conditions=conds, box_gains=tuple(cert.box_gains),
                                box_limits={k: (0.0, 1e3) for k in cert.box_gains}, findings=findings, extra=extra,
                                assumptions=[_beta_assumption(cert, beta, meas)])


def _round_up(x: float, digits: int = 3) -> float:
    """``x`` rounded up to ``digits`` significant decimal digits (a larger beta only tightens Remark 5).

    The measured beta comes from a float simulation; rounding it up keeps the certified point the same
    when a re-run differs in the last bits.
    """
    if not x > 0:
        return 0.0
    d = Decimal(repr(float(x)))
    q = Decimal(1).scaleb(d.adjusted() - digits + 1)
    return float((d / q).to_integral_value(rounding=ROUND_CEILING) * q)


def _beta_assumption(cert: Certification, beta: float, meas: dict[str, float] | None) -> str:
    """The sentence stating which ``beta = (eps l2)^2`` Remark 5 is checked at, and how to check the other."""
    if cert.beta_source == "measured":
        return (f"beta = (eps l2)^2 = {beta:g}: the square of sup|x2_hat - x2| after the transient measured on one "
                f"simulated run ({meas['beta_measured']:.6g}, extra.beta_measured) rounded up to 3 digits, not a "
                f"bound proved for every run")
    seen = ("" if meas is None else f"; measured on the proposed run: {meas['beta_measured']:.4g}"
            f"{' (above it)' if meas['beta_measured'] > beta else ''}")
    return (f"beta = (eps l2)^2 = {beta:g} assumed a priori (certification.beta{seen}); certify at the measured "
            f"value with --set certification.beta_source=measured")
