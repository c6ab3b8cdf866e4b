"""idkit tune on the generic DC-motor examples, end to end (slow: identify, tune, then the other commands).

When tune claims feasibility, ``idkit simulate DIR/design.toml --gains DIR/cert.json --params result.json
--param-corners`` (the certified box's corners at every corner of the identified intervals) exits 0,
``idkit verify`` accepts the certificate and ``idkit montecarlo --gains`` runs on it.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from idkit.cli.main import main as cli

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("motor") / "result.json"
    assert cli(["identify", "--model", str(ROOT / "examples" / "dc_motor" / "dc_motor.py"), "--data",
                str(ROOT / "data" / "dc_motor_id.csv"), "--fix", "R=2.0", "--fix", "L=0.05", "--hold", "zoh",
                "--out", str(out)]) == 0
    return out


def _tune(args: list[str], out: Path) -> dict:
    code = cli(["tune", *args, "--out", str(out), "--no-plots", "--max-evaluations", "12", "--seed", "2"])
    summ = json.loads((out / "summary.json").read_text())
    assert code == (0 if summ["feasible"] and summ["certified"] else 1)
    assert summ["feasible"] and summ["certified"], summ["verdict"]
    assert summ["tuned"]["objective"] <= summ["design_gains"]["objective"]
    return summ


def test_tuned_with_params_simulates_at_the_parameter_corners(result: Path, tmp_path: Path) -> None:
    out = tmp_path / "tuned"
    _tune([str(ROOT / "examples" / "dc_motor" / "motor_pid.toml"), "--params", str(result)], out)
    assert cli(["verify", str(out / "cert.json"), "--design", str(out / "design.toml"), "--params", str(result)]) == 0
    assert cli(["simulate", str(out / "design.toml"), "--gains", str(out / "cert.json"), "--params", str(result),
                "--param-corners", "--out", str(tmp_path / "sim"), "--no-plots", "--fixed-step"]) == 0


@pytest.mark.parametrize("design", ["motor_pid.toml", "motor_lqr.toml"])
def test_tuned_design_file_accepted_by_verify_simulate_montecarlo(result: Path, tmp_path: Path, design: str) -> None:
    # the design names its result itself (plant.params), as the examples do: no --params anywhere
    text = (ROOT / "examples" / "dc_motor" / design).read_text()
    text = text.replace('model = "dc_motor.py"', f'model = "{ROOT / "examples" / "dc_motor" / "dc_motor.py"}"')
    text = text.replace('params = "result.json"', f'params = "{result}"')
    (tmp_path / design).write_text(text)
    out = tmp_path / "tuned"
    _tune([str(tmp_path / design)], out)
    assert cli(["verify", str(out / "cert.json"), "--design", str(out / "design.toml")]) == 0
    assert cli(["simulate", str(out / "design.toml"), "--gains", str(out / "cert.json"), "--out",
                str(tmp_path / "sim"), "--no-plots", "--fixed-step"]) == 0
    assert cli(["montecarlo", str(out / "design.toml"), "--gains", str(out / "cert.json"), "--samples", "8",
                "--seed", "1", "--out", str(tmp_path / "mc"), "--no-plots", "--no-progress"]) == 0
