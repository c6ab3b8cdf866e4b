"""notebooks/your_own_plant.ipynb: stored with outputs, its cells are the generator's, it runs again.

Fast (default): the stored cells are exactly those ``scripts/make_user_plant_notebook.py`` builds,
every code cell has outputs and no error, it shows plots, and it only calls idkit.  Slow: a fresh
build is executed (fast mode) without error and shows the same identified values as stored.
When the first test fails, rerun ``.venv/bin/python scripts/make_user_plant_notebook.py``.
"""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

ROOT = Path(__file__).resolve().parents[1]
PATH = ROOT / "notebooks" / "your_own_plant.ipynb"


def _script():
    spec = importlib.util.spec_from_file_location("make_user_plant_notebook",
                                                  ROOT / "scripts" / "make_user_plant_notebook.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _images(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _estimates(nb) -> str:
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
                   if o.get("output_type") == "stream")
    return "\n".join(line for line in text.splitlines() if re.match(r"\s+(K|J|b|Tc)\s", line))


def test_stored_notebook_is_the_generators_and_complete():
    nb, ref = nbformat.read(str(PATH), as_version=4), _script().build()
    assert [(c.cell_type, c.source) for c in nb.cells] == [(c.cell_type, c.source) for c in ref.cells], \
        "notebooks/your_own_plant.ipynb differs from scripts/make_user_plant_notebook.py: rerun it"
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        assert c.execution_count is not None and c.outputs, "a code cell has no stored output"
        assert not any(o.get("output_type") == "error" for o in c.outputs)
        assert not re.search(r"^\s*(def|class|lambda)\b|\bca\.SX\b|casadi", c.source, re.M), "only idkit calls"
    assert _images(nb) >= 2
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for section in ("## Question", "## Set-up", "## Results", "## Interpretation", "## What to try next"):
        assert section in text
    assert len(_estimates(nb).splitlines()) == 4  # the identified K, J, b, Tc are shown


@pytest.mark.slow
def test_notebook_executes_again(monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("IDKIT_FAST", "1")
    nb = _script().build()
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(PATH.parent)}}).execute()
    assert _images(nb) >= 2
    assert _estimates(nb) == _estimates(nbformat.read(str(PATH), as_version=4))
