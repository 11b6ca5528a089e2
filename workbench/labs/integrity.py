"""What ``lab grade`` reads in a submission besides the checks: the notebook against the handout, the written answers.

* :func:`notebook_flags`: every cell of the handout (``labs/N_*/starter.py``) that is not an
  exercise must be in the submitted notebook, in order, with the same source (compared by
  SHA-256 of the whitespace-normalised source; the ``parameters`` cell's ``QUICK`` value may
  differ).  A cell edited or deleted, an exercise's cell deleted, a cell added (not tagged as an
  exercise of the lab) is one flag each.  Exercise cells are recognised by the *handout's* tags:
  tagging a checking cell ``exercise`` does not make it the student's.
* :func:`written_answers`: the student's markdown answer cells, one per question of the handout,
  ``None`` where the student left the handout's text (OPEN) and ``"MISSING"`` where the cell is gone.

Plain functions of two notebooks (``nbformat`` nodes): nothing of the student's runs here.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from typing import Any

from workbench.labs.notebook import EXERCISE_TAG, PARAMETERS_TAG, cell_label, read_source, tags
from workbench.labs.types import Lab

#: the answer a student did not give (the handout's text left as it was)
OPEN = None
#: the answer cell is not in the submitted notebook
MISSING = "MISSING"


@dataclass(frozen=True)
class Flag:
    """One thing a grader flags: a short ``code`` (``cell-edited``, ``imports-baselines``, ...) and one line why."""

    code: str
    text: str

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code, "text": self.text}


def exercise_of(cell: Any) -> str | None:
    """The exercise a cell is tagged as (``"3.1"``), ``None`` for a cell that is not an exercise's."""
    meta = cell.get("metadata", {})
    return str(meta["exercise"]) if EXERCISE_TAG in tags(cell) and meta.get("exercise") else None


_exercise = exercise_of


def _normalised(cell: Any) -> str:
    source = "\n".join(line.rstrip() for line in str(cell.get("source", "")).strip().splitlines())
    if PARAMETERS_TAG in tags(cell):
        source = re.sub(r"^QUICK\s*=\s*(True|False)", "QUICK = ?", source, flags=re.MULTILINE)
    return source


def cell_digest(cell: Any) -> str:
    """SHA-256 of a cell's type and whitespace-normalised source (the parameters cell's ``QUICK`` value left out)."""
    return hashlib.sha256(f"{cell.get('cell_type')}\n{_normalised(cell)}".encode()).hexdigest()


def handout(lab: Lab) -> Any:
    """The handout's notebook (``starter.py``)."""
    return read_source(lab.starter)


def handout_digests(lab: Lab) -> list[dict[str, str]]:
    """The checksum of each cell of the handout that is not an exercise: ``{"label", "sha256"}`` in order."""
    return [{"label": cell_label(c), "sha256": cell_digest(c)} for c in handout(lab).cells if _exercise(c) is None]


def _key(cell: Any, exercise_ids: set[str]) -> str:
    ex = _exercise(cell)
    return f"exercise:{ex}:{cell.get('cell_type')}" if ex in exercise_ids else cell_digest(cell)


def notebook_flags(lab: Lab, submitted: Any, starter: Any | None = None) -> list[Flag]:
    """The flags of ``submitted`` (a notebook node) against the handout's cells (see the module docstring)."""
    import difflib

    starter = starter if starter is not None else handout(lab)
    ids = {e for e in (_exercise(c) for c in starter.cells) if e}
    a = [_key(c, ids) for c in starter.cells]
    b = [_key(c, ids) for c in submitted.cells]
    flags: list[Flag] = []
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes():
        if op == "equal":
            continue
        edited = 0
        for i in range(i1, i2):
            cell = starter.cells[i]
            ex = _exercise(cell)
            if ex is not None:
                if not any(k == a[i] for k in b[j1:j2]) and b.count(a[i]) < a.count(a[i]):
                    flags.append(Flag("exercise-deleted", f"a cell of exercise {ex} ({cell.cell_type}) is not in "
                                      "the notebook: deleted"))
                continue
            replaced = op == "replace" and edited < sum(1 for k in b[j1:j2] if not k.startswith("exercise:"))
            edited += replaced
            what = "edited" if replaced else "deleted"
            flags.append(Flag(f"cell-{what}", f"the handout's cell {i + 1} ({cell_label(cell)}) is not in the "
                              f"notebook as handed out: {what} (its checksum differs)"))
        extra = [j for j in range(j1, j2) if not b[j].startswith("exercise:") and b[j] not in a]
        for j in extra[edited:]:
            cell = submitted.cells[j]
            flags.append(Flag("cell-added", f"cell {j + 1} ({cell_label(cell)}) is not in the handout: added"))
    return flags


def questions(lab: Lab, starter: Any | None = None) -> list[dict[str, Any]]:
    """The handout's written questions: ``{"exercise", "n", "prompt", "text"}`` per markdown exercise cell."""
    starter = starter if starter is not None else handout(lab)
    out: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    prompt = ""
    for c in starter.cells:
        ex = _exercise(c)
        if ex is None:
            if c.cell_type == "markdown":
                prompt = next((ln.strip("# ").strip() for ln in str(c.source).splitlines() if ln.strip()), "")
            continue
        if c.cell_type != "markdown":
            continue
        seen[ex] = seen.get(ex, 0) + 1
        out.append({"exercise": ex, "n": seen[ex], "prompt": prompt, "text": str(c.source).strip()})
    return out


def written_answers(lab: Lab, submitted: Any, starter: Any | None = None) -> list[dict[str, Any]]:
    """Each question of :func:`questions` with the student's ``answer``: text, :data:`OPEN` or :data:`MISSING`."""
    given: dict[str, list[str]] = {}
    for c in submitted.cells:
        ex = _exercise(c)
        if ex is not None and c.cell_type == "markdown":
            given.setdefault(ex, []).append(str(c.source).strip())
    out = []
    for q in questions(lab, starter):
        mine = given.get(q["exercise"], [])
        if len(mine) < q["n"]:
            answer: str | None = MISSING
        else:
            text = mine[q["n"] - 1]
            answer = OPEN if " ".join(text.split()) == " ".join(q["text"].split()) else text
        out.append({**q, "answer": answer})
    return out
