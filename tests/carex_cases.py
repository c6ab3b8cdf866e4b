"""The 20 CAREX examples (Benner, Laub & Mehrmann 1995, continuous-time case) as plain matrices.

P. Benner, A. J. Laub, V. Mehrmann, "A collection of benchmark examples for the
numerical solution of algebraic Riccati equations I: continuous-time case",
Tech. Report SPC 95_23, TU Chemnitz-Zwickau, 1995.  The equation is

    0 = Q + A^T X + X A - X B R^-1 B^T X,

i.e. idkit's ``A^T P + P A + P M P + Q = 0`` with ``M = -B R^-1 B^T``.

Parameters are the ones scipy's own tests use (scipy/linalg/tests/test_solvers.py),
which are the collection's defaults except where noted per case:

* carex 8: scipy uses ``eps = 1e-6`` (collection default ``1e-8``);
* carex 10: scipy uses ``Q = I`` (the collection has ``Q = eps^2 I``; that
  variant is :func:`carex10_collection`, with its closed-form solution).

Examples 6, 18 and 20 are data sets (a jet-engine model, a finite element
heat-flow model, a 421-state vehicle string).  6 and 20 are only available as
data: they are read from the copy scipy ships with its test suite
(``scipy/linalg/tests/data/carex_*_data.npz``) and are ``None`` when that
directory is not installed.  15, 18 and 19 are built here from the
collection's formulas (and cross-checked against scipy's copy in the tests).

Closed-form stabilising solutions given by the collection are attached as
``X`` (carex 1, 2, 7, 9, 11, 12, 16, and ``X[0, n-1] = sqrt(Q0 R)`` for 17).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg as sla

__all__ = ["CarexCase", "carex", "all_cases", "carex10_collection", "scipy_carex_data"]

_DATA = Path(scipy.__file__).parent / "linalg" / "tests" / "data"


@dataclass(frozen=True)
class CarexCase:
    """One CAREX example: ``0 = Q + A^T X + X A - X B R^-1 B^T X``.

    Attributes
    ----------
    number : int
        Example number in the collection (1..20).
    A, B, Q, R : ndarray
        Data (``R`` as an ``m x m`` matrix).
    X : ndarray or None
        Closed-form stabilising solution when the collection gives one.
    note : str
        What the example is meant to stress.
    X_corner : float or None
        Carex 17 only: the known entry ``X[0, n-1]``.
    """

    number: int
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    X: np.ndarray | None = None
    note: str = ""
    X_corner: float | None = None

    @property
    def M(self) -> np.ndarray:
        """``M = -B R^-1 B^T`` (idkit's sign convention), symmetrised."""
        G = self.B @ np.linalg.solve(self.R, self.B.T)
        return -(G + G.T) / 2

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]


def scipy_carex_data(k: int) -> dict[str, np.ndarray] | None:
    """Matrices of carex ``k`` from scipy's test-data copy, or None when scipy's tests are not installed."""
    f = _DATA / f"carex_{k}_data.npz"
    if not f.exists():
        return None
    with np.load(f) as d:
        return {key: np.array(d[key], dtype=float) for key in d.files}


def _m(x: object) -> np.ndarray:
    return np.atleast_2d(np.asarray(x, dtype=float))


def _c15(l: int = 20) -> tuple[np.ndarray, ...]:
    # string of high-speed vehicles: n = 2 l - 1, positions/velocities interleaved
    n = 2 * l - 1
    A = np.zeros((n, n))
    B = np.zeros((n, l))
    C = np.zeros((l - 1, n))
    for i in range(l - 1):
        k, j = 2 * i, 2 * i + 1
        A[k, k] = -1.0
        A[j, k] = 1.0
        A[j, j + 1] = -1.0
        B[k, i] = 1.0
        C[i, j] = 1.0
    A[n - 1, n - 1] = -1.0
    B[n - 1, l - 1] = 1.0
    return A, B, 10.0 * C.T @ C, np.eye(l)


def _hat_integral(i: int, n: int, lo: float, hi: float) -> float:
    """Integral over [lo, hi] of the i-th (1-based) hat function on the uniform grid with step 1/(n+1)."""
    h = 1.0 / (n + 1)
    a, b = max((i - 1) * h, lo), min((i + 1) * h, hi)
    if a >= b:
        return 0.0
    mid = i * h
    total = 0.0
    # rising part on [(i-1)h, ih]: phi = t/h - (i-1); falling part on [ih, (i+1)h]: phi = (i+1) - t/h
    ra, rb = a, min(b, mid)
    if ra < rb:
        total += (rb**2 - ra**2) / (2 * h) - (i - 1) * (rb - ra)
    fa, fb = max(a, mid), b
    if fa < fb:
        total += (i + 1) * (fb - fa) - (fb**2 - fa**2) / (2 * h)
    return total


def _c18(n: int = 100, alpha: float = 0.01, beta: float = 1.0, gamma: float = 1.0,
         b_int: tuple[float, float] = (0.2, 0.3), c_int: tuple[float, float] = (0.2, 0.3)) -> tuple[np.ndarray, ...]:
    # heat flow in a thin rod, linear finite elements: Gram matrix Mg, stiffness K, A = Mg^-1 (alpha K)
    e = np.ones(n - 1)
    Mg = (np.diag(e, -1) + 4 * np.eye(n) + np.diag(e, 1)) / (6 * (n + 1))
    K = (n + 1) * (np.diag(e, -1) - 2 * np.eye(n) + np.diag(e, 1))
    A = np.linalg.solve(Mg, alpha * K)
    b = np.array([beta * _hat_integral(i, n, *b_int) for i in range(1, n + 1)])
    c = np.array([gamma * _hat_integral(i, n, *c_int) for i in range(1, n + 1)])
    B = np.linalg.solve(Mg, b).reshape(n, 1)
    return A, B, np.outer(c, c), np.eye(1)


def _c19(l: int = 30, mu: float = 4.0, kappa: float = 1.0, delta: float = 4.0) -> tuple[np.ndarray, ...]:
    # l masses coupled by springs, forces at both ends: n = 2 l, m = 2
    d = np.r_[1.0, 2.0 * np.ones(l - 2), 1.0]
    T = np.diag(d) - np.diag(np.ones(l - 1), 1) - np.diag(np.ones(l - 1), -1)
    A = np.block([[np.zeros((l, l)), np.eye(l)], [-kappa * T / mu, -delta / mu * np.eye(l)]])
    B = np.zeros((2 * l, 2))
    B[l, 0] = 1.0 / mu
    B[2 * l - 1, 1] = -1.0 / mu
    return A, B, np.eye(2 * l), np.eye(2)


def carex(k: int) -> CarexCase | None:
    """Example ``k`` (1..20) of the collection; None for a data example whose data is not installed.

    Parameters
    ----------
    k : int
        Example number.

    Returns
    -------
    CarexCase or None
    """
    if k == 1:
        return CarexCase(1, _m([[0, 1], [0, 0]]), _m([[0], [1]]), np.diag([1.0, 2.0]), _m(1),
                         X=_m([[2, 1], [1, 2]]), note="Laub 1979, Ex. 1")
    if k == 2:
        return CarexCase(2, _m([[4, 3], [-4.5, -3.5]]), _m([[1], [-1]]), _m([[9, 6], [6, 4]]), _m(1),
                         X=(1 + np.sqrt(2)) * _m([[9, 6], [6, 4]]), note="Laub 1979, Ex. 2")
    if k == 3:
        A = _m([[0, 1, 0, 0], [0, -1.89, 0.39, -5.53], [0, -0.034, -2.98, 2.43], [0.034, -0.0011, -0.99, -0.21]])
        B = _m([[0, 0], [0.36, -1.6], [-0.95, -0.032], [0.03, 0]])
        Q = _m([[2.313, 2.727, 0.688, 0.023], [2.727, 4.271, 1.148, 0.323], [0.688, 1.148, 0.313, 0.102],
                [0.023, 0.323, 0.102, 0.083]])
        return CarexCase(3, A, B, Q, np.eye(2), note="Beale & Shafai 1989, gyro")
    if k == 4:
        A = np.zeros((8, 8))
        diag = [-0.991, -1.051, -1.118, -1.548, -1.64, -1.721, -1.823, -1.943]
        sup = [0.529, 0.596, 0.596, 0.718, 0.799, 0.901, 1.021]
        sub = [0.522, 0.522, 0.522, 0.922, 0.922, 0.922, 0.922]
        A += np.diag(diag) + np.diag(sup, 1) + np.diag(sub, -1)
        B = 0.001 * _m([[3.84, 4.00, 37.60, 3.08, 2.36, 2.88, 3.08, 3.00],
                        [-2.88, -3.04, -2.80, -2.32, -3.32, -3.82, -4.12, -3.96]]).T
        Q12 = _m([[0.5, 0, 0, 0.1], [0.1, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 0, 0]])
        Q = np.block([[np.eye(4), Q12], [Q12.T, 0.1 * np.eye(4)]])
        return CarexCase(4, A, B, Q, np.eye(2), note="binary distillation column")
    if k == 5:
        A = _m([[-4.019, 5.12, 0, 0, -2.082, 0, 0, 0, 0.87],
                [-0.346, 0.986, 0, 0, -2.34, 0, 0, 0, 0.97],
                [-7.909, 15.407, -4.069, 0, -6.45, 0, 0, 0, 2.68],
                [-21.816, 35.606, -0.339, -3.87, -17.8, 0, 0, 0, 7.39],
                [-60.196, 98.188, -7.907, 0.34, -53.008, 0, 0, 0, 20.4],
                [0, 0, 0, 0, 94.0, -147.2, 0, 53.2, 0],
                [0, 0, 0, 0, 0, 94.0, -147.2, 0, 0],
                [0, 0, 0, 0, 0, 12.8, 0, -31.6, 0],
                [0, 0, 0, 0, 12.8, 0, 0, 18.8, -31.6]])
        B = np.zeros((9, 3))
        B[:5, 0] = [0.010, 0.003, 0.009, 0.024, 0.068]
        B[:5, 1] = [-0.011, -0.021, -0.059, -0.162, -0.445]
        B[0, 2] = -0.151
        return CarexCase(5, A, B, np.eye(9), np.eye(3), note="tubular ammonia reactor")
    if k in (6, 20):
        d = scipy_carex_data(k)
        if d is None:
            return None
        note = "J-100 jet engine (n = 30)" if k == 6 else "string of 211 vehicles (n = 421), badly scaled"
        return CarexCase(k, d["A"], d["B"], (d["Q"] + d["Q"].T) / 2, np.atleast_2d(d["R"]), note=note)
    if k == 7:
        e = 1e-6
        s = np.sqrt(1 + e**2)
        s2 = 2 + s
        X = _m([[(1 + s) / e**2, 1 / s2], [1 / s2, (1 - e**2 / s2**2) / 4]])
        return CarexCase(7, _m([[1, 0], [0, -2]]), _m([[e], [0]]), np.ones((2, 2)), _m(1), X=X,
                         note="eps = 1e-6: nearly unstabilisable, X11 ~ 2e12")
    if k == 8:
        e = 1e-6
        return CarexCase(8, np.diag([-0.1, -0.02]), _m([[0.1, 0], [0.001, 0.01]]), _m([[100, 1000], [1000, 10000]]),
                         _m([[1 + e, 1], [1, 1]]), note="eps = 1e-6 (scipy; collection default 1e-8): R nearly singular")
    if k == 9:
        e = 1e6
        s = np.sqrt(1 + 2 * e)
        return CarexCase(9, _m([[0, e], [0, 0]]), _m([[0], [1]]), np.eye(2), _m(1), X=_m([[s / e, 1], [1, s]]),
                         note="eps = 1e6: badly scaled A")
    if k == 10:
        e = 1e-7
        return CarexCase(10, _m([[1 + e, 1], [1, 1 + e]]), np.eye(2), np.eye(2), np.eye(2),
                         note="eps = 1e-7, Q = I as in scipy's tests (see carex10_collection)")
    if k == 11:
        return CarexCase(11, _m([[3, 1], [4, 2]]), _m([[1], [1]]), _m([[-11, -5], [-5, -2]]), _m(1),
                         X=_m([[2, 1], [1, 1]]),
                         note="eps = 0: A - G X = [[0,-1],[1,0]], so the symmetric solution X is not stabilising")
    if k == 12:
        e = 1e6
        C = np.eye(3) - (2 / 3) * np.ones((3, 3))
        A = e * (C @ np.diag([1.0, 2.0, 3.0]) @ C)
        Q = C @ np.diag([1 / e, 1, e]) @ C
        dd = e**2
        xd = [dd + np.sqrt(1 + dd**2), 2 * dd + np.sqrt(e + 4 * dd**2), 3 * dd + e * np.sqrt(1 + 9 * dd)]
        return CarexCase(12, A, np.eye(3), (Q + Q.T) / 2, e * np.eye(3), X=C @ np.diag(xd) @ C,
                         note="eps = 1e6: ||X|| ~ 1e12, ill-conditioned")
    if k == 13:
        e = 1e-6
        A = _m([[0, 0.4, 0, 0], [0, 0, 0.345, 0], [0, -0.524 / e, -0.465 / e, 0.262 / e], [0, 0, 0, -1 / e]])
        return CarexCase(13, A, _m([[0], [0], [0], [1 / e]]), np.diag([1.0, 0, 1.0, 0]), _m(1),
                         note="eps = 1e-6: stiff, eigenvalues from 1e-1 to 1e6")
    if k == 14:
        e = 1e-6
        A = _m([[-e, 1, 0, 0], [-1, -e, 0, 0], [0, 0, e, 1], [0, 0, -1, e]])
        return CarexCase(14, A, np.ones((4, 1)), np.ones((4, 4)), _m(1),
                         note="eps = 1e-6: eigenvalues of A at -+1e-6 +- i")
    if k == 15:
        A, B, Q, R = _c15()
        return CarexCase(15, A, B, Q, R, note="string of 20 high-speed vehicles (n = 39)")
    if k == 16:
        n = 64
        A = np.diag(np.ones(n - 1), -1) - 2 * np.eye(n) + np.diag(np.ones(n - 1), 1)
        A[0, n - 1] = A[n - 1, 0] = 1.0
        cv = np.cos(2 * np.pi * np.arange(n) / n)
        su = -2 + 2 * cv + np.sqrt(5 - 8 * cv + 4 * cv**2)
        X = np.real(sla.toeplitz(np.fft.fft(su) / n))
        return CarexCase(16, A, np.eye(n), np.eye(n), np.eye(n), X=X, note="n = 64, circulant A")
    if k == 17:
        n = 21
        A = np.diag(np.ones(n - 1), 1)
        B = np.zeros((n, 1))
        B[n - 1, 0] = 1.0
        Q = np.zeros((n, n))
        Q[0, 0] = 1.0
        return CarexCase(17, A, B, Q, _m(1), X_corner=1.0,
                         note="n = 21 integrator chain: ||X|| ~ 1e9 range of magnitudes (X[0, n-1] = 1)")
    if k == 18:
        A, B, Q, R = _c18()
        return CarexCase(18, A, B, Q, R, note="heat flow in a thin rod, n = 100 (dense A)")
    if k == 19:
        A, B, Q, R = _c19()
        return CarexCase(19, A, B, Q, R, note="30 masses and springs, n = 60")
    raise ValueError(f"carex has examples 1..20, not {k}")


def carex10_collection(e: float = 1e-7) -> CarexCase:
    """Carex 10 as the collection defines it (``Q = eps^2 I``), with its closed-form solution."""
    d1 = e + 1
    x1 = (2 * d1 + np.sqrt(2 * d1**2 + 2) + np.sqrt(2) * e) / 2
    x2 = x1 / (x1 - d1)
    return CarexCase(10, _m([[d1, 1], [1, d1]]), np.eye(2), e**2 * np.eye(2), np.eye(2),
                     X=_m([[x1, x2], [x2, x1]]), note="collection's Q = eps^2 I")


def all_cases() -> list[CarexCase]:
    """Every available example, in order (6 and 20 missing when scipy's test data is not installed)."""
    return [c for c in (carex(k) for k in range(1, 21)) if c is not None]
