"""The package's import graph: no cycle between modules, counting imports inside functions too.

The layers contract (import-linter) only sees imports between layers; a cycle inside one layer,
or one hidden in a function-level import, is found here from the source's syntax trees."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    mods = {}
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        mods[".".join(parts)] = path
    return mods


def _imported(node: ast.AST, package: str) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = package.split(".")[: len(package.split(".")) - node.level + 1]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        return [mod] + [f"{mod}.{a.name}" for a in node.names]
    return []


def import_graph() -> nx.DiGraph:
    """Module -> module it imports (anywhere in its source), within pipeline/."""
    mods = _modules()
    graph = nx.DiGraph()
    for mod, path in mods.items():
        graph.add_node(mod)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            for name in _imported(node, package):
                while name and name not in mods:
                    name = name.rpartition(".")[0]
                # a module importing its own package's __init__ is how re-exports work
                if name and name != mod and not mod.startswith(name + "."):
                    graph.add_edge(mod, name)
    return graph


def test_the_graph_covers_the_package() -> None:
    graph = import_graph()
    assert set(_modules()) == set(graph)
    assert "pipeline.core.errors" in nx.descendants(graph, "pipeline.interfaces.cli")


def test_no_import_cycle_between_modules() -> None:
    cycles = [sorted(c) for c in nx.strongly_connected_components(import_graph()) if len(c) > 1]
    assert cycles == []
