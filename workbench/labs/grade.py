"""``workbench lab grade N DIR...``: a class's submissions graded in parallel, each in its own process, under a limit.

The batch (:func:`grade_batch`, in the teacher's process):

1. hashes every submitted file (SHA-256, before anything runs);
2. computes the lab's *key* once, with shipped (and the teacher's) code only: for lab 3 the
   optimum's peaks, the hidden tests' bars (``instructor/labs/3_reference/hidden_tests.json``),
   the shipped references' and the solution's traces (:func:`workbench.labs.lab3.grade_key`);
3. grades each submission in a worker process of its own (``python -m workbench.labs.grade``),
   ``--jobs`` at a time, each killed past ``--timeout`` (plus a minute for the kernel's start and
   the feedback page): a submission that crashes, times out or is missing gets its rows and
   never stops the batch;
4. writes, each atomically, ``OUT/grades.csv`` (one row per student and exercise, the hidden
   tests included), ``OUT/grades.json`` (versions, commit, hashes, timestamp, rows and flags),
   ``OUT/digest.md`` (the written answers, per question, for the teacher to mark; OPEN where the
   student left the handout's text) and ``OUT/feedback/STUDENT.html`` (the executed notebook
   with the grade's lines on top; the maths by a MathJax copied into ``OUT/feedback/mathjax/``,
   nothing fetched from the network).

A worker (:func:`grade_one`) runs the notebook as ``lab check`` does (a kernel of its own, the
student's folder its working folder), but with the grade's own settings (lab 3: every grade
angle, ``my_reference.py:MyReference`` whatever the notebook's ``REFERENCE``), compares the
notebook's cells with the handout's (:mod:`workbench.labs.integrity`), and replays the student's
code only in a child process (:mod:`workbench.labs.replay`): the worker reads back plain JSON.
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from workbench.errors import UsageError
from workbench.io import atomic_write_text
from workbench.labs.types import Context, Lab, Outcome

#: bump when a change of the grader could change a grade
CHECKER_VERSION = "1"
#: the statuses of a row: a check's, and what the batch found
ROW_STATUSES = ("pass", "fail", "open", "crashed", "timeout", "missing")
#: the flags that withhold a submission's points until the teacher has looked (the others are noted only)
WITHHOLDING = ("cell-edited", "cell-deleted", "exercise-deleted", "imports-shipped", "subclasses-shipped",
               "loads-code", "copy-solution", "copy-shipped", "behaves-as-shipped", "behaves-as-solution")
#: the worker's allowance beyond --timeout: its own start, the kernel's, the feedback page [s]
GRACE_S = 60.0
#: what the feedback pages load MathJax from (copied beside them from the jupyter-server-mathjax package)
MATHJAX_URL = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"
CSV_COLUMNS = ("student", "exercise", "status", "value", "bar", "points", "flags", "detail")


# --------------------------------------------------------------------------- small helpers
def file_hashes(folder: Path, limit_bytes: int = 64 << 20) -> dict[str, str]:
    """``{relative path: SHA-256}`` of every file in ``folder`` (caches and files over ``limit_bytes`` left out)."""
    out: dict[str, str] = {}
    if not folder.is_dir():
        return out
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        skipped = any(p in ("__pycache__", ".ipynb_checkpoints") for p in rel.parts)
        if not path.is_file() or path.is_symlink() or skipped:
            continue
        if path.stat().st_size > limit_bytes:
            out[str(rel)] = f"not hashed: over {limit_bytes >> 20} MiB"
            continue
        h = hashlib.sha256()
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        out[str(rel)] = h.hexdigest()
    return out


def git_commit() -> str | None:
    """The workbench's git commit (``None`` outside a git checkout)."""
    from workbench.paths import PROJECT_ROOT

    try:
        run = subprocess.run(["git", "-C", str(PROJECT_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return run.stdout.strip() or None if run.returncode == 0 else None


def lab_module(lab: Lab) -> Any:
    """The module holding the lab's checks (and, where it has them, its grade hooks)."""
    return importlib.import_module(lab.exercises[0].check.__module__)


def exercise_ids(lab: Lab, key: dict[str, Any]) -> list[tuple[str, str]]:
    """``(id, title)`` of every row a submission gets: the exercises, then the hidden tests."""
    return [(e.id, e.title) for e in lab.exercises] + [(t["id"], t.get("title", "")) for t in key.get("hidden", [])]


def mathjax_folder() -> Path | None:
    """The MathJax files of the ``jupyter-server-mathjax`` package where it is installed (``None``: not)."""
    import importlib.util

    spec = importlib.util.find_spec("jupyter_server_mathjax")  # found, not imported (it would import jupyter_server)
    if spec is None or not spec.submodule_search_locations:
        return None
    static = Path(next(iter(spec.submodule_search_locations))) / "static"
    return static if (static / "MathJax.js").is_file() else None


# --------------------------------------------------------------------------- the key
def load_hidden(lab: Lab, instructor: Path | None) -> tuple[dict[str, Any] | None, Path | None]:
    """The lab's hidden tests (``instructor/labs/N_*/hidden_tests.json``) and their file; ``(None, None)`` if none."""
    if instructor is None:
        return None, None
    path = instructor / "labs" / lab.slug / "hidden_tests.json"
    if not path.is_file():
        return None, None
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise UsageError(f"{path} is not JSON ({exc}): expected the lab's hidden tests") from None
    return data, path


def make_key(lab: Lab, quick: bool, instructor: Path | None) -> dict[str, Any]:
    """The lab's key (its module's ``grade_key``; ``{}`` for a lab without grade hooks)."""
    module = lab_module(lab)
    hidden, _ = load_hidden(lab, instructor)
    key = module.grade_key(quick, hidden, instructor) if hasattr(module, "grade_key") else {}
    key["solution_cells"] = solution_cells(lab, instructor)
    return key


def solution_cells(lab: Lab, instructor: Path | None) -> list[dict[str, str]]:
    """The solved notebook's exercise cells that differ from the handout's: ``{"exercise", "source"}``."""
    from workbench.labs.integrity import exercise_of, handout
    from workbench.labs.notebook import read_source

    if instructor is None or not (instructor / "labs" / lab.slug / "solution.py").is_file():
        return []
    given = {str(c.source).strip() for c in handout(lab).cells if exercise_of(c)}
    solved = read_source(lab.solution_source(instructor))
    return [{"exercise": str(exercise_of(c)), "source": str(c.source).strip()} for c in solved.cells
            if exercise_of(c) and str(c.source).strip() not in given]


def solution_flags(submitted: Any, cells: list[dict[str, str]]) -> list[Any]:
    """A ``copy-solution`` flag where the notebook's exercise cells are, on average, 90 % the solution's or more."""
    import difflib

    from workbench.labs.integrity import Flag, exercise_of

    if not cells:
        return []
    mine: dict[str, list[str]] = {}
    for c in submitted.cells:
        if exercise_of(c):
            mine.setdefault(str(exercise_of(c)), []).append(str(c.source).strip())
    ratios = [max((difflib.SequenceMatcher(None, m, sol["source"], autojunk=False).ratio()
                   for m in mine.get(sol["exercise"], [])), default=0.0) for sol in cells]
    mean = sum(ratios) / len(ratios)
    if mean < 0.9:
        return []
    return [Flag("copy-solution", f"the notebook's exercise cells are {100 * mean:.0f} % the solution notebook's "
                 "(difflib ratio, on average over its solved cells; the flag's bar is 90 %)")]


def save_key(key: dict[str, Any], folder: Path) -> None:
    """``key`` as ``key.json`` and ``traces.npz`` (arrays), for the workers: plain data, no pickle."""
    import numpy as np

    arrays = {f"{name}\x1f{label}": np.asarray(q2, dtype=float) for name, traces in key.get("traces", {}).items()
              for label, q2 in traces.items() if q2 is not None}
    np.savez(folder / "traces.npz", **arrays)
    rest = {k: v for k, v in key.items() if k != "traces"}
    rest["optimum"] = [[a, p] for a, p in key.get("optimum", {}).items()]
    (folder / "key.json").write_text(json.dumps(rest))


def load_key(folder: Path) -> dict[str, Any]:
    """The key :func:`save_key` wrote."""
    import numpy as np

    key = json.loads((folder / "key.json").read_text())
    key["optimum"] = {float(a): float(p) for a, p in key.get("optimum", [])}
    traces: dict[str, dict[str, Any]] = {}
    with np.load(folder / "traces.npz", allow_pickle=False) as z:
        for name in z.files:
            ref, _, label = name.partition("\x1f")
            traces.setdefault(ref, {})[label] = z[name]
    key["traces"] = traces
    return key


# --------------------------------------------------------------------------- one submission (the worker)
def _rows(ids: list[tuple[str, str]], status: str, detail: str) -> list[dict[str, Any]]:
    return [{"exercise": i, "title": t, "status": status, "value": None, "bar": None, "detail": detail}
            for i, t in ids]


def _row(exercise: str, title: str, o: Outcome, status: str | None = None) -> dict[str, Any]:
    return {"exercise": exercise, "title": title, "status": status or o.status, "value": o.value, "bar": o.bar,
            "detail": o.text}


def grade_one(lab: Lab, folder: Path, quick: bool, timeout_s: float, key: dict[str, Any],
              html: Path | None = None) -> dict[str, Any]:
    """Grade one submission (see the module docstring): ``{"rows", "flags", "written", "problem", "wall_s"}``."""
    import nbformat

    from workbench.labs.checker import execute, judge
    from workbench.labs.integrity import notebook_flags, written_answers

    t0 = time.perf_counter()
    ids = exercise_ids(lab, key)
    result: dict[str, Any] = {"rows": [], "flags": [], "written": [], "problem": None}
    nb_path = folder / lab.notebook_name
    if not nb_path.is_file():
        result["problem"] = f"{nb_path.name} is not in the folder" if folder.is_dir() else "the folder does not exist"
        result["rows"] = _rows(ids, "missing", result["problem"])
        return {**result, "wall_s": time.perf_counter() - t0}
    try:
        submitted = nbformat.read(str(nb_path), as_version=4)
    except Exception as exc:  # not JSON, not a notebook
        result["problem"] = f"{nb_path.name} is not a readable notebook: {' '.join(str(exc).split())[:200]}"
        result["rows"] = _rows(ids, "crashed", result["problem"])
        return {**result, "wall_s": time.perf_counter() - t0}
    flags = notebook_flags(lab, submitted) + solution_flags(submitted, key.get("solution_cells", []))
    result["written"] = written_answers(lab, submitted)
    try:
        execution = execute(nb_path, lab, quick, timeout_s)
    except UsageError as exc:  # no parameters cell, no kernel
        result["problem"] = str(exc)
        result["rows"] = _rows(ids, "crashed", str(exc))
        result["flags"] = [f.to_dict() for f in flags]
        return {**result, "wall_s": time.perf_counter() - t0}
    problem = execution.problem.line() if execution.problem else None
    result["problem"] = problem
    if problem and "limit of a cell" in problem:
        result["rows"] = _rows(ids, "timeout", f"the notebook {problem}")
    elif not execution.collected:
        result["rows"] = _rows(ids, "crashed", f"the notebook {problem or 'did not finish'}")
    else:
        module = lab_module(lab)
        settings = module.grade_settings(quick) if hasattr(module, "grade_settings") else {}
        ctx = Context({**execution.answers, **settings}, folder.resolve(), quick, timeout_s=timeout_s)
        extra = module.grade(ctx, key, execution.answers) if hasattr(module, "grade") else {}
        flags += extra.get("flags", [])
        broken = "timeout" if extra.get("timeout") else "crashed" if extra.get("crashed") else None
        for exercise in lab.exercises:
            o = judge(exercise, ctx)
            result["rows"].append(_row(exercise.id, exercise.title, o, broken if o.status != "pass" and broken
                                       else None))
        for hid, title, o in extra.get("hidden", []):
            result["rows"].append(_row(hid, title, o, broken if o.status != "pass" and broken else None))
    result["flags"] = [f.to_dict() for f in flags]
    if html is not None and execution.notebook is not None:
        write_feedback(html, lab, folder.name, result, execution.notebook)
    return {**result, "wall_s": time.perf_counter() - t0}


def points(result: dict[str, Any]) -> None:
    """Set each row's ``points`` (1 for a pass), 0 for every row where a withholding flag is set."""
    withheld = sorted({f["code"] for f in result.get("flags", []) if f["code"] in WITHHOLDING})
    for row in result["rows"]:
        row["points"] = 0 if withheld else int(row["status"] == "pass")
    result["withheld"] = withheld


# --------------------------------------------------------------------------- the feedback page
def summary_lines(lab: Lab, student: str, result: dict[str, Any]) -> list[str]:
    """The grade's lines for one student (the feedback page's top, as markdown)."""
    out = [f"# Lab {lab.number} — feedback for {student}", ""]
    if result.get("problem"):
        out += [f"**The notebook:** {result['problem']}", ""]
    out += ["| exercise | status | points | the check |", "| --- | --- | --- | --- |"]
    for r in result["rows"]:
        detail = str(r.get("detail", "")).replace("|", "\\|")
        out.append(f"| {r['exercise']} {r.get('title', '')} | {r['status'].upper()} | {r.get('points', '')} | "
                   f"{detail} |")
    if result.get("flags"):
        out += ["", "**Flags** (for the teacher to look at"
                + ("; the points are withheld until then" if result.get("withheld") else "") + "):", ""]
        out += [f"* `{f['code']}`: {f['text']}" for f in result["flags"]]
    return out


def _export_html(nb: Any) -> str:
    import re

    from nbconvert import HTMLExporter

    # nothing from the network: MathJax from beside the page; require.js, jQuery, widgets and mermaid not at all
    # (the page shows no widget or diagram: a mermaid import happens only where the notebook has a diagram)
    exporter = HTMLExporter(mathjax_url=MATHJAX_URL, require_js_url="", jquery_url="", mermaid_js_url="",
                            mermaid_layout_elk_js_url="", jupyter_widgets_base_url="")
    body, _ = exporter.from_notebook_node(nb)
    body = re.sub(r'<script[^>]*\ssrc=""[^>]*>\s*</script>\s*', "", body)
    # the package ships MathJax's STIX web fonts only (not its TeX fonts): tell MathJax so
    return body.replace("messageStyle: 'none',", "messageStyle: 'none',\n                \"HTML-CSS\": "
                        "{availableFonts: [], webFont: \"STIX-Web\", imageFont: null},", 1)


def write_feedback(path: Path, lab: Lab, student: str, result: dict[str, Any], executed: Any | None) -> None:
    """The student's feedback page: the grade's lines, then the executed notebook (or only the lines), as HTML."""
    import copy

    import nbformat

    points(result)
    nb = copy.deepcopy(executed) if executed is not None else nbformat.v4.new_notebook()
    nb.cells.insert(0, nbformat.v4.new_markdown_cell("\n".join(summary_lines(lab, student, result))))
    nb.metadata.setdefault("language_info", {"name": "python"})
    atomic_write_text(path, _export_html(nb))


# --------------------------------------------------------------------------- the batch
@dataclass
class Submission:
    """One folder of the batch: the student's name in the outputs (the folder's name, made unique) and the folder."""

    student: str
    folder: Path


def submissions(folders: Sequence[str | os.PathLike[str]]) -> list[Submission]:
    """The batch's submissions, named by their folder (``name-2`` where two folders have one name)."""
    out: list[Submission] = []
    seen: dict[str, int] = {}
    for f in folders:
        path = Path(f)
        name = path.resolve().name or str(path)
        seen[name] = seen.get(name, 0) + 1
        out.append(Submission(name if seen[name] == 1 else f"{name}-{seen[name]}", path))
    return out


def _stop(proc: subprocess.Popen) -> None:
    """End a worker past its limit: SIGTERM first (it shuts its kernel and its replay's child down), then SIGKILL."""
    for sig, wait_s in ((signal.SIGTERM, 15.0), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait_s)
            break
        except subprocess.TimeoutExpired:
            continue
    proc.wait()


def _run_worker(lab: Lab, sub: Submission, quick: bool, timeout_s: float, keydir: Path, work: Path,
                feedback: Path) -> dict[str, Any]:
    """One submission in a worker process of its own, killed (its process group) past the limit."""
    result_path = work / f"{sub.student}.json"
    html = feedback / f"{sub.student}.html"
    cmd = [sys.executable, "-m", "workbench.labs.grade", str(lab.number), str(sub.folder), str(keydir),
           str(result_path), str(html), repr(float(timeout_s))] + (["--quick"] if quick else [])
    from workbench.labs.replay import workbench_env

    t0 = time.perf_counter()
    with (work / f"{sub.student}.log").open("wb") as log:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=workbench_env(),
                                start_new_session=True)
        try:
            proc.wait(timeout=timeout_s + GRACE_S)
        except subprocess.TimeoutExpired:
            _stop(proc)
            return {"rows": [], "problem": f"the submission ran past the {timeout_s:g} s limit (--timeout) and was "
                    "stopped", "status": "timeout", "wall_s": time.perf_counter() - t0, "flags": [], "written": []}
    if proc.returncode == 0 and result_path.is_file():
        return json.loads(result_path.read_text())
    tail = (work / f"{sub.student}.log").read_text(errors="replace").strip().splitlines()
    return {"rows": [], "status": "crashed", "flags": [], "written": [], "wall_s": time.perf_counter() - t0,
            "problem": f"the grader's worker ended with exit code {proc.returncode}"
                       + (f": {tail[-1][:200]}" if tail else "")}


def grade_batch(lab: Lab, folders: Sequence[str | os.PathLike[str]], out: Path, jobs: int = 2,
                timeout_s: float | None = None, quick: bool = False, instructor: Path | None = None,
                progress: Any = None) -> dict[str, Any]:
    """Grade ``folders`` into ``out`` (see the module docstring); returns what ``grades.json`` holds."""
    timeout_s = float(timeout_s if timeout_s is not None else lab.timeout_s)
    subs = submissions(folders)
    hashes = {s.student: file_hashes(s.folder) for s in subs}
    _, hidden_path = load_hidden(lab, instructor)
    key = make_key(lab, quick, instructor)
    ids = exercise_ids(lab, key)
    feedback = out / "feedback"
    feedback.mkdir(parents=True, exist_ok=True)
    mathjax = mathjax_folder()
    if mathjax is not None and not (feedback / "mathjax" / "MathJax.js").is_file():
        tmp = Path(tempfile.mkdtemp(prefix=".mathjax.", dir=str(feedback)))
        shutil.copytree(mathjax, tmp, dirs_exist_ok=True)
        shutil.rmtree(feedback / "mathjax", ignore_errors=True)
        os.replace(tmp, feedback / "mathjax")
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="workbench-grade-") as tmp_s:
        keydir, work = Path(tmp_s) / "key", Path(tmp_s) / "work"
        keydir.mkdir()
        work.mkdir()
        save_key(key, keydir)

        def one(sub: Submission) -> tuple[Submission, dict[str, Any]]:
            r = _run_worker(lab, sub, quick, timeout_s, keydir, work, feedback)
            if progress is not None:
                progress(sub.student, r)
            return sub, r

        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            for sub, r in pool.map(one, subs):
                results[sub.student] = r
    students = []
    for sub in subs:
        r = results[sub.student]
        if not r.get("rows"):
            r["rows"] = _rows(ids, r.get("status", "crashed"), r.get("problem") or "")
        points(r)
        html = feedback / f"{sub.student}.html"
        if not html.is_file():  # missing, crashed or stopped before its page: a page that says so
            write_feedback(html, lab, sub.student, r, None)
        students.append({"student": sub.student, "folder": str(sub.folder.resolve()), "files": hashes[sub.student],
                         "feedback": str(html.relative_to(out)), **r})
    import workbench

    record = {"lab": lab.number, "title": lab.title, "quick": quick, "timeout_s": timeout_s,
              "workbench_version": workbench.__version__, "git_commit": git_commit(),
              "checker_version": CHECKER_VERSION, "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
              "hidden_tests": None if hidden_path is None else {
                  "file": str(hidden_path), "sha256": hashlib.sha256(hidden_path.read_bytes()).hexdigest()},
              "mathjax": "bundled" if mathjax is not None else "not installed: the maths is shown as TeX",
              "students": students}
    atomic_write_text(out / "grades.json", json.dumps(record, indent=1, default=float))
    atomic_write_text(out / "grades.csv", grades_csv(students))
    atomic_write_text(out / "digest.md", digest(lab, students))
    return record


def _number(v: Any) -> str:
    return "" if v is None else f"{float(v):.4g}"


def grades_csv(students: list[dict[str, Any]]) -> str:
    """``grades.csv``: one row per student and exercise (:data:`CSV_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for s in students:
        codes = " ".join(sorted({f["code"] for f in s.get("flags", [])}))
        for r in s["rows"]:
            w.writerow([s["student"], r["exercise"], r["status"], _number(r.get("value")), _number(r.get("bar")),
                        r.get("points", 0), codes, " ".join(str(r.get("detail", "")).split())[:600]])
    return buf.getvalue()


def digest(lab: Lab, students: list[dict[str, Any]]) -> str:
    """``digest.md``: each written question, then every student's answer (OPEN: the handout's text left)."""
    from workbench.labs.integrity import MISSING, questions

    out = [f"# Lab {lab.number}, {lab.title}: the written answers", "",
           "One section per question, one entry per student, to mark by hand. OPEN: the student left the "
           "handout's text; MISSING: the cell is not in the notebook.", ""]
    for i, q in enumerate(questions(lab)):
        out += [f"## {q['exercise']} ({q['prompt']}): {q['text']}", ""]
        for s in students:
            written = s.get("written") or []
            answer = written[i]["answer"] if i < len(written) else MISSING
            out.append(f"### {s['student']}")
            out.append("")
            if answer is None:
                out.append("**OPEN**")
            elif answer == MISSING:
                out.append("**MISSING**" + (f" ({s['problem']})" if s.get("problem") and not written else ""))
            else:
                out.append(str(answer))
            out.append("")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """The worker: ``LAB FOLDER KEYDIR RESULT_JSON HTML TIMEOUT_S [--quick]``; writes the result as JSON."""
    from workbench.labs import registry

    def stop(signum: int, frame: Any) -> None:  # the batch's SIGTERM: unwind, so the kernel and the child are shut
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    args = list(sys.argv[1:] if argv is None else argv)
    quick = "--quick" in args
    args = [a for a in args if a != "--quick"]
    lab = registry.get(int(args[0]))
    result = grade_one(lab, Path(args[1]), quick, float(args[5]), load_key(Path(args[2])), Path(args[4]))
    atomic_write_text(Path(args[3]), json.dumps(result, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
