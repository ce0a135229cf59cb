"""The import graph of leakgym and leakgym_agents: no cycles, and the simulator never imports the training package.

The graph is read from the source with ``ast``, so every import counts: module level,
function-local and ``if TYPE_CHECKING`` ones alike. ``from package import name`` is an edge
to ``package.name`` when that is a module, else to ``package``; importing a module does not
count as importing its parent packages.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"leakgym": ROOT / "leakgym", "leakgym_agents": ROOT / "agents"}


def _modules() -> dict[str, Path]:
    modules = {}
    for name, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[0] == "configs":
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((name, *parts))] = path
    return modules


def _target(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, dict[str, int]]:
    """``{module: {imported module: first line}}`` over both packages' own modules."""
    modules = _modules()

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for module, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [known(alias.name) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _target(module, is_package, node)
                targets = [known(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base) for a in node.names]
            else:
                continue
            for target in targets:
                if target is not None and target != module:
                    graph[module].setdefault(target, node.lineno)
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _describe(graph: dict[str, dict[str, int]], component: frozenset[str]) -> str:
    modules = _modules()
    edges = [
        f"  {a} -> {b}  ({modules[a].relative_to(ROOT)}:{line})"
        for a in sorted(component)
        for b, line in sorted(graph[a].items())
        if b in component
    ]
    return "\n".join([f"cycle of {len(component)} modules:", *edges])


def test_the_graph_sees_function_local_and_type_checking_imports(tmp_path):
    graph = import_graph()
    # a function-local import of the training package's checkpoint, and a package __init__'s own modules
    assert "leakgym_agents.speed.checkpoint" in graph["leakgym_agents.ship"]
    assert "leakgym.envs.vector" in graph["leakgym.envs"]
    assert cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}) == [frozenset("abc")]


def test_no_import_cycles():
    graph = import_graph()
    found = cycles(graph)
    assert not found, "\n\n".join(_describe(graph, c) for c in found)


def test_leakgym_never_imports_the_training_package():
    graph = import_graph()
    offenders = [
        f"{a} -> {b}"
        for a, targets in graph.items()
        if a.split(".")[0] == "leakgym"
        for b in targets
        if b.split(".")[0] == "leakgym_agents"
    ]
    assert not offenders
    # the graph only knows the packages' own modules: also catch a leakgym_agents import it cannot resolve
    for path in (ROOT / "leakgym").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            assert not any(n.split(".")[0] in ("leakgym_agents", "agents") for n in names), path
