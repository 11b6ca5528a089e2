"""What ``lab grade`` flags in a student's source and behaviour: shipped code handed in as the student's own.

* :func:`import_flags`: the source's imports, read (``ast``), never run: importing the shipped
  references (``baselines``, ``workbench.references``), the checker (``workbench.labs``) or the
  teacher's folder (``instructor``), subclassing a class imported from them, loading code by name
  (``importlib``, ``__import__``, ``exec``, ``eval``).
* :func:`similarity` and :func:`similar_flags`: ``difflib``'s ratio of the source to the solution
  and to the shipped references' sources, compared class by class after ``ast.unparse`` (comments,
  docstrings and layout do not count).
* :func:`behaviour_flags`: the swing's trace of the student's replay against each shipped
  reference's (and the solution's) on the same scenario: ``np.allclose`` over the whole episode.
"""

from __future__ import annotations

import ast
import difflib
from collections.abc import Mapping
from typing import Any

from workbench.labs.integrity import Flag

#: modules a student's reference may not import: the shipped references, the checker, the teacher's folder
FORBIDDEN = ("baselines", "workbench.references", "workbench.labs", "instructor")
#: calls that load code by name or text (what an import check cannot follow)
DYNAMIC = ("__import__", "exec", "eval", "compile", "import_module", "run_path", "spec_from_file_location")
#: a source this similar (difflib ratio, 0..1) to the solution or a shipped reference is flagged
SIMILARITY_BAR = 0.8
#: two traces of q2 within this [rad] at every step are the same behaviour
SAME_TRACE_ATOL = 1e-6


def _forbidden(module: str) -> bool:
    return any(module == f or module.startswith(f + ".") for f in FORBIDDEN)


def import_flags(source: str, filename: str = "my_reference.py") -> list[Flag]:
    """The flags of ``source``'s imports and class bases (see the module docstring); none where it does not parse."""
    try:
        tree = ast.parse(source, filename=filename)
    except SyntaxError:
        return []
    flags: list[Flag] = []
    shipped_names: dict[str, str] = {}  # local name -> the module it came from
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _forbidden(alias.name):
                    shipped_names[alias.asname or alias.name.split(".")[0]] = alias.name
                    flags.append(Flag("imports-shipped", f"{filename}:{node.lineno} imports {alias.name} "
                                      "(the shipped references, the checker or the teacher's folder)"))
        elif isinstance(node, ast.ImportFrom):
            module = "." * node.level + (node.module or "")
            if _forbidden(module):
                names = ", ".join(a.name for a in node.names)
                for alias in node.names:
                    shipped_names[alias.asname or alias.name] = f"{module}.{alias.name}"
                flags.append(Flag("imports-shipped", f"{filename}:{node.lineno} imports {names} from {module} "
                                  "(the shipped references, the checker or the teacher's folder)"))
        elif isinstance(node, ast.Call):
            fn = node.func
            called = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
            if called in DYNAMIC:
                flags.append(Flag("loads-code", f"{filename}:{node.lineno} calls {called}() (code loaded by name "
                                  "or text is not the student's own source)"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                root = base
                while isinstance(root, ast.Attribute):
                    root = root.value
                if isinstance(root, ast.Name) and root.id in shipped_names:
                    flags.append(Flag("subclasses-shipped", f"{filename}:{node.lineno} class {node.name} subclasses "
                                      f"{ast.unparse(base)} (from {shipped_names[root.id]})"))
    return flags


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]  # type: ignore[attr-defined]
    return tree


def _units(source: str) -> list[str]:
    """The source's classes and functions (top level), each normalised; the whole file where it does not parse."""
    try:
        tree = _strip_docstrings(ast.parse(source))
    except SyntaxError:
        return [source]
    units = [ast.unparse(n) for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))]  # type: ignore[attr-defined]
    return units or [ast.unparse(tree)]


def similarity(source: str, other: str) -> float:
    """The largest ``difflib`` ratio between a class (or function) of ``source`` and one of ``other`` (0..1)."""
    best = 0.0
    for a in _units(source):
        for b in _units(other):
            m = difflib.SequenceMatcher(None, a, b, autojunk=False)
            if m.real_quick_ratio() > best and m.quick_ratio() > best:
                best = max(best, m.ratio())
    return best


def similar_flags(source: str, candidates: Mapping[str, str], code: str, bar: float = SIMILARITY_BAR) -> list[Flag]:
    """A flag ``code`` for each of ``candidates`` (``{label: source}``) ``source`` is ``bar`` similar to, or more."""
    flags = []
    for label, other in candidates.items():
        r = similarity(source, other)
        if r >= bar:
            flags.append(Flag(code, f"my_reference.py is {100 * r:.0f} % similar to {label} (difflib ratio; the "
                              f"flag's bar is {100 * bar:.0f} %)"))
    return flags


def behaviour_flags(mine: Mapping[str, Any], theirs: Mapping[str, Mapping[str, Any]]) -> list[Flag]:
    """A flag for each of ``theirs`` (``{name: {scenario: q2}}``) whose trace is the student's on every scenario.

    ``mine``: ``{scenario: q2}`` of the student's replay (arrays; ``None`` where it did not finish).
    """
    import numpy as np

    flags = []
    for name, traces in theirs.items():
        common = [k for k in mine if k in traces and mine[k] is not None and traces[k] is not None]
        if not common:
            continue
        same = all(len(mine[k]) == len(traces[k]) and np.allclose(mine[k], traces[k], rtol=0.0, atol=SAME_TRACE_ATOL)
                   for k in common)
        if same:
            code = "behaves-as-solution" if name == "the solution" else "behaves-as-shipped"
            flags.append(Flag(code, f"the replay's swing q2(t) is {name}'s on every scenario replayed "
                              f"({', '.join(common)}; within {SAME_TRACE_ATOL:g} rad at every step)"))
    return flags
