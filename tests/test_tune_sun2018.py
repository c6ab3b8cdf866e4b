"""idkit tune on sun2018 (002): the reported figures against the plain-Python transcription of the loop.

``benchmarks/baselines/sun2018_rk4.py`` integrates plant (34) and the Section 4 controller by hand
(floats and ``math``, no CasADi, no idkit).  The objective terms and the |x2| margin that
``summary.json`` reports, at the paper's gains and at the tuned gains, must equal what it computes.
"""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # about 30 s on a shared machine (a short tuning and four 20 s plain-Python runs)


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"tune_{name}", ROOT / "benchmarks" / "baselines" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _plain(gains: dict[str, float]) -> dict[str, float]:
    plain, consts = _load("sun2018_rk4"), _load("cbaseline")
    dt, T = 1e-3, 20.0
    n = int(round(T / dt))
    _, met = plain.run(n, dt, {**consts.SUN2018_PAR, **gains}, consts.SUN2018_Z0)
    return {"ise": met["sse"] * dt, "effort": met["energy"], "x2max": met["zmax"][1]}


@pytest.fixture(scope="module")
def sun(tmp_path_factory: pytest.TempPathFactory):
    from idkit.cli.main import main as cli

    out = tmp_path_factory.mktemp("sun") / "out"
    code = cli(["tune", str(ROOT / "design" / "sun2018_blf.toml"), "--out", str(out), "--no-plots",
                "--max-evaluations", "8", "--robustness", "nominal", "--set", "tune.population=6"])
    return code, json.loads((out / "summary.json").read_text()), out


def test_reported_figures_are_the_plain_simulation(sun) -> None:
    _, summ, _ = sun
    for key in ("design_gains", "tuned"):
        rep = summ[key]
        ref = _plain(rep["gains"])
        assert rep["terms"]["ise.e"]["nominal"] == pytest.approx(ref["ise"], rel=1e-9)
        assert rep["terms"]["effort.u"]["nominal"] == pytest.approx(ref["effort"], rel=1e-9)
        assert rep["constraints"]["|x2| <= 1.5"]["nominal"] == pytest.approx(1 - ref["x2max"] / 1.5, rel=1e-9)
    # the paper's gains breach |x2| < 1.5 (max |x2| = 1.833)
    assert summ["design_gains"]["constraints"]["|x2| <= 1.5"]["nominal"] < -0.2


def test_infeasible_run_says_what_binds_and_verifies(sun) -> None:
    import idkit

    code, summ, out = sun
    if summ["feasible"] and summ["certified"]:
        assert code == 0
    else:
        assert code == 1 and summ["tuned"]["binding"]["name"]
    assert summ["status"] == "max_evaluations" and summ["evaluations"] >= 8
    assert idkit.verify(out / "cert.json") == []  # no user files: verifies from its contents alone
