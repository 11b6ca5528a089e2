"""The layout's rules, checked on the source: the import graph (module- and function-level imports)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("workbench", "baselines")


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


def _graph() -> dict[str, set[str]]:
    """Every import of one of our modules, resolved to the longest module name it names."""
    mods = _modules()

    def resolve(name: str) -> str | None:
        parts = name.split(".")
        while parts:
            if ".".join(parts) in mods:
                return ".".join(parts)
            parts.pop()
        return None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                r = resolve(t)
                if r and r != m:
                    edges[m].add(r)
    return edges


def _is_face(module: str) -> bool:
    """A package ``__init__`` (its imports of its own children only re-export them)."""
    return _modules()[module].name == "__init__.py"


def test_no_import_cycles() -> None:
    edges = _graph()
    inner = {m: {w for w in ws if not _is_face(w)} for m, ws in edges.items() if not _is_face(m)}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for w in inner.get(m, ()):
            assert state.get(w) != 1, f"import cycle: {' -> '.join(stack[stack.index(w):] + [w])}"
            if w not in state:
                visit(w, stack + [w])
        state[m] = 2

    for m in inner:
        if m not in state:
            visit(m, [m])


def test_workbench_never_imports_baselines() -> None:
    bad = sorted(f"{m} -> {w}" for m, ws in _graph().items() if m.startswith("workbench")
                 for w in ws if w.startswith("baselines"))
    assert not bad, bad


def test_report_imports_no_physics() -> None:
    """The report reads results (``compare.results``, analysis types); it never reaches the physics."""
    physics = ("workbench.plant", "workbench.control", "workbench.sim")
    edges = _graph()
    readers = [m for m in edges if m.startswith("workbench.report")]
    bad = sorted(f"{m} -> {w}" for m in readers for w in edges[m]
                 if w.startswith(physics) or (w.startswith("workbench.compare") and w != "workbench.compare.results"))
    assert not bad, bad
