"""The identify -> certify -> simulate -> report pipeline, end to end on a short EHS study."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from idkit.cli.main import main as cli_main
from idkit.errors import DesignError
from idkit.pipeline import load_pipeline, run_pipeline

ROOT = Path(__file__).resolve().parents[1]


def _small(tmp_path: Path, extra: str = "") -> Path:
    text = f"""
description = "short test study"
[identify]
model = "ehs_pump"
data = "{ROOT / 'data' / 'ehs_random.csv'}"
free = ["V10", "V20", "D1", "beta_e"]
hold = "foh"
max_iter = 30
[design]
file = "{ROOT / 'design' / 'ehs_ibs_sine.toml'}"
run = "ibs"
identified_into = ["plant", "initial.estimates"]
overrides = ["simulation.dt=5e-5", "simulation.transient=0.2"]
[simulate]
t_final = 0.5
[montecarlo]
samples = 12
seed = 3
t_final = 0.4
chunk_size = 5
tracking_bounds = {{ e = 1e-3 }}
[report]
title = "test study"
{extra}"""
    p = tmp_path / "pipe.toml"
    p.write_text(text)
    return p


def test_pipeline_end_to_end(tmp_path, capsys):
    pipe = _small(tmp_path)
    out = tmp_path / "out"
    assert cli_main(["run", str(pipe), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'report.md'}" in printed
    for f in ("report.md", "report.html", "identification.json", "certificate.json", "montecarlo.json",
              "montecarlo_samples.csv", "nominal_trajectory.csv", "nominal_tracking.png", "mc_tracking.png"):
        assert (out / f).exists(), f
    ident = json.loads((out / "identification.json").read_text())
    cert = json.loads((out / "certificate.json").read_text())
    mc = json.loads((out / "montecarlo.json").read_text())
    # units beside the numbers, from the model's declarations
    assert ident["parameters"]["V10"]["unit"] == "m^3" and ident["parameters"]["beta_e"]["unit"] == "Pa"
    assert json.loads((out / "nominal_metrics.json").read_text())["units"]
    # the certification used the identified intervals, not Table 3
    assert cert["extra"]["box"]["V10"] == pytest.approx(ident["parameters"]["V10"]["ci95"])
    # the certificate re-verifies from its contents
    assert cli_main(["verify", str(out / "certificate.json")]) == 0
    # gain samples inside the certified box; parameter samples centred on the estimates
    import pandas as pd

    df = pd.read_csv(out / "montecarlo_samples.csv")
    assert len(df) == 12
    for g, (lo, hi) in cert["gain_set"]["box"].items():
        assert df[f"gain:{g}"].between(lo, hi).all()
    for n in ("V10", "V20"):
        e = ident["parameters"][n]
        z = (df[f"param:{n}"] - e["value"]) / e["std"]
        assert np.all(np.abs(z) < 6)
    # the fractions in the summary are the direct count over the samples
    ok = (df["finite"] > 0) & (df["max_after_transient:e"] <= 1e-3)
    assert mc["summary"]["tracking"]["e"]["fraction_met"] == pytest.approx(ok.mean())
    report = (out / "report.md").read_text()
    assert "Verdict: CERTIFIED" in report or "Verdict: REFUTED" in report or "Verdict: INCONCLUSIVE" in report
    assert "samples meeting it" in report


@pytest.mark.slow  # ~25 s: two whole pipelines; the seeded Monte Carlo draws are checked fast in test_montecarlo
def test_same_seed_same_study(tmp_path):
    pipe = _small(tmp_path)
    a = run_pipeline(pipe, tmp_path / "a", progress=False, log=lambda m: None, samples=4)
    b = run_pipeline(pipe, tmp_path / "b", progress=False, log=lambda m: None, samples=4)
    da = (tmp_path / "a" / "montecarlo_samples.csv").read_text()
    db = (tmp_path / "b" / "montecarlo_samples.csv").read_text()
    assert da == db and a.montecarlo["summary"] == b.montecarlo["summary"]


def test_unknown_key_exit_2(tmp_path, capsys):
    pipe = _small(tmp_path)
    pipe.write_text(pipe.read_text().replace("[report]", "[report]\ncolour = 'red'"))
    out = tmp_path / "out"
    assert cli_main(["run", str(pipe), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "report.colour" in err[0] and "unknown key" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("edit, key", [
    (("samples = 12", "samples = 0"), "montecarlo.samples"),
    (("samples = 12", "samples = \"many\""), "montecarlo.samples"),
    (("hold = \"foh\"", "hold = \"cubic\""), "identify.hold"),
    (("model = \"ehs_pump\"\n", ""), "identify.model"),
])
def test_bad_values_name_the_key(tmp_path, edit, key):
    pipe = _small(tmp_path)
    pipe.write_text(pipe.read_text().replace(*edit))
    with pytest.raises(DesignError) as exc:
        load_pipeline(pipe)
    assert key in str(exc.value)


def test_bad_design_reference_exit_2(tmp_path, capsys):
    pipe = _small(tmp_path)
    pipe.write_text(pipe.read_text().replace("simulation.dt=5e-5", "simulation.nope=1"))
    assert cli_main(["run", str(pipe), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "simulation.nope" in err[0]


def test_flagship_pipeline_file_is_valid():
    cfg = load_pipeline(ROOT / "design" / "pipeline_ehs.toml")
    assert cfg.identify.model == "ehs_pump" and cfg.design.run == "ibs"
    assert (ROOT / "design" / cfg.design.file).exists()
    assert (ROOT / "design" / cfg.identify.data).exists()


def _bad_last_row_log(tmp_path: Path) -> Path:
    lines = (ROOT / "data" / "ehs_random.csv").read_text().splitlines()
    cells = lines[-1].split(",")
    cells[-1] = "1_0"
    lines[-1] = ",".join(cells)
    p = tmp_path / "bad_last_row.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_every_stage_is_checked_before_the_first_runs(tmp_path, capsys):
    """A bad last log row, an output folder in use and an over-budget request stop the run before identify."""
    bad = _bad_last_row_log(tmp_path)
    pipe = _small(tmp_path)
    pipe.write_text(pipe.read_text().replace(str(ROOT / "data" / "ehs_random.csv"), str(bad)))
    out = tmp_path / "out"
    assert cli_main(["run", str(pipe), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    n_rows = len(bad.read_text().splitlines()) - 1
    assert len(err) == 1 and str(bad) in err[0] and f"data row {n_rows}" in err[0] and "1_0" in err[0], err
    assert not out.exists()

    good = _small(tmp_path)
    out.mkdir()
    (out / "keep.txt").write_text("an earlier study\n")
    assert cli_main(["run", str(good), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0] and "[1/5]" not in "".join(err)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]

    out2 = tmp_path / "out2"
    assert cli_main(["run", str(good), "--out", str(out2), "--no-progress", "--max-memory", "2M"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "memory budget" in err[0] and "needs about" in err[0], err
    assert not out2.exists()

    pipe.write_text(good.read_text().replace("[identify]", "[identify]\nfixed = { V10 = 1e-4 }\nstart = { V10 = 2e-4 }"))
    assert cli_main(["run", str(pipe), "--out", str(out2), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "V10" in err[0] and "identify.start" in err[0], err


def test_rejected_fit_stops_the_pipeline(tmp_path, capsys):
    """An identification that fails its acceptance checks (here: 1 LM iteration from a start far
    from the log's parameters) must not feed certification: exit 5, the reason named, nothing written."""
    out = tmp_path / "study"
    rc = cli_main(["run", str(ROOT / "design/pipeline_ehs.toml"), "--out", str(out),
                   "--set", "identify.max_iter=1", "--set", "identify.start={V10 = 4.8e-4, V20 = 3.2e-4}"])
    err = capsys.readouterr().err
    assert rc == 5, err
    assert "rejected" in err and "before certify" in err
    assert not out.exists()
