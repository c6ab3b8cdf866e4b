"""LMI form against the Riccati solution; independent checks; Q < 0 bounds nothing."""
from __future__ import annotations

import numpy as np

from idkit.certification.problem import RiccatiProblem
from idkit.certification.lmi import LMI_DOES_NOT_PROVE, solve_lmi
from idkit.certification.riccati import solve_riccati

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])


def test_lmi_lqr_approaches_stabilising_solution():
    # every P with A'P + PA - PBB'P + Q <= 0 satisfies P >= P_stab; maximal X = P^-1 gives P close to P_stab
    prob = RiccatiProblem("lqr", A2, -B2 @ B2.T, np.eye(2))
    r = solve_lmi(prob)
    s = solve_riccati(prob)
    assert r.feasible and r.form == "X" and not r.bounds_nothing
    assert np.linalg.eigvalsh(r.P - s.P).min() > -1e-6
    np.testing.assert_allclose(r.P, s.P, atol=1e-3)
    assert r.exact["P_positive_definite"] and r.exact["strict_inequality"]["holds"]


def test_lmi_hinf_feasible_iff_riccati_exists():
    A = -np.eye(2)
    for c, expect in ((0.8, True), (1.3, False)):
        prob = RiccatiProblem("hinf", A, c * B2 @ B2.T, np.eye(2))
        assert solve_lmi(prob).feasible is expect
        assert solve_riccati(prob).exists is expect


def test_lmi_form_P_with_positive_M():
    prob = RiccatiProblem("hinf", -np.eye(2), 0.5 * B2 @ B2.T, np.eye(2))
    r = solve_lmi(prob, form="P")
    assert r.feasible and not r.conservative
    Ric = prob.A.T @ r.P + r.P @ prob.A + r.P @ prob.M @ r.P + prob.Q
    assert np.linalg.eigvalsh(Ric).max() < 0 and np.linalg.eigvalsh(r.P).min() > 0


def test_negative_Q_trivially_feasible_but_bounds_nothing():
    c = 2 / 0.65**2 - 0.65 / 0.1
    prob = RiccatiProblem("eq20", A2, c * B2 @ B2.T, -2 * np.eye(2))
    r = solve_lmi(prob)
    assert r.feasible and r.bounds_nothing and r.conservative
    assert not solve_riccati(prob).exists  # the equation itself has no solution
    assert "bounds nothing" in LMI_DOES_NOT_PROVE
