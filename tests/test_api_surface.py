"""The public surface a notebook user touches: lazy names, the named design, short reprs."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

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


PUBLIC_WORKFLOW = ["identify", "predict", "certify", "verify", "simulate", "montecarlo", "run_pipeline",
                   "load_design", "load_result", "get_model", "trim", "plot_gain_slices", "ModelBuilder"]


def test_the_workflow_is_in_the_public_api():
    """Every step a notebook takes is a top-level name with a docstring (issue 22)."""
    for name in PUBLIC_WORKFLOW:
        assert name in idkit.__all__ and name in dir(idkit)
        assert (getattr(idkit, name).__doc__ or "").strip(), name


def test_notebook_generators_use_only_the_public_api():
    """scripts/make_*notebook*.py import nothing from idkit's internals: only ``import idkit``."""
    import re

    for script in sorted((ROOT / "scripts").glob("make_*notebook*.py")):
        text = script.read_text()
        internal = re.findall(r"(?:from|import)\s+(idkit\.[\w.]+)", text)
        assert not internal, f"{script.name} imports {sorted(set(internal))}"
        used = set(re.findall(r"\bidkit\.(\w+)", text))
        assert used <= set(idkit.__all__) | {"__version__", "__file__"}, sorted(used - set(idkit.__all__))


def test_public_montecarlo_matches_single_runs():
    """idkit.montecarlo's per-sample metrics equal idkit.simulate at the same gains (a separate code path)."""
    mc = idkit.montecarlo(ROOT / "design/sun2018_blf.toml", samples=3, seed=7, gains={"k1": (1.0, 4.0)},
                          overrides=["simulation.t_final=2", "simulation.transient=1"], tracking_bounds={"e": 0.5},
                          progress=False)
    table = mc.to_pandas()
    assert len(table) == 3 and "gain:k1" in table
    for i, k1 in enumerate(table["gain:k1"]):
        assert 1.0 <= k1 <= 4.0
        (run, res), = idkit.simulate(ROOT / "design/sun2018_blf.toml",
                                     overrides=["simulation.t_final=2", "simulation.transient=1", f"gains.k1={k1!r}"])
        assert mc.result.metrics["tracking_rmse"]["e"][i] == pytest.approx(res.metrics["tracking_rmse"]["e"], rel=1e-6)
    met = mc.stats["tracking"]["e"]["fraction_met"]
    assert met == pytest.approx(float(np.mean(table["max_after_transient:e"] <= 0.5)))
    assert "3 samples" in repr(mc) and "<table" in mc._repr_html_()
    assert len(repr(mc.result)) < 200 and "3 samples" in repr(mc.result)
    assert mc.plot() is not None
    with pytest.raises(idkit.errors.DesignError, match="no tracking error"):
        idkit.montecarlo(ROOT / "design/sun2018_blf.toml", samples=2, seed=1, tracking_bounds={"nope": 1.0},
                         progress=False)
