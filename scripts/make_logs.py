"""Generate the synthetic sample logs of ``data/`` with idkit's own open-loop simulator.

Deterministic (fixed seeds).  Run from the repository root::

    .venv/bin/python scripts/make_logs.py

Writes ``data/piezo_multisine.csv`` (t, u, x), ``data/piezo_multisine_v.csv``
(t, u, x, v with v the measured velocity), ``data/ehs_random.csv`` (t, u, x, v,
P1, P2) and copies the Bouc-Wen benchmark into ``data/boucwen_benchmark/``.
The logs are simulated with 8 RK4 substeps per sample, finer than the
estimator's automatic choice, so that a fit is not the simulator inverting
itself exactly.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from idkit.models import get_model
from idkit.identification.openloop import simulate

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
BENCH_SRC = Path("/work/shared/data/boucwen_benchmark")

PIEZO_SEED = 20200
PIEZO_NOISE = {"x": 5e-3, "v": 5e-3}
EHS_SEED = 4004
EHS_NOISE = {"x": 1e-6, "v": 1e-5, "P1": 1e3, "P2": 1e3}


def multisine(n: int, dt: float, f_lo: float, f_hi: float, peak: float, rng: np.random.Generator) -> np.ndarray:
    """Random-phase, flat-amplitude multisine over exactly one period of ``n`` samples, scaled to ``peak``."""
    t = np.arange(n) * dt
    T = n * dt
    ks = np.arange(max(1, int(np.ceil(f_lo * T))), int(np.floor(f_hi * T)) + 1)
    ph = rng.uniform(0, 2 * np.pi, ks.size)
    u = np.sum(np.cos(2 * np.pi * np.outer(t, ks) / T + ph), axis=1)
    return peak * u / np.max(np.abs(u))


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    """Write columns with 10 significant digits (time exact to the sample)."""
    names = list(cols)
    arr = np.column_stack([cols[n] for n in names])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    np.savetxt(tmp, arr, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    tmp.replace(path)


def piezo_logs(seed: int = PIEZO_SEED) -> dict[str, dict[str, np.ndarray]]:
    """Piezo logs: 10 s at 1 kHz, multisine 0.1-5 Hz, peak 2.5 V, from rest."""
    rng = np.random.default_rng(seed)
    dt, n = 1e-3, 10000
    t = np.arange(n) * dt
    u = multisine(n, dt, 0.1, 5.0, 2.5, rng)
    m = get_model("piezo_boucwen", input="u", velocity_output=True)
    y, _ = simulate(m, t, u[:, None], hold="bandlimited", substeps=8)
    x = y[:, 0] + PIEZO_NOISE["x"] * rng.standard_normal(n)
    v = y[:, 1] + PIEZO_NOISE["v"] * rng.standard_normal(n)
    return {"piezo_multisine.csv": {"t": t, "u": u, "x": x}, "piezo_multisine_v.csv": {"t": t, "u": u, "x": x, "v": v}}


def ehs_random_input(n: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """Random input: white noise low-pass filtered (2nd order, 3 Hz) and scaled to 5 V peak, not periodic."""
    from scipy.signal import butter, lfilter

    b, a = butter(2, 3.0 * 2 * dt)
    w = lfilter(b, a, rng.standard_normal(n + 2000))[2000:]
    return 5.0 * w / np.max(np.abs(w))


def ehs_log(seed: int = EHS_SEED) -> dict[str, np.ndarray]:
    """EHS log: 20 s at 2 ms, open-loop random input, x, v, P1, P2 with noise."""
    rng = np.random.default_rng(seed)
    dt, n = 2e-3, 10001
    t = np.arange(n) * dt
    u = ehs_random_input(n, dt, rng)
    m = get_model("ehs_pump", form="physical")
    y, _ = simulate(m, t, u[:, None], hold="foh", substeps=8)
    out = {"t": t, "u": u}
    for j, name in enumerate(m.output_names):
        out[name] = y[:, j] + EHS_NOISE[name] * rng.standard_normal(n)
    return out


def main(argv: list[str] | None = None) -> int:
    """Write every log (``--only piezo|ehs|bench`` to restrict)."""
    args = sys.argv[1:] if argv is None else argv
    only = args[args.index("--only") + 1] if "--only" in args else None
    if only in (None, "piezo"):
        for name, cols in piezo_logs().items():
            write_csv(DATA / name, cols)
            print("wrote", DATA / name)
    if only in (None, "ehs"):
        write_csv(DATA / "ehs_random.csv", ehs_log())
        print("wrote", DATA / "ehs_random.csv")
    if only in (None, "bench") and BENCH_SRC.exists():
        dst = DATA / "boucwen_benchmark"
        dst.mkdir(parents=True, exist_ok=True)
        for f in BENCH_SRC.iterdir():
            shutil.copyfile(f, dst / f.name)
        print("copied", dst)
    return 0


if __name__ == "__main__":
    sys.exit(main())
