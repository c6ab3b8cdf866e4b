"""Design files are data: validated on load, one-line errors with file and key, exit code 2."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from idkit.cli.main import main
from idkit.errors import DesignError
from idkit.scenario import SCENARIOS, load_design

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = sorted((ROOT / "design").glob("*.toml"))


@pytest.mark.parametrize("path", [p for p in DESIGNS if not p.name.startswith("pipeline")], ids=lambda p: p.name)
def test_every_design_file_validates(path):
    mod, design = load_design(str(path))
    assert mod.NAME in SCENARIOS
    runs = mod.runs(design)
    assert runs, "a design must produce at least one run"


def _write(tmp_path, text):
    p = tmp_path / "d.toml"
    p.write_text(text)
    return str(p)


def test_unknown_key_is_named(tmp_path, capsys):
    p = _write(tmp_path, 'scenario = "sun2018_blf"\n[gains]\nk1 = 2.0\nk9 = 1.0\n')
    with pytest.raises(DesignError) as ei:
        load_design(p)
    assert "gains.k9" in str(ei.value) and p in str(ei.value)
    code = main(["simulate", p, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "gains.k9" in err
    assert not (tmp_path / "out").exists()


def test_wrong_type_and_bad_values(tmp_path):
    for text, key in [
        ('scenario = "sun2018_blf"\n[gains]\nk1 = "two"\n', "gains.k1"),
        ('scenario = "sun2018_blf"\n[simulation]\ndt = -1.0\n', "simulation.dt"),
        ('scenario = "sun2018_blf"\n[fuzzy]\ncentres = 3\n', "fuzzy.centres"),
        ('scenario = "sun2018_blf"\ngains = 3\n', "gains"),
        ('scenario = "nope"\n', "scenario"),
        ('[gains]\nk1 = 1.0\n', "scenario"),
        ('scenario = "sun2018_blf"\n[gains\n', None),
    ]:
        with pytest.raises(DesignError) as ei:
            load_design(_write(tmp_path, text))
        if key:
            assert f"'{key}'" in str(ei.value), (text, str(ei.value))


def test_overrides_are_validated(tmp_path):
    mod, d = load_design(str(ROOT / "design/sun2018_blf.toml"), ["gains.k1=3.5", "simulation.t_final=1.0"])
    assert d.gains.k1 == 3.5 and d.simulation.t_final == 1.0
    with pytest.raises(DesignError):
        load_design(str(ROOT / "design/sun2018_blf.toml"), ["gains.k1=abc"])
    with pytest.raises(DesignError):
        load_design(str(ROOT / "design/sun2018_blf.toml"), ["gains.nokey=1"])


def test_simulate_cli_writes_outputs(tmp_path):
    out = tmp_path / "sim"
    proc = subprocess.run([sys.executable, "-m", "idkit.cli.main", "simulate", str(ROOT / "design/sun2018_blf.toml"),
                           "--out", str(out), "--set", "simulation.t_final=2.0"], capture_output=True, text=True)
    # exit 1: the paper's design violates its own constraint |x2| < k_c2 = 1.5 (x2 reaches 1.83; blf.kb2 of the
    # certificate fails too); the outputs are written all the same
    assert proc.returncode == 1 and "violate a constraint" in proc.stdout, proc.stderr
    for f in ("metrics.json", "trajectory.csv", "outputs.png", "tracking_error.png", "control_input.png",
              "states.png"):
        assert (out / f).exists(), f
    m = json.loads((out / "metrics.json").read_text())["runs"]["blf"]
    for key in ("tracking_rmse", "tracking_max_after_transient", "control_energy", "state_max_abs",
                "constraints", "dt", "steps", "wall_s"):
        assert key in m
    assert m["step_refinement"]["dt_design"] == 0.001 and m["steps"] == round(2.0 / m["dt"])  # dt by refinement
    import pandas as pd

    df = pd.read_csv(out / "trajectory.csv")
    assert len(df) == 2000 and {"t", "x1", "x2", "u", "e"} <= set(df.columns)
