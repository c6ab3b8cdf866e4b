"""``idkit compare LOG r1.json r2.json`` (issue 20): fit % of each result, checked against the exact response."""
from __future__ import annotations

import json

import numpy as np
import pytest

from idkit.cli.main import main
from test_identify_usability import PLANT, _exact, _signals


def test_compare_two_results_fit_percent(tmp_path, capsys):
    plant = tmp_path / "decay.py"
    plant.write_text(PLANT)
    t, u, y = _signals(4)
    log = tmp_path / "log.csv"
    log.write_text("t,u,y\n" + "".join(f"{a:.17g},{b:.17g},{c:.17g}\n" for a, b, c in zip(t, u, y)))
    base = ["identify", "--model", str(plant), "--data", str(log), "--hold", "zoh", "--starts", "1"]
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    assert main(base + ["--out", str(good)]) == 0
    assert main(base + ["--fix", "k=1.2", "--out", str(bad)]) in (0, 5)  # a worse model (k held wrong)
    out = tmp_path / "cmp.json"
    assert main(["compare", "--model", str(plant), "--hold", "zoh", "--no-fit-x0", "--out", str(out), str(log),
                 str(good), str(bad)]) == 0
    doc = json.loads(out.read_text())
    fits = []
    for row, path in zip(doc["results"], (good, bad)):
        par = json.loads(path.read_text())["parameters"]
        ysim = _exact(par["a"]["value"], par["k"]["value"], 0.0, u)  # model default x(0) = 0
        ref = 100 * (1 - np.linalg.norm(y - ysim) / np.linalg.norm(y - y.mean()))
        assert row["fit_percent"]["y"] == pytest.approx(ref, abs=1e-4)
        assert row["rmse"]["y"] == pytest.approx(float(np.sqrt(np.mean((y - ysim) ** 2))), rel=1e-5)
        fits.append(row["fit_percent"]["y"])
    assert fits[0] > fits[1]
    assert (tmp_path / "cmp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "good.json" in printed and "fit" in printed
    assert main(["compare", "--model", str(plant), str(log), str(tmp_path / "missing.json")]) == 2
