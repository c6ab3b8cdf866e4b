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

* ``--riccati-scale`` (this table only): the exact imaginary-axis test
  (:func:`idkit.certification.exact.hamiltonian_axis_proof`) at n = 10..60 against the rational Sturm count it
  replaced (run on the same q, n <= 30), and ``solve_riccati`` at n = 20..150 on random stabilisable LQR problems and
  on a near-uncontrollable n = 30 case against ``scipy.linalg.solve_continuous_are`` (same data, interleaved, best
  of 3) and against the solver of commit ``10dd65e`` (loaded from git, same run); the solver table is then
  repeated in a fresh process with ``OPENBLAS_NUM_THREADS=1`` (``--default-threads-only`` leaves that out).  The BLAS
  thread setting and the load are printed: on a loaded 2-core machine OpenBLAS's worker threads make every
  BLAS/LAPACK call vary by 10x and more, and a solver making many short calls suffers most.

Run: ``.venv/bin/python benchmarks/bench_certify.py [--carex20] [--certificates-only] [--no-baseline]``,
``.venv/bin/python benchmarks/bench_certify.py --riccati-scale [--default-threads-only]``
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


RICCATI_BASELINE = "10dd65e"


def _old_module(rel: str, name: str):
    """Module ``rel`` (a path in the repository) of commit :data:`RICCATI_BASELINE`, imported as ``name``."""
    import importlib.util
    import subprocess
    import tempfile

    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "show", f"{RICCATI_BASELINE}:{rel}"], cwd=root, capture_output=True, text=True,
                         check=True).stdout
    path = Path(tempfile.mkdtemp(prefix="idkit-bench-")) / f"{name}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _old_solver():
    """``solve_riccati`` of commit :data:`RICCATI_BASELINE`, calling that commit's exact axis test (Sturm count)."""
    ric = _old_module("idkit/certification/riccati.py", "riccati_old")
    ex = _old_module("idkit/certification/exact.py", "exact_old")
    key = "idkit.certification.exact"

    def solve(p: RiccatiProblem):
        new = sys.modules[key]
        sys.modules[key] = ex  # the old solver imports the axis test inside the call
        try:
            return ric.solve_riccati(p)
        finally:
            sys.modules[key] = new

    return solve


def _rel_residual(A, M, Q, P) -> float:
    terms = (A.T @ P, P @ A, P @ M @ P, Q)
    return float(np.linalg.norm(sum(terms)) / sum(np.linalg.norm(t) for t in terms))


def _interleaved(fs: dict, reps: int = 3) -> dict:
    """Best time of each callable over ``reps`` interleaved rounds (load changes hit all of them alike)."""
    best = {k: float("inf") for k in fs}
    for _ in range(reps):
        for k, f in fs.items():
            if best[k] > 5.0 and best[k] < float("inf"):
                continue  # one run of a slow case is enough
            t0 = time.perf_counter()
            try:
                f()
            except Exception:  # noqa: BLE001 - scipy raises LinAlgError on hard cases; the time still counts
                pass
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def axis_scale_table() -> None:
    """hamiltonian_axis_proof at n = 10..60; the rational Sturm count it replaced, on the same q, for n <= 30."""
    import flint

    from idkit.certification import exact

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from riccati_cases import random_lqr

    print(f"\n{'n':>4} {'axis proof [s]':>15} {'on_axis':>8} {'old Sturm count [s]':>20} {'old/new':>8}")
    for n in (10, 20, 30, 40, 60):
        A, B, Q = random_lqr(n, max(1, n // 10), n)
        t0 = time.perf_counter()
        ax = exact.hamiltonian_axis_proof(A, -B @ B.T, Q)
        tn = time.perf_counter() - t0
        to = float("nan")
        if n <= 30:
            q = flint.fmpq_poly([flint.fmpq(*map(int, (c.split("/") + ["1"])[:2])) for c in ax["q"]])
            g = q.gcd(q.derivative())
            t0 = time.perf_counter()
            count = exact._sturm_count_nonpositive(q // g if g.degree() > 0 else q)
            to = time.perf_counter() - t0
            assert count == ax["roots_nonpositive"]
        print(f"{n:>4} {tn:>15.3f} {str(ax['on_axis']):>8} {to:>20.3f} {to / tn:>8.0f}")


def riccati_scale_table() -> None:
    """solve_riccati vs scipy.linalg.solve_continuous_are and vs the solver of RICCATI_BASELINE, same data."""
    import os

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from riccati_cases import near_uncontrollable, random_lqr

    old = _old_solver()
    print(f"\nBLAS threads: OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'case':<22} {'ours [s]':>9} {'scipy [s]':>10} {'ours/scipy':>11} {RICCATI_BASELINE + ' [s]':>12} "
          f"{'old/scipy':>10} {'status':>13} {'rel.res':>8} {'scipy rel.res':>14}")
    cases = [(f"random n={n} m={m} #{k}", *random_lqr(n, m, 100 * n + k)) for n, m in
             ((20, 3), (50, 5), (100, 10), (100, 25), (150, 15)) for k in range(2)]
    cases.append(("near-uncontr. n=30", *near_uncontrollable(30, 1e-12)))
    ratios = []
    for name, A, B, Q in cases:
        M = -B @ B.T
        p = RiccatiProblem(name, A, M, Q)
        R = np.eye(B.shape[1])
        t = _interleaved({"ours": lambda: solve_riccati(p), "scipy": lambda: sla.solve_continuous_are(A, B, Q, R),
                          "old": lambda: old(p)})
        s = solve_riccati(p)
        try:
            srr = f"{_rel_residual(A, M, Q, sla.solve_continuous_are(A, B, Q, R)):.1e}"
        except np.linalg.LinAlgError:
            srr = "raises"
        ours_rr = "-" if s.P is None else f"{_rel_residual(A, M, Q, s.P):.1e}"
        ratios.append(t["ours"] / t["scipy"])
        print(f"{name:<22} {t['ours']:>9.4f} {t['scipy']:>10.4f} {t['ours'] / t['scipy']:>11.2f} {t['old']:>12.4f} "
              f"{t['old'] / t['scipy']:>10.2f} {s.status:>13} {ours_rr:>8} {srr:>14}")
    print(f"ours/scipy: min {min(ratios):.2f}, max {max(ratios):.2f}")


def riccati_scale_one_thread() -> None:
    """The solver table again in a fresh process with ``OPENBLAS_NUM_THREADS=1`` (same run, same data)."""
    import os
    import subprocess

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    code = ("import sys; sys.path.insert(0, 'benchmarks'); import bench_certify as b; b.riccati_scale_table()")
    subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1], env=env, check=True)


if __name__ == "__main__":
    if "--riccati-scale" in sys.argv:
        axis_scale_table()
        riccati_scale_table()
        if "--default-threads-only" not in sys.argv:
            riccati_scale_one_thread()
        sys.exit(0)
    if "--certificates-only" not in sys.argv:
        main()
    certificate_table(baseline="--no-baseline" not in sys.argv)
