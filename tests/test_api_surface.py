"""The public surface a notebook user touches: lazy names, the named design, short reprs."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import idkit

ROOT = Path(__file__).resolve().parents[1]


def test_subpackages_reachable_after_bare_import():
    code = "import idkit; m = idkit.models.get_model('strict_feedback'); print(m.name)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "strict_feedback"


def test_load_design_is_named_and_gives_runs_and_problem():
    loaded = idkit.load_design(str(ROOT / "design/sun2018_blf.toml"))
    mod, design = loaded  # still unpacks as a pair
    assert loaded.scenario is mod and loaded.design is design
    runs = loaded.runs()
    assert runs and all(r.t_final > 0 for r in runs)
    problem = loaded.problem()
    assert {c.id for c in problem.conditions}  # the paper's conditions, not an empty list
    assert "sun2018" in repr(loaded)


def test_model_repr_is_short_and_names_the_declaration():
    m = idkit.models.get_model("piezo_boucwen")
    text = repr(m)
    assert len(text) < 200 and "SX" not in text
    for s in m.states:
        assert s.name in text


def test_api_identify_result_json_has_units(tmp_path):
    out = tmp_path / "r.json"
    m = idkit.models.get_model("piezo_boucwen", input="u")
    idkit.identify(m, str(ROOT / "data/piezo_multisine.csv"), fixed={"M": 1.0}, out=str(out))
    import json

    doc = json.loads(out.read_text())
    declared = {p.name: p.unit for p in m.parameters}
    for name, entry in doc["parameters"].items():
        assert entry["unit"] == (declared[name] or "-") or entry["unit"] == declared[name]
