"""Make the DC-motor logs of ``data/`` with scipy alone (no idkit code): the worked example's "rig".

Run from the repository root::

    .venv/bin/python scripts/make_dc_motor_log.py

The motor (written here independently of ``examples/dc_motor/dc_motor.py``)::

    L di/dt = V - R i - K w
    J dw/dt = K i - b w - Tc tanh(w / w_s)

with R = 2 ohm, L = 50 mH, K = 0.12 N m/A, J = 2e-3 kg m^2, b = 1e-3 N m s/rad,
Tc = 0.03 N m, w_s = 0.1 rad/s.  The voltage is a random staircase (levels
uniform in [-12, 12] V held 0.1-0.6 s, changing only at sample instants, so a
zero-order hold is exact); each constant-voltage piece is integrated by
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10, atol 1e-12) from the end
of the previous one.  Samples at 1 kHz, white Gaussian noise on the measured
current (0.01 A) and speed (0.05 rad/s).  Deterministic seeds.

Writes ``data/dc_motor_id.csv`` (10 s, seed 1010) for identification and
``data/dc_motor_val.csv`` (6 s, seed 2020) for validation; columns t, V, current, speed.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"

TRUE = {"R": 2.0, "L": 0.05, "K": 0.12, "J": 2e-3, "b": 1e-3, "Tc": 0.03}
W_S = 0.1          # rad/s, tanh smoothing of the Coulomb friction
DT = 1e-3          # s, sampling period
NOISE = {"current": 0.01, "speed": 0.05}


def motor_rhs(_t: float, z: np.ndarray, volts: float, p: dict) -> list[float]:
    """Right-hand side of the motor at a constant voltage."""
    cur, w = z
    di = (volts - p["R"] * cur - p["K"] * w) / p["L"]
    dw = (p["K"] * cur - p["b"] * w - p["Tc"] * np.tanh(w / W_S)) / p["J"]
    return [di, dw]


def staircase(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random voltage levels held for 100-600 samples."""
    v = np.empty(n)
    k = 0
    while k < n:
        hold = int(rng.integers(100, 601))
        v[k:k + hold] = rng.uniform(-12.0, 12.0)
        k += hold
    return v


def make_log(path: Path, seconds: float, seed: int) -> None:
    """Simulate one log and write it as CSV."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / DT))
    t = np.arange(n) * DT
    volts = staircase(n, rng)
    states = np.zeros((n, 2))
    z = np.zeros(2)
    k = 0
    while k < n:  # integrate each constant-voltage piece exactly (to rtol 1e-10)
        j = k
        while j + 1 < n and volts[j + 1] == volts[k]:
            j += 1
        t_eval = t[k:j + 1]
        t_end = t[j + 1] if j + 1 < n else t[j]
        span = (t[k], max(t_end, t[j]))
        sol = solve_ivp(motor_rhs, span, z, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t_eval,
                        args=(volts[k], TRUE))
        if not sol.success:
            raise RuntimeError(sol.message)
        states[k:j + 1] = sol.y.T
        if j + 1 < n:
            z = solve_ivp(motor_rhs, (t[j], t_end), sol.y[:, -1], method="DOP853", rtol=1e-10, atol=1e-12,
                          args=(volts[k], TRUE)).y[:, -1]
        k = j + 1
    cur = states[:, 0] + rng.normal(0.0, NOISE["current"], n)
    spd = states[:, 1] + rng.normal(0.0, NOISE["speed"], n)
    with path.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["t", "V", "current", "speed"])
        for row in zip(t, volts, cur, spd):
            wr.writerow([f"{row[0]:.4f}", f"{row[1]:.6f}", f"{row[2]:.6f}", f"{row[3]:.6f}"])


if __name__ == "__main__":
    make_log(DATA / "dc_motor_id.csv", 10.0, 1010)
    make_log(DATA / "dc_motor_val.csv", 6.0, 2020)
    print("wrote data/dc_motor_id.csv and data/dc_motor_val.csv")
