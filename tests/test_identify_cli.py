"""``idkit identify`` / ``idkit predict``: exit codes, nothing written on failure, outputs on success."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from idkit.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "data"
PIEZO = ["--model", "piezo_boucwen", "--option", "input=u"]


def _small_log(tmp_path, n=3000):
    """First 3000 samples of the bundled piezo log (keeps the tests fast)."""
    lines = (DATA / "piezo_multisine.csv").read_text().splitlines()[: n + 1]
    p = tmp_path / "piezo.csv"
    p.write_text("\n".join(lines) + "\n")
    return p, lines


def test_identify_and_predict(tmp_path, capsys):
    log = DATA / "piezo_multisine.csv"
    out = tmp_path / "result.json"
    rc = main(["identify", *PIEZO, "--data", str(log), "--fix", "M=1", "--fix", "n=2", "--out", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= {"parameters", "identifiability", "fit", "solver"}
    for n in ("D", "F", "mu1", "mu2", "beta", "chi"):
        p = doc["parameters"][n]
        assert not p["fixed"] and p["std"] > 0 and p["ci95"][0] < p["value"] < p["ci95"][1]
    assert doc["parameters"]["M"]["fixed"] and doc["parameters"]["M"]["value"] == 1.0
    assert set(doc["identifiability"]) >= {"singular_values", "condition_number", "unidentifiable"}
    assert doc["fit"]["rmse"]["x"] > 0 and "x" in doc["fit"]["nrmse_percent"]
    assert set(doc["solver"]) >= {"status", "success", "iterations", "wall_s"}
    pred = tmp_path / "pred.json"
    rc = main(["predict", "--model", "piezo_boucwen", "--params", str(out),
               "--data", str(DATA / "piezo_multisine_v.csv"), "--out", str(pred)])
    assert rc == 0
    pd_ = json.loads(pred.read_text())
    assert pd_["rmse"]["x"] < 2 * 5e-3  # noise level of the log (README)
    assert (tmp_path / "pred.png").stat().st_size > 1000
    assert not list(tmp_path.glob(".*"))  # no temp files left
    assert "rejected fit" not in capsys.readouterr().err
    # the same values marked as a rejected fit: predict still runs, and says so
    doc["verdict"] = {"accepted": False, "reasons": ["lack of fit in x of piezo.csv"]}
    rej = tmp_path / "rejected.json"
    rej.write_text(json.dumps(doc))
    rc = main(["predict", "--model", "piezo_boucwen", "--params", str(rej),
               "--data", str(DATA / "piezo_multisine_v.csv")])
    err = capsys.readouterr().err
    assert rc == 0 and "holds a rejected fit (lack of fit in x of piezo.csv)" in err


def test_unidentifiable_exit_3_nothing_written(tmp_path, capsys):
    log, _ = _small_log(tmp_path, 1500)
    out = tmp_path / "r.json"
    rc = main(["identify", *PIEZO, "--data", str(log), "--fix", "n=2", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3 and not out.exists()
    assert "M, D, F, mu1, mu2" in err and "--fix M=" in err


def _mut(lines, i, text):
    lines = list(lines)
    lines[i] = text
    return lines


@pytest.mark.parametrize("case, phrase", [
    ("missing", "column"),
    ("nan", "not a finite"),
    ("empty", "empty cell"),
    ("text", "not a number"),
    ("dup_time", "duplicated time"),
    ("back_time", "time decreases"),
    ("few", "too few samples"),
    ("badmap", "no such column"),
    ("badfix", "unknown parameter"),
    ("badfixvalue", "is not a number"),
    ("nofile", "not found"),
    ("badoption", "colour"),
])
def test_bad_input_exit_2_nothing_written(tmp_path, capsys, case, phrase):
    _, lines = _small_log(tmp_path, 200)
    extra: list[str] = []
    if case == "missing":
        lines = [ln.rsplit(",", 1)[0] for ln in lines]
    elif case == "nan":
        lines = _mut(lines, 50, "0.049,nan,0.1")
    elif case == "empty":
        lines = _mut(lines, 50, "0.049,,0.1")
    elif case == "text":
        lines = _mut(lines, 50, "0.049,0.1,oops")
    elif case == "dup_time":
        lines = _mut(lines, 51, lines[50])
    elif case == "back_time":
        lines = _mut(lines, 51, "0.01," + lines[51].split(",", 1)[1])
    elif case == "few":
        lines = lines[:5]
    elif case == "badmap":
        extra = ["--map", "pos=x"]
    elif case == "badfix":
        extra = ["--fix", "Q=1"]
    elif case == "badfixvalue":
        extra = ["--fix", "M=heavy"]
    elif case == "badoption":
        extra = ["--option", "colour=red"]
    log = tmp_path / "bad.csv"
    log.write_text("\n".join(lines) + "\n")
    data = str(tmp_path / "absent.csv") if case == "nofile" else str(log)
    out = tmp_path / "r.json"
    rc = main(["identify", *PIEZO, "--data", data, "--fix", "M=1", "--fix", "n=2", *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists()
    assert phrase in err[-1] and len(err[-1]) < 400
    if case in ("nan", "empty", "text"):
        assert "data row 50 (file line 51)" in err[-1] and "column '" in err[-1]
    if case == "missing":
        assert "column 'x'" in err[-1] or "no column for any output" in err[-1]


def test_predict_bad_params_exit_2(tmp_path, capsys):
    bad = tmp_path / "r.json"
    bad.write_text(json.dumps({"parameters": {"M": {"value": "heavy"}}}))
    out = tmp_path / "pred.json"
    rc = main(["predict", *PIEZO, "--params", str(bad), "--data", str(DATA / "piezo_multisine.csv"),
               "--out", str(out)])
    assert rc == 2 and not out.exists() and not (tmp_path / "pred.png").exists()
    bad.write_text("{not json")
    assert main(["predict", *PIEZO, "--params", str(bad), "--data", str(DATA / "piezo_multisine.csv"),
                 "--out", str(out)]) == 2
