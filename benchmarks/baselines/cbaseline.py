"""Compile and call the plain-C transcription ``sun2018_rk4.c`` (at bench time, ``cc -O2``)."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

__all__ = ["SUN2018_PAR", "SUN2018_Z0", "compile_c", "run_c"]

HERE = Path(__file__).resolve().parent

#: sun2018 design values in the order of ``sun2018_run``'s ``par`` (design/sun2018_blf.toml)
SUN2018_PAR = {"theta1": 0.1, "theta2": 0.2, "d_amp": 0.2, "k1": 2.0, "k2": 2.0, "kb1": 1.0, "kb2": 1.0,
               "a1": 1.0, "a2": 1.0, "gamma": 1.0, "amplitude": 0.5, "omega": 2.0, "width": 1.0, "tau1": 1.0,
               "tau2": 2.0, "transient": 5.0}
SUN2018_Z0 = (0.6, -0.2, 0.1)


def compile_c(folder: Path, flags: tuple[str, ...] = ("-O2",)) -> ctypes.CDLL:
    """Compile ``sun2018_rk4.c`` into ``folder`` and load it.

    Parameters
    ----------
    folder : Path
        Build folder.
    flags : tuple of str
        Optimisation flags.
    """
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        raise RuntimeError("no C compiler")
    out = Path(folder) / "sun2018_rk4.so"
    subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(out), str(HERE / "sun2018_rk4.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(out))
    lib.sun2018_run.restype = ctypes.c_int
    return lib


def run_c(lib: ctypes.CDLL, n_steps: int, h: float, par: dict[str, float] | None = None,
          z0: tuple[float, float, float] = SUN2018_Z0) -> tuple[np.ndarray, np.ndarray]:
    """One whole run: allocate the record buffer, integrate, return ``(rows (n, 5), metrics (6,))``.

    Parameters
    ----------
    lib : ctypes.CDLL
        From :func:`compile_c`.
    n_steps : int
        Number of steps.
    h : float
        Step [s].
    par : dict, optional
        Overrides of :data:`SUN2018_PAR`.
    z0 : tuple
        Initial ``(x1, x2, theta_hat)``.
    """
    p = dict(SUN2018_PAR)
    p.update(par or {})
    P = np.array(list(p.values()), dtype=float)
    Z = np.array(z0, dtype=float)
    rec = np.empty((n_steps, 5))
    met = np.empty(6)
    dp = ctypes.POINTER(ctypes.c_double)
    code = lib.sun2018_run(ctypes.c_int(n_steps), ctypes.c_double(h), P.ctypes.data_as(dp), Z.ctypes.data_as(dp),
                           rec.ctypes.data_as(dp), met.ctypes.data_as(dp))
    if code:
        raise RuntimeError(f"sun2018_run failed ({code})")
    return rec, met
