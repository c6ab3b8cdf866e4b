"""`idkit models` / `idkit describe` and the parameter table's validation."""
from __future__ import annotations

import csv
import math

import pytest

from idkit.cli.main import main
from idkit.models import MODELS, get_model
from idkit.parameters import Parameter, ParameterTable


def test_models_lists_every_registered_model(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in MODELS)


def test_describe_writes_the_parameter_table(tmp_path, capsys):
    tsv = tmp_path / "p.tsv"
    assert main(["describe", "ehs_pump", "--tsv", str(tsv)]) == 0
    rows = list(csv.DictReader(tsv.open(), delimiter="\t"))
    m = get_model("ehs_pump")
    assert [r["parameterId"] for r in rows] == m.parameters.names
    for r, p in zip(rows, m.parameters):
        assert float(r["nominalValue"]) == p.nominal and r["parameterScale"] == p.scale
    assert "beta_e" in capsys.readouterr().out


def test_describe_bad_model_and_option(capsys):
    assert main(["describe", "nope"]) == 2
    assert main(["describe", "piezo_boucwen", "--option", "nonsense=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("idkit describe: error:") for line in err)


def test_validate_reports_by_severity():
    from idkit.errors import ModelError

    for nominal in (5.0, math.nan, math.inf):  # nominal outside its bounds or not finite: refused where declared
        with pytest.raises(ModelError, match="parameter a: nominal value"):
            Parameter("a", nominal, 0.0, 1.0, unit="m")
    t = ParameterTable((Parameter("a", 0.5, 0.0, 1.0, unit="m"), Parameter("b", 1.0, 1e-3, 1e3, unit=""),
                        Parameter("c", 1.0, 1e-3, 1e3, unit="s", scale="log")))
    found = {(i.severity, i.name) for i in t.validate()}
    assert not any(n == "a" for _, n in found)
    assert ("warning", "b") in found        # six decades on a linear scale
    assert ("info", "b") in found           # no unit
    assert not any(n == "c" for _, n in found)
