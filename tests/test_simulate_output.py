"""Output volume of ``idkit simulate``: no table written twice, written trajectories decimated to --max-rows."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import idkit
from idkit.cli.main import main as idkit_main
from idkit.cli.simulate import trajectory_every

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("n, m", [(20000, 10000), (20001, 10000), (10001, 10000), (7, 2), (7, 3), (1000, 999),
                                  (10, 10), (3, 0)])
def test_stride_keeps_at_most_max_rows_with_the_last_sample(n, m):
    k = trajectory_every(n, m)
    rows = set(range(0, n, k)) | {n - 1}  # what to_csv writes
    assert len(rows) <= (m if m else n) and (m == 0 or n > m or k == 1)
    assert k == 1 or len(set(range(0, n, k - 1)) | {n - 1}) > m  # the smallest stride that fits


def test_every_run_written_once_and_decimated_rows_are_the_simulated_samples(tmp_path):
    out = tmp_path / "sim"
    sets = ["--set", "simulation.t_final=0.5"]
    design = ROOT / "design" / "li2020_piezo_sf.toml"
    assert idkit_main(["simulate", str(design), "--out", str(out), "--no-plots", "--fixed-step",
                       "--max-rows", "400"] + sets) in (0, 1)
    metrics = json.loads((out / "metrics.json").read_text())["runs"]
    csvs = sorted(p.name for p in out.glob("*.csv"))
    assert csvs == sorted(m["trajectory_file"] for m in metrics.values()) and len(csvs) == len(metrics) > 1
    first = next(iter(metrics))
    assert metrics[first]["trajectory_file"] == "trajectory.csv" and not (out / f"trajectory_{first}.csv").exists()
    sims = idkit.simulate(design, overrides=["simulation.t_final=0.5"])  # the API, every sample
    for run, res in sims:
        m = metrics[run.label]
        written = pd.read_csv(out / m["trajectory_file"])
        full = res.to_pandas().reset_index()
        k = m["trajectory_every"]
        assert len(written) <= 400 and k == trajectory_every(len(full), 400) and k > 1
        idx = sorted(set(range(0, len(full), k)) | {len(full) - 1})
        np.testing.assert_allclose(written["t"], full["t"].iloc[idx], rtol=1e-9, atol=1e-12)
        for col in ("x", "e", "u"):
            ref = full[col].iloc[idx].to_numpy()
            np.testing.assert_allclose(written[col], ref, rtol=1e-8, atol=1e-9 * max(1.0, np.abs(ref).max()))


def test_max_rows_zero_writes_every_sample_and_bad_values_are_refused(tmp_path, capsys):
    design = str(ROOT / "design" / "sun2018_blf.toml")
    sets = ["--set", "simulation.t_final=1", "--set", "simulation.transient=0.5", "--no-plots", "--fixed-step"]
    assert idkit_main(["simulate", design, "--out", str(tmp_path / "a"), "--max-rows", "0"] + sets) in (0, 1)
    n = len(pd.read_csv(tmp_path / "a" / "trajectory.csv"))
    (run, res), = idkit.simulate(design, overrides=["simulation.t_final=1", "simulation.transient=0.5"])
    assert n == len(res.time)
    capsys.readouterr()
    assert idkit_main(["simulate", design, "--out", str(tmp_path / "b"), "--max-rows", "1"] + sets) == 2
    assert "--max-rows" in capsys.readouterr().err and not (tmp_path / "b").exists()
