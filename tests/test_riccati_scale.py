"""Riccati solver and exact imaginary-axis test at scale (issue 21 s.3).

References: scipy.linalg.solve_continuous_are (a different algorithm: QZ on the extended pencil) where
its answer passes a residual check written here, closed forms (decoupled scalar equations rotated by a
random orthogonal matrix), numpy's eigenvalues, and the rational Sturm count for the root count.
Speed is measured in benchmarks/bench_certify.py --riccati-scale, not here.
"""
from __future__ import annotations

from fractions import Fraction

import flint
import numpy as np
import pytest
import scipy.linalg as sla

import idkit.certification.exact as exact
from idkit.certification.exact import hamiltonian_axis_proof
from idkit.certification.problem import RiccatiProblem
from idkit.certification.riccati import solve_riccati
from riccati_cases import near_uncontrollable, random_lqr


def _rel_residual(A: np.ndarray, M: np.ndarray, Q: np.ndarray, P: np.ndarray) -> float:
    terms = (A.T @ P, P @ A, P @ M @ P, Q)
    return float(np.linalg.norm(sum(terms)) / sum(np.linalg.norm(t) for t in terms))


def _rotated_scalars(a: np.ndarray, m: np.ndarray, q: np.ndarray, seed: int):
    """U diag(.) U^T data of decoupled scalar equations m p^2 + 2 a p + q = 0, and the closed-form P."""
    U, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((a.size, a.size)))
    disc = a * a - m * q
    with np.errstate(invalid="ignore"):
        p = (-a - np.sqrt(disc)) / m  # the root with a + m p = -sqrt(disc) < 0 (nan where disc < 0)
    rot = lambda v: U @ np.diag(v) @ U.T  # noqa: E731
    return rot(a), rot(m), rot(q), rot(p), U


@pytest.mark.parametrize("n,m,seed", [(8, 2, 0), (20, 3, 1), (40, 8, 2), (60, 15, 3)])
def test_random_stabilisable_against_scipy(n, m, seed):
    A, B, Q = random_lqr(n, m, seed)
    M = -B @ B.T
    s = solve_riccati(RiccatiProblem("lqr", A, M, Q))
    assert s.status == "solved" and s.exists, s.reason
    # our own checks, recomputed here
    assert np.array_equal(s.P, s.P.T)
    assert _rel_residual(A, M, Q, s.P) <= 1e-10
    cl = np.linalg.eigvals(A + M @ s.P)
    assert np.max(cl.real) < 0
    np.testing.assert_allclose(np.sort_complex(s.closed_loop_eigenvalues), np.sort_complex(cl), rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(np.sort_complex(s.hamiltonian_eigenvalues),
                               np.sort_complex(np.linalg.eigvals(np.block([[A, M], [-Q, -A.T]]))), rtol=1e-7, atol=1e-9)
    X = sla.solve_continuous_are(A, B, Q, np.eye(m))
    assert _rel_residual(A, M, Q, X) <= 1e-10  # scipy's answer is a reference only where it passes the same check
    assert np.linalg.norm(s.P - X) / np.linalg.norm(X) <= 1e-8


def test_rotated_closed_form_n100():
    rng = np.random.default_rng(7)
    n = 100
    a = rng.uniform(-2, 2, n)
    m = -rng.uniform(0.5, 2, n)
    q = rng.uniform(0.1, 3, n)
    A, M, Q, P, _ = _rotated_scalars(a, m, q, seed=8)
    s = solve_riccati(RiccatiProblem("rot", A, M, Q))
    assert s.status == "solved", s.reason
    assert np.linalg.norm(s.P - P) / np.linalg.norm(P) <= 1e-10
    # closed loop A + M P = U diag(-sqrt(a^2 - m q)) U^T
    np.testing.assert_allclose(np.sort(s.closed_loop_eigenvalues.real), np.sort(-np.sqrt(a * a - m * q)), rtol=1e-9)
    assert s.forward_error_estimate < 1e-10


def test_imaginary_pair_at_n40_is_refuted_with_checkable_brackets():
    # scalar block a = 0, m = 1, q = 1: H = [[0, 1], [-1, 0]] has the simple pair +-i (p^2 + 1 = 0 has no real root).
    # A simple imaginary eigenvalue of a Hamiltonian matrix stays on the axis under Hamiltonian perturbations,
    # so the rounded, rotated data keeps it: q(t) has a root near t = -1.
    rng = np.random.default_rng(11)
    n = 40
    a = np.concatenate([[0.0], rng.uniform(-2, -0.5, n - 1)])
    m = np.concatenate([[1.0], -rng.uniform(0.5, 2, n - 1)])
    q = np.concatenate([[1.0], rng.uniform(0.1, 3, n - 1)])
    A, M, Q, _, _ = _rotated_scalars(a, m, q, seed=12)
    ev = np.linalg.eigvals(np.block([[A, M], [-Q, -A.T]]))
    assert np.min(np.abs(ev.real)) < 1e-8  # numpy sees the pair near +-i
    ax = hamiltonian_axis_proof(A, M, Q)
    assert ax["on_axis"] and ax["roots_nonpositive"] == 1 and not ax["zero_root"]
    # re-check the stored bracket independently (Fractions, Horner): q changes sign on it, around t = -1
    coeffs = [Fraction(c) for c in ax["q"]]
    (lo, hi), = [(Fraction(x), Fraction(y)) for x, y in ax["negative_root_brackets"]]

    def qval(t: Fraction) -> Fraction:
        v = Fraction(0)
        for c in reversed(coeffs):
            v = v * t + c
        return v

    assert lo < hi < 0 and (qval(lo) > 0) != (qval(hi) > 0)
    assert lo < Fraction(-1) + Fraction(1, 10**6) and hi > Fraction(-1) - Fraction(1, 10**6)
    s = solve_riccati(RiccatiProblem("axis", A, M, Q))
    assert s.status == "no_solution" and not s.exists and s.P is None
    assert "proved exactly" in s.reason


def test_axis_count_agrees_with_the_rational_sturm_count():
    # small integer data: axis eigenvalues (including 0 and repeated ones) are common
    rng = np.random.default_rng(3)
    on = 0
    for _ in range(120):
        n = int(rng.integers(1, 6))
        A = rng.integers(-2, 3, (n, n)).astype(float)
        S1, S2 = rng.integers(-1, 2, (n, n)), rng.integers(-1, 2, (n, n))
        M, Q = (S1 + S1.T) * float(rng.integers(0, 2)), (S2 + S2.T) * float(rng.integers(0, 2))
        ax = hamiltonian_axis_proof(A, M, Q)
        qp = flint.fmpq_poly([flint.fmpq(Fraction(c).numerator, Fraction(c).denominator) for c in ax["q"]])
        g = qp.gcd(qp.derivative()) if qp.degree() > 0 else flint.fmpq_poly([1])
        f = qp // g if g.degree() > 0 else qp
        zero = f[0] == 0
        if zero:
            f = f // flint.fmpq_poly([0, 1])
        count = int(zero) + (exact._sturm_count_nonpositive(f) if f.degree() > 0 else 0)
        assert ax["roots_nonpositive"] == count
        assert ax["zero_root"] == zero
        on += ax["on_axis"]
    assert 20 <= on <= 100  # both verdicts are exercised


def test_sturm_fallback_gives_the_same_verdict(monkeypatch):
    # Table 1 of do2020 (q(t) = t^2 - 2 c t + 2 c, c < 0: one root t < 0) with the ball isolation disabled
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    M, Q = np.diag([0.0, -3.0]), -2 * np.eye(2)
    fast = hamiltonian_axis_proof(A, M, Q)
    monkeypatch.setattr(exact, "_ROOT_PRECISIONS", ())
    slow = hamiltonian_axis_proof(A, M, Q)
    assert fast["on_axis"] and slow["on_axis"] and fast["roots_nonpositive"] == slow["roots_nonpositive"] == 1
    assert slow["negative_root_brackets"] is None and "Sturm" in slow["method"]


def test_near_uncontrollable_n30_is_inconclusive_with_the_exact_test():
    # delta = 1e-12: P ~ 1/delta^2, the stable subspace is numerically not a graph; H has no axis eigenvalue
    # (its eigenvalues near the axis are those of A, which are off it), so nothing may be claimed.
    A, B, Q = near_uncontrollable(30, 1e-12)
    M = -B @ B.T
    s = solve_riccati(RiccatiProblem("nu", A, M, Q))
    assert s.status == "inconclusive" and not s.exists
    assert s.axis_proof is not None and not s.axis_proof["on_axis"]
    assert "no stabilising solution exists" not in s.reason
    # with delta = 1e-3 the float route succeeds and agrees with scipy
    A, B, Q = near_uncontrollable(30, 1e-3)
    s = solve_riccati(RiccatiProblem("nu", A, -B @ B.T, Q))
    assert s.status == "solved"
    X = sla.solve_continuous_are(A, B, Q, np.eye(2))
    assert np.linalg.norm(s.P - X) / np.linalg.norm(X) <= 1e-8


def test_above_the_exact_limit_the_skip_is_stated():
    A, B, Q = near_uncontrollable(45, 0.0)  # uncontrollable unstable mode: no stabilising solution
    M = -B @ B.T
    s = solve_riccati(RiccatiProblem("nu", A, M, Q))
    assert s.status == "inconclusive" and s.axis_proof is None
    assert "skipped: n = 45 above the exact limit exact_max_n = 40" in s.reason
    assert "no stabilising solution exists" not in s.reason
    s2 = solve_riccati(RiccatiProblem("nu", A, M, Q), exact_max_n=45)
    assert s2.status == "inconclusive" and s2.axis_proof is not None and not s2.axis_proof["on_axis"]


def test_lyapunov_from_schur_against_scipy():
    from idkit.certification.riccati import _lyapunov_schur, _real_schur

    rng = np.random.default_rng(5)
    F = rng.standard_normal((30, 30)) - 8 * np.eye(30)
    C = rng.standard_normal((30, 30))
    T, U, w = _real_schur(F)
    np.testing.assert_allclose(np.sort_complex(w), np.sort_complex(np.linalg.eigvals(F)), rtol=1e-10)
    X = U @ _lyapunov_schur(T, U, C) @ U.T
    np.testing.assert_allclose(F @ X + X @ F.T, C, atol=1e-10)
    np.testing.assert_allclose(X, sla.solve_continuous_lyapunov(F, C), rtol=1e-9, atol=1e-12)
