"""One compiled call per run: a C driver generated beside the CasADi step function.

The step function of :func:`idkit.simulation.integrator.build_step` maps ``(carry, window, P)`` to
the next carry and a recorded vector.  The driver here owns everything around it in C:

* the grid histories of the long delays (values and rates, one C array each, with the
  constant pre-history before ``t = 0``);
* the window of each step: for every long delay and RK4 stage time ``s = t + c h`` it resolves
  the grid interval holding ``s - tau(s)`` by integer index and passes the Hermite operands
  ``(y0, m0, y1, m1, theta, 1 - tau')``, with the same arithmetic as the numpy window of
  :class:`idkit.simulation.runner._History` (so the states agree with the block runner to
  rounding);
* the recorded rows, written straight into a numpy buffer (every ``every``-th grid point);
* a loop over samples (OpenMP threads, one set of history buffers per thread) for Monte Carlo.

Setups are cached twice.  In memory, per process: the key is structural (a hash of the
serialized closed-loop expressions, the delay geometry, the step and the recording options),
so rebuilding the same run (a new ``Run`` object, a Monte Carlo chunk on a worker, another
horizon or transient window) does not rebuild the step function.  On disk: the shared library
is keyed on the serialized step and delay functions, the driver source, the flags and CasADi's
version, so a cache hit generates no C code at all.  Without a C compiler (or when compilation
fails) :func:`setup` returns a setup with ``library = None`` and the caller runs the block runner
in CasADi's virtual machine.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from idkit.errors import ModelError
from idkit.simulation import compile as _compile
from idkit.simulation.closedloop import ClosedLoopSystem
from idkit.simulation.integrator import LONG_WINDOW, StepLayout, build_step

__all__ = ["DriverSetup", "setup", "structural_key", "DRIVER_SOURCE"]

_MAX_SETUPS = 16  # setups kept in memory per process (least recently used dropped)

DRIVER_SOURCE = r"""
/* idkit closed-loop driver: RK4 steps of cl_step with the long delays' histories in C. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "idk_cl.c"

#define IDK_WIN %(win)d

typedef struct {
  const casadi_real* arg[8];
  casadi_real* res[8];
  casadi_int* iw;
  casadi_real* w;
  const casadi_real* targ[1];
  casadi_real* tres[1];
  casadi_int* tiw;
  casadi_real* tw;
  double *ca, *cb, *win, *rec, *tau_out, *hist;
  long hist_len;
} idk_work;

static void idk_free(idk_work* k) {
  free(k->iw); free(k->w); free(k->tiw); free(k->tw);
  free(k->ca); free(k->cb); free(k->win); free(k->rec); free(k->tau_out); free(k->hist);
}

static int idk_alloc(idk_work* k, int n_carry, int n_long, int n_rec, long hist_len) {
  casadi_int a, r, i, w;
  memset(k, 0, sizeof(*k));
  cl_step_work(&a, &r, &i, &w);
  if (a > 8 || r > 8) return -3;
  k->iw = malloc(sizeof(casadi_int) * (i > 0 ? i : 1));
  k->w = malloc(sizeof(casadi_real) * (w > 0 ? w : 1));
  cl_tau_work(&a, &r, &i, &w);
  if (a > 1 || r > 1) return -3;
  k->tiw = malloc(sizeof(casadi_int) * (i > 0 ? i : 1));
  k->tw = malloc(sizeof(casadi_real) * (w > 0 ? w : 1));
  k->ca = malloc(sizeof(double) * (n_carry > 0 ? n_carry : 1));
  k->cb = malloc(sizeof(double) * (n_carry > 0 ? n_carry : 1));
  k->win = malloc(sizeof(double) * (n_long * IDK_WIN + 1));
  k->rec = malloc(sizeof(double) * (n_rec > 0 ? n_rec : 1));
  k->tau_out = malloc(sizeof(double) * (2 * n_long + 1));
  k->hist = malloc(sizeof(double) * (hist_len > 0 ? hist_len : 1));
  k->hist_len = hist_len;
  if (!k->iw || !k->w || !k->tiw || !k->tw || !k->ca || !k->cb || !k->win || !k->rec || !k->tau_out || !k->hist)
    return -1;
  return 0;
}

/* One sample: n_steps RK4 steps from carry c0; the final carry goes to cout, the first n_keep
   entries of every every-th recorded vector to rec (row-major; NULL: nothing recorded).
   pre[j]: pre-history points of long delay j; tau_c[j]: its constant delay, or NaN when it
   varies (then cl_tau gives tau and 1 - tau'). */
static int idk_one(idk_work* k, int n_steps, int every, double h, int n_long, const int* pre,
                   const double* tau_c, int any_varying, const double* c0, int n_carry, const double* p,
                   const double* e0, double* cout, double* rec, int n_keep, int n_rec) {
  double *cur = k->ca, *nxt = k->cb;
  double* V[64];
  double* R[64];
  long off = 0;
  if (n_long > 64) return -3;
  for (int j = 0; j < n_long; ++j) {
    long len = (long)pre[j] + n_steps + 1;
    V[j] = k->hist + off; off += len;
    R[j] = k->hist + off; off += len;
    for (int i = 0; i <= pre[j]; ++i) { V[j][i] = e0[j]; R[j][i] = 0.0; }
  }
  memcpy(cur, c0, sizeof(double) * n_carry);
  static const double stage[3] = {0.0, 0.5, 1.0};
  for (int s = 0; s < n_steps; ++s) {
    long avail = s - 1 > 0 ? s - 1 : 0;
    for (int ci = 0; ci < 3 && n_long; ++ci) {
      double tt = ((double)s + stage[ci]) * h;
      if (any_varying) {
        k->targ[0] = &tt;
        k->tres[0] = k->tau_out;
        if (cl_tau(k->targ, k->tres, k->tiw, k->tw, 0)) return -4;
      }
      for (int j = 0; j < n_long; ++j) {
        double tau, fac;
        if (isnan(tau_c[j])) { tau = k->tau_out[j]; fac = k->tau_out[n_long + j]; }
        else { tau = tau_c[j]; fac = 1.0; }
        double q = (tt - tau) / h;
        long i = (long)floor(q + 1e-9);
        double th = q - (double)i;
        if (fabs(th) < 1e-9) th = 0.0;
        if (th == 0.0) { i -= 1; th = 1.0; }
        if (i + 1 > avail || i < -(long)pre[j]) return -2;
        long g0 = i + pre[j];
        double* wj = k->win + IDK_WIN * j + 6 * ci;
        wj[0] = V[j][g0]; wj[1] = R[j][g0]; wj[2] = V[j][g0 + 1];
        wj[3] = (i + 1 > 0) ? R[j][g0 + 1] : 0.0;
        wj[4] = th; wj[5] = fac;
      }
    }
    k->arg[0] = cur; k->arg[1] = k->win; k->arg[2] = p;
    k->res[0] = nxt; k->res[1] = k->rec;
    if (cl_step(k->arg, k->res, k->iw, k->w, 0)) return -4;
    for (int j = 0; j < n_long; ++j) {
      V[j][pre[j] + s] = k->rec[n_keep + 2 * j];
      R[j][pre[j] + s] = k->rec[n_keep + 2 * j + 1];
    }
    if (rec && s %% every == 0) memcpy(rec + (long)(s / every) * n_keep, k->rec, sizeof(double) * n_keep);
    double* tmp = cur; cur = nxt; nxt = tmp;
  }
  memcpy(cout, cur, sizeof(double) * n_carry);
  return 0;
}

/* ns samples (row-major C0: ns x n_carry, P: ns x n_p, E0: ns x n_long) on nthreads threads;
   rec only for ns == 1.  Returns 0, or the first error code of a sample. */
CASADI_SYMBOL_EXPORT int idk_simulate(int ns, int nthreads, int n_steps, int every, double h, int n_long,
                                      const int* pre, const double* tau_c, const double* C0, int n_carry,
                                      const double* P, int n_p, const double* E0, double* Cout, double* rec,
                                      int n_keep, int n_rec) {
  long hist_len = 0;
  int any_varying = 0, failed = 0;
  for (int j = 0; j < n_long; ++j) { hist_len += 2 * ((long)pre[j] + n_steps + 1); any_varying |= isnan(tau_c[j]); }
  #pragma omp parallel num_threads(nthreads)
  {
    idk_work k;
    int err = idk_alloc(&k, n_carry, n_long, n_rec, hist_len);
    if (err) {
      #pragma omp atomic write
      failed = err;
    }
    #pragma omp for schedule(dynamic)
    for (int i = 0; i < ns; ++i) {
      if (err) continue;
      int e = idk_one(&k, n_steps, every, h, n_long, pre, tau_c, any_varying, C0 + (long)i * n_carry, n_carry,
                      P + (long)i * n_p, E0 + (long)i * (n_long > 0 ? n_long : 0), Cout + (long)i * n_carry,
                      ns == 1 ? rec : NULL, n_keep, n_rec);
      if (e) {
        #pragma omp atomic write
        failed = e;
      }
    }
    idk_free(&k);
  }
  return failed;
}
"""

_ERRORS = {-1: "out of memory",
           -2: "a delayed argument was read outside the kept history (a time-varying delay outside its "
               "declared [tau_min, tau_max]?)",
           -3: "internal size limit exceeded", -4: "the step function failed"}


class _Library:
    """The loaded shared library of one setup (``idk_simulate`` through ctypes)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lib = ctypes.CDLL(str(path))
        f = self._lib.idk_simulate
        f.restype = ctypes.c_int
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        ci, cd = ctypes.c_int, ctypes.c_double
        f.argtypes = [ci, ci, ci, ci, cd, ci, ip, dp, dp, ci, dp, ci, dp, dp, dp, ci, ci]
        self._f = f

    def __call__(self, *args: Any) -> int:
        return int(self._f(*args))


@dataclass
class DriverSetup:
    """Everything a run needs that does not depend on the parameter values.

    Attributes
    ----------
    step : casadi.Function
        One RK4 step ``(carry, window, P) -> (carry_next, recorded)``.
    layout : StepLayout
        Carry and record layout of ``step``.
    e0 : casadi.Function or None
        Delayed expressions at ``(t, z, P)`` (the constant history before ``t = 0``).
    library : object or None
        The compiled driver (None: no C compiler, or compilation failed).
    pre : ndarray of int32
        Pre-history points of each long delay.
    tau_const : ndarray
        Constant delay of each long delay (NaN: time-varying).
    info : dict
        ``compiled``, ``compile_s`` (time spent building this setup's library), ``cache_hit``.
    """

    step: ca.Function
    layout: StepLayout
    e0: ca.Function | None
    library: _Library | None
    pre: np.ndarray
    tau_const: np.ndarray
    info: dict[str, Any]

    def initial_delays(self, z0: np.ndarray, Pm: np.ndarray) -> np.ndarray:
        """Values of every delayed expression at ``t = 0``: shape (n_delays, ns) for ``Pm`` (n_p, ns)."""
        ns = Pm.shape[1]
        if self.e0 is None:
            return np.zeros((0, ns))
        if ns == 1:
            return np.array(self.e0(0.0, z0, Pm[:, 0])).reshape(-1, 1)
        return np.array(self.e0.map(ns)(0.0, np.tile(z0[:, None], (1, ns)), Pm)).reshape(-1, ns)

    def run(self, C0: np.ndarray, Pm: np.ndarray, E0: np.ndarray, n_steps: int, h: float, *, every: int = 1,
            record: bool = True, threads: int = 1) -> tuple[np.ndarray, np.ndarray | None]:
        """Integrate ``ns`` samples in one compiled call.

        Parameters
        ----------
        C0 : ndarray, shape (n_carry, ns)
            Initial carries.
        Pm : ndarray, shape (n_p, ns)
            Parameter vectors.
        E0 : ndarray, shape (n_delays, ns)
            Delayed expressions at ``t = 0`` (:meth:`initial_delays`).
        n_steps : int
            Number of steps.
        h : float
            Step [s].
        every : int
            Keep every ``every``-th recorded row (``ns == 1`` only).
        record : bool
            Return the recorded rows (``ns == 1`` only).
        threads : int
            OpenMP threads over the samples.

        Returns
        -------
        carry : ndarray, shape (n_carry, ns)
            Final carries (state and metrics).
        rec : ndarray, shape (rows, n_rec) or None
            Recorded rows (states, applied inputs, outputs, signals) of the single sample.

        Raises
        ------
        ModelError
            When the library reports an error.
        """
        if self.library is None:
            raise ModelError("no compiled driver for this closed loop")
        ns = int(C0.shape[1])
        lay = self.layout
        n_long = len(lay.long)
        n_rec = int(self.step.size1_out(1))
        n_keep = n_rec - 2 * n_long
        C0r = np.ascontiguousarray(C0.T, dtype=float)
        Pr = np.ascontiguousarray(Pm.T, dtype=float)
        El = np.ascontiguousarray(E0[list(lay.long), :].T if n_long else np.zeros((ns, 0)), dtype=float)
        Cout = np.empty_like(C0r)
        keep = record and ns == 1 and n_keep > 0
        rows = len(range(0, n_steps, max(1, every)))
        rec = np.empty((rows, n_keep)) if keep else np.empty((1, 1))
        dp = ctypes.POINTER(ctypes.c_double)

        def ptr(a: np.ndarray) -> Any:
            return a.ctypes.data_as(dp)

        code = self.library(ns, max(1, int(threads)), int(n_steps), max(1, int(every)), float(h), n_long,
                            self.pre.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), ptr(self.tau_const), ptr(C0r),
                            int(C0r.shape[1]), ptr(Pr), int(Pr.shape[1]), ptr(El), ptr(Cout),
                            ptr(rec) if keep else None, n_keep if keep else 0, n_rec)
        if code:
            raise ModelError(f"compiled driver: {_ERRORS.get(code, f'error {code}')}")
        return Cout.T, (rec if keep else None)


def structural_key(cl: ClosedLoopSystem, h: float, *, record: bool = True) -> str:
    """Hash of everything the step function and the driver are built from (not the parameter values).

    Parameters
    ----------
    cl : ClosedLoopSystem
        The assembled closed loop.
    h : float
        Step [s].
    record : bool
        Whether the step records the trajectory.
    """
    sig_names = list(cl.signals)
    sig = ca.vertcat(*[cl.signals[n] for n in sig_names]) if sig_names else ca.SX(0, 1)
    dexpr = ca.vertcat(*[d.expr for d in cl.delays]) if cl.delays else ca.SX(0, 1)
    taus = ca.vertcat(*[ca.SX(d.tau) for d in cl.delays]) if cl.delays else ca.SX(0, 1)
    inv = ca.vertcat(*[e for _, e in cl.invariants]) if cl.invariants else ca.SX(0, 1)
    f = ca.Function("key", [cl.t, cl.z, cl.P, cl.dval, cl.drate],
                    [cl.zdot, cl.u, cl.u_applied, cl.outputs, sig, dexpr, taus, inv])
    meta = repr((h, record, [(d.name, d.constant, d.tau_min, d.tau_max) for d in cl.delays],
                 sig_names, cl.errors, cl.state_names, list(cl.input_names), list(cl.output_names),
                 sorted(cl.limits.items()), [n for n, _ in cl.invariants], _compile.compiler_available()))
    return hashlib.sha256(f.serialize().encode() + meta.encode()).hexdigest()


def _tau_function(cl: ClosedLoopSystem, layout: StepLayout) -> ca.Function:
    t = ca.SX.sym("t")
    taus, facs = [], []
    for j in layout.long:
        d = cl.delays[j]
        if d.constant:
            taus.append(ca.SX(float(d.tau)))
            facs.append(ca.SX(1.0))
        else:
            tau_e = ca.substitute(d.tau, cl.t, t)
            taus.append(tau_e)
            facs.append(1 - ca.jacobian(tau_e, t))
    out = ca.vertcat(*taus, *facs) if taus else ca.SX(0, 1)
    return ca.Function("cl_tau", [t], [out])


def _library(step: ca.Function, tau: ca.Function) -> tuple[_Library | None, dict[str, Any]]:
    t0 = time.perf_counter()
    src = DRIVER_SOURCE % {"win": LONG_WINDOW}
    flags = ("-O2",)
    key_material = (step.serialize() + "\n" + tau.serialize() + "\n" + src).encode()

    def write_sources(folder: Path) -> list[str]:
        cg = ca.CodeGenerator("idk_cl", {"with_header": True})
        cg.add(step)
        cg.add(tau)
        cg.generate(str(folder) + "/")
        (folder / "idk_driver.c").write_text(src)
        return ["idk_driver.c"]

    lib_path, hit = _compile.cached_library_from_sources("idk_driver", key_material, write_sources, flags,
                                                        optional_flags=("-fopenmp",))
    info = {"compiled": lib_path is not None, "compile_s": time.perf_counter() - t0, "cache_hit": hit}
    if lib_path is None:
        return None, info
    try:
        return _Library(lib_path), info
    except (OSError, AttributeError) as exc:  # passed its checks but does not load (invalid ELF header, issue 12)
        _compile.discard_cached(lib_path, str(exc))
        return None, {**info, "compiled": False}


_SETUPS: "OrderedDict[str, DriverSetup]" = OrderedDict()
_KEYS: "OrderedDict[tuple[int, float, bool, str | None], tuple[ClosedLoopSystem, str]]" = OrderedDict()


def setup(cl: ClosedLoopSystem, h: float, *, record: bool = True, compile: bool | None = None) -> DriverSetup:
    """The (cached) step function, layout and compiled driver of a closed loop.

    Parameters
    ----------
    cl : ClosedLoopSystem
        The assembled closed loop.
    h : float
        Step [s].
    record : bool
        Whether the step records states, inputs, outputs and signals.
    compile : bool or None
        ``False``: no library (the caller runs CasADi's virtual machine); otherwise the driver
        is compiled when a C compiler is present.

    Returns
    -------
    DriverSetup
        ``library`` is None without a compiler or when compilation failed;
        ``info["compile_s"]`` is the time spent on the library in this call (about 0 when the
        setup was cached in memory or on disk).
    """
    cc = _compile.compiler_available()
    memo = _KEYS.get((id(cl), h, record, cc))
    if memo is not None and memo[0] is cl:
        key = memo[1]
    else:
        key = structural_key(cl, h, record=record)
        _KEYS[(id(cl), h, record, cc)] = (cl, key)  # holds cl: its id stays its own
        while len(_KEYS) > 4 * _MAX_SETUPS:
            _KEYS.popitem(last=False)
    hit = _SETUPS.get(key)
    want_lib = compile is not False and cc is not None
    if hit is not None and (hit.library is not None or not want_lib or hit.info.get("compile_failed")):
        _SETUPS.move_to_end(key)
        lib_info = {"compiled": want_lib and hit.library is not None, "compile_s": 0.0, "cache_hit": True}
        return DriverSetup(hit.step, hit.layout, hit.e0, hit.library if want_lib else None, hit.pre,
                           hit.tau_const, lib_info)
    step, layout = build_step(cl, h, 0.0, record=record)
    e0 = None
    if cl.delays:
        e0 = ca.Function("e0", [cl.t, cl.z, cl.P], [ca.vertcat(*[d.expr for d in cl.delays])])
    pre = np.array([layout.geometry[j][1] for j in layout.long], dtype=np.int32)
    tau_c = np.array([float(cl.delays[j].tau) if cl.delays[j].constant else math.nan for j in layout.long])
    lib, info = (None, {"compiled": False, "compile_s": 0.0, "cache_hit": False})
    if want_lib:
        lib, info = _library(step, _tau_function(cl, layout))
    if want_lib and lib is None:
        info = {**info, "compile_failed": True}  # not retried in this process: the VM runs it
    su = DriverSetup(step, layout, e0, lib, pre, tau_c, info)
    _SETUPS[key] = su
    while len(_SETUPS) > _MAX_SETUPS:
        _SETUPS.popitem(last=False)
    return su
