"""Random and constructed Riccati data shared by tests/test_riccati_scale.py and benchmarks/bench_certify.py."""
from __future__ import annotations

import numpy as np


def random_lqr(n: int, m: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, Q)``: A with spectral radius about 1 (unstable modes included), m inputs, ``Q = C^T C / n + I / 100``."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((n // 2 + 1, n))
    return A, B, C.T @ C / n + 1e-2 * np.eye(n)


def near_uncontrollable(n: int, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, Q)``: a stable random part plus the unstable mode ``x_n' = x_n + delta u_1``.

    Stabilisable iff ``delta != 0``; the stabilising ``P`` grows like ``1 / delta^2``.
    """
    rng = np.random.default_rng(0)
    A = np.zeros((n, n))
    A[:n - 1, :n - 1] = rng.standard_normal((n - 1, n - 1)) / np.sqrt(n) - 1.5 * np.eye(n - 1)
    A[-1, -1] = 1.0
    B = np.zeros((n, 2))
    B[:n - 1] = rng.standard_normal((n - 1, 2))
    B[-1, 0] = delta
    return A, B, np.eye(n)
