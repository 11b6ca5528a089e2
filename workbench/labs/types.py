"""The lab's types: a lab, its exercises, what a check finds, and what a check reads.

Importable without the simulator: ``workbench lab list`` and ``--help`` read these only.  A
check is a function of the student's answers (the notebook's variables, collected after it ran)
and the workbench's own measurement, computed in the checker's process.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import UsageError
from workbench.paths import PROJECT_ROOT

#: where the labs' handouts live (``labs/N_slug/starter.py``, ``starter_files/``): what a student gets
LABS_DIR = PROJECT_ROOT / "labs"
#: the teacher's folder (``instructor/labs/N_slug/solution.py``, ``solution_files/``): kept apart, never handed out
INSTRUCTOR_DIR = PROJECT_ROOT / "instructor"
#: the environment variable naming another instructor folder
INSTRUCTOR_ENV = "WORKBENCH_INSTRUCTOR"
#: a cell's time limit in a check when the lab sets none [s]
DEFAULT_TIMEOUT_S = 300.0
#: what a check can find: passed, failed (with the measured value and the bar), not yet answered
STATUSES = ("pass", "fail", "open")


def instructor_dir(given: str | os.PathLike[str] | None = None) -> Path:
    """The instructor folder: ``given``, else ``$WORKBENCH_INSTRUCTOR``, else ``instructor/`` at the repository root.

    A one-line :class:`UsageError` where it is not there (or holds no ``labs/``), naming the
    folder looked for and how to give one.
    """
    env = os.environ.get(INSTRUCTOR_ENV, "").strip()
    if given is not None:
        where, how = Path(given), "--instructor"
    elif env:
        where, how = Path(env), INSTRUCTOR_ENV
    else:
        where, how = INSTRUCTOR_DIR, ""
    if (where / "labs").is_dir():
        return where
    if not how:
        raise UsageError(f"the solutions are not in this copy: no instructor folder {where} (the teacher's, with "
                         f"labs/N_*/solution.py; it is not handed out); give its path with --instructor PATH or "
                         f"{INSTRUCTOR_ENV}=PATH")
    what = "does not exist" if not where.exists() else f"is not an instructor folder (it has no {where / 'labs'})"
    raise UsageError(f"{how} {str(where)!r} {what}: expected the teacher's folder holding labs/N_*/solution.py")


class Open(Exception):  # noqa: N818 - a state of an answer, not an error
    """Raised by a check: the answer is not given yet (the exercise is open)."""


class Wrong(Exception):  # noqa: N818
    """Raised by a check: the answer is there but unusable (wrong type, out of range); the message says why."""


@dataclass(frozen=True)
class Outcome:
    """What the check of one exercise found: ``status`` and one line saying the measured value and the bar.

    ``value`` and ``bar``: the measured number and its bar where the check has one number to
    grade by (``lab grade``'s CSV columns; ``None``: the line says it all).
    """

    status: str
    text: str
    value: float | None = None
    bar: float | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} is not one of {STATUSES}")

    @classmethod
    def judge(cls, ok: bool, text: str, value: float | None = None, bar: float | None = None) -> Outcome:
        return cls("pass" if ok else "fail", text, value, bar)


@dataclass
class Context:
    """What a check reads: the notebook's answers, the lab's folder, quick mode, a cell's time limit, a shared memo.

    ``memo(key, fn)`` computes the workbench's own measurement once per check run (several
    exercises compare against the same simulation).
    """

    answers: dict[str, Any]
    folder: Path
    quick: bool = False
    cache: dict[Any, Any] = field(default_factory=dict)
    #: the limit of one notebook cell in this check [s]; a replay of the student's code gets the same
    timeout_s: float = DEFAULT_TIMEOUT_S

    def memo(self, key: Any, fn: Callable[[], Any]) -> Any:
        if key not in self.cache:
            self.cache[key] = fn()
        return self.cache[key]

    def value(self, name: str) -> Any:
        """The answer ``name``; :class:`Open` if it is missing or still ``None``."""
        value = self.answers.get(name)
        if value is None:
            raise Open(f"{name} is not set yet")
        if isinstance(value, dict) and "__unserialisable__" in value:
            raise Wrong(f"{name} = {value['__unserialisable__']}: expected plain numbers, text, lists or dicts")
        return value

    def number(self, name: str) -> float:
        """The answer ``name`` as a finite float (:class:`Wrong` otherwise)."""
        value = self.value(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise Wrong(f"{name} = {value!r}: expected a finite number")
        return float(value)

    def choice(self, name: str, allowed: tuple[str, ...]) -> str:
        value = self.value(name)
        if not isinstance(value, str) or value.strip().lower() not in allowed:
            raise Wrong(f"{name} = {value!r}: expected one of {', '.join(repr(a) for a in allowed)}")
        return value.strip().lower()

    def need(self, *names: str) -> None:
        """:class:`Open` naming every answer of ``names`` that is not set yet."""
        missing = [n for n in names if self.answers.get(n) is None]
        if missing:
            raise Open(f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not set yet")


@dataclass(frozen=True)
class Exercise:
    """One checked exercise: its number (``"1.3"``), a title, the notebook variables it reads, its check."""

    id: str
    title: str
    answers: tuple[str, ...]
    check: Callable[[Context], Outcome]


@dataclass(frozen=True)
class Lab:
    """One lab: its notebook (from ``starter.py``), the files a student starts with, the solution, the checks.

    ``settings``: notebook variables the checks read besides the answers (the parameters a
    student may change, e.g. the sweep); ``timeout_s``: the default limit of one cell in a check;
    ``outputs``: what a full run of the notebook writes in the student's folder (a quick run writes
    each under its :func:`quick_output` name instead, never over a full run's).  The solution is in
    the instructor folder (:func:`instructor_dir`), not beside the starter.
    """

    number: int
    slug: str
    title: str
    summary: str
    exercises: tuple[Exercise, ...]
    settings: tuple[str, ...] = ("QUICK",)
    timeout_s: float = DEFAULT_TIMEOUT_S
    outputs: tuple[str, ...] = ()

    @property
    def folder(self) -> Path:
        return LABS_DIR / self.slug

    @property
    def starter(self) -> Path:
        """The notebook's source, as a student gets it (jupytext py:percent)."""
        return self.folder / "starter.py"

    @property
    def starter_files(self) -> Path:
        """Files copied beside the notebook (a template to fill in); may not exist."""
        return self.folder / "starter_files"

    def instructor_folder(self, instructor: str | os.PathLike[str] | None = None) -> Path:
        """This lab's folder in the instructor folder (:func:`instructor_dir`; a :class:`UsageError` without one)."""
        return instructor_dir(instructor) / "labs" / self.slug

    def solution_source(self, instructor: str | os.PathLike[str] | None = None) -> Path:
        """The solved notebook's source, from the instructor folder; a one-line :class:`UsageError` where it is not."""
        path = self.instructor_folder(instructor) / "solution.py"
        if not path.is_file():
            raise UsageError(f"{path} does not exist: the instructor folder has no solution of lab {self.number}")
        return path

    @property
    def solution(self) -> Path:
        """:meth:`solution_source` in the default instructor folder."""
        return self.solution_source()

    @property
    def solution_files(self) -> Path:
        """The solved versions of :attr:`starter_files`, in the default instructor folder; may not exist."""
        return self.instructor_folder() / "solution_files"

    @property
    def notebook_name(self) -> str:
        """The notebook's file name in a student's folder."""
        return f"lab{self.slug}.ipynb"

    def output(self, name: str, quick: bool) -> str:
        """Where the notebook writes its output ``name`` (one of :attr:`outputs`) in quick or full mode."""
        return quick_output(name) if quick else name

    def answer_names(self) -> list[str]:
        """Every notebook variable the checks read, each once, in order."""
        names: list[str] = []
        for n in (*self.settings, *(a for ex in self.exercises for a in ex.answers)):
            if n not in names:
                names.append(n)
        return names

    def line(self) -> str:
        """One line of ``workbench lab list``."""
        n = len(self.exercises)
        return f"{self.number}  {self.title}: {self.summary} ({n} checked exercise{'s' if n != 1 else ''})"


def quick_output(name: str) -> str:
    """The name a quick run gives a notebook's output ``name``: ``-quick`` after its stem.

    ``compare`` -> ``compare-quick``, ``validate.json`` -> ``validate-quick.json``, ``runs/lab4`` ->
    ``runs/lab4-quick``: beside a full run's output, never over it.
    """
    path = Path(name)
    return str(path.with_name(f"{path.stem}-quick{path.suffix}"))
