"""Structure of idkit.identification: no import cycle between its modules, and none through the CLI."""
from __future__ import annotations

import ast
from pathlib import Path

import idkit.identification

_PKG = Path(idkit.identification.__file__).parent


def _graph() -> dict[str, set[str]]:
    """Module -> idkit modules it imports (at module level or inside functions)."""
    graph: dict[str, set[str]] = {}
    for p in _PKG.glob("*.py"):
        mod = f"idkit.identification.{p.stem}"
        deps: set[str] = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("idkit"):
                deps.add(node.module)
                deps.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("idkit"))
        graph[mod] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    g = {m: {d for d in ds if d in graph and d != m} for m, ds in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_detector_finds_a_cycle():
    """The detector itself: a two-module cycle and a three-module cycle are found, a chain is not."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_cycle_in_identification():
    assert _cycles(_graph()) == []


def test_identification_does_not_import_the_cli():
    bad = {m: sorted(d for d in deps if d.startswith("idkit.cli")) for m, deps in _graph().items()}
    assert {m: d for m, d in bad.items() if d} == {}
