"""The imports of leakgym and leakgym_agents: no cycles, no training package in the simulator, no re-exports.

The graph is read from the source with ``ast``, so every import counts: module level,
function-local and ``if TYPE_CHECKING`` ones alike. ``from package import name`` is an edge
to ``package.name`` when that is a module, else to ``package``; importing a module does not
count as importing its parent packages. Every ``from X import name`` (in the packages, the
tests and the benchmarks) names the module that defines ``name``: no import goes through a
re-export.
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


def _defined_names(path: Path) -> set[str]:
    """The names a module binds itself at top level (functions, classes, assignments, also
    inside top-level ``if``/``try`` blocks); names it only imports are not among them."""
    names: set[str] = set()

    def bind(nodes) -> None:
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
            elif isinstance(node, ast.If):
                bind(node.body)
                bind(node.orelse)
            elif isinstance(node, ast.Try):
                bind(node.body)
                bind(node.orelse)
                bind(node.finalbody)
                for handler in node.handlers:
                    bind(handler.body)

    bind(ast.parse(path.read_text(encoding="utf-8")).body)
    return names


def misplaced_imports(files: dict[str, Path], modules: dict[str, Path], root: Path = ROOT) -> list[str]:
    """``from X import name`` in ``files`` ({module: path}) where X is one of ``modules`` and
    neither defines ``name`` nor has it as a submodule: an import through a re-export."""
    defined = {}
    found = []
    for module, path in sorted(files.items()):
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = _target(module, is_package, node)
            if base not in modules:
                continue
            if base not in defined:
                defined[base] = _defined_names(modules[base])
            for alias in node.names:
                if alias.name != "*" and f"{base}.{alias.name}" not in modules and alias.name not in defined[base]:
                    found.append(f"{path.relative_to(root)}:{node.lineno}: {alias.name} from {base}")
    return found


def test_the_import_home_check_sees_a_re_export(tmp_path):
    (tmp_path / "home.py").write_text("def f():\n    pass\n\n\nif True:\n    G = 1\n")
    (tmp_path / "shim.py").write_text("from home import f\n")
    (tmp_path / "user.py").write_text("from shim import f\nfrom home import G, f\n")
    modules = {name: tmp_path / f"{name}.py" for name in ("home", "shim", "user")}
    assert misplaced_imports({"user": modules["user"]}, modules, tmp_path) == ["user.py:1: f from shim"]


def test_every_import_names_the_module_that_defines_the_name():
    modules = _modules()
    files = dict(modules)
    for folder in ("tests", "benchmarks"):
        for path in (ROOT / folder).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    found = misplaced_imports(files, modules)
    assert not found, "import each name from its defining module:\n" + "\n".join(found)
