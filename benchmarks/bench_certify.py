"""Timing of the certification kernels (no asserts on time).

* LMI form (cvxpy + CLARABEL) for chain-of-integrator plants n = 2..32
  (A = shift - I, B = e_n, M = -B B^T, Q = I: an LQR-type Riccati inequality;
  the undamped chain of integrators makes CLARABEL fail from n = 16 on, P being too ill-conditioned);
* the Hamiltonian Riccati solve for the same data;
* the exact certificate (rational P > 0, exact residual, Routh-Hurwitz of A + M P) for n <= 16.

Run: ``.venv/bin/python benchmarks/bench_certify.py``
"""
from __future__ import annotations

import time

import numpy as np

from idkit.certification.problem import RiccatiProblem
from idkit.errors import SolverError
from idkit.certification.exact import riccati_certificate
from idkit.certification.lmi import solve_lmi
from idkit.certification.riccati import solve_riccati


def chain(n: int) -> RiccatiProblem:
    A = np.diag(np.ones(n - 1), 1) - np.eye(n)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return RiccatiProblem(f"chain{n}", A, -B @ B.T, np.eye(n))


def main() -> None:
    print(f"{'n':>3} {'riccati [s]':>12} {'lmi [s]':>9} {'lmi ok':>7} {'exact [s]':>10} {'exact ok':>9} "
          f"{'lmi/riccati':>12}")
    solve_lmi(chain(2), exact=False)  # warm-up (imports, canonicalisation caches)
    for n in (2, 4, 8, 12, 16, 24, 32):
        p = chain(n)
        t0 = time.perf_counter()
        s = solve_riccati(p)
        tr = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            ok = str(solve_lmi(p, exact=False).feasible)
        except SolverError:
            ok = "fail"
        tl = time.perf_counter() - t0
        te, eok = float("nan"), "-"
        if n <= 16 and s.P is not None:
            t0 = time.perf_counter()
            c = riccati_certificate(p.A, p.M, p.Q, s.P)
            te = time.perf_counter() - t0
            eok = str(bool(c["P_positive_definite"] and c["closed_loop"]["hurwitz"]))
        print(f"{n:>3} {tr:>12.4f} {tl:>9.3f} {ok:>7} {te:>10.3f} {eok:>9} {tl / tr:>12.0f}")


if __name__ == "__main__":
    main()
