"""Timing of the certification kernels (no asserts on time).

* LMI form (cvxpy + CLARABEL) for chain-of-integrator plants n = 2..32
  (A = shift - I, B = e_n, M = -B B^T, Q = I: an LQR-type Riccati inequality;
  the undamped chain of integrators makes CLARABEL fail from n = 16 on, P being too ill-conditioned);
* the Hamiltonian Riccati solve for the same data, against scipy.linalg.solve_continuous_are
  (same data, same run: the ratio is the fair figure);
* the exact certificate (rational P > 0, exact residual, Routh-Hurwitz of A + M P) for n <= 16.

* the CAREX collection (tests/carex_cases.py, examples 1-19; 20 with ``--carex20``):
  solve_riccati against scipy.linalg.solve_continuous_are, per example and in total.

* whole certificates (``idkit certify``, end to end in a fresh process: imports, the scenario's
  measurement run, box search and final verification, then ``idkit verify``) of the output-feedback
  li2020 design and of teleop, against the code of commit ``c7d6a6e`` (exported by ``git archive``
  into a temporary folder and run the same way, in the same run); the boxes found are compared.

Run: ``.venv/bin/python benchmarks/bench_certify.py [--carex20] [--certificates-only] [--no-baseline]``
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla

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


def _best(f, reps: int = 3) -> float:
    t = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        t = min(t, time.perf_counter() - t0)
    return t


def carex_table(with20: bool) -> None:
    """solve_riccati vs scipy.linalg.solve_continuous_are on the CAREX examples (best of 3, 1 for n > 64)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from carex_cases import carex

    print(f"\n{'carex':>5} {'n':>4} {'ours [s]':>9} {'scipy [s]':>10} {'ours/scipy':>11} {'status':>13} {'rel.res':>8}")
    tot_o = tot_s = 0.0
    for k in range(1, 21 if with20 else 20):
        c = carex(k)
        if c is None:
            continue
        p = RiccatiProblem(f"carex{k}", c.A, c.M, c.Q)
        reps = 1 if c.n > 64 else 3
        to = _best(lambda: solve_riccati(p), reps)
        ts = _best(lambda: sla.solve_continuous_are(c.A, c.B, c.Q, c.R), reps)
        s = solve_riccati(p)
        tot_o, tot_s = tot_o + to, tot_s + ts
        print(f"{k:>5} {c.n:>4} {to:>9.4f} {ts:>10.4f} {to / ts:>11.1f} {s.status:>13} {s.relative_residual:>8.1e}")
    print(f"{'total':>5} {'':>4} {tot_o:>9.3f} {tot_s:>10.3f} {tot_o / tot_s:>11.1f}")


def main() -> None:
    print(f"{'n':>3} {'riccati [s]':>12} {'scipy care [s]':>15} {'ric/scipy':>10} {'lmi [s]':>9} {'lmi ok':>7} "
          f"{'exact [s]':>10} {'exact ok':>9} {'lmi/riccati':>12}")
    solve_lmi(chain(2), exact=False)  # warm-up (imports, canonicalisation caches)
    for n in (2, 4, 8, 12, 16, 24, 32):
        p = chain(n)
        tr = _best(lambda: solve_riccati(p))
        s = solve_riccati(p)
        B = -p.M[:, -1:]  # M = -B B^T with B = e_n
        ts = _best(lambda: sla.solve_continuous_are(p.A, B, p.Q, np.eye(1)))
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
        print(f"{n:>3} {tr:>12.4f} {ts:>15.4f} {tr / ts:>10.1f} {tl:>9.3f} {ok:>7} {te:>10.3f} {eok:>9} "
              f"{tl / tr:>12.0f}")
    carex_table("--carex20" in sys.argv[1:])


CERT_DESIGNS = ("design/li2020_piezo_of.toml", "design/teleop_bnftsmc.toml")
BASELINE = "c7d6a6e"


def _timed(cmd: list[str], cwd: Path, pythonpath: Path) -> tuple[float, int]:
    import os
    import subprocess

    env = dict(os.environ, PYTHONPATH=str(pythonpath))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, proc.returncode


def certificate_table(baseline: bool = True) -> None:
    """``idkit certify`` of the OF and teleop designs: this code against commit c7d6a6e, same run."""
    import json
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="idkit-bench-") as tmp:
        old = Path(tmp) / "old"
        old.mkdir()
        if baseline:
            subprocess.run(f"git archive {BASELINE} | tar -x -C {old}", shell=True, cwd=root, check=True)
        print(f"\n{'design':<28} {'certify [s]':>12} {'verify [s]':>11} {'old ' + BASELINE + ' [s]':>17} "
              f"{'speed-up':>9} {'box rel. diff':>14}  verdicts")
        for d in CERT_DESIGNS:
            new_out = Path(tmp) / (Path(d).stem + ".new.json")
            t_new, rc_new = _timed([sys.executable, "-m", "idkit.cli.main", "certify", d, "--out", str(new_out)],
                                   root, root)
            t_ver, rc_ver = _timed([sys.executable, "-m", "idkit.cli.main", "verify", str(new_out)], root, root)
            new = json.loads(new_out.read_text())
            t_old, diff, v_old = float("nan"), float("nan"), "-"
            if baseline:
                old_out = Path(tmp) / (Path(d).stem + ".old.json")
                t_old, _ = _timed([sys.executable, "-m", "idkit.cli", "certify", d, "--out", str(old_out)],
                                  old, old)
                oc = json.loads(old_out.read_text())
                v_old = oc["verdict"]
                nb, ob = new["gain_set"].get("box") or {}, oc["gain_set"].get("box") or {}
                diff = max((abs(nb[g][i] - ob[g][i]) / max(abs(ob[g][i]), 1e-12) for g in ob if g in nb
                            for i in (0, 1)), default=float("nan"))
            print(f"{Path(d).stem:<28} {t_new:>12.2f} {t_ver:>11.2f} {t_old:>17.2f} {t_old / t_new:>9.1f} "
                  f"{diff:>14.2g}  new {new['verdict']} (verify rc {rc_ver}), old {v_old}")


if __name__ == "__main__":
    if "--certificates-only" not in sys.argv:
        main()
    certificate_table(baseline="--no-baseline" not in sys.argv)
