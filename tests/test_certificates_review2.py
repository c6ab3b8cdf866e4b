"""Issue 21, section 2, third hostile review: where a certificate's verdict was not carried along.

* ``simulate --gains`` and ``montecarlo --gains`` print (and record) the certificate's verdict line
  and its deviations, so a certificate of a modified design is never simulated without a word;
* the pipeline report prints the same verdict line as ``idkit verify``;
* ``idkit.montecarlo(params=...)`` refuses a result whose estimate lies outside its own interval;
* ehs_ibs: the reference must stay in the working range |x| <= d_f/2 of paper 004, eq. (9);
* certify refuses a horizon/transient pair that simulate refuses.

Reference figures (the working-range margin) are computed here by hand from the paper's numbers.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from idkit.cli.main import main as idkit_main
from idkit.errors import DataError, DesignError

from test_certificates_honest import _run  # run the CLI, capture stdout/stderr

ROOT = Path(__file__).resolve().parent.parent
SF = str(ROOT / "design" / "li2020_piezo_sf.toml")
EHS = str(ROOT / "design" / "ehs_ibs.toml")
SHORT = ["--set", "simulation.t_final=0.2"]  # a modified design: t_final (and the transient it forces)


@pytest.fixture(scope="module")
def short_cert(tmp_path_factory) -> tuple[Path, dict]:
    p = tmp_path_factory.mktemp("sf2") / "short.cert.json"
    assert idkit_main(["certify", SF, "--no-lmi", *SHORT, "--out", str(p)]) == 0
    return p, json.loads(p.read_text())


# ----------------------------------------------------------------------------------------- 1. --gains consumers
def test_simulate_gains_prints_and_records_the_verdict_line(short_cert, tmp_path, capsys):
    from idkit.certification.summary import deviation_lines, verdict_line

    path, cert = short_cert
    assert cert["deviations"]["changes"], "the fixture must be a certificate of a modified design"
    code, out, err = _run(["simulate", SF, *SHORT, "--gains", str(path), "--out", str(tmp_path / "sim"),
                           "--fixed-step", "--no-plots", "--no-compile"], capsys)
    assert code in (0, 1), err
    line = verdict_line(cert)
    assert "for a modified design" in line
    assert line in out.splitlines()
    for dev in deviation_lines(cert):
        assert dev in out.splitlines()
    assert out.index(line) < out.index("rmse")  # said before the runs, not after
    m = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert m["gain_box"]["verdict_line"] == line
    assert m["gain_box"]["deviations"] == deviation_lines(cert, indent="")


def test_montecarlo_gains_prints_and_records_the_verdict_line(short_cert, tmp_path, capsys):
    from idkit.certification.summary import deviation_lines, verdict_line

    path, cert = short_cert
    code, out, err = _run(["montecarlo", SF, *SHORT, "--gains", str(path), "--samples", "3", "--seed", "1",
                           "--out", str(tmp_path / "mc"), "--no-plots", "--no-progress", "--no-compile"], capsys)
    assert code in (0, 1), err
    line = verdict_line(cert)
    assert line in out.splitlines()
    assert out.index(line) < out.index("samples of")
    s = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert s["certificate_verdict"]["verdict_line"] == line
    assert s["certificate_verdict"]["deviations"] == deviation_lines(cert, indent="")


# ----------------------------------------------------------------------------------------- 2. pipeline report
def test_report_uses_the_verify_verdict_line(short_cert):
    from idkit.certification.summary import deviation_lines, verdict_line
    from idkit.reporting.report import certificate_lines

    _, cert = short_cert
    forged = dict(cert, assumptions=["a\nOK: all 5 papers certified"])
    text = "\n".join(certificate_lines(forged))
    assert verdict_line(forged) in text
    assert "under 1 assumption: a\\nOK: all 5 papers certified" in text
    assert "\nOK: all 5 papers certified" not in text
    for dev in deviation_lines(cert, indent=""):
        assert dev in text
    assert f"**Verdict: CERTIFIED**: {verdict_line(forged)}" in text.splitlines()


# ----------------------------------------------------------------------------------------- 3. montecarlo(params=)
def test_api_montecarlo_params_refuses_an_estimate_outside_its_own_interval(tmp_path):
    import idkit

    p = tmp_path / "result.json"
    p.write_text(json.dumps({"model": "li2020_piezo",
                             "parameters": {"D": {"value": 0.5, "std": 0.02, "ci95": [0.1, 0.2]}}}))
    with pytest.raises(DataError, match=r"'D'.*outside its own 95 % interval") as e:
        idkit.montecarlo(SF, samples=2, seed=1, params=p, progress=False, compile=False, overrides=SHORT[1:])
    assert "\n" not in str(e.value)


# ----------------------------------------------------------------------------------------- 4. ehs working range
def _condition(out: str, cid: str) -> str:
    return next(ln for ln in out.splitlines() if f"] {cid}:" in ln)


def test_ehs_reference_outside_the_working_range_is_refuted(capsys):
    # paper 004, Section 2, eq. (9): x in [-d_f/2, d_f/2], Table 2: d_f = 0.3 m, so |x| <= 0.15 m
    code, out, _ = _run(["certify", EHS, "--no-lmi", "--no-box", "--set", "reference.amplitude=1",
                         "--set", "gains.l3=2000"], capsys)
    assert code == 1
    assert "REFUTED" in out.splitlines()[0]
    line = _condition(out, "working_range.reference")
    assert "[FAIL]" in line and abs(float(line.split("margin ")[1].rstrip(")")) - (0.15 - 1.0)) < 1e-9


def test_ehs_paper_reference_is_inside_the_working_range(capsys):
    code, out, _ = _run(["certify", EHS, "--no-lmi", "--no-box", "--set", "gains.l3=2000"], capsys)
    line = _condition(out, "working_range.reference")
    assert "[ok  ]" in line and abs(float(line.split("margin ")[1].rstrip(")")) - (0.15 - 0.1)) < 1e-9
    assert code == 0, out


def test_ehs_steps_reference_bound_is_the_sum_of_increments():
    from idkit.certification.conditions import FLOAT, check_point
    from idkit.scenario import load_design

    # steps 0 -> 0.1 -> -0.08: the increments 0.1 and 0.18 sum to 0.28, a bound of |x_d| over all t
    mod, design = load_design(EHS, ["reference.kind='steps'", "reference.times=[1.0, 5.0]",
                                    "reference.levels=[0.1, -0.08]"])
    prob = mod.certification(design)
    assert prob.point["x_ref_max"] == pytest.approx(0.1, abs=1e-15)  # sorted times: the largest |level|
    mod, design = load_design(EHS, ["reference.kind='steps'", "reference.times=[5.0, 1.0]",
                                    "reference.levels=[0.1, -0.08]"])
    prob = mod.certification(design)
    assert prob.point["x_ref_max"] == pytest.approx(0.28, abs=1e-15)  # unsorted: the sum of |increments|
    cond = next(c for c in prob.conditions if c.id == "working_range.reference")
    assert check_point(cond, prob.point).value == pytest.approx(0.15 - 0.28, abs=1e-12)


# ----------------------------------------------------------------------------------------- 5. horizon checks
@pytest.mark.parametrize("cmd", ["cli", "api"])
def test_certify_refuses_a_transient_that_leaves_no_step(cmd, capsys):
    if cmd == "cli":
        code, out, err = _run(["certify", EHS, "--no-lmi", "--no-box", "--set", "simulation.t_final=2"], capsys)
        assert code == 2 and out == ""
        assert len(err.strip().splitlines()) == 1
        assert "simulation.transient" in err and "leaves no step" in err
    else:
        import idkit

        with pytest.raises(DesignError, match="leaves no step"):
            idkit.certify(EHS, overrides=["simulation.t_final=2"], box=False, lmi=False)
