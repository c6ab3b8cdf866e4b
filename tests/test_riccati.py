"""Riccati solver against closed forms, a no-solution case and a plausible non-solution our checks catch."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from idkit.certification.problem import RiccatiProblem
from idkit.errors import ModelError
from idkit.certification.riccati import hinf_norm, matrix_sign, riccati_residual, solve_riccati, structured_conditions

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])


def _table1_like(rho: float = 0.65, beta_min: float = 0.65, R: float = 0.1) -> RiccatiProblem:
    c = 2 / rho**2 - beta_min / R
    return RiccatiProblem("eq20", A2, c * B2 @ B2.T, -2 * np.eye(2))


def test_double_integrator_lqr_closed_form():
    # A'P + PA - P B B' P + I = 0: P = [[sqrt3, 1], [1, sqrt3]] (solve the 3 scalar equations by hand)
    s = solve_riccati(RiccatiProblem("lqr", A2, -B2 @ B2.T, np.eye(2)))
    s3 = np.sqrt(3.0)
    assert s.exists and s.stabilizing and s.positive_definite and s.symmetric
    np.testing.assert_allclose(s.P, [[s3, 1.0], [1.0, s3]], rtol=1e-12)
    assert s.residual < 1e-12
    assert np.all(s.closed_loop_eigenvalues.real < 0)


@pytest.mark.parametrize("a,m,q", [(-1.0, 0.5, 1.0), (2.0, -3.0, 0.5), (-0.3, -1.0, -0.02), (1.0, -2.0, 4.0)])
def test_decoupled_scalar_closed_forms(a, m, q):
    # diagonal 2x2 with two independent scalar equations m p^2 + 2 a p + q = 0, stabilising root: a + m p < 0
    def root(a, m, q):
        disc = a * a - m * q
        p = (-a - np.sqrt(disc)) / m  # a + m p = -sqrt(disc) < 0
        return p

    A = np.diag([a, 2 * a])
    M = np.diag([m, m])
    Q = np.diag([q, q])
    s = solve_riccati(RiccatiProblem("diag", A, M, Q))
    assert s.exists
    np.testing.assert_allclose(np.diag(s.P), [root(a, m, q), root(2 * a, m, q)], rtol=1e-10)
    assert abs(s.P[0, 1]) < 1e-12
    assert s.positive_definite == bool(np.all(np.diag(s.P) > 0))


def test_no_real_solution_imaginary_axis():
    # scalar 2 a p + m p^2 + q = 0 with a^2 < m q has no real root; H eigenvalues are +-i sqrt(m q - a^2)
    s = solve_riccati(RiccatiProblem("none", np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]])))
    assert not s.exists and s.P is None
    assert "imaginary axis" in s.reason
    np.testing.assert_allclose(np.sort(np.abs(s.hamiltonian_eigenvalues.imag)), [np.sqrt(0.75)] * 2, rtol=1e-12)


def test_a_plausible_non_solution_is_caught_by_our_checks():
    # A candidate P that a solver could plausibly hand back for Table 1: the stabilising LQR solution of
    # the neighbouring admissible problem (Q = +2 I), in closed form for the double integrator
    # A'P + PA + c P e2 e2' P + 2 I = 0 with c < 0, entry by entry: c p12^2 + 2 = 0, p11 + c p12 p22 = 0,
    # 2 p12 + c p22^2 + 2 = 0, so p12 = sqrt(-2/c), p22 = sqrt(-(2 p12 + 2)/c), p11 = -c p12 p22.  (Older scipy releases returned such an indefinite non-solution for Table 1 without
    # error; scipy 1.17 raises instead.  Neither behaviour is relied on here.)
    prob = _table1_like()
    c = float(prob.M[1, 1])
    assert c < 0
    p12 = np.sqrt(-2.0 / c)
    p22 = np.sqrt(-(2.0 * p12 + 2.0) / c)
    P = np.array([[-c * p12 * p22, p12], [p12, p22]])
    # it solves the admissible equation (our residual helper against the closed form) ...
    assert np.linalg.norm(riccati_residual(prob.A, prob.M, 2 * np.eye(2), P)) < 1e-10
    # ... and not Table 1's: the residual there is exactly -4 I, which our checks must see
    np.testing.assert_allclose(riccati_residual(prob.A, prob.M, prob.Q, P), -4 * np.eye(2), atol=1e-10)
    from idkit.certification.exact import riccati_certificate

    cert = riccati_certificate(prob.A, prob.M, prob.Q, P)
    assert cert["shifted_inequality"]["Q_minus_rI_positive_definite"] is False
    s = solve_riccati(prob)
    assert not s.exists and s.P is None
    assert "imaginary axis" in s.reason
    assert s.status == "no_solution" and s.axis_proof is not None and s.axis_proof["on_axis"]


def test_table1_axis_proof_matches_hand_derivation():
    # H v = s v with v = (x1, x2, y1, y2), A = [[0,1],[0,0]], M = diag(0, c), Q = -2 I gives x2 = s x1,
    # c y2 = s x2, 2 x1 = s y1, 2 x2 - y1 = s y2, hence s^4 - 2 c s^2 + 2 c = 0: q(t) = t^2 - 2 c t + 2 c.
    # For c < 0, q(0) = 2 c < 0 and q(t) -> +inf as t -> -inf, so q has a root t < 0: eigenvalues +-i sqrt(-t).
    # This holds for every c < 0, so the verdict does not hinge on the rounding of c = 2/rho^2 - beta_min/R.
    from fractions import Fraction

    from idkit.certification.exact import hamiltonian_axis_proof

    prob = _table1_like()
    c = Fraction(repr(float(prob.M[1, 1])))
    assert c < 0
    ax = hamiltonian_axis_proof(prob.A, prob.M, prob.Q)
    assert [Fraction(v) for v in ax["q"]] == [2 * c, -2 * c, Fraction(1)]
    assert ax["on_axis"] and ax["roots_nonpositive"] == 1


def test_structured_conditions_table1_no_pd_solution():
    sc = structured_conditions(A2, B2, 2 / 0.65**2, 0.65, 0.1, -2 * np.eye(2), names=("2/rho^2", "beta_min"))
    assert sc.M_sign == "nsd" and sc.Q_sign == "nd"
    assert sc.admits_pd_solution is False
    assert any("no positive-definite solution" in t for t in sc.statements)


def test_structured_conditions_lqr_case_exists():
    # beta_min / R > 2 / rho^2 and Q > 0: LQR-type, a PD stabilising solution exists
    sc = structured_conditions(A2, B2, 2 / 0.65**2, 0.65, 0.1, 2 * np.eye(2))
    assert sc.admits_pd_solution is True
    c = 2 / 0.65**2 - 0.65 / 0.1
    s = solve_riccati(RiccatiProblem("eq20", A2, c * B2 @ B2.T, 2 * np.eye(2)))
    assert s.exists and s.positive_definite


def test_hinf_bound_is_the_threshold():
    # M = c B B^T >= 0, Q = I, A = -I: solution exists iff ||(sI-A)^-1 B||_inf < 1/sqrt(c); here the norm is 1
    A = -np.eye(2)
    assert hinf_norm(A, B2, np.eye(2)) == pytest.approx(1.0, rel=1e-6)
    for c, expect in ((0.9, True), (1.1, False)):
        sc = structured_conditions(A, B2, c, 0.0, 1.0, np.eye(2))
        assert sc.admits_pd_solution is expect
        s = solve_riccati(RiccatiProblem("hinf", A, c * B2 @ B2.T, np.eye(2)))
        assert s.exists is expect


def test_nonpositive_stabilising_solution_reported():
    # Q < 0, M >= 0: stabilising solution exists but is negative definite
    s = solve_riccati(RiccatiProblem("neg", -np.eye(2), 0.5 * np.eye(2), -np.eye(2)))
    assert s.exists and s.stabilizing and not s.positive_definite
    assert matrix_sign(s.P) == "nd"


def test_bad_input_raises():
    with pytest.raises(ModelError):
        solve_riccati(RiccatiProblem("bad", A2, np.array([[0.0, 1.0], [0.0, 0.0]]), np.eye(2)))
