"""The package's structure: no module imports itself back, not even for type checking."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

SRC = Path(__file__).resolve().parents[1] / "src"


def _import_graph() -> nx.DiGraph:
    """Module -> modules it imports, with imports inside functions and under TYPE_CHECKING
    (each is a dependency: a type checker follows it, a call runs it)."""
    mods = {}
    for p in (SRC / "counterfault").rglob("*.py"):
        parts = list(p.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for m, p in mods.items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # a name that is a submodule is that module; any other, the module imported from
                names = [f"{node.module}.{a.name}" for a in node.names]
                targets = [n for n in names if n in mods] or [node.module]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m:
                    g.add_edge(m, t)
    return g


def test_no_import_cycle_even_for_type_checking():
    g = _import_graph()
    assert g.number_of_nodes() > 50
    cycles = sorted(nx.simple_cycles(g), key=len)
    assert not cycles, f"import cycles: {cycles[:5]}"
