"""Benchmark of the closed-loop runner on the sun2018 scenario (002, Section 4).

1. The compiled block runner against a plain-Python RK4 loop of the same scheme (the same
   closed-loop vector field, evaluated per stage from Python, with the same Hermite history for
   the delays), 20 s at 1 ms, in the same run.  Both must agree to rounding.
2. 1,000 gain samples (k1, k2 ~ U[1, 3]) in one mapped call per block, as runs per second.

Run: ``.venv/bin/python benchmarks/bench_simulate.py [--samples N]``.
"""
from __future__ import annotations

import argparse
import math
import time

import casadi as ca
import numpy as np

from idkit.simulation.closedloop import assemble
from idkit.scenario import load_design
from idkit.simulation.runner import initial_state, parameter_vector, simulate_run, simulate_samples


def python_rk4(run) -> np.ndarray:
    """Plain-Python RK4 with a Python list history and cubic Hermite reads."""
    cl = assemble(run)
    f = ca.Function("f", [cl.t, cl.z, cl.P, cl.dval, cl.drate], [cl.zdot])
    dex = ca.Function("e", [cl.t, cl.z, cl.P], [ca.vertcat(*[d.expr for d in cl.delays])])
    zd = ca.SX.sym("zd", cl.z.numel())
    dexpr = ca.vertcat(*[d.expr for d in cl.delays])
    rate = ca.Function("r", [cl.t, cl.z, cl.P, zd], [ca.jacobian(dexpr, cl.t) + ca.mtimes(ca.jacobian(dexpr, cl.z), zd)])
    P = parameter_vector(run)
    z = initial_state(run)
    h = run.dt
    taus = [float(d.tau) for d in cl.delays]
    e0 = np.array(dex(0.0, z, P)).ravel()
    hv: list[np.ndarray] = []
    hr: list[np.ndarray] = []

    def read(s: float) -> tuple[np.ndarray, np.ndarray]:
        vals = np.empty(len(taus))
        rates = np.empty(len(taus))
        for j, tau in enumerate(taus):
            q = (s - tau) / h
            if q <= 0:
                vals[j], rates[j] = e0[j], 0.0
                continue
            i = math.floor(q - 1e-9)
            th = q - i
            if i < 0:  # interval [-h, 0]: constant history on the left, left-limit rate 0 at t = 0
                y0, m0, y1, m1 = e0[j], 0.0, hv[0][j], 0.0
                i = -1
            else:
                y0, m0, y1, m1 = hv[i][j], hr[i][j], hv[i + 1][j], hr[i + 1][j]
            th2, th3 = th * th, th * th * th
            vals[j] = (2 * th3 - 3 * th2 + 1) * y0 + (th3 - 2 * th2 + th) * h * m0 + (-2 * th3 + 3 * th2) * y1 \
                + (th3 - th2) * h * m1
            rates[j] = ((6 * th2 - 6 * th) * y0 + (3 * th2 - 4 * th + 1) * h * m0 + (-6 * th2 + 6 * th) * y1
                        + (3 * th2 - 2 * th) * h * m1) / h
        return vals, rates

    n = int(round(run.t_final / h))
    out = np.empty((n, len(z)))
    for k in range(n):
        t = k * h
        out[k] = z
        dv, dr = read(t)
        k1 = np.array(f(t, z, P, dv, dr)).ravel()
        hv.append(np.array(dex(t, z, P)).ravel())
        hr.append(np.array(rate(t, z, P, k1)).ravel())
        dv, dr = read(t + h / 2)
        k2 = np.array(f(t + h / 2, z + h / 2 * k1, P, dv, dr)).ravel()
        k3 = np.array(f(t + h / 2, z + h / 2 * k2, P, dv, dr)).ravel()
        dv, dr = read(t + h)
        k4 = np.array(f(t + h, z + h * k3, P, dv, dr)).ravel()
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1000)
    args = ap.parse_args()
    _, design = load_design("design/sun2018_blf.toml")
    from idkit.scenarios.sun2018 import runs

    run = runs(design)[0]
    simulate_run(run)  # warm the compile cache (compile time reported below)
    import shutil

    from idkit.simulation.compile import cache_dir

    shutil.rmtree(cache_dir(), ignore_errors=True)
    first = simulate_run(run)
    comp = first.metrics["compile_s"]
    best = min(simulate_run(run).metrics["integration_s"] for _ in range(3))
    t0 = time.perf_counter()
    ref = python_rk4(run)
    t_py = time.perf_counter() - t0
    vm = min(simulate_run(run, compile=False).metrics["integration_s"] for _ in range(2))
    agree = float(np.max(np.abs(ref - first.states)))
    print(f"sun2018, 20 s at 1 ms ({first.metrics['steps']} steps)")
    print(f"  compile (C, -O2):             {comp:8.3f} s (once; cached afterwards)")
    print(f"  compiled blocks:              {best:8.4f} s")
    print(f"  CasADi VM blocks:             {vm:8.4f} s")
    print(f"  plain-Python RK4 loop:        {t_py:8.3f} s")
    print(f"  speed-up compiled vs Python:  {t_py / best:8.1f} x   (target >= 50 x)")
    print(f"  max |difference| of states:   {agree:.2e}")
    rng = np.random.default_rng(0)
    ns = args.samples
    k1 = rng.uniform(1, 3, ns)
    k2 = rng.uniform(1, 3, ns)
    t0 = time.perf_counter()
    mc = simulate_samples(run, gains={"k1": k1, "k2": k2})
    wall = time.perf_counter() - t0
    print(f"{ns} gain samples (k1, k2 ~ U[1, 3]) in mapped calls (2 threads): {wall:.2f} s, "
          f"{ns / wall:.1f} runs/s; x2 constraint violated in "
          f"{np.mean(mc['constraint_max']['x2'] > 1.5) * 100:.1f} % of samples")


if __name__ == "__main__":
    main()
