"""The labs' notebooks: read from their plain-text source (jupytext py:percent), started in a student's folder.

The ``.py`` is the source of truth (``labs/N_slug/starter.py``; the solved one in the instructor
folder, ``instructor/labs/N_slug/solution.py``); the ``.ipynb`` a student opens is generated from it
by :func:`start`, never kept in git.  Cells carry their role in their
metadata: ``tags=["parameters"]`` (the ``QUICK`` switch the checker sets), ``tags=["exercise"]``
with ``exercise="1.2"`` (what the student fills in).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from workbench.errors import UsageError
from workbench.labs.types import Lab

PARAMETERS_TAG = "parameters"
EXERCISE_TAG = "exercise"
KERNELSPEC = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}


def read_source(path: str | Path) -> Any:
    """The notebook (``nbformat.NotebookNode``) of a py:percent source, without jupytext's own metadata."""
    import jupytext

    nb = jupytext.read(str(path), fmt="py:percent")
    nb.metadata.pop("jupytext", None)
    nb.metadata["kernelspec"] = dict(KERNELSPEC)
    nb.metadata.setdefault("language_info", {"name": "python"})
    return nb


def notebook_text(source: str | Path) -> str:
    """The ``.ipynb`` text generated from ``source`` (validated by nbformat)."""
    import nbformat

    nb = read_source(source)
    nbformat.validate(nb)
    return nbformat.writes(nb)


def tags(cell: Any) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def cell_label(cell: Any) -> str:
    """How a report names a cell: its exercise, its tag, or its first line."""
    meta = cell.get("metadata", {})
    if meta.get("exercise"):
        return f"exercise {meta['exercise']}"
    if PARAMETERS_TAG in tags(cell):
        return "the parameters cell"
    first = next((ln.strip() for ln in str(cell.get("source", "")).splitlines() if ln.strip()), "")
    return first if len(first) <= 60 else first[:57] + "..."


def student_files(lab: Lab, solution: bool = False,
                  instructor: str | os.PathLike[str] | None = None) -> dict[str, Path | str]:
    """What ``lab start`` writes: ``{name: source file or generated text}`` (the notebook first).

    ``solution``: the solved notebook and files, from the instructor folder (``instructor``, else
    :func:`~workbench.labs.types.instructor_dir`'s default); a one-line :class:`UsageError` without one.
    """
    if solution:
        source = lab.solution_source(instructor)
        folders = (lab.starter_files, lab.instructor_folder(instructor) / "solution_files")
    else:
        source, folders = lab.starter, (lab.starter_files,)
    files: dict[str, Path | str] = {lab.notebook_name: notebook_text(source)}
    for folder in folders:
        if folder.is_dir():
            for f in sorted(folder.iterdir()):
                if f.is_file() and not f.name.startswith(".") and f.suffix != ".pyc":
                    files[f.name] = f
    return files


def start(lab: Lab, folder: str | Path, solution: bool = False,
          instructor: str | os.PathLike[str] | None = None) -> list[Path]:
    """Write lab ``lab``'s notebook and starter files into ``folder`` (made if missing); returns the paths.

    Refuses (one-line :class:`UsageError`, nothing written) when any of them exists: a
    student's work is never overwritten.  ``solution``: the solved notebook and files (teachers,
    tests), from the instructor folder (``instructor`` or the default, :func:`student_files`).
    """
    from workbench.io import atomic_write_text

    dest = Path(folder)
    if dest.exists() and not dest.is_dir():
        raise UsageError(f"{str(dest)!r} is a file: expected a folder for the lab")
    files = student_files(lab, solution, instructor)
    there = [name for name in files if (dest / name).exists() or (dest / name).is_symlink()]
    if there:
        raise UsageError(f"{dest / there[0]} already exists: lab start never overwrites a student's work "
                         f"(move it away, or start lab {lab.number} in another folder)")
    try:
        dest.mkdir(parents=True, exist_ok=True)
        written = []
        for name, what in files.items():
            target = dest / name
            if isinstance(what, Path):
                tmp = target.with_name(f".{name}.tmp")
                shutil.copyfile(what, tmp)
                tmp.replace(target)
            else:
                atomic_write_text(target, what)
            written.append(target)
    except OSError as exc:
        raise UsageError(f"cannot write the lab into {str(dest)!r}: {exc.strerror or exc}") from None
    return written
