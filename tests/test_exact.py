"""Exact rational checks against matrices with known definiteness and spectra."""
from __future__ import annotations

import numpy as np

from idkit.certification.exact import (check_riccati_certificate, exact_hurwitz, exact_positive_definite, hamiltonian_axis_proof,
                         rationalize, riccati_certificate)
from idkit.certification.riccati import solve_riccati
from idkit.certification.problem import RiccatiProblem

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])


def test_pd_known_matrices():
    assert exact_positive_definite([["2", "1"], ["1", "2"]])["positive_definite"]
    r = exact_positive_definite([["1", "2"], ["2", "1"]])  # eigenvalues 3, -1
    assert not r["positive_definite"] and r["failed_at"] == 1
    assert not exact_positive_definite([["1", "1"], ["1", "1"]])["positive_definite"]  # singular
    # Hilbert matrix: PD but nearly singular (condition ~1e13 for n = 8); floats struggle, rationals do not
    n = 8
    H = [[f"1/{i + j + 1}" for j in range(n)] for i in range(n)]
    assert exact_positive_definite(H)["positive_definite"]
    # ... and lowering one diagonal entry by the exact Schur complement makes it singular, one ulp more indefinite
    eps_pd = [["1", "1"], ["1", "1000000000000000001/1000000000000000000"]]
    eps_nd = [["1", "1"], ["1", "999999999999999999/1000000000000000000"]]
    assert exact_positive_definite(eps_pd)["positive_definite"]
    assert not exact_positive_definite(eps_nd)["positive_definite"]


def test_pd_matches_cholesky_on_random_matrices():
    rng = np.random.default_rng(3)
    for _ in range(40):
        n = int(rng.integers(1, 6))
        X = rng.normal(size=(n, n))
        S = X @ X.T - rng.uniform(0, 1.5) * np.eye(n)
        S = np.round(S, 6)
        w = np.linalg.eigvalsh(S).min()
        if abs(w) < 1e-6:
            continue
        assert exact_positive_definite(rationalize(S, symmetric=True))["positive_definite"] == (w > 0)


def test_hurwitz_against_eigenvalues():
    rng = np.random.default_rng(4)
    for _ in range(60):
        n = int(rng.integers(1, 6))
        X = rng.normal(size=(n, n)) - rng.uniform(0, 1) * np.eye(n)
        assert exact_hurwitz(X)["hurwitz"] == bool(np.linalg.eigvals(X).real.max() < 0)
    assert not exact_hurwitz(np.diag([-1.0, 0.0]))["hurwitz"]  # eigenvalue exactly on the axis
    assert not exact_hurwitz(np.array([[0.0, 1.0], [-1.0, 0.0]]))["hurwitz"]  # +-i


def test_exact_riccati_certificate_lqr():
    s = solve_riccati(RiccatiProblem("lqr", A2, -B2 @ B2.T, np.eye(2)))
    cert = riccati_certificate(A2, -B2 @ B2.T, np.eye(2), s.P)
    assert cert["P_positive_definite"] and cert["closed_loop"]["hurwitz"]
    assert cert["shifted_inequality"]["Q_minus_rI_positive_definite"]
    from fractions import Fraction
    assert Fraction(cert["residual_bound"]) < Fraction(1, 10**12)
    # an equation solution is not a strict-inequality certificate with any margin above its residual
    c2 = riccati_certificate(A2, -B2 @ B2.T, np.eye(2), s.P, margin="1/1000000")
    assert not c2["strict_inequality"]["holds"]
    assert check_riccati_certificate(cert) == []
    # tamper with P: the stored pivots and residual no longer match
    bad = dict(cert)
    bad["P"] = [row[:] for row in cert["P"]]
    bad["P"][0][0] = "2"
    assert check_riccati_certificate(bad)


def test_exact_strict_inequality_with_known_P():
    # A = -I, M = 0, Q = I: P = I gives A'P + PA + Q = -I < 0 exactly
    c = riccati_certificate(-np.eye(2), np.zeros((2, 2)), np.eye(2), np.eye(2), margin="1/2")
    assert c["strict_inequality"]["holds"] and c["residual_frobenius2"] == "2"
    c = riccati_certificate(-np.eye(2), np.zeros((2, 2)), np.eye(2), np.eye(2), margin="1")
    assert not c["strict_inequality"]["holds"]  # -I + I = 0 is not < 0


def test_hamiltonian_axis_exact():
    c = 2 / 0.65**2 - 0.65 / 0.1
    assert hamiltonian_axis_proof(A2, c * B2 @ B2.T, -2 * np.eye(2))["on_axis"]
    assert not hamiltonian_axis_proof(A2, -B2 @ B2.T, np.eye(2))["on_axis"]
    rng = np.random.default_rng(5)
    for _ in range(40):
        n = int(rng.integers(1, 4))
        A = rng.normal(size=(n, n))
        M = rng.normal(size=(n, n))
        Q = rng.normal(size=(n, n))
        M, Q = M + M.T, Q + Q.T
        e = np.linalg.eigvals(np.block([[A, M], [-Q, -A.T]]))
        assert hamiltonian_axis_proof(A, M, Q)["on_axis"] == bool(np.any(np.abs(e.real) < 1e-9))
