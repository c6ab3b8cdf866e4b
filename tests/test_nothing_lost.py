"""Issue 21, sections 3 and 4: Monte Carlo exit codes and plots; nothing lost, nothing silent.

Every case of the hostile review is kept here as a short test: inputs never deleted, staging
folders unique and crash-safe, one-line errors instead of tracebacks and hangs, usage errors on
one line, inputs that were accepted silently now refused or warned about.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from idkit.cli.main import main as idkit_main

ROOT = Path(__file__).resolve().parents[1]
SUN = ROOT / "design" / "sun2018_blf.toml"
LI_SF = ROOT / "design" / "li2020_piezo_sf.toml"
PY = sys.executable


def _err_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


# ------------------------------------------------------------------------------ section 3: montecarlo
def test_montecarlo_exits_1_when_samples_violate_a_constraint_like_simulate(tmp_path, capsys):
    """sun2018 at its design point exceeds |x2| <= 1.5 near t = 1 s: simulate and montecarlo both exit 1."""
    rc_mc = idkit_main(["montecarlo", str(SUN), "--samples", "3", "--seed", "1", "--t-final", "2",
                        "--out", str(tmp_path / "mc"), "--no-progress", "--no-plots"])
    out = capsys.readouterr().out
    rc_sim = idkit_main(["simulate", str(SUN), "--set", "simulation.t_final=2", "--set", "simulation.transient=1",
                         "--out", str(tmp_path / "sim"), "--no-plots", "--fixed-step"])
    capsys.readouterr()
    assert rc_mc == 1 and rc_sim == 1
    assert "FAILED: 3 of 3 samples miss x2 <= 1.5" in out
    summ = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert summ["all_pass"] is False and summ["constraints"]["x2"]["fraction_met"] == 0.0
    # without --vary every sample is the design point: its max |x2| is the recorded trajectory's
    traj = pd.read_csv(tmp_path / "sim" / "trajectory.csv")
    samples = pd.read_csv(tmp_path / "mc" / "samples.csv")
    assert len(samples) == 3
    x2 = [c for c in samples.columns if "x2" in c and "max" in c][0]
    np.testing.assert_allclose(samples[x2], np.abs(traj["x2"]).max(), rtol=1e-6)


def test_montecarlo_without_vary_runs_every_sample(tmp_path, capsys):
    """No --vary, no --gains: 20 samples (chunks of 2) used to write 10 rows and crash in samples.csv."""
    rc = idkit_main(["montecarlo", str(LI_SF), "--samples", "20", "--seed", "1", "--t-final", "1",
                     "--out", str(tmp_path / "mc"), "--no-progress", "--no-plots"])
    capsys.readouterr()
    assert rc == 0
    df = pd.read_csv(tmp_path / "mc" / "samples.csv")
    assert len(df) == 20 and df.nunique().max() <= 20
    metric = [c for c in df.columns if c.startswith("rmse") or "rmse" in c][0]
    assert df[metric].nunique() == 1  # every sample is the design point


def test_montecarlo_help_example_runs_and_writes_the_plots(tmp_path, capsys, monkeypatch):
    """The example of `idkit montecarlo --help` (certify, then sample) runs as printed (fewer samples)."""
    with pytest.raises(SystemExit):
        idkit_main(["montecarlo", "--help"])
    text = capsys.readouterr().out.split("example:", 1)[1]
    commands = [c.split() for c in text.replace("\\\n", " ").strip().splitlines()]
    assert [c[1] for c in commands] == ["certify", "montecarlo"]
    (tmp_path / "design").mkdir()
    shutil.copy(LI_SF, tmp_path / "design" / LI_SF.name)
    monkeypatch.chdir(tmp_path)
    assert idkit_main(commands[0][1:]) == 0
    mc = commands[1][1:]
    mc[mc.index("--samples") + 1] = "24"
    assert idkit_main(mc + ["--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "FAILED" not in out
    d = tmp_path / "out" / "mc"
    for name in ("summary.json", "samples.csv", "mc_tracking.png", "mc_constraints.png", "mc_gains.png",
                 "mc_envelope.png"):
        assert (d / name).stat().st_size > 0, name
    summ = json.loads((d / "summary.json").read_text())
    df = pd.read_csv(d / "samples.csv")
    u_max = [c for c in df.columns if "u" in c and "max" in c]
    assert summ["all_pass"] is True and summ["constraints"]["u"]["fraction_met"] == 1.0
    assert u_max and (df[u_max[0]] <= 3.0).all()
    assert not list(tmp_path.glob("out/.idkit-*"))  # no staging folder left


# ------------------------------------------------------------------------------ (d) usage errors
@pytest.mark.parametrize("argv", [["simulate"], ["montecarlo", str(SUN), "--samples", "2"],
                                  ["simulate", str(SUN), "--out", "x", "--bogus"],
                                  ["montecarlo", str(SUN), "--samples", "two", "--seed", "1", "--out", "x"],
                                  ["run"]])
def test_usage_errors_are_one_line(argv, capsys):
    rc = idkit_main(argv)
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"idkit {argv[0]}: error: ") and "--help" in lines[0]


# ------------------------------------------------------------------------------ (b) tracebacks
@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_montecarlo_t_final_not_a_positive_number(value, tmp_path, capsys):
    rc = idkit_main(["montecarlo", str(SUN), "--samples", "2", "--seed", "1", "--t-final", value,
                     "--out", str(tmp_path / "mc")])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "--t-final" in lines[0]
    assert not (tmp_path / "mc").exists()


def test_scheduler_empty_string_is_refused(tmp_path, capsys):
    rc = idkit_main(["montecarlo", str(SUN), "--samples", "2", "--seed", "1", "--scheduler", "",
                     "--out", str(tmp_path / "mc")])
    lines = _err_lines(capsys)
    assert rc == 2 and len(lines) == 1 and "--scheduler" in lines[0]
