"""Experiment design checked by re-identification on logs of the independent scipy simulators (slow).

Piezo (000): a D-optimal multisine (10 s at 2 ms, |u| <= 2.5 V, M fixed) is played into
``tests/independent_sims.piezo_log`` with noise for 40 seeds; every log is identified.  The predicted
standard deviations must match the identified ones within 20 % on average, the 95 % intervals must cover
the truth 92-98 % of the time (pooled over parameters and seeds), and the geometric mean of the identified
standard deviations must be at least 2x smaller than with the simulator's own random-phase multisine of the
same band and peak.  ``python tests/test_experiment_study.py`` prints the figures (docs/identification.md).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from idkit.identification.estimator import Dataset, identify
from idkit.models import get_model
from independent_sims import PIEZO_TRUE, piezo_log
from test_experiment import PIEZO, PIEZO_FREE, _bandlimited

SEEDS = 40


def _design(out: Path) -> dict:
    r = subprocess.run([sys.executable, "-m", "idkit", "design-experiment", *PIEZO, "--fix", "M=1", "--duration", "10",
                        "--dt", "0.002", "--u-min", "-2.5", "--u-max", "2.5", "--no-progress", "--out", str(out)],
                       capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "design.json").read_text())


def _fit(log: dict, hold: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = get_model("piezo_boucwen", input="u")
    ds = Dataset("sim", log["t"], log["u"][:, None], {"x": log["x"]}, hold, "user")
    res = identify(m, ds, fixed={"M": 1.0}, noise={"x": 5e-3}, starts=1)
    idx = [res.names.index(n) for n in PIEZO_FREE]
    return res.values[idx], res.std[idx], np.column_stack([res.ci_low[idx], res.ci_high[idx]])


def piezo_study(out: Path, seeds: int = SEEDS, first: int = 0) -> dict:
    """Figures of the piezo study (module docstring)."""
    doc = _design(out)
    data = np.loadtxt(out / "input.csv", delimiter=",", skiprows=1)
    u, ud = _bandlimited(data[:, 0], data[:, 1])
    pred = np.array([doc["designed"]["predicted_sd"][n] for n in PIEZO_FREE])
    truth = np.array([PIEZO_TRUE[n] for n in PIEZO_FREE])
    est, sds, cover = [], [], []
    for s in range(first, first + seeds):
        v, sd, ci = _fit(piezo_log(s, T=10.0, dt=0.002, pre=0.0, inputs=(u, ud)), doc["designed"]["hold"])
        est.append(v)
        sds.append(sd)
        cover.append((ci[:, 0] <= truth) & (truth <= ci[:, 1]))
    base = [_fit(piezo_log(s, T=10.0, dt=0.002, pre=0.0), "bandlimited")[1] for s in range(3)]
    sds, est = np.array(sds), np.array(est)
    gm = float(np.exp(np.mean(np.log(sds.mean(axis=0) / truth))))
    gm_base = float(np.exp(np.mean(np.log(np.mean(base, axis=0) / truth))))
    return {"predicted_sd": dict(zip(PIEZO_FREE, pred.tolist())),
            "identified_sd_mean": dict(zip(PIEZO_FREE, sds.mean(axis=0).tolist())),
            "empirical_sd": dict(zip(PIEZO_FREE, est.std(axis=0, ddof=1).tolist())),
            "mean_abs_rel_error_identified_vs_predicted": float(np.mean(np.abs(sds.mean(axis=0) / pred - 1))),
            "mean_abs_rel_error_empirical_vs_predicted": float(np.mean(np.abs(est.std(axis=0, ddof=1) / pred - 1))),
            "coverage_95": float(np.mean(cover)), "covered": int(np.sum(cover)), "seeds": seeds, "first_seed": first,
            "estimates": est.tolist(),
            "geomean_rel_sd_designed": gm, "geomean_rel_sd_random_multisine": gm_base,
            "measured_improvement": gm_base / gm, "predicted_improvement": doc["predicted_improvement"]}


@pytest.mark.slow
def test_piezo_predicted_sd_coverage_and_improvement_by_reidentification(tmp_path) -> None:
    f = piezo_study(tmp_path / "d")
    assert f["mean_abs_rel_error_identified_vs_predicted"] <= 0.20, f
    assert f["mean_abs_rel_error_empirical_vs_predicted"] <= 0.20, f  # 40 seeds: the spread's own sd is ~11 %
    assert 0.92 <= f["coverage_95"] <= 0.98, f
    assert f["measured_improvement"] >= 2.0, f


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        n, k = (int(sys.argv[1]) if len(sys.argv) > 1 else SEEDS), (int(sys.argv[2]) if len(sys.argv) > 2 else 0)
        print(json.dumps(piezo_study(Path(d) / "d", n, k), indent=1))
