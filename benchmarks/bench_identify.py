"""Identification benchmarks (figures measured in one run, printed).

    .venv/bin/python benchmarks/bench_identify.py [--skip-scipy] [--skip-ehs] [--skip-shooting]

The timed fits run with a warm compile cache (one warm-up call each).

1. piezo_boucwen, 10 s at 1 kHz (data/piezo_multisine.csv), 6 free parameters
   (D, F, mu1, mu2, beta, chi; M and n fixed), start 20-30 % off: idkit's
   Levenberg-Marquardt with CasADi forward sensitivities (target <= 1 s wall),
   against what a user would otherwise write: scipy.optimize.least_squares
   (finite-difference Jacobian) on a single-shooting solve_ivp simulation of a
   hand-written numpy right-hand side with the input a cubic spline (see
   ``_scipy_baseline`` for the tuning to equal accuracy).  Both fit the same parameters from the
   same start with the initial state known (rest); accuracy is compared by the
   final RMSE and the parameter errors.
2. ehs_pump physical form, 20 s at 2 ms (data/ehs_random.csv): the default
   free set (8 of Section 4's 10; C_cpil and b4 fixed, see
   ``idkit.identification.estimator.default_fixed``) from a start 20-35 % off, target <= 10 s;
   and Section 4's 10 with ``allow_unidentifiable`` (does not converge: b4
   and C_cpil run to their bounds; reported, not a target).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from idkit.identification.logs import read_log
from idkit.identification.estimator import identify, make_dataset
from idkit.models import get_model

DATA = Path(__file__).resolve().parents[1] / "data"
TRUE = {"D": 0.15, "F": 1.0, "mu1": 1.0, "mu2": 1.0, "beta": 1.0, "chi": 0.5}
START = {"D": 0.2, "F": 1.2, "mu1": 0.8, "mu2": 1.2, "beta": 1.3, "chi": 0.4}


def _scipy_baseline(t: np.ndarray, u: np.ndarray, x: np.ndarray, rtol: float = 1e-8,
                    diff_step: float = 1e-5, method: str = "trf") -> tuple[dict[str, float], float, float, int]:
    """What a careful user writes with scipy: least_squares on a single-shooting solve_ivp simulation.

    Tuned for equal accuracy (the first version, rtol 1e-6 and the default
    finite-difference step, stalled at 20x the noise): the adaptive solver at
    ``rtol`` (default 1e-8, atol 1e-11) makes the simulation smooth enough in
    the parameters for a forward-difference Jacobian of relative step
    ``diff_step`` (1e-5 on log-parameters, well above the ~1e-8 solver
    noise); ``x_scale='jac'``; ftol = xtol = gtol = 1e-12 (the defaults
    stop it at 1.47x the noise RMSE, 79 % parameter error, after 96
    simulations); method ``trf`` (``lm`` measured worse: 2.1x the noise RMSE);
    ``DOP853`` (high order suits the tight
    tolerance on this non-stiff plant).  The input is a cubic spline of the
    samples (``scipy.interpolate.CubicSpline``) and du/dt its derivative:
    with linear interpolation the slope jumps at every sample and DOP853 at
    rtol 1e-8 needs 2.4e6 right-hand-side calls (36 s) per simulation,
    which no user would accept.  idkit fits the same log with its default
    (band-limited) reconstruction, the closest to a smooth interpolant.
    """
    from scipy.integrate import solve_ivp
    from scipy.interpolate import CubicSpline
    from scipy.optimize import least_squares

    names = list(TRUE)
    spl = CubicSpline(t, u)
    dspl = spl.derivative()
    nfev = [0]

    def rhs(tt, s, D, F, mu1, mu2, beta, chi):
        uu = float(spl(tt))
        ud = float(dspl(tt))
        x1, x2, th = s
        w = mu1 * uu + mu2 * th
        dth = ud - beta * abs(ud) * abs(th) * th - chi * ud * th * th  # n = 2
        return [x2, (w - D * x2 - F * x1) / 1.0, dth]

    def resid(q):
        nfev[0] += 1
        p = np.exp(q)  # positive parameters, log scale (what a careful user does)
        sol = solve_ivp(rhs, (t[0], t[-1]), [0.0, 0.0, 0.0], t_eval=t, args=tuple(p), rtol=rtol, atol=1e-11,
                        method="DOP853")
        if not sol.success or sol.y.shape[1] != t.size:
            return np.full(t.size, 1e3)
        return sol.y[0] - x

    q0 = np.log([START[n] for n in names])
    t0 = time.perf_counter()
    sol = least_squares(resid, q0, method=method, x_scale="jac", diff_step=diff_step, ftol=1e-12, xtol=1e-12,
                        gtol=1e-12, max_nfev=400)
    print(f"  scipy least_squares: status {sol.status} ({sol.message}), nfev {sol.nfev}", flush=True)
    wall = time.perf_counter() - t0
    est = dict(zip(names, np.exp(sol.x)))
    rmse = float(np.sqrt(np.mean(sol.fun**2)))
    return est, rmse, wall, nfev[0]


def _timed(fn, *a, **kw):
    t0 = time.perf_counter()
    r = fn(*a, **kw)
    return r, time.perf_counter() - t0


def bench_piezo(skip_scipy: bool, skip_shooting: bool) -> None:
    m = get_model("piezo_boucwen", input="u")
    log = read_log(DATA / "piezo_multisine.csv")
    ds = make_dataset(m, log)  # default reconstruction (band-limited: a whole-period multisine)
    # warm the compile cache of every structure used below (a one-time cost, reported by the EHS line)
    identify(m, ds, fixed={"M": 1.0, "n": 2.0}, start=START, starts=1)
    identify(m, ds, fixed={"M": 1.0, "n": 2.0}, start=START, fit_x0=False, starts=1)
    res, wall = _timed(identify, m, ds, fixed={"M": 1.0, "n": 2.0}, start=START)  # defaults: x0 from the log, multi-start
    err = {n: res.value(n) / v - 1 for n, v in TRUE.items()}
    print(f"piezo_boucwen 10 s @ 1 kHz, 6 free + 3 initial states, defaults (multi-start, "
          f"{res.solver['starts_tried']} starts tried, {res.solver['starts_reached_best']} at the best): "
          f"wall {wall:.3f} s (target <= 1 s), {res.solver['iterations']} it, rmse {res.fit['rmse']['x']:.5g}, "
          f"max |rel. error| {max(abs(e) for e in err.values()):.2e}, status {res.solver['status']}", flush=True)
    one, wall1 = _timed(identify, m, ds, fixed={"M": 1.0, "n": 2.0}, start=START, starts=1)
    print(f"piezo_boucwen: single LM start (--starts 1): wall {wall1:.3f} s, {one.solver['iterations']} it, "
          f"status {one.solver['status']}", flush=True)
    known, wallk = _timed(identify, m, ds, fixed={"M": 1.0, "n": 2.0}, start=START, fit_x0=False, starts=1)
    print(f"piezo_boucwen: single LM start, initial state known (rest, as the scipy baseline): wall {wallk:.3f} s, "
          f"{known.solver['iterations']} it, rmse {known.fit['rmse']['x']:.5g}", flush=True)
    if not skip_shooting:
        ms, wallm = _timed(identify, m, ds, fixed={"M": 1.0, "n": 2.0}, start=START, method="multiple-shooting")
        print(f"piezo_boucwen: multiple shooting (IPOPT): wall {wallm:.3f} s, status {ms.solver['status']}, "
              f"max |multiple shooting / LM - 1| {max(abs(ms.value(n) / res.value(n) - 1) for n in TRUE):.1e}",
              flush=True)
    if skip_scipy:
        return
    est, rmse, swall, nfev = _scipy_baseline(ds.time, ds.inputs[:, 0], ds.outputs["x"])
    serr = {n: est[n] / v - 1 for n, v in TRUE.items()}
    diff = max(abs(est[n] / known.value(n) - 1) for n in TRUE)
    print(f"piezo_boucwen: scipy least_squares + solve_ivp (cubic-spline input, DOP853 rtol 1e-8, diff_step 1e-5, "
          f"x_scale jac), initial state known  "
          f"wall {swall:.3f} s, {nfev} simulations, rmse {rmse:.5g}, "
          f"max |rel. error| {max(abs(e) for e in serr.values()):.2e}, max |scipy/idkit - 1| {diff:.1e}")
    equal = abs(rmse / known.fit['rmse']['x'] - 1) < 1e-3
    print(f"piezo_boucwen: speed-up vs scipy, same problem (x0 known, one start): {swall / wallk:.1f}x; "
          f"idkit defaults (x0 fitted, multi-start) vs scipy: {swall / wall:.1f}x (target >= 5x) at "
          f"{'equal' if equal else 'UNEQUAL'} accuracy (rmse ratio {rmse / known.fit['rmse']['x']:.5f})")


EHS_START = {"M": 12.0, "b1": 5.0, "b23": 200.0, "V10": 4.0e-4, "V20": 3.2e-4, "C_cli": 1.2e-10, "D1": 5.0e-7,
             "beta_e": 7e8}  # 20-35 % off Section 4's values (the truth of the log)


def bench_ehs(skip_shooting: bool) -> None:
    m = get_model("ehs_pump", form="physical")
    log = read_log(DATA / "ehs_random.csv")
    ds = make_dataset(m, log)
    identify(m, ds, start=EHS_START, starts=1)  # compile cache (reported below for the first call)
    res, wall = _timed(identify, m, ds, start=EHS_START, workers=2)  # defaults: 8 free, x0 from the log, multi-start
    inside = sum(res.ci_low[res.names.index(n)] <= m.parameters[n].nominal <= res.ci_high[res.names.index(n)]
                 for n in res.free)
    worst = max(abs(res.value(n) / m.parameters[n].nominal - 1) for n in res.free)
    print(f"ehs_pump 20 s @ 2 ms, default 8 free + 4 initial states, start 20-35 % off, defaults with multi-start "
          f"on 2 processes ({res.solver['starts_tried']} starts tried, {res.solver['starts_reached_best']} at the "
          f"best): wall {wall:.2f} s (target <= 10 s), {res.solver['iterations']} it, status {res.solver['status']}, "
          f"max |rel. error| {worst:.2e}, truth inside 95 % CI for {inside}/{len(res.free)}", flush=True)
    rest = make_dataset(m, read_log(DATA / "ehs_from_rest.csv"))
    r2, wall2 = _timed(identify, m, rest, workers=2)
    print(f"ehs_pump on ehs_from_rest.csv (independent simulator, from rest at x = 0.01 m, truth 10-25 % off the "
          f"nominal start): wall {wall2:.2f} s, {r2.solver['iterations']} it, status {r2.solver['status']}", flush=True)
    if not skip_shooting:
        ms, wallm = _timed(identify, m, ds, start=EHS_START, method="multiple-shooting")
        print(f"ehs_pump: multiple shooting (IPOPT) from the same start: wall {wallm:.2f} s, status "
              f"{ms.solver['status']}, max |multiple shooting / LM - 1| "
              f"{max(abs(ms.value(n) / res.value(n) - 1) for n in res.free):.1e}", flush=True)
    ten = ["M", "b1", "b23", "b4", "V10", "V20", "C_cli", "C_cpil", "D1", "beta_e"]
    res, wall = _timed(identify, m, ds, free=ten, start=EHS_START, allow_unidentifiable=True, starts=1)
    print(f"ehs_pump, Section 4's 10 free (--allow-unidentifiable; flagged {res.identifiability['unidentifiable']}): "
          f"wall {wall:.2f} s, {res.solver['iterations']} it, status {res.solver['status']}, reasons "
          f"{res.solver['reasons']}")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and print the figures."""
    args = sys.argv[1:] if argv is None else argv
    bench_piezo("--skip-scipy" in args, "--skip-shooting" in args)
    if "--skip-ehs" not in args:
        bench_ehs("--skip-shooting" in args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
