"""Identification benchmarks (figures measured in one run, printed).

    .venv/bin/python benchmarks/bench_identify.py [--skip-scipy] [--skip-ehs] [--skip-shooting]
        [--ehs-scipy-cap=SECONDS] [--independent-only]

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
1b. piezo_boucwen on a log of the independent scipy simulator (tests/independent_sims.py,
   seed 0, 10 s at 1 kHz; not a whole period: the hold rule says ``foh``, the intersample check
   may keep ``bandlimited`` when it fits better; the baseline uses the hold and substeps idkit used):
   idkit against the baseline of issue 20, a user matching idkit's discretisation by hand:
   fixed-step RK4 with the same hold and substeps written as a plain Python loop, fitted by
   ``scipy.optimize.least_squares`` with a finite-difference Jacobian over the same decision
   vector (6 parameters and 3 initial states) from the same start (``_rk4_loop_baseline``);
   target >= 10x.  ``--independent-only`` runs only this one.
2. ehs_pump physical form, 20 s at 2 ms (data/ehs_random.csv): the default
   free set (8 of Section 4's 10; C_cpil and b4 fixed, see
   ``idkit.identification.estimator.default_fixed``) from a start 20-35 % off, target <= 10 s;
   and Section 4's 10 with ``allow_unidentifiable`` (does not converge: b4
   and C_cpil run to their bounds; reported, not a target).  Against the
   same kind of scipy baseline (``_scipy_ehs_baseline``: least_squares on a
   solve_ivp LSODA simulation of a hand-written right-hand side, the same 8
   parameters as log10 and the 4 initial states, from the same start); it is
   slow (about 2 s a simulation, 13 per Jacobian), so it is stopped after
   ``--ehs-scipy-cap`` seconds (default ``EHS_SCIPY_CAP``) and, when it has not
   reached idkit's cost by then, the printed ratio is a lower bound.
   ``--skip-scipy`` skips both baselines.
"""
from __future__ import annotations

import math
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


def _stage_inputs(t: np.ndarray, u: np.ndarray, hold: str, substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """Input and its rate on the grid of RK4 stage times (``2 substeps`` points per sample interval), by hand.

    ``foh``: straight lines, the rate the slope of each interval (the value at
    an interval's end point belongs to that interval).  ``bandlimited``: the
    trigonometric interpolant of the samples (numpy FFT, zero-padded; the
    Nyquist coefficient split evenly between +N/2 and -N/2, as idkit does) and
    its exact derivative.  Returns arrays of shape ``(N - 1, 2 substeps + 1)``.
    """
    n, f = t.size, 2 * substeps
    if hold == "foh":
        frac = np.arange(f + 1) / f
        uu = u[:-1, None] + (u[1:] - u[:-1])[:, None] * frac[None, :]
        ud = np.repeat(((u[1:] - u[:-1]) / np.diff(t))[:, None], f + 1, axis=1)
        return uu, ud
    if hold != "bandlimited":
        raise ValueError(hold)
    dt = float((t[-1] - t[0]) / (n - 1))
    m = f * n
    c = np.fft.rfft(u)
    fine = np.zeros(m // 2 + 1, dtype=complex)
    fine[:c.size] = c
    if n % 2 == 0:
        fine[n // 2] = c[n // 2] / 2
    w = 2 * np.pi * np.arange(fine.size) / (n * dt)
    uf = np.fft.irfft(fine, m) * (m / n)
    udf = np.fft.irfft(1j * w * fine, m) * (m / n)
    idx = np.arange(n - 1)[:, None] * f + np.arange(f + 1)[None, :]
    return uf[idx], udf[idx]


def _rk4_loop_baseline(t: np.ndarray, u: np.ndarray, x: np.ndarray, start: dict[str, float], x0: np.ndarray,
                       substeps: int, hold: str) -> tuple[dict[str, float], np.ndarray, float, float, int]:
    """A user matching idkit's accuracy by hand: fixed-step RK4 with idkit's hold, the integration a Python loop.

    Piezo eqs. 1-3 of 000 (``input="u"``, M = 1, n = 2) typed again; the input
    and its rate at the RK4 stage times come from :func:`_stage_inputs` (the
    reconstruction idkit's fit used, computed once); ``substeps`` RK4 steps
    per sample, as idkit's fit used.  ``scipy.optimize.least_squares`` (trf,
    x_scale 'jac', 2-point finite-difference Jacobian, ftol = xtol = gtol =
    1e-10) fits the same decision vector as idkit, the six parameters and the
    three initial states, from the same start.  Returns the estimates, the
    initial state, the RMSE, the wall time and the number of simulations.
    """
    from scipy.optimize import least_squares

    names = list(TRUE)
    n = t.size
    nfev = [0]
    uu, udd = _stage_inputs(t, u, hold, substeps)
    hs = np.diff(t) / substeps

    def simulate(th: np.ndarray) -> np.ndarray:
        D, F, mu1, mu2, beta, chi = (float(v) for v in th[:6])
        s1, s2, s3 = (float(v) for v in th[6:])
        out = np.empty(n)
        out[0] = s1
        nfev[0] += 1
        with np.errstate(all="ignore"):
            for k in range(n - 1):
                h = float(hs[k])
                uk, udk = uu[k], udd[k]
                for j in range(substeps):
                    u0, um, ue = float(uk[2 * j]), float(uk[2 * j + 1]), float(uk[2 * j + 2])
                    d0, dm, de = float(udk[2 * j]), float(udk[2 * j + 1]), float(udk[2 * j + 2])
                    k1 = (s2, mu1 * u0 + mu2 * s3 - D * s2 - F * s1,
                          d0 - beta * abs(d0) * abs(s3) * s3 - chi * d0 * s3 * s3)
                    a1, a2, a3 = s1 + 0.5 * h * k1[0], s2 + 0.5 * h * k1[1], s3 + 0.5 * h * k1[2]
                    k2 = (a2, mu1 * um + mu2 * a3 - D * a2 - F * a1,
                          dm - beta * abs(dm) * abs(a3) * a3 - chi * dm * a3 * a3)
                    b1, b2, b3 = s1 + 0.5 * h * k2[0], s2 + 0.5 * h * k2[1], s3 + 0.5 * h * k2[2]
                    k3 = (b2, mu1 * um + mu2 * b3 - D * b2 - F * b1,
                          dm - beta * abs(dm) * abs(b3) * b3 - chi * dm * b3 * b3)
                    c1, c2, c3 = s1 + h * k3[0], s2 + h * k3[1], s3 + h * k3[2]
                    k4 = (c2, mu1 * ue + mu2 * c3 - D * c2 - F * c1,
                          de - beta * abs(de) * abs(c3) * c3 - chi * de * c3 * c3)
                    s1 += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                    s2 += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                    s3 += h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
                out[k + 1] = s1
        return out

    th0 = np.array([start[k] for k in names] + list(x0), dtype=float)
    t0 = time.perf_counter()
    sol = least_squares(lambda th: simulate(th) - x, th0, method="trf", x_scale="jac", ftol=1e-10, xtol=1e-10,
                        gtol=1e-10)
    wall = time.perf_counter() - t0
    rmse = float(np.sqrt(np.mean(sol.fun ** 2)))
    return dict(zip(names, sol.x[:6])), sol.x[6:], rmse, wall, nfev[0]


def bench_piezo_independent(skip_scipy: bool) -> None:
    """Piezo on a log of the independent scipy simulator (not a whole period: idkit picks foh) against the RK4 loop."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from independent_sims import piezo_log
    from idkit.identification.logs import Log

    d = piezo_log(0, T=10.0, dt=1e-3, sigma=5e-3)
    m = get_model("piezo_boucwen", input="u")
    ds = make_dataset(m, Log("independent_piezo.csv", d["t"], {"u": d["u"], "x": d["x"]}))
    fixed = {"M": 1.0, "n": 2.0}
    identify(m, ds, fixed=fixed, start=START, starts=1)  # warm the compile cache
    res, wall = _timed(identify, m, ds, fixed=fixed, start=START)
    one, wall1 = _timed(identify, m, ds, fixed=fixed, start=START, starts=1)
    print(f"piezo independent log (10 s @ 1 kHz, scipy DOP853 simulator, hold {one.info['hold']}, "
          f"{one.info['substeps']} substep(s)): idkit defaults wall {wall:.3f} s ({res.solver['starts_tried']} starts), "
          f"single start {wall1:.3f} s, rmse {one.fit['rmse']['x']:.6g}, status {one.solver['status']}", flush=True)
    if skip_scipy:
        return
    x0 = np.array([float(v) for v in np.asarray(d["x"])[:1]] + [0.0, 0.0])  # as idkit starts: x1 from the log
    est, x0b, rmse, bwall, nfev = _rk4_loop_baseline(ds.time, ds.inputs[:, 0], ds.outputs["x"], START, x0,
                                                     int(one.info["substeps"]), one.info["hold"])
    diff = max(abs(est[n] / one.value(n) - 1) for n in TRUE)
    print(f"piezo independent log: plain-Python RK4 loop ({one.info['hold']}, {one.info['substeps']} substep(s)) + scipy "
          f"least_squares (trf, 2-point jac, x_scale jac), same 6 parameters + 3 initial states from the same start: "
          f"wall {bwall:.3f} s, {nfev} simulations, rmse {rmse:.6g} (idkit {one.fit['rmse']['x']:.6g}), "
          f"max |baseline/idkit - 1| {diff:.1e}")
    print(f"piezo independent log: speed-up vs the RK4-loop baseline, single start: {bwall / wall1:.1f}x; "
          f"idkit defaults (multi-start): {bwall / wall:.1f}x (target >= 10x)", flush=True)


EHS_START = {"M": 12.0, "b1": 5.0, "b23": 200.0, "V10": 4.0e-4, "V20": 3.2e-4, "C_cli": 1.2e-10, "D1": 5.0e-7,
             "beta_e": 7e8}  # 20-35 % off Section 4's values (the truth of the log)


EHS_SIGMA = {"x": 1e-6, "v": 1e-5, "P1": 1e3, "P2": 1e3}  # the log's noise levels (data/README.md)
EHS_CONST = {"A1": 1.9635e-3, "A2": 1.2566e-3, "K_dr": 5.0, "b4": 532.0, "C_cpil": 2.4e-16}  # Table 2, fixed
EHS_BOUNDS = {"M": (0.8, 50.0), "b1": (2.0, 100.0), "b23": (10.0, 3000.0), "V10": (3.1e-4, 4.9e-4),
              "V20": (2.2e-4, 4.2e-4), "C_cli": (5e-11, 1.6e-10), "D1": (1e-7, 5.5e-5),
              "beta_e": (1.0 / 2e-8, 1.0 / 6.67e-10)}  # Table 3 of 004


#: default wall-time cap [s] of the EHS scipy baseline (keeps the EHS bench near 5 min on a loaded 2-core machine)
EHS_SCIPY_CAP = 200.0


class _WallCap(Exception):
    """Raised from the baseline's residual function when its wall-time budget is spent."""


def _scipy_ehs_baseline(t: np.ndarray, u: np.ndarray, y: dict[str, np.ndarray], start: dict[str, float], *,
                        cap_s: float = EHS_SCIPY_CAP, rtol: float = 1e-6, h_log: float = 1e-2, h_state: float = 1.0,
                        method: str = "LSODA", verbose: int = 0) -> dict:
    """EHS baseline: scipy least_squares on a single-shooting solve_ivp simulation, 8 parameters + x0.

    The right-hand side is 004's eqs. (1)-(11) typed again in numpy/math
    (Assumption 1, delta_p = 0, standard tanh friction, lam1 = 1000 s/m, the
    Table 2 constants and b4, C_cpil held at Section 4's values, as idkit's
    default free set).  Unknowns: log10 of M, b1, b23, V10, V20, C_cli, D1,
    beta_e (bounded by Table 3's ranges) and the 4 initial states in units of
    their output's noise level (``x0 / sigma``), started at the log's first
    sample.  Holding x0 at the first sample is not an option: its pressure
    noise (3 kPa on P2) alone leaves the position 520 sigma off at the
    truth.  Residuals are (simulated - measured) / sigma per output with the
    log's documented noise levels; ``x_scale='jac'``, method ``trf``.

    Tuning (measured on this log at the truth, 2-core machine under load):

    * input: linear interpolation of the samples (what ``np.interp`` gives,
      written as an index look-up because it is called 10^5 times per
      simulation) and u' the segment slope: the log was simulated with a
      first-order hold, so this is exact; a cubic spline leaves 0.6 sigma of
      model error on x and is slower (the spline is evaluated per call).
    * integrator: ``LSODA`` (it switches between Adams and BDF); at rtol 1e-5
      with the same simulation error (0.02-0.06 sigma on x, v) LSODA took
      1.4 s, BDF 5.3 s, Radau 8.4 s, RK45 1.4 s (the plant, a 144 Hz
      hydraulic mode with 1.5 % damping, is oscillatory more than stiff at
      these values; LSODA is kept for robustness away from them).
    * tolerance and Jacobian: the adaptive step control makes the
      simulation a noisy function of the parameters, so a forward
      difference is only as good as rtol allows.  Relative error of one
      finite-difference Jacobian column (d r / d log10 M) against a central
      difference at rtol 1e-9 (pressure atol 1e-7 rtol): 4.4 (rtol 1e-5,
      step 1e-3), 0.51 (1e-6, 1e-3), 0.036 (1e-6, 1e-2), 0.020 (1e-7,
      3e-3), 0.013 (1e-8, 1e-3, but 4.4 s per simulation).  Default rtol
      1e-6 with a log10 step 1e-2 (2.3 %), the cheapest with a Jacobian good
      to a few per cent, and atol 1e-9 m, 1e-8 m/s, 1e-3 Pa (1e-3 of the
      noise on x, v, 1e-6 on the pressures).  Whole fits from ``EHS_START``
      (one run each, loaded machine): this setting stops on xtol after
      540 s, 290 simulations, at cost 27482 (noise floor 20002: x 1.49
      sigma, parameters up to 68 % off): the trust region shrinks to nothing,
      most likely on the Jacobian's noise (a local minimum is not excluded); with pressure atol 0.1 Pa it was at
      cost 72929 after the 200 s cap; rtol 1e-7 with step 3e-3 was at cost
      2.0e6 after 480 s (226 simulations, M 3.2x the truth), so a tighter
      tolerance does not help within any sensible budget.  scipy's ``diff_step`` is relative to
      ``|x|``, which is meaningless for log-parameters (from -9.8 to 8.7) and
      initial states near zero, so the user passes a forward-difference
      ``jac`` with absolute steps (``h_log`` on log10 p, ``h_state`` = 1
      sigma on x0), one simulation per column like '2-point'.
    * ftol = xtol = gtol = 1e-8 (above the cost's simulation noise).

    The fit is stopped by ``cap_s`` seconds of wall time (an exception from
    the residual function) or ``max_nfev`` = 200 residual calls; the best
    point evaluated (lowest cost, a finite-difference point included) is
    returned.

    Parameters
    ----------
    t, u : ndarray (N,)
        Sample times (uniform) and input voltage of the log.
    y : dict
        Measured outputs ``x, v, P1, P2`` of the log.
    start : dict
        Start values of the 8 free parameters.
    cap_s : float
        Wall-time budget [s].
    rtol : float
        ``solve_ivp`` relative tolerance (atol scales with it).
    h_log, h_state : float
        Forward-difference steps on log10 p and on x0 / sigma.
    method : str
        ``solve_ivp`` method.
    verbose : int
        ``least_squares`` verbosity.

    Returns
    -------
    dict
        ``est`` (parameters), ``x0``, ``cost`` (0.5 sum of squared weighted
        residuals), ``rmse_over_sigma`` per output, ``wall`` [s], ``sims``
        (simulations), ``status`` (how it stopped).
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import least_squares

    names = list(EHS_BOUNDS)
    outs = ["x", "v", "P1", "P2"]
    sig = np.array([EHS_SIGMA[o] for o in outs])
    Y = np.vstack([y[o] for o in outs])
    A1, A2, kdr, b4, ccp = (EHS_CONST[k] for k in ("A1", "A2", "K_dr", "b4", "C_cpil"))
    dA = A1 - A2
    dt = float(t[1] - t[0])
    slope = np.diff(u) / np.diff(t)
    last = slope.size - 1
    atol = rtol * np.array([1e-3, 1e-2, 1e3, 1e3])  # 1e-9 m, 1e-8 m/s, 1e-3 Pa at rtol 1e-6

    def simulate(p: np.ndarray, x0: np.ndarray):
        M, b1, b23, V10, V20, ccli, D1, be = p

        def rhs(tt, s):
            k = min(max(int(tt / dt), 0), last)
            uu = u[k] + slope[k] * (tt - t[k])
            x, v, P1, P2 = s
            qp = kdr * (D1 * uu + ccp * slope[k])                        # (4), (8), (11)
            leak = ccli * (P1 - P2)                                      # (8)
            sv = 0.5 * (1.0 + math.tanh(500.0 * v))                      # sm(v), (7), lam1 = 1000
            return [v, (A1 * P1 - A2 * P2 - b1 * x - b23 * v - b4 * math.tanh(v)) / M,   # (1), (14)-(16)
                    be / (V10 + A1 * x) * (qp + v * dA * (1.0 - sv) - A1 * v - leak),    # (2), (3), (6)
                    be / (V20 - A2 * x) * (-qp + v * dA * sv + A2 * v + leak)]           # (2), (3), (6)

        return solve_ivp(rhs, (t[0], t[-1]), x0, method=method, t_eval=t, rtol=rtol, atol=atol)

    n_p = len(names)
    state = {"best": math.inf, "q": None, "r": None, "sims": 0, "t0": 0.0, "cache": (None, None)}

    def resid(q: np.ndarray) -> np.ndarray:
        if time.perf_counter() - state["t0"] > cap_s:
            raise _WallCap
        state["sims"] += 1
        sol = simulate(10.0 ** q[:n_p], q[n_p:] * sig)
        if not sol.success or sol.y.shape[1] != t.size or not np.all(np.isfinite(sol.y)):
            r = np.full(Y.size, 1e6)
        else:
            r = ((sol.y - Y) / sig[:, None]).ravel()
        c = 0.5 * float(r @ r)
        if c < state["best"]:
            state["best"], state["q"], state["r"] = c, q.copy(), r
        state["cache"] = (q.copy(), r)
        return r

    steps = np.r_[np.full(n_p, h_log), np.full(4, h_state)]

    def jac(q: np.ndarray) -> np.ndarray:
        cq, r0 = state["cache"]
        if cq is None or not np.array_equal(cq, q):
            r0 = resid(q)
        J = np.empty((r0.size, q.size))
        for j in range(q.size):
            qj = q.copy()
            # step away from a bound (the perturbed point stays feasible)
            s = steps[j] if j >= n_p or qj[j] + steps[j] <= hi[j] else -steps[j]
            qj[j] += s
            J[:, j] = (resid(qj) - r0) / s
        state["cache"] = (q.copy(), r0)
        return J

    lo = np.r_[np.log10([EHS_BOUNDS[n][0] for n in names]), np.full(4, -np.inf)]
    hi = np.r_[np.log10([EHS_BOUNDS[n][1] for n in names]), np.full(4, np.inf)]
    q0 = np.r_[np.log10([start[n] for n in names]), Y[:, 0] / sig]
    status = ""
    state["t0"] = time.perf_counter()
    try:
        sol = least_squares(resid, q0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-8,
                            xtol=1e-8, gtol=1e-8, max_nfev=200, verbose=verbose)
        status = f"stopped by scipy: status {sol.status} ({sol.message}), nfev {sol.nfev}, njev {sol.njev}"
    except _WallCap:
        status = f"stopped by the wall-time cap of {cap_s:g} s"
    wall = time.perf_counter() - state["t0"]
    qb, rb = state["q"], state["r"].reshape(Y.shape)
    return {"est": dict(zip(names, 10.0 ** qb[:n_p])), "x0": qb[n_p:] * sig, "cost": state["best"],
            "rmse_over_sigma": {o: float(np.sqrt(np.mean(rb[i] ** 2))) for i, o in enumerate(outs)},
            "wall": wall, "sims": state["sims"], "status": status}


def bench_ehs(skip_shooting: bool, skip_scipy: bool = False, scipy_cap: float = EHS_SCIPY_CAP) -> None:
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
    defaults, dwall = res, wall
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
          f"{res.solver['reasons']}", flush=True)
    if not skip_scipy:
        _compare_ehs_scipy(m, ds, defaults, dwall, scipy_cap)


def _compare_ehs_scipy(m, ds, res, wall: float, cap: float) -> None:
    """Run the EHS scipy baseline from ``EHS_START`` and print it against idkit's defaults (``res``, ``wall``)."""
    sb = _scipy_ehs_baseline(ds.time, ds.inputs[:, 0], ds.outputs, EHS_START, cap_s=cap)
    n = ds.time.size
    ik = {o: res.fit["rmse"][o] / s for o, s in EHS_SIGMA.items()}
    icost = 0.5 * n * sum(v**2 for v in ik.values())
    fmt = lambda d: ", ".join(f"{k} {v:.4g}" for k, v in d.items())  # noqa: E731
    serr = {k: v / m.parameters[k].nominal - 1 for k, v in sb["est"].items()}
    ierr = {k: res.value(k) / m.parameters[k].nominal - 1 for k in sb["est"]}
    print(f"ehs_pump: scipy least_squares (trf, x_scale jac, forward-difference jac, log10 steps 1e-2) + solve_ivp "
          f"(LSODA rtol 1e-6, linear-interpolated input), 8 free + 4 initial states from EHS_START: {sb['status']}; "
          f"wall {sb['wall']:.1f} s, {sb['sims']} simulations", flush=True)
    print(f"ehs_pump: rmse / noise level per output: scipy {fmt(sb['rmse_over_sigma'])}; idkit {fmt(ik)}")
    print(f"ehs_pump: cost 0.5 sum((r/sigma)^2): scipy {sb['cost']:.6g}, idkit {icost:.6g} "
          f"(noise floor about {0.5 * 4 * n:.0f})")
    print("ehs_pump: relative error vs the log's truth: scipy " + ", ".join(f"{k} {v:+.1e}" for k, v in serr.items())
          + f" (max {max(abs(v) for v in serr.values()):.2e}); idkit max {max(abs(v) for v in ierr.values()):.2e}")
    ratio = sb["cost"] / icost
    if ratio > 1 + 1e-3:
        verdict = f"scipy reached a worse minimum (cost {ratio:.4g}x idkit's), so the ratio is a lower bound"
    elif ratio < 1 - 1e-3:
        verdict = f"scipy reached a LOWER cost than idkit ({ratio:.5f}x): idkit stopped short of the minimum"
    else:
        verdict = f"at equal accuracy (cost ratio {ratio:.5f})"
    print(f"ehs_pump: speed-up vs scipy, idkit defaults (x0 fitted, multi-start on 2 processes) vs scipy (one start): "
          f"{sb['wall'] / wall:.1f}x; {verdict}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and print the figures."""
    args = sys.argv[1:] if argv is None else argv
    if "--independent-only" in args:
        bench_piezo_independent("--skip-scipy" in args)
        return 0
    bench_piezo("--skip-scipy" in args, "--skip-shooting" in args)
    bench_piezo_independent("--skip-scipy" in args)
    if "--skip-ehs" not in args:
        caps = [float(a.split("=", 1)[1]) for a in args if a.startswith("--ehs-scipy-cap=")]
        bench_ehs("--skip-shooting" in args, "--skip-scipy" in args, caps[-1] if caps else EHS_SCIPY_CAP)
    return 0


if __name__ == "__main__":
    sys.exit(main())
