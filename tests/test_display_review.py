"""Review of issue 22 (notebook display): results a new user meets through ``import idkit``.

Each result must have a short ``repr`` (no dataclass dump of arrays, CasADi objects or design
dictionaries), plots with units on their axes (the units the DC motor plant file declares:
i in A, omega in rad/s, V in V), and the API's ``map`` must mean what its docstring says
(``{column: signal}``, as the CLI's ``--map COLUMN=signal``).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import idkit

ROOT = Path(__file__).resolve().parents[1]
MOTOR = str(ROOT / "examples" / "dc_motor" / "dc_motor.py")
LQR = str(ROOT / "examples" / "dc_motor" / "motor_lqr.toml")
ID_LOG = ROOT / "data" / "dc_motor_id.csv"
VAL_LOG = ROOT / "data" / "dc_motor_val.csv"
DECLARED = {"i": "A", "omega": "rad/s", "V": "V"}  # as examples/dc_motor/dc_motor.py declares them


@pytest.fixture(scope="module")
def motor_result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("motor") / "result.json"
    idkit.identify(MOTOR, str(ID_LOG), fixed={"R": 2.0, "L": 0.05}, hold="zoh", out=out)
    return out


def _ylabels(fig) -> list[str]:
    return [a.get_ylabel() for a in fig.axes]


def test_tune_result_repr_is_short_and_plot_has_units(motor_result: Path) -> None:
    res = idkit.tune(LQR, params=motor_result, overrides=["simulation.t_final=0.3", "simulation.transient=0.15"],
                     max_evaluations=4, plots=False)
    text = repr(res)
    assert len(text) < 300, text[:300]
    assert "Prepared(" not in text and "array(" not in text
    labels = _ylabels(res.plot())
    for name in ("V", "i"):
        assert f"{name} [{DECLARED[name]}]" in labels, labels


def test_experiment_design_repr_is_short_and_plot_has_units(motor_result: Path) -> None:
    res = idkit.design_experiment(MOTOR, params=str(motor_result), duration=0.5, dt=0.005, u_min=-5.0, u_max=5.0,
                                  max_iter=5)
    text = repr(res)
    assert len(text) < 300, text[:300]
    assert "array(" not in text and "object at 0x" not in text
    fig = res.plot()
    labels = _ylabels(fig)
    for name, unit in DECLARED.items():
        assert f"{name} [{unit}]" in labels, labels
    assert any(a.get_xlabel() == "t [s]" for a in fig.axes), [a.get_xlabel() for a in fig.axes]


def test_api_map_is_column_to_signal(motor_result: Path) -> None:
    frame = pd.read_csv(VAL_LOG)
    plain = idkit.predict(MOTOR, str(motor_result), frame)
    renamed = frame.rename(columns={"speed": "w_meas"})
    mapped = idkit.predict(MOTOR, str(motor_result), renamed, map={"w_meas": "speed"})
    assert set(mapped.predicted) == set(plain.predicted) == {"current", "speed"}
    np.testing.assert_allclose(mapped.predicted["speed"], plain.predicted["speed"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(mapped.measured["speed"], frame["speed"].to_numpy(), rtol=0, atol=0)


def test_montecarlo_params_applies_the_result_to_the_design(motor_result: Path) -> None:
    """``params=`` is the design's identification result as in certify/simulate (the design's own
    ``plant.params``, a result.json that does not exist in examples/dc_motor, is not read)."""
    common = dict(samples=3, seed=1, progress=False, compile=False)
    short = ["simulation.t_final=0.2", "simulation.transient=0.1"]
    study = idkit.montecarlo(LQR, params=motor_result, overrides=short, **common)
    text = Path(LQR).read_text()  # the same design with plant.params pointing at the result itself
    assert text.count('params = "result.json"') == 1
    own = motor_result.parent / "motor_lqr_own.toml"
    own.write_text(text.replace('model = "dc_motor.py"', f'model = "{MOTOR}"')
                   .replace('params = "result.json"', f'params = "{motor_result}"'))
    explicit = idkit.montecarlo(own, params=motor_result, overrides=short, **common)
    pd.testing.assert_frame_equal(study.to_pandas(), explicit.to_pandas())


_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")  # control characters other than tab and line feed


def test_identification_report_escapes_what_it_read_from_files(motor_result: Path, tmp_path: Path) -> None:
    """A log file name and a result file's units with control characters and markup: escaped everywhere."""
    doc = json.loads(motor_result.read_text())
    doc["info"]["data"] = "/logs/run\x1b[31m<script>alert(1)</script>.csv"
    doc["parameters"]["K"]["unit"] = "N m/A\x07<script>"
    forged = tmp_path / "result.json"
    forged.write_text(json.dumps(doc))
    rep = idkit.load_result(forged)
    for text in (rep.summary(), repr(rep), rep._repr_html_()):
        assert not _CONTROL.search(text), repr(text[:300])
    page = rep._repr_html_()
    assert "<script" not in page and "&lt;script&gt;" in page


def _log_text(header: str, end: str = "\n") -> str:
    rows = [f"{0.1 * k:.1f},{np.sin(k):.6f},{1e-3 * k:.6g}" for k in range(20)]
    return end.join([header] + rows) + end


@pytest.mark.parametrize("header, expected", [("t,,y", "column 2 has no name"),
                                              ("t,u,y,", "column 4 has no name")])
def test_csv_header_with_an_unnamed_column_is_one_line_naming_it(tmp_path: Path, header: str, expected: str) -> None:
    from idkit.errors import DataError
    from idkit.identification.logs import read_log

    path = tmp_path / "log.csv"
    trailing = header.endswith(",")  # a trailing comma on every line, as some exporters write
    path.write_text(_log_text(header[:-1]).replace("\n", ",\n") if trailing else _log_text(header))
    with pytest.raises(DataError) as info:
        read_log(path)
    msg = str(info.value)
    assert expected in msg and str(path) in msg and "\n" not in msg, msg


def test_csv_bare_cr_line_ends_are_named(tmp_path: Path) -> None:
    from idkit.errors import DataError
    from idkit.identification.logs import read_log

    path = tmp_path / "mac.csv"
    path.write_bytes(_log_text("t,u,y", end="\r").encode())
    with pytest.raises(DataError) as info:
        read_log(path)
    msg = str(info.value)
    assert "line ends" in msg and "universal-newline" not in msg and "\r" not in msg, msg


@pytest.mark.parametrize("argv, hint", [
    (["certify", "--ot", "x.json", "design.toml"], "--out"),
    (["identify", "--modle", "piezo_boucwen", "--data", "x.csv"], "--model"),
    (["tune", "--paramz", "r.json", "design.toml", "--out", "o"], "--params"),
    (["design-experiment", "--modle", "m"], "--model"),
    (["linearize", "--modle", "m"], "--model"),
])
def test_mistyped_option_is_one_line_with_did_you_mean(argv: list[str], hint: str, tmp_path: Path) -> None:
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "idkit", *argv], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    line = p.stderr.strip().splitlines()[-1]
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert line.count(f"idkit {argv[0]}:") == 1, line  # the command named once
    assert f"did you mean '{hint}'" in line, line


def test_mistyped_build_option_of_piezo_is_called_an_option_with_did_you_mean() -> None:
    from idkit.errors import ModelError

    with pytest.raises(ModelError) as info:
        idkit.get_model("piezo_boucwen", inptu="u")
    msg = str(info.value)
    assert "did you mean 'input'" in msg and "option" in msg, msg
    assert idkit.get_model("piezo_boucwen", input="u", M=2.0).name == "piezo_boucwen"  # options and values still taken


@pytest.mark.parametrize("bad", ["zz", [1, 2], {"names": ["K"]}])
def test_montecarlo_refuses_a_malformed_covariance_key(motor_result: Path, tmp_path: Path, bad) -> None:
    """A result whose 'covariance' is not a names/matrix table is refused naming the key (it was silently
    replaced by independent draws from the std values)."""
    from idkit.errors import DataError

    doc = json.loads(motor_result.read_text())
    doc["covariance"] = bad
    forged = tmp_path / "result.json"
    forged.write_text(json.dumps(doc))
    with pytest.raises(DataError) as info:
        idkit.montecarlo(LQR, params=forged, samples=2, seed=1, progress=False, compile=False,
                         overrides=["simulation.t_final=0.2", "simulation.transient=0.1"])
    assert "key 'covariance'" in str(info.value) and str(forged) in str(info.value), str(info.value)


def test_simulation_result_plot_has_units_without_passing_the_run(motor_result: Path) -> None:
    """``sims[0][1].plot()`` (what a notebook user types) labels its axes with the plant's declared units."""
    sims = idkit.simulate(LQR, params=motor_result, overrides=["simulation.t_final=0.2", "simulation.transient=0.1"],
                          compile=False)
    run, res = sims[0]
    labels = _ylabels(res.plot())
    assert labels == _ylabels(res.plot(run=run)), labels
    assert any("[A]" in s for s in labels) and any("[rad/s]" in s for s in labels), labels
    assert len(repr(res)) < 300, repr(res)[:300]


def test_certificate_eigenvalue_plot_has_units(motor_result: Path) -> None:
    """Continuous-time closed-loop eigenvalues (the Hurwitz test) are in 1/s."""
    cert = idkit.certify(LQR, params=motor_result)
    axes = [a for a in cert.plot().axes if "eigenvalues" in a.get_title()]
    assert axes and (axes[0].get_xlabel(), axes[0].get_ylabel()) == ("Re [1/s]", "Im [1/s]")
