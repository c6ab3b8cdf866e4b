"""The notebooks of notebooks/ are the design studies, stored with outputs that are current.

Fast checks (default run): each notebook's cells are exactly those ``scripts/make_notebooks.py``
builds; every code cell ran without error and the notebook shows plots; the study's sections are
there; no function or dynamics is defined in a notebook; and the outputs are current: the idkit
modules the notebook ran (recorded by the script from the kernel) have the code they had when the
outputs were made (AST hash, docstrings and comments excluded).  When this fails, rerun
``.venv/bin/python scripts/make_notebooks.py``.

Execution check (default run, about 50 s for the six): every notebook is executed again and its
text outputs are compared with the stored ones: words exactly, numbers to 0.5 % (two numbers both below
1e-12 in magnitude, round-off such as a residual of 3e-15, count as equal).
"""
from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = {"li2020_piezo", "do2020_seat", "sun2018_blf", "teleop", "ehs_ibs", "overview"}
SECTIONS = ("## Question", "## Set-up", "## Results", "## Interpretation", "## What to try next")


def _script():
    spec = importlib.util.spec_from_file_location("make_notebooks", ROOT / "scripts" / "make_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MK = _script()


def _stored(name: str):
    return nbformat.read(str(ROOT / "notebooks" / f"{name}.ipynb"), as_version=4)


def test_one_notebook_per_paper_plus_overview():
    assert EXPECTED == set(MK.NOTEBOOKS)
    for name in EXPECTED:
        assert (ROOT / "notebooks" / f"{name}.ipynb").exists(), f"{name}.ipynb missing: run scripts/make_notebooks.py"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cells_are_the_scripts(name):
    nb, ref = _stored(name), MK.build(name)
    assert [(c.cell_type, c.source) for c in nb.cells] == [(c.cell_type, c.source) for c in ref.cells], \
        f"{name}.ipynb differs from scripts/make_notebooks.py: rerun it"
    assert nb.metadata["idkit"]["cells_sha256"] == MK.cells_sha256(ref)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_stored_outputs_complete_and_study_shaped(name):
    nb = _stored(name)
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")
    for s in SECTIONS:
        assert s in text, f"{name}: no '{s}' section"
    assert "docs/reproductions" in text, f"{name}: the verdicts of docs/reproductions.md are not cited"
    images = 0
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        assert c.execution_count is not None and c.outputs, f"{name}: a code cell has no stored output"
        for o in c.outputs:
            assert o.get("output_type") != "error", f"{name}: stored error {o.get('ename')}: {o.get('evalue')}"
            images += "image/png" in o.get("data", {})
        assert not re.search(r"^\s*(def|class|lambda)\b|\bca\.SX\b|casadi", c.source, re.M), \
            f"{name}: a notebook only calls idkit (no functions, no dynamics)"
    assert images >= 2, f"{name}: shows {images} plots"


def test_overview_walks_the_pipeline_without_wall_time_chart():
    nb = _stored("overview")
    src = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    order = [src.index(k) for k in ("idkit.identify(", "idkit.certify(", "idkit.simulate(")]
    assert order == sorted(order)
    assert "wall" not in src


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_stored_outputs_are_current(name):
    rec = _stored(name).metadata["idkit"]["sources"]
    assert rec, f"{name}: no record of the idkit modules it ran"
    assert any(k.startswith("idkit/") for k in rec)
    changed = [f for f, h in rec.items() if not (ROOT / f).exists() or MK.source_hash(ROOT / f) != h]
    assert not changed, (f"{name}.ipynb outputs are stale: {', '.join(changed[:6])} changed since they were made; "
                         "rerun scripts/make_notebooks.py")


def test_source_hash_ignores_docstrings_and_comments(tmp_path):
    a, b, c = tmp_path / "a.py", tmp_path / "b.py", tmp_path / "c.py"
    a.write_text('"""doc"""\ndef f(x):\n    """one"""\n    return x + 1\n')
    b.write_text('"""other doc"""\n# a comment\ndef f(x):\n    """two"""\n    return x + 1  # same\n')
    c.write_text('"""doc"""\ndef f(x):\n    """one"""\n    return x + 2\n')
    assert MK.source_hash(a) == MK.source_hash(b) != MK.source_hash(c)


_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
# numbers below this in magnitude are round-off (residuals of 1e-15 and the like): equal to each other
_ROUNDOFF = 1e-12


def _rounded(text: str) -> str:
    """Whitespace folded; every number replaced by a placeholder (the numbers are compared by _numbers)."""
    return _NUM.sub("#", re.sub(r"\s+", " ", text)).strip()


def _numbers(text: str) -> list[float]:
    return [float(m) for m in _NUM.findall(text)]


def _same_number(a: float, b: float) -> bool:
    if abs(a) < _ROUNDOFF and abs(b) < _ROUNDOFF:
        return True
    return math.isclose(a, b, rel_tol=5e-3, abs_tol=0.0)


def _same_outputs(new: list[str], old: list[str]) -> list[str]:
    """Differences between two notebooks' output texts: words exactly, numbers to 0.5 % (round-off equal)."""
    if len(new) != len(old):
        return [f"{len(new)} outputs against {len(old)} stored"]
    problems = []
    for k, (a, b) in enumerate(zip(new, old)):
        if _rounded(a) != _rounded(b):
            problems.append(f"output {k}: text differs:\n{a[:300]}\n--- stored ---\n{b[:300]}")
            continue
        bad = [(x, y) for x, y in zip(_numbers(a), _numbers(b)) if not _same_number(x, y)]
        if bad:
            problems.append(f"output {k}: numbers differ (new, stored): {bad[:5]}")
    return problems


def test_output_comparison_tolerates_round_off_only():
    assert not _same_outputs(["residual 2.88e-15, P > 0"], ["residual 3.95e-15, P > 0"])
    assert not _same_outputs(["rmse 0.14431 m"], ["rmse 0.1443 m"])
    assert _same_outputs(["rmse 0.1443 m"], ["rmse 0.0269 m"])
    assert _same_outputs(["residual 2.9e-9"], ["residual 3.9e-9"])
    assert _same_outputs(["certified"], ["refuted"])


def _texts(nb) -> list[str]:
    """Per code cell: its printed text (stream messages joined: the kernel splits them as timing has it),
    then each displayed value's text."""
    out = []
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        streams = {}
        shown = []
        for o in c.outputs:
            if o.get("output_type") == "stream":
                streams[o.get("name", "stdout")] = streams.get(o.get("name", "stdout"), "") + o.get("text", "")
            else:
                shown.append(o.get("data", {}).get("text/plain", ""))
        for t in [streams[k] for k in sorted(streams)] + shown:
            if t and "Figure size" not in t and "<IPython" not in t:
                out.append(_REPO_PATH.sub("<repo>/", t.replace(str(ROOT), "<repo>")))
    return out


def test_stream_messages_are_compared_joined():
    split = nbformat.from_dict({"cells": [{"cell_type": "code", "source": "", "metadata": {}, "execution_count": 1,
                                           "outputs": [{"output_type": "stream", "name": "stdout", "text": "a 1\n"},
                                                       {"output_type": "stream", "name": "stdout", "text": "b 2\n"}]}],
                                "metadata": {}, "nbformat": 4, "nbformat_minor": 5})
    whole = nbformat.from_dict({"cells": [{"cell_type": "code", "source": "", "metadata": {}, "execution_count": 1,
                                           "outputs": [{"output_type": "stream", "name": "stdout",
                                                        "text": "a 1\nb 2\n"}]}],
                                "metadata": {}, "nbformat": 4, "nbformat_minor": 5})
    assert _texts(split) == _texts(whole) == ["a 1\nb 2\n"]


# an absolute path into a checkout (the one that made the stored outputs, or this one) is not a result
_REPO_PATH = re.compile(r"/[^\s'\"]*?/(?=(?:data|design|examples|out|notebooks|docs)/)")


def test_checkout_paths_are_not_compared():
    a = "Identified model 'm' from /work/main/data/x.csv rmse 0.1"
    b = "Identified model 'm' from /tmp/ci/clone/data/x.csv rmse 0.1"
    assert _REPO_PATH.sub("<repo>/", a) == _REPO_PATH.sub("<repo>/", b)
    assert _REPO_PATH.sub("<repo>/", "rmse 0.1 m/s") == "rmse 0.1 m/s"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_reexecutes_to_its_stored_outputs(name):  # ~50 s for all six: CI checks they execute
    pytest.importorskip("nbclient")
    nb = MK.build(name)
    MK.execute(nb)
    problems = _same_outputs(_texts(nb), _texts(_stored(name)))
    assert not problems, "\n".join(problems)
