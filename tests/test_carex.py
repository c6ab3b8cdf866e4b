"""solve_riccati on the CAREX collection (Benner, Laub & Mehrmann 1995), against independent references.

For every example the solver must either return the stabilising solution,
checked here from scratch (relative residual, symmetry, closed-loop spectrum),
or refuse for a reason that is true.  References: the collection's closed-form
solutions, scipy.linalg.solve_continuous_are (where scipy's own answer passes
the same checks), and, for carex 11, an exact rational computation written here.
"""
from __future__ import annotations

import functools
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sla

from carex_cases import CarexCase, carex, carex10_collection, scipy_carex_data
from idkit.certification.problem import RiccatiProblem
from idkit.certification.riccati import solve_riccati

RTOL = 1e-10

# ||P - X|| / ||X|| allowed against a reference X that itself passes the checks.  The stabilising solution is
# unique, so two accurate solvers agree up to the problem's condition; the loose entries are the examples
# the collection built to be ill-conditioned (the reason is given).
AGREE = {
    14: 1e-2,  # closed loop at -5e-13 +- i: the Lyapunov operator has separation ~1e-12, forward error ~1e-4
    17: 1e-6,  # ||X|| ~ 2.4e9 with X[0, n-1] = 1: entries over nine decades
    20: 1e-4,  # badly scaled (||A|| ~ 3e11)
}


def _problem(c: CarexCase) -> RiccatiProblem:
    return RiccatiProblem(f"carex{c.number}", c.A, c.M, c.Q)


def _rel_residual(c: CarexCase, P: np.ndarray) -> float:
    # written independently of idkit: the CARE in the collection's own form 0 = Q + A'X + XA - X B R^-1 B' X
    K = np.linalg.solve(c.R, c.B.T @ P)
    terms = [c.A.T @ P, P @ c.A, P @ c.B @ K, c.Q]
    R = terms[0] + terms[1] - terms[2] + terms[3]
    return float(np.linalg.norm(R) / sum(np.linalg.norm(t) for t in terms))


def _check_solution(c: CarexCase, P: np.ndarray) -> None:
    assert np.all(np.isfinite(P))
    assert np.array_equal(P, P.T)
    assert _rel_residual(c, P) <= RTOL
    Acl = c.A - c.B @ np.linalg.solve(c.R, c.B.T @ P)
    # eigenvalues of the balanced closed loop (balancing is a similarity, so this is the same spectrum)
    Ab = sla.matrix_balance(Acl, permute=False)[0]
    assert np.max(np.linalg.eigvals(Ab).real) < 0


@functools.lru_cache(maxsize=None)
def _scipy_reference_k(k: int) -> np.ndarray | None:
    c = carex(k)
    return None if c is None else _scipy_reference(c)


def _scipy_reference(c: CarexCase) -> np.ndarray | None:
    """scipy's answer, used only when it passes the same checks (for some examples it does not)."""
    X = sla.solve_continuous_are(c.A, c.B, c.Q, c.R)
    try:
        _check_solution(c, (X + X.T) / 2)
    except AssertionError:
        return None
    return (X + X.T) / 2


FAST = [k for k in range(1, 20) if k != 11]


@pytest.mark.parametrize("k", FAST)
def test_carex_solved_and_checked(k):
    c = carex(k)
    if c is None:
        pytest.skip(f"carex {k} data (scipy's test data) not installed")
    s = solve_riccati(_problem(c))
    assert s.exists and s.status == "solved", s.reason
    _check_solution(c, s.P)
    assert s.relative_residual <= RTOL and s.stabilizing
    tol = AGREE.get(k, 1e-8)
    if c.X is not None:
        assert np.linalg.norm(s.P - c.X) / np.linalg.norm(c.X) <= tol
    if c.X_corner is not None:
        assert s.P[0, -1] == pytest.approx(c.X_corner, rel=tol)
    X = _scipy_reference_k(k)
    if X is not None:
        assert np.linalg.norm(s.P - X) / np.linalg.norm(X) <= tol


def test_scipy_reference_is_used_where_it_is_accurate():
    # guard against the comparison above silently never running: scipy passes the checks on most examples
    used = [k for k in FAST if _scipy_reference_k(k) is not None]
    assert len(used) >= 12, used


def test_carex11_refused_with_exact_proof():
    # eps = 0: the symmetric solution X = [[2,1],[1,1]] gives A - B B' X = [[0,-1],[1,0]], eigenvalues +-i.
    # Independent exact check: X solves the equation exactly, and H is similar to blockdiag(A_c, -A_c'),
    # so H has the eigenvalues +-i and no stabilising solution exists.
    c = carex(11)
    A, M, Q, X = (np.array([[Fraction(v) for v in row] for row in m.tolist()], dtype=object)
                  for m in (c.A, c.M, c.Q, c.X))
    R = A.T.dot(X) + X.dot(A) + X.dot(M).dot(X) + Q
    assert all(v == 0 for v in R.ravel())
    Ac = A + M.dot(X)
    assert Ac[0, 0] + Ac[1, 1] == 0 and Ac[0, 0] * Ac[1, 1] - Ac[0, 1] * Ac[1, 0] == 1  # s^2 + 1
    s = solve_riccati(_problem(c))
    assert not s.exists and s.status == "no_solution" and s.P is None
    assert s.axis_proof is not None and s.axis_proof["on_axis"]
    assert "proved exactly" in s.reason and "imaginary axis" in s.reason
    # scipy returns a matrix with a tiny residual and a float-Hurwitz closed loop: only the exact test refutes it
    Xs = sla.solve_continuous_are(c.A, c.B, c.Q, c.R)
    assert _rel_residual(c, Xs) < 1e-12
    assert abs(np.max(np.linalg.eigvals(c.A + c.M @ Xs).real)) < 1e-6


def test_carex14_near_axis_decided_exactly():
    s = solve_riccati(_problem(carex(14)))
    assert s.status == "solved" and s.closed_loop_margin < 1e-11
    assert s.axis_proof is not None and not s.axis_proof["on_axis"]
    assert s.forward_error_estimate > 1e-8  # ill-conditioned: reported, not hidden


def test_carex10_collection_variant_closed_form():
    c = carex10_collection()
    s = solve_riccati(_problem(c))
    assert s.exists
    _check_solution(c, s.P)
    np.testing.assert_allclose(s.P, c.X, rtol=1e-9)


@pytest.mark.parametrize("k", [1, 3, 7, 9, 12, 13, 14])
@pytest.mark.parametrize("alpha", [1e-8, 1e8])
def test_time_scaling_invariance(k, alpha):
    # A -> alpha A, M -> alpha M, Q -> alpha Q leaves P unchanged: the verdict must not depend on the time unit
    c = carex(k)
    s0 = solve_riccati(_problem(c))
    s1 = solve_riccati(RiccatiProblem("scaled", alpha * c.A, alpha * c.M, alpha * c.Q))
    assert s1.status == s0.status == "solved"
    assert np.linalg.norm(s1.P - s0.P) / np.linalg.norm(s0.P) <= AGREE.get(k, 1e-8)


def test_time_scaling_keeps_the_refusal():
    c = carex(11)
    s = solve_riccati(RiccatiProblem("scaled", 1e6 * c.A, 1e6 * c.M, 1e6 * c.Q))
    assert s.status == "no_solution"


@pytest.mark.parametrize("k", [15, 18, 19])
def test_builders_match_scipy_transcription(k):
    d = scipy_carex_data(k)
    if d is None:
        pytest.skip("scipy's test data not installed")
    c = carex(k)
    for name in ("A", "B", "Q", "R"):
        ref = np.atleast_2d(d[name])
        assert np.max(np.abs(getattr(c, name) - ref)) <= 1e-13 * max(1.0, float(np.max(np.abs(ref))))


@pytest.mark.slow
def test_carex20_large_badly_scaled():
    c = carex(20)
    if c is None:
        pytest.skip("carex 20 data (scipy's test data) not installed")
    s = solve_riccati(_problem(c))
    assert s.exists and s.status == "solved", s.reason
    _check_solution(c, s.P)
    # lightly damped modes of A (-0.034 +- 42749i) stay in the closed loop: near the axis in relative terms
    assert s.near_axis and s.axis_proof is None and "opposite semidefinite signs" in s.reason
    X = _scipy_reference(c)  # scipy's residual is about 4e-5 here, so it is not a reference
    if X is not None:
        assert np.linalg.norm(s.P - X) / np.linalg.norm(X) <= AGREE[20]


def test_not_a_graph_is_inconclusive_not_no_solution():
    # A = 1, M = 0, Q = 0: H = diag(1, -1) has no imaginary eigenvalue, its stable subspace span(e2) is not a
    # graph; A + M P = 1 for every P, so indeed nothing stabilises, but the solver has no proof of that: it must
    # say inconclusive, and must not claim "no stabilising solution exists"
    s = solve_riccati(RiccatiProblem("graph", np.array([[1.0]]), np.array([[0.0]]), np.array([[0.0]])))
    assert not s.exists and s.status == "inconclusive" and s.P is None
    assert "no stabilising solution exists" not in s.reason
    assert s.axis_proof is not None and not s.axis_proof["on_axis"]


def test_large_on_axis_case_is_flagged_and_refuted_exactly():
    # carex 11 next to a 41-state LQR chain (n = 43 > exact_max_n): floats alone cannot tell it from a solvable
    # neighbour; the solver flags it (near_axis, no exact test), and the exact test (the certifier runs it for
    # every equation) refutes it.  With exact_max_n raised the solver refutes it itself.
    from idkit.certification.exact import hamiltonian_axis_proof

    c = carex(11)
    m = 41
    A2 = np.diag(np.ones(m - 1), 1) - np.eye(m)
    B2 = np.eye(m)[:, -1:]
    A, M, Q = sla.block_diag(c.A, A2), sla.block_diag(c.M, -B2 @ B2.T), sla.block_diag(c.Q, np.eye(m))
    s = solve_riccati(RiccatiProblem("emb", A, M, Q))
    assert s.near_axis and s.axis_proof is None and "not excluded" in s.reason
    assert hamiltonian_axis_proof(A, M, Q)["on_axis"]
    s2 = solve_riccati(RiccatiProblem("emb", A, M, Q), exact_max_n=50)
    assert s2.status == "no_solution" and not s2.exists
