"""``idkit identify``: several --data logs, --x0/--fix-x0, --plots, exit 5 for a rejected fit, exit 2 for bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

import independent_sims as S
from idkit.cli.main import main
from idkit.errors import EXIT_CODES, FitRejectedError

PIEZO = ["--model", "piezo_boucwen", "--option", "input=u", "--fix", "M=1", "--fix", "n=2", "--starts", "1"]


def _write(path, cols):
    names = list(cols)
    np.savetxt(path, np.column_stack([cols[n] for n in names]), delimiter=",", header=",".join(names),
               comments="", fmt="%.10g")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    out = []
    for seed, pre in ((21, 0.9), (22, 1.7)):
        L = S.piezo_log(seed, T=4.0, dt=2e-3, pre=pre)
        p = d / f"p{seed}.csv"
        _write(p, {"t": L["t"], "u": L["u"], "x": L["x"]})
        out.append((p, L))
    return out


def test_two_logs_x0_report_and_plots(tmp_path, logs, capsys):
    out = tmp_path / "r.json"
    plots = tmp_path / "plots"
    rc = main(["identify", *PIEZO, "--data", str(logs[0][0]), "--data", str(logs[1][0]), "--out", str(out),
               "--plots", str(plots)])
    text = capsys.readouterr().out
    assert rc == 0, text
    doc = json.loads(out.read_text())
    assert doc["verdict"]["accepted"] and doc["solver"]["status"] == "converged"
    assert [r["data"] for r in doc["initial_states"]] == [str(logs[0][0]), str(logs[1][0])]
    for row, (_, L) in zip(doc["initial_states"], logs):
        lo, hi = row["states"]["x1"]["ci95"]
        assert lo <= L["state0"][0] <= hi
    assert "x" in doc["residuals"]["datasets"][1]["outputs"]
    assert sorted(p.name for p in plots.iterdir()) == ["compare_1.png", "compare_2.png", "residuals_1.png",
                                                       "residuals_2.png"]
    assert "x1(0)" in text and "reached the best minimum" in text
    # one fit line per log, each naming its log; plots readable like the JSON (0644 under the usual umask)
    for p_, _ in logs:
        assert f"fit x ({p_}): rmse" in text
    import os
    import stat

    umask = os.umask(0)
    os.umask(umask)
    for png in plots.iterdir():
        assert stat.S_IMODE(png.stat().st_mode) == stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask


def test_fixed_state_from_x0(tmp_path, logs):
    out = tmp_path / "r.json"
    L = logs[0][1]
    rc = main(["identify", *PIEZO, "--data", str(logs[0][0]), "--x0", f"theta={L['state0'][2]:.12g}",
               "--fix-x0", "theta", "--out", str(out)])
    assert rc == 0
    th = json.loads(out.read_text())["initial_states"][0]["states"]["theta"]
    assert th["fixed"] and th["source"] == "user" and th["value"] == pytest.approx(L["state0"][2], rel=1e-10)


def test_rejected_fit_exits_5_and_writes_the_reasons(tmp_path, logs, capsys):
    out = tmp_path / "r.json"
    rc = main(["identify", *PIEZO, "--data", str(logs[0][0]), "--fix", "beta=0.2", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == FitRejectedError.exit_code == 5 and EXIT_CODES[[k for k in EXIT_CODES if "rejected" in k][0]] == 5
    doc = json.loads(out.read_text())
    assert not doc["verdict"]["accepted"] and doc["solver"]["status"] == "rejected"
    # with beta held at 0.2 the fit either misses the noise level or escapes to chi > beta (both seen)
    assert "fit rejected" in err[-1] and doc["verdict"]["reasons"]
    assert all(r in err[-1] for r in doc["verdict"]["reasons"])
    assert any("lack of fit" in r or "beta_gt_abs_chi" in r for r in doc["verdict"]["reasons"])


@pytest.mark.parametrize("extra, phrase", [
    (["--x0", "zz=1"], "no state 'zz'"),
    (["--fix-x0", "speed"], "no state 'speed'"),
    (["--start", "x1=0.01"], "--x0 x1=VALUE"),
    (["--map", "u=x"], "clashing columns"),
    (["--x0", "x1=abc"], "is not a number"),
    (["--starts", "0"], "must be >= 1"),
])
def test_bad_input_exit_2_nothing_written(tmp_path, logs, capsys, extra, phrase):
    out = tmp_path / "r.json"
    plots = tmp_path / "plots"
    rc = main(["identify", *PIEZO, "--data", str(logs[0][0]), *extra, "--out", str(out), "--plots", str(plots)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists() and not plots.exists()
    assert phrase in err[-1] and len(err[-1]) < 400


def test_state_on_its_bound_is_printed_with_its_value(capsys):
    from idkit.cli.identify import _print_result

    doc = {"parameters": {"D": {"fixed": False, "value": 0.2, "std": 0.01, "ci95": [0.18, 0.22]}},
           "fit": {"rmse": {"x": 0.005}, "nrmse_percent": {"x": 1.7}, "per_log": [
               {"data": "a.csv", "rmse": {"x": 0.005}, "nrmse_percent": {"x": 1.7}},
               {"data": "b.csv", "rmse": {"x": 0.006}, "nrmse_percent": {"x": 1.9}}]},
           "initial_states": [{"data": "a.csv", "states": {"theta": {
               "value": 0.84613, "fixed": False, "source": "model default", "std": None, "ci95": None,
               "bounds": [-0.84613, 0.84613], "at_bound": True}}}],
           "solver": {"status": "converged", "success": True, "iterations": 3, "wall_s": 0.1, "reasons": []},
           "identifiability": {"condition_number": 10.0},
           "verdict": {"warnings": ["residuals of x are correlated"], "notes": ["x1(0) is held"]}}
    _print_result(doc)
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith("theta(0)"))
    assert "0.84613" in line and "on its bound" in line and "nan" not in line
    assert "fit x (a.csv): rmse 0.005" in text and "fit x (b.csv): rmse 0.006" in text
    assert "warning: residuals of x are correlated" in text and "note: x1(0) is held" in text
