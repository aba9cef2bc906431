"""The package's structure: no import cycle (imports inside functions included), no CVXPY internals."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mpcbook"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom | ast.Import, known: set[str]) -> set[str]:
    """The package modules an import statement loads (explicitly)."""
    out = set()
    if isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name.split(".")[0] == "mpcbook":
                out.add(alias.name)
        return out & known
    base = module if is_package else module.rsplit(".", 1)[0]
    if node.level:
        for _ in range(node.level - 1):
            base = base.rsplit(".", 1)[0]
        target = f"{base}.{node.module}" if node.module else base
    else:
        target = node.module or ""
    if target.split(".")[0] != "mpcbook":
        return set()
    for alias in node.names:  # `from . import x` may name a submodule
        if f"{target}.{alias.name}" in known:
            out.add(f"{target}.{alias.name}")
    if target in known:
        out.add(target)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    known = set(modules)
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        edges = set()
        for node in ast.walk(tree):  # every import, at module level or inside a function
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges |= _resolve(name, path.name == "__init__.py", node, known)
        graph[name] = edges - {name}
    return graph


def test_the_import_graph_is_read_from_the_sources():
    graph = import_graph()
    assert "mpcbook.controllers.lpvmpc" in graph["mpcbook.controllers"]  # inside make_controller
    assert "mpcbook.lpv" in graph["mpcbook.prediction"] and "mpcbook.params" in graph["mpcbook.lpv"]


def test_no_import_cycle_in_the_package():
    graph = import_graph()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, " | ".join(" -> ".join(c) for c in cycles)


def test_no_cvxpy_internals_are_read():
    """Backends use CVXPY's public API only (the problem-data internals change between releases)."""
    internals = ("PARAM_PROB", "param_id_to_col", "reduced_A", "reduced_P", "id_to_param", "var_id_to_col")
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        for name in internals:
            assert name not in text, f"{path.relative_to(PACKAGE.parent)} reads CVXPY's internal {name}"
