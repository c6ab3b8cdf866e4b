"""A mistyped command, option or choice gets a "did you mean" on its one error line (exit 2)."""
from __future__ import annotations

from pathlib import Path

import pytest

from idkit.cli.main import COMMANDS, did_you_mean
from idkit.cli.main import main as idkit_main

ROOT = Path(__file__).resolve().parents[1]
DESIGN = str(ROOT / "design" / "sun2018_blf.toml")


def _err(capsys) -> str:
    return capsys.readouterr().err


def test_unknown_command(capsys):
    assert idkit_main(["simulat", DESIGN]) == 2
    first = _err(capsys).splitlines()[0]
    assert "unknown command 'simulat'" in first and "did you mean 'simulate'?" in first
    assert idkit_main(["zzzzzz"]) == 2
    assert "did you mean" not in _err(capsys)  # nothing close: no guess


@pytest.mark.parametrize("argv, typed, meant", [
    (["simulate", DESIGN, "--out", "o", "--fixed-stp"], "--fixed-stp", "--fixed-step"),
    (["simulate", DESIGN, "--outt", "o"], "--outt", "--out"),  # argparse first says --out is missing
    (["montecarlo", DESIGN, "--samples", "2", "--seed", "1", "--out", "o", "--vari", "x"], "--vari", "--vary"),
    (["linearize", "--model", "m", "--at-trim"], "--at-trim", "--trim"),
])
def test_unknown_option(tmp_path, capsys, monkeypatch, argv, typed, meant):
    monkeypatch.chdir(tmp_path)
    assert idkit_main(argv) == 2
    err = _err(capsys).strip().splitlines()
    assert len(err) == 1 and f"'{meant}'" in err[0] and "did you mean" in err[0], err
    assert not (tmp_path / "o").exists()


def test_helper_is_quiet_when_nothing_is_close():
    assert did_you_mean("certfy", list(COMMANDS)).startswith("; did you mean 'certify'")  # the closest first
    assert did_you_mean("--qqq", ["--out", "--set"]) == ""


def test_describe_and_identify_parsers_hint_too(capsys):
    assert idkit_main(["describe", "piezo_boucwen", "--optoin", "input=u"]) == 2
    err = _err(capsys).strip().splitlines()
    assert len(err) == 1 and "did you mean '--option'?" in err[0]
    assert idkit_main(["identify", "--model", "m", "--data", "d.csv", "--method", "lmm"]) == 2
    err = _err(capsys).strip().splitlines()
    assert len(err) == 1 and "did you mean 'lm'?" in err[0]
