"""``workbench compare`` end to end on short scenarios, its isolation and its atomic output.

The layout's rules, checked on the source: the import graph (module- and function-level imports, those
under ``TYPE_CHECKING`` too) between modules and between packages, and where numba's internals are read."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path


def test_the_report_imports_no_physics() -> None:
    """The report draws what the comparison captured: importing it loads no plant, controller or MuJoCo."""
    code = ("import sys, workbench.report; "
            "print(sorted(m for m in sys.modules if m == 'mujoco' or m.startswith(('workbench.plant', "
            "'workbench.control', 'workbench.sim', 'workbench.compare'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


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
            elif isinstance(node, ast.ImportFrom):
                base = m.split(".") if path.name == "__init__.py" else m.split(".")[:-1]
                parts = (base[:len(base) - node.level + 1] if node.level else []) + (
                    [node.module] if node.module else [])
                module = ".".join(parts)
                targets = [module] + [f"{module}.{a.name}" for a in node.names]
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
    """The report reads results (``workbench.results``, analysis types); it never reaches the physics."""
    physics = ("workbench.plant", "workbench.control", "workbench.sim")
    edges = _graph()
    readers = [m for m in edges if m.startswith("workbench.report")]
    bad = sorted(f"{m} -> {w}" for m in readers for w in edges[m] if w.startswith(physics))
    assert not bad, bad


# ---------------------------------------------------------------------------------------- packages
def _package(module: str) -> str:
    """``workbench.compare.runner`` -> ``workbench.compare``; a top-level module (``workbench.io``) stands for
    itself, and so does a top-level package (``baselines``)."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 or _modules()[module].name == "__init__.py" else module


def _package_edges() -> dict[str, dict[str, list[str]]]:
    """``{package: {package it imports: [the module edges that make it]}}`` (a package's own edges left out)."""
    out: dict[str, dict[str, list[str]]] = {}
    for m, ws in _graph().items():
        for w in ws:
            a, b = _package(m), _package(w)
            if a != b:
                out.setdefault(a, {}).setdefault(b, []).append(f"{m} -> {w}")
    return out


def test_no_cycles_between_packages() -> None:
    """No ``workbench.X`` imports ``workbench.Y`` while ``Y`` imports ``X``, through any of their modules and
    any number of packages between (``compare -> report -> compare`` as much as ``compare <-> report``)."""
    edges = _package_edges()
    state: dict[str, int] = {}

    def visit(p: str, stack: list[str]) -> None:
        state[p] = 1
        for q in edges.get(p, {}):
            if state.get(q) == 1:
                ring = stack[stack.index(q):] + [q]
                why = "; ".join(edges[a][b][0] for a, b in zip(ring, ring[1:], strict=False))
                raise AssertionError(f"package cycle: {' -> '.join(ring)} ({why})")
            if q not in state:
                visit(q, stack + [q])
        state[p] = 2

    for p in sorted(edges):
        if p not in state:
            visit(p, [p])


def test_the_report_imports_none_of_compare_sweep_or_the_command_line() -> None:
    """The report draws results (``workbench.results``): it never imports what makes them, nor the CLI."""
    makers = ("workbench.compare", "workbench.sweep", "workbench.cli")
    bad = sorted(e for b, es in _package_edges().get("workbench.report", {}).items() if b in makers for e in es)
    assert not bad, bad


def test_compare_and_sweep_import_each_other_nowhere() -> None:
    """The comparison and the sweep are peers: what both need (results, timeouts, tables, digests) lives below
    both."""
    peers = {"workbench.compare": "workbench.sweep", "workbench.sweep": "workbench.compare"}
    edges = _graph()
    bad = sorted(f"{m} -> {w}" for m, ws in edges.items() for w in ws
                 if _package(m) in peers and _package(w) == peers[_package(m)])
    assert not bad, bad


def test_the_package_checks_see_the_edges_they_judge() -> None:
    """The checks above are not vacuous: the graph holds edges they would flag if they appeared."""
    edges = _package_edges()
    assert "workbench.results" in edges.get("workbench.report", {}), edges.get("workbench.report")
    assert "workbench.report" in edges.get("workbench.compare", {})  # compare writes the PDF
    assert {"workbench.compare", "workbench.sweep", "workbench.report"} <= set(edges.get("workbench.cli", {}))


# ---------------------------------------------------------------------------------------- numba's internals
#: reads of numba's private names: its internal modules, its private attributes, a dispatcher's cache and overloads
_PRIVATE_NUMBA = re.compile(r"numba\.core\b|numba\._(?!_)|\._cache\b|\.overloads\b")  # not numba.__version__


COMPAT = "workbench/numba_compat.py"


def test_only_the_compat_module_reads_numbas_internals() -> None:
    """Every private name of numba is read in :mod:`workbench.numba_compat`, behind a function saying what it relies
    on (code, not comments or docstrings: names in the code's tokens)."""
    import io
    import tokenize

    bad = []
    for path in sorted(p for pkg in (*PACKAGES, "benchmarks") for p in (ROOT / pkg).rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel == COMPAT:
            continue
        tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
        code = " ".join(t.string for t in tokens if t.type in (tokenize.NAME, tokenize.OP))
        code = code.replace(" . ", ".")
        bad.extend(f"{rel}: {hit}" for hit in sorted(set(_PRIVATE_NUMBA.findall(code))))
    assert not bad, f"read numba's internals through {COMPAT} instead: {bad}"


# ---------------------------------------------------------------------------------------- the tests' own layout
TESTS = ROOT / "tests"
#: test files about the project as a whole, not one module of it
WHOLE_PROJECT = {"tests/test_layout.py"}


def _tested_module(test: Path) -> Path | None:
    """The module ``tests/<package path>/test_<module>.py`` is named after, if it exists: ``tests/compare/
    test_runner.py`` -> ``workbench/compare/runner.py``, ``tests/baselines/trajopt/test_ocp.py`` ->
    ``baselines/trajopt/ocp.py``, ``tests/test_worker.py`` -> ``workbench/worker.py`` (a package counts too)."""
    parts = test.relative_to(TESTS).parent.parts
    folder = ROOT.joinpath(*parts) if parts[:1] == ("baselines",) else ROOT.joinpath("workbench", *parts)
    name = test.stem.removeprefix("test_")
    for candidate in (folder / f"{name}.py", folder / name / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def test_every_test_file_is_named_after_the_module_it_tests() -> None:
    """``tests/`` mirrors the source: each test file is ``tests/<package>/test_<module>.py`` for a module that
    exists (``tests/docs`` tests the docs site), so that a module's tests are found beside its path."""
    bad = []
    for test in sorted(TESTS.rglob("test_*.py")):
        rel = test.relative_to(ROOT).as_posix()
        if rel in WHOLE_PROJECT or test.parent == TESTS / "docs" or _tested_module(test) is not None:
            continue
        bad.append(rel)
    assert not bad, f"test files named after no module (tests/<package>/test_<module>.py): {bad}"


def test_every_test_folder_is_a_package() -> None:
    """Test files of one name in two folders (``tests/compare/test_runner.py``, ``tests/sim/test_runner.py``)
    import as ``tests.compare.test_runner`` and ``tests.sim.test_runner``: every folder holds an ``__init__.py``."""
    folders = {p.parent for p in TESTS.rglob("*.py") if "__pycache__" not in p.parts}
    bad = sorted(f.relative_to(ROOT).as_posix() for f in folders if not (f / "__init__.py").is_file())
    assert not bad, f"test folders without an __init__.py: {bad}"


def test_the_layout_check_sees_the_test_files() -> None:
    """Not vacuous: the mirror finds the modules of some test files, and refuses a name of no module."""
    assert _tested_module(TESTS / "compare" / "test_runner.py") == ROOT / "workbench" / "compare" / "runner.py"
    assert _tested_module(TESTS / "baselines" / "trajopt" / "test_ocp.py") == ROOT / "baselines" / "trajopt" / "ocp.py"
    assert _tested_module(TESTS / "test_worker.py") == ROOT / "workbench" / "worker.py"
    assert _tested_module(TESTS / "test_speed_contracts.py") is None
