"""Layout rules checked on the source with ``ast`` (issue 24): no import cycle between the package's
modules, and no class much beyond 350 lines.

Import graph rule: an edge A -> B for every import statement of module A that can run, at module level
**or inside a function** (a deferred import is still a dependency), naming B or a name inside B;
imports under ``if TYPE_CHECKING:`` never run and are not edges. The repository's ``baselines/``,
``agents/`` and ``configs/`` install as ``coop_envs.baselines`` / ``.agents`` / ``.configs``.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGES = {"coop_envs": "coop_envs", "baselines": "coop_envs.baselines", "agents": "coop_envs.agents",
            "configs": "coop_envs.configs"}
# Known cycles still to remove, each with its reason; the test fails on any other cycle (and on a listed
# one that has gone, so the list stays true). None is left.
KNOWN_CYCLES: set[frozenset[str]] = set()
MAX_CLASS_LINES = 350
# Classes above the limit still to split; the test fails on any other (and on a listed one that has shrunk,
# so the list stays true). None is left: the residual env was split in issue 24.
KNOWN_LARGE_CLASSES: set[str] = set()


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, package in PACKAGES.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = [p for p in path.relative_to(REPO / folder).with_suffix("").parts if p != "__init__"]
            mods[".".join([package, *parts])] = path
    return mods


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement that can run (all nesting levels, TYPE_CHECKING blocks skipped)."""
    out: list[ast.Import | ast.ImportFrom] = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (see the module docstring for the rule)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _imports(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    parent = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*parent, *([node.module] if node.module else [])])
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            for target in targets:
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target and target != name and not name.startswith(target + "."):
                    graph[name].add(target)
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[frozenset[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(frozenset(comp))
    return out


def test_cycle_finder_finds_a_cycle_and_respects_type_checking() -> None:
    """The checker itself: a two-module cycle is found, a chain is not, TYPE_CHECKING imports are no edge."""
    assert strongly_connected({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [frozenset({"a", "b"})]
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": set()}) == []
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import x\ndef f():\n    import y\n")
    assert [a.name for node in _imports(tree) if isinstance(node, ast.Import) for a in node.names] == ["y"]


def test_no_import_cycle() -> None:
    """No import cycle between the package's modules (module- and function-level imports), except the
    known ones listed above; the two removed in issue 24 (arm_model-params-robots, core-physics-task) stay
    removed."""
    graph = import_graph()
    assert "coop_envs.robots" in graph["coop_envs.arm_model"] and "coop_envs.core" in graph["coop_envs.physics"]
    cycles = set(strongly_connected(graph))
    assert cycles <= KNOWN_CYCLES, sorted(sorted(c) for c in cycles - KNOWN_CYCLES)
    assert cycles == KNOWN_CYCLES, f"a known cycle is gone; remove it from KNOWN_CYCLES: {KNOWN_CYCLES - cycles}"


def test_no_class_much_beyond_350_lines() -> None:
    sizes = {}
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                sizes[f"{name}.{node.name}"] = node.end_lineno - node.lineno + 1
    large = {k for k, v in sizes.items() if v > MAX_CLASS_LINES}
    assert large <= KNOWN_LARGE_CLASSES, {k: sizes[k] for k in large - KNOWN_LARGE_CLASSES}
    assert large == KNOWN_LARGE_CLASSES, f"a known large class has shrunk; remove it: {KNOWN_LARGE_CLASSES - large}"
