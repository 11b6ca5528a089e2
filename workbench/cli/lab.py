"""``workbench lab list|start|check``: the teaching labs (``labs/``, :mod:`workbench.labs`)."""

from __future__ import annotations

import argparse

from workbench.cli.common import finite_float, int_range, path_arg


def _lab_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a lab number (see `workbench lab list`)") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lab", help="teaching labs: list them, start one in a folder, check a student's notebook",
                       description="Four teaching labs, each a Jupyter notebook (generated from the plain-text "
                       "source under labs/) with exercises a student fills in: 1 the plant, 2 the hierarchy, "
                       "3 your own swing-up reference, 4 learning against optimisation.")
    actions = p.add_subparsers(dest="lab_command", metavar="ACTION", parser_class=type(p))
    actions.required = True
    actions.add_parser("list", help="the labs, one line each", description="The labs, one line each.")
    s = actions.add_parser("start", help="copy lab N's notebook and starter files into DIR",
                           description="Write lab N's notebook (.ipynb generated from labs/N_*/starter.py) and its "
                           "starter files into DIR (made if missing). Refuses, writing nothing, when any of them "
                           "exists there: a student's work is never overwritten.")
    s.add_argument("number", type=_lab_number, metavar="N", help="the lab (workbench lab list)")
    s.add_argument("folder", type=path_arg("folder"), metavar="DIR", help="the student's folder")
    s.add_argument("--solution", action="store_true",
                   help="teachers: the solved notebook and files instead of the starter (from the instructor "
                   "folder: instructor/ at the repository root, --instructor or $WORKBENCH_INSTRUCTOR)")
    s.add_argument("--instructor", type=path_arg("folder"), metavar="PATH",
                   help="with --solution: the instructor folder holding labs/N_*/solution.py (default: "
                   "$WORKBENCH_INSTRUCTOR, else instructor/ at the repository root)")
    c = actions.add_parser("check", help="run DIR's notebook of lab N headless and check each exercise",
                           description="Run the lab's notebook in DIR headless (a fresh kernel, DIR the working "
                           "folder; the notebook file is not changed) and report per exercise what passes and what "
                           "does not, with the measured value and the bar. Exit code 0 when all pass, 1 otherwise "
                           "(or when a cell raises: its number and error on one line), 2 on bad input.")
    c.add_argument("number", type=_lab_number, metavar="N", help="the lab (workbench lab list)")
    c.add_argument("folder", type=path_arg("folder"), metavar="DIR", help="the folder `lab start` wrote")
    c.add_argument("--quick", action="store_true",
                   help="run with QUICK = True (short horizons, few training steps; what the tests run)")
    c.add_argument("--timeout", type=finite_float(1, 3600, "s"), metavar="S",
                   help="time limit of one cell [s], and of each episode of the check's replay of the "
                   "student's code (default: the lab's, 300 s)")
    c.add_argument("--json", type=path_arg("file path"), metavar="FILE", help="also write the results as JSON here")
    g = actions.add_parser("grade", help="teachers: grade a class's folders of lab N in parallel into OUT",
                           description="Grade each DIR (one student's folder) of lab N: its notebook run headless "
                           "with the grade's own settings, the student's code replayed in a process of its own, the "
                           "hidden tests from the instructor folder, the notebook's cells compared with the handout's, "
                           "copies of the solution or of shipped references flagged. Writes OUT/grades.csv, "
                           "OUT/grades.json, OUT/digest.md (the written answers) and OUT/feedback/STUDENT.html. A "
                           "submission that crashes, times out or is missing gets its rows; the batch goes on.")
    g.add_argument("number", type=_lab_number, metavar="N", help="the lab (workbench lab list)")
    g.add_argument("folders", type=path_arg("folder"), metavar="DIR", nargs="+", help="the students' folders")
    g.add_argument("--out", type=path_arg("folder"), metavar="OUT", required=True, help="where the grades go")
    g.add_argument("--jobs", type=int_range(1, 64, "submissions at a time"), default=2, metavar="J",
                   help="submissions graded at a time (default 2)")
    g.add_argument("--timeout", type=finite_float(1, 3600, "s"), metavar="S",
                   help="time limit of one submission [s] (each of its cells and replays too; default: the lab's, "
                   "300 s); past it the submission's row says timeout")
    g.add_argument("--quick", action="store_true", help="grade in quick mode (QUICK = True, fewer angles)")
    g.add_argument("--instructor", type=path_arg("folder"), metavar="PATH",
                   help="the instructor folder with the hidden tests and the solution (default: "
                   "$WORKBENCH_INSTRUCTOR, else instructor/ at the repository root)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from workbench.errors import UsageError
    from workbench.labs import registry

    if args.lab_command in ("start", "check", "grade"):
        import importlib.util

        missing = [m for m in ("jupytext", "nbformat", "nbclient", "ipykernel") if importlib.util.find_spec(m) is None]
        if missing:
            raise UsageError(f"workbench lab {args.lab_command} needs {', '.join(missing)}: "
                             "pip install -e '.[labs]' (the labs extra)")

    if args.lab_command == "list":
        for lab in registry.LABS.values():
            print(lab.line())
        return 0
    lab = registry.get(args.number)
    if args.lab_command == "start":
        from workbench.labs.notebook import start

        if args.instructor is not None and not args.solution:
            raise UsageError(f"--instructor {args.instructor}: only with --solution (a starter needs no "
                             "instructor folder)")
        written = start(lab, args.folder, solution=args.solution, instructor=args.instructor)
        what = "solution" if args.solution else "starter"
        print(f"lab {lab.number} ({lab.title}, {what}) in {args.folder}: {', '.join(p.name for p in written)}")
        print(f"open it with `jupyter lab {written[0]}`; check it with `workbench lab check {lab.number} "
              f"{args.folder}`")
        return 0
    if args.lab_command == "grade":
        return _grade(lab, args)
    from workbench.io import atomic_write_json, check_output_file
    from workbench.labs.checker import check

    check_output_file(args.json, "--json")
    report = check(lab, args.folder, quick=args.quick, timeout_s=args.timeout)
    print("\n".join(report.lines()))
    if args.json:
        atomic_write_json(args.json, report.to_dict())
    return report.exit_code


def _grade(lab, args: argparse.Namespace) -> int:  # noqa: ANN001 - a Lab (imported lazily)
    """``lab grade``: the batch, one line per submission as it ends, then where the outputs are."""
    from workbench.errors import UsageError
    from workbench.labs.grade import grade_batch
    from workbench.labs.types import instructor_dir

    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {str(args.out)!r} is a file: expected a folder for the grades")
    try:
        instructor = instructor_dir(args.instructor)
    except UsageError:
        if args.instructor is not None:
            raise
        instructor = None
        print("no instructor folder: graded without the hidden tests and without comparing with the solution")

    def said(student: str, result: dict) -> None:
        rows = result.get("rows") or []
        what = ", ".join(f"{r['exercise']} {r['status']}" for r in rows) or result.get("status", "")
        flags = " ".join(sorted({f["code"] for f in result.get("flags", [])}))
        print(f"{student}: {what}" + (f"; flags: {flags}" if flags else "")
              + (f"; {result['problem']}" if result.get("problem") else ""), flush=True)

    record = grade_batch(lab, args.folders, args.out, jobs=args.jobs, timeout_s=args.timeout, quick=args.quick,
                         instructor=instructor, progress=said)
    print(f"{len(record['students'])} submissions of lab {lab.number} graded into {args.out}: grades.csv, "
          "grades.json, digest.md, feedback/")
    return 0
