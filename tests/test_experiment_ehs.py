"""EHS (004) experiment design checked on the independent scipy simulator (slow).

A D-optimal piecewise-constant input (20 s at 2 ms, |u| <= 4 V, the declared stroke |x1| <= 0.15 m)
is played into ``tests/independent_sims.ehs_log`` (LSODA, from rest at x = 0 with unpressurised chambers,
as the design assumes) with noise; the stroke must hold along the whole simulated experiment, and the
geometric mean of the standard deviations identified on those logs must be at least 2x smaller than
on logs of the design's own random-phase multisine baseline (same band and limits, amplitude scaled to
keep the stroke).  ``python tests/test_experiment_ehs.py`` prints the figures.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from idkit.experiment.basis import Limits, random_phase_multisine
from idkit.identification.estimator import Dataset, identify
from idkit.models import get_model
from independent_sims import EHS_TRUE, ehs_log
from test_experiment import _bandlimited

NOISE = {"x": 1e-6, "v": 1e-5, "P1": 1e3, "P2": 1e3}
FREE = list(EHS_TRUE)
SEEDS = 3


def _design(out: Path) -> dict:
    args = ["--model", "ehs_pump", *[f"--noise={k}={v}" for k, v in NOISE.items()], "--duration", "20", "--dt", "0.002",
            "--u-min", "-4", "--u-max", "4", "--basis", "piecewise-constant", "--max-iter", "40", "--no-progress",
            "--out", str(out)]
    r = subprocess.run([sys.executable, "-m", "idkit", "design-experiment", *args], capture_output=True, text=True,
                       timeout=3600)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "design.json").read_text())


def _foh(t_s: np.ndarray, u_s: np.ndarray):
    """Straight lines between the samples (what a DAC with linear interpolation plays), and their slope."""
    slope = np.diff(u_s) / np.diff(t_s)

    def u(t):
        return np.interp(t, t_s, u_s)

    def ud(t):
        k = np.clip(np.searchsorted(t_s, t, side="right") - 1, 0, slope.size - 1)
        return slope[k]

    return u, ud


def _fit(log: dict, hold: str) -> np.ndarray:
    m = get_model("ehs_pump")
    ds = Dataset("sim", log["t"], log["u"][:, None], {k: log[k] for k in NOISE}, hold, "user")
    res = identify(m, ds, noise=NOISE, starts=1)
    return res.std[[res.names.index(n) for n in FREE]]


def ehs_study(out: Path, seeds: int = SEEDS) -> dict:
    """Figures of the EHS study (module docstring)."""
    doc = _design(out)
    data = np.loadtxt(out / "input.csv", delimiter=",", skiprows=1)
    t_s, u_s = data[:, 0], data[:, 1]
    lim = Limits(-4.0, 4.0)
    f = doc["baselines"]["random-phase multisine"]["amplitude_scale"]
    ms = f * random_phase_multisine(t_s, tuple(doc["band_hz"]), lim, np.random.default_rng(doc["seed"]))
    kw = dict(T=float(t_s[-1]), dt=0.002, x0=0.0, p_charge=0.0, params=EHS_TRUE)
    sd_d, sd_b, stroke = [], [], []
    for s in range(seeds):
        log = ehs_log(s, noise=NOISE, inputs=_foh(t_s, u_s), **kw)
        stroke.append(float(np.max(np.abs(log["x_true"]))))
        sd_d.append(_fit(log, "foh"))
        logb = ehs_log(s, noise=NOISE, inputs=_bandlimited(t_s, ms), **kw)
        stroke.append(float(np.max(np.abs(logb["x_true"]))))
        sd_b.append(_fit(logb, "bandlimited"))
    truth = np.array([EHS_TRUE[n] for n in FREE])
    gd = float(np.exp(np.mean(np.log(np.mean(sd_d, axis=0) / truth))))
    gb = float(np.exp(np.mean(np.log(np.mean(sd_b, axis=0) / truth))))
    pred = np.array([doc["designed"]["predicted_sd"][n] for n in FREE])
    return {"max_abs_x": max(stroke), "geomean_rel_sd_designed": gd, "geomean_rel_sd_random_multisine": gb,
            "measured_improvement": gb / gd, "predicted_improvement": doc["predicted_improvement"],
            "identified_over_predicted_sd": dict(zip(FREE, (np.mean(sd_d, axis=0) / pred).tolist())), "seeds": seeds}


@pytest.mark.slow
def test_ehs_design_keeps_the_stroke_and_halves_the_sd_by_reidentification(tmp_path) -> None:
    f = ehs_study(tmp_path / "d")
    assert f["max_abs_x"] <= 0.15, f
    assert f["measured_improvement"] >= 2.0, f


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(ehs_study(Path(d) / "d", int(sys.argv[1]) if len(sys.argv) > 1 else SEEDS), indent=1))
