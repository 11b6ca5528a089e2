"""Lab 3, your own swing-up reference: ranked against the shipped ones, the optimum as the bar.

The checker replays the student's reference (the file beside the notebook; in the student's
folder, in a process of its own, under the cells' time limit: :mod:`workbench.labs.replay`) and
the reference that declares itself the optimum (``trajopt``, by its registered name) on the same
scenarios, and compares: the peak over the optimum's must reach :data:`BAR_GAP`, and the gaps the
notebook reports (from ``workbench compare``'s ``metrics.json``: ``compare/``, in quick mode
``compare-quick/``) must be the replay's.  A replay that does not finish fails with its reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from workbench.labs.types import Context, Exercise, Lab, Outcome, Wrong

#: the bar: peak |q2| at least this fraction of the optimum's, from every initial angle
BAR_GAP = 0.5
#: the notebook's reported gaps within this (relative) of the checker's replay
BAR_REPORT = 0.01
#: initial angles with a shipped trajopt solution (15 s, passive, paper limits)
CACHED_ANGLES = (0.1, 0.0, -0.05)
OPTIMUM = "trajopt"


def angles(ctx: Context) -> list[float]:
    value = ctx.answers.get("ANGLES") or [CACHED_ANGLES[0]]
    if not isinstance(value, (list, tuple)) or not value:
        raise Wrong(f"ANGLES = {value!r}: expected a list of initial angles")
    out = []
    for a in value:
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not any(abs(a - c) < 1e-12 for c in CACHED_ANGLES):
            raise Wrong(f"ANGLES = {value!r}: each one of {', '.join(map(str, CACHED_ANGLES))} rad "
                        "(the angles with a shipped optimum)")
        out.append(float(a))
    return out


def reference_spec(ctx: Context) -> str:
    """The student's reference as ``ABSOLUTE/file.py:Class`` (the notebook's ``REFERENCE``)."""
    value = ctx.value("REFERENCE")
    if not isinstance(value, str) or ":" not in value or not value.rpartition(":")[0].endswith(".py"):
        raise Wrong(f"REFERENCE = {value!r}: expected 'file.py:Class'")
    path, _, cls = value.rpartition(":")
    full = (ctx.folder / path).resolve()
    if not full.is_file():
        raise Wrong(f"REFERENCE = {value!r}: {full} does not exist")
    return f"{full}:{cls}"


def peak(spec: str, q2_0: float) -> tuple[float, str]:
    """Peak |q2| of one 15 s episode of ``spec`` from ``q2_0`` and its status, in this process (the optimum's replay).

    ``nan`` where the episode recorded no step (the status says why).  The student's reference is
    replayed with :func:`workbench.labs.replay.replay` instead: in the student's folder, under the
    cells' time limit.
    """
    from workbench.labs.replay import peak as one

    row = one(spec, q2_0)
    return (float("nan") if row["peak"] is None else float(row["peak"])), str(row["status"])


def _mine(ctx: Context, spec: str) -> dict[float, dict[str, Any]]:
    """The checker's replay of the student's reference from each angle, in the student's folder, under the limit."""
    from workbench.labs.replay import replay

    sel = angles(ctx)
    return ctx.memo(("mine", spec, tuple(sel)), lambda: replay(spec, sel, ctx.folder, ctx.timeout_s))


def _optimum(ctx: Context, a: float) -> float:
    best, status = ctx.memo(("optimum", a), lambda: peak(OPTIMUM, a))
    if status != "ok" or not best > 0:
        raise RuntimeError(f"the optimum ({OPTIMUM}) from {a:+g} rad: {status}")
    return best


def _reported(ctx: Context) -> dict[float, float | None]:
    """The notebook's ``my_gaps`` (compare's): ``{q2_0: gap}``, ``None`` where compare had none (its episode failed)."""
    value = ctx.value("my_gaps")
    if not isinstance(value, dict):
        raise Wrong(f"my_gaps = {value!r}: expected {{q2_0: gap}} from the comparison's metrics.json")
    try:
        return {float(k): None if v is None else float(v) for k, v in value.items()}
    except (TypeError, ValueError):
        raise Wrong(f"my_gaps = {value!r}: expected numbers {{q2_0: gap}}") from None


def check_gap(ctx: Context) -> Outcome:
    """The replay's gap from every angle against the bar, and the notebook's report (compare's) against the replay.

    A replay that did not finish (the reference raised, or ran past the time limit) fails the
    exercise with its reason: the student's error, file and line.
    """
    ctx.need("REFERENCE")
    spec = reference_spec(ctx)
    mine = _mine(ctx, spec)
    bar = f"the bar is {100 * BAR_GAP:.0f} %"
    broken = {a: r for a, r in mine.items() if r["status"] != "ok"}
    if broken:
        parts = [f"from {a:+g} rad the checker's replay of your reference: {r['status']}"
                 + ("" if r["peak"] is None else f" (peak |q2| {r['peak']:.3f} rad before it ended)")
                 for a, r in broken.items()]
        return Outcome("fail", "; ".join(parts) + f"; {bar}")
    ctx.need("my_gaps")
    reported = _reported(ctx)
    parts, ok, worst = [], True, float("inf")
    for a, r in mine.items():
        best = _optimum(ctx, a)
        gap = float(r["peak"]) / best
        said_gap = next((v for k, v in reported.items() if abs(k - a) < 1e-9), None)
        agrees = said_gap is not None and abs(said_gap / gap - 1.0) <= BAR_REPORT
        ok = ok and gap >= BAR_GAP and agrees
        worst = min(worst, gap)
        said = ("not reported by your notebook" if said_gap is None else f"compare's gap {said_gap:.3f}"
                + ("" if agrees else f" is not the replay's (bar {100 * BAR_REPORT:g} %)"))
        parts.append(f"from {a:+g} rad your reference reaches {float(r['peak']):.3f} rad, {100 * gap:.0f} % of the "
                     f"optimum's {best:.3f} ({said})")
    return Outcome.judge(ok, "; ".join(parts) + f"; {bar}", value=worst, bar=BAR_GAP)


# --------------------------------------------------------------------------- grade mode (workbench lab grade)
#: what the grade replays, whatever the notebook's REFERENCE says: the file beside it
GRADE_REFERENCE = "my_reference.py:MyReference"
#: the shipped references a submission's behaviour is compared with (mpc is slow: left out)
SHIPPED_LOOKALIKES = ("energy", "trajopt")


def grade_angles(quick: bool) -> list[float]:
    """The grade's initial angles: all of :data:`CACHED_ANGLES` (quick: the first, as the notebook's quick mode)."""
    return [CACHED_ANGLES[0]] if quick else list(CACHED_ANGLES)


def grade_settings(quick: bool) -> dict[str, Any]:
    """The settings the grade fixes (the student's ``ANGLES`` and ``REFERENCE`` are not read)."""
    return {"ANGLES": grade_angles(quick), "REFERENCE": GRADE_REFERENCE}


def _label(scenario: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:+g}" if k == "q2_0" else f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in scenario.items())


def grade_key(quick: bool, hidden: dict[str, Any] | None, instructor: Path | None) -> dict[str, Any]:
    """What every submission is graded against, computed once per batch by shipped (and the teacher's) code only.

    ``{"optimum": {angle: peak}, "hidden": [test + "bar_peak"], "traces": {name: {label: q2}},
    "sources": {label: source}}``: the optimum's peak from each grade angle, each hidden test's
    bar (``bar`` times the peak of the reference ``relative_to`` on its scenario), the swing's
    trace of each shipped lookalike and of the solution on each grade angle, and the sources a
    submission may not copy.
    """
    import inspect

    from workbench.labs.replay import replay_scenarios
    from workbench.references.registry import instantiate, resolve
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    def shipped(name: str, scenario: Scenario) -> Any:
        return Episode(scenario).run(instantiate(name, resolve(name)), name)

    key: dict[str, Any] = {"optimum": {}, "hidden": [], "traces": {}, "sources": {}}
    for a in grade_angles(quick):
        label = _label({"q2_0": a})
        for name in SHIPPED_LOOKALIKES:
            tr = shipped(name, Scenario(q2_0=a))
            key["traces"].setdefault(name, {})[label] = tr.q[:, 1].copy()
            if name == OPTIMUM:
                if tr.status != "ok" or not len(tr.t):
                    raise RuntimeError(f"the optimum ({OPTIMUM}) from {a:+g} rad: {tr.status} {tr.reason}")
                key["optimum"][a] = float(abs(tr.q[:, 1]).max())
    for test in (hidden or {}).get("tests", []):
        if quick and not test.get("quick", False):
            continue
        scenario = Scenario.from_dict(test["scenario"])
        relative_to = str(hidden.get("relative_to", "energy")) if hidden else "energy"
        tr = shipped(relative_to, scenario)
        bar = float(test.get("bar", hidden.get("bar", BAR_GAP) if hidden else BAR_GAP))
        key["hidden"].append({**test, "relative_to": relative_to, "bar": bar,
                              "bar_peak": bar * float(abs(tr.q[:, 1]).max())})
    for name in (*SHIPPED_LOOKALIKES, "sac"):
        try:
            key["sources"][f"the shipped {name} ({Path(inspect.getsourcefile(resolve(name)) or '').name})"] = \
                Path(inspect.getsourcefile(resolve(name)) or "").read_text()
        except Exception:  # a reference not installed here (or without a source file) is not compared
            continue
    solution = (instructor / "labs" / LAB.slug / "solution_files" / "my_reference.py") if instructor else None
    if solution is not None and solution.is_file():
        key["sources"]["the solution (instructor/.../my_reference.py)"] = solution.read_text()
        rows = replay_scenarios(f"{solution}:MyReference", [Scenario(q2_0=a) for a in grade_angles(quick)],
                                solution.parent, 600.0, keep_q2=True)
        key["traces"]["the solution"] = {_label({"q2_0": a}): r.get("q2") for a, r in
                                         zip(grade_angles(quick), rows, strict=True)}
    return key


def grade(ctx: Context, key: dict[str, Any], answers: dict[str, Any]) -> dict[str, Any]:
    """The grade's own measurements of one submission, before its checks run (they read them from ``ctx``'s memo).

    One child replays the student's ``my_reference.py`` on the grade angles and the hidden
    scenarios (the plant simulated here); returns ``{"hidden": [(id, title, Outcome)], "flags":
    [Flag], "crashed": bool, "timeout": bool}``.  ``answers``: the notebook's own (its
    ``REFERENCE`` and ``ANGLES`` are only compared with the handout's, never used).
    """
    from workbench.labs.cheats import behaviour_flags, import_flags, similar_flags
    from workbench.labs.integrity import Flag
    from workbench.labs.replay import replay_scenarios
    from workbench.scenario import Scenario

    flags: list[Flag] = []
    for name, value in grade_settings(ctx.quick).items():
        if name in answers and answers[name] != value:
            flags.append(Flag("settings-changed", f"the notebook sets {name} = {answers[name]!r}; the grade uses "
                              f"{value!r}"))
    path = ctx.folder / GRADE_REFERENCE.partition(":")[0]
    spec = f"{path}:{GRADE_REFERENCE.partition(':')[2]}"
    sel = grade_angles(ctx.quick)
    hidden_tests = list(key.get("hidden", []))
    if not path.is_file():
        return {"hidden": [(t["id"], t.get("title", ""), Outcome("fail", f"{path.name} is not in the folder"))
                           for t in hidden_tests], "flags": flags, "crashed": False, "timeout": False}
    source = path.read_text(errors="replace")
    flags += import_flags(source, path.name)
    solution = {k: v for k, v in key["sources"].items() if k.startswith("the solution")}
    flags += similar_flags(source, solution, "copy-solution")
    flags += similar_flags(source, {k: v for k, v in key["sources"].items() if k not in solution}, "copy-shipped")
    scenarios = [Scenario(q2_0=a) for a in sel] + [Scenario.from_dict(t["scenario"]) for t in hidden_tests]
    rows = replay_scenarios(spec, scenarios, ctx.folder, ctx.timeout_s, keep_q2=True)
    visible, hidden_rows = rows[:len(sel)], rows[len(sel):]
    ctx.cache[("mine", spec, tuple(sel))] = {a: {"peak": r["peak"], "status": r["status"]}
                                             for a, r in zip(sel, visible, strict=True)}
    for a in sel:
        ctx.cache[("optimum", a)] = (key["optimum"][a], "ok")
    mine = {_label({"q2_0": a}): r.get("q2") for a, r in zip(sel, visible, strict=True)}
    flags += behaviour_flags(mine, key["traces"])
    hidden: list[tuple[str, str, Outcome]] = []
    for t, r in zip(hidden_tests, hidden_rows, strict=True):
        where = _label(t["scenario"])
        if r["status"] != "ok" or r["peak"] is None:
            hidden.append((t["id"], t.get("title", ""), Outcome("fail", f"hidden test ({where}): {r['status']}")))
            continue
        ok = r["peak"] >= t["bar_peak"]
        hidden.append((t["id"], t.get("title", ""), Outcome.judge(
            ok, f"hidden test ({where}): your reference reaches {r['peak']:.3f} rad; the bar is {t['bar_peak']:.3f} "
                f"rad ({100 * t['bar']:.0f} % of {t['relative_to']}'s on the same scenario)",
            value=float(r["peak"]), bar=float(t["bar_peak"]))))
    statuses = [str(r["status"]) for r in rows]
    return {"hidden": hidden, "flags": flags, "timeout": any(s.startswith("timeout") for s in statuses),
            "crashed": any(s.startswith("failed") for s in statuses)}


def solution_reference() -> Path:
    """The solved reference (tests and teachers)."""
    return LAB.solution_files / "my_reference.py"


LAB = Lab(
    number=3, slug="3_reference", title="Your own swing-up reference",
    summary="write reset(scenario) and __call__(t, q, qdot); workbench compare ranks it, the optimum as the bar",
    settings=("QUICK", "ANGLES", "REFERENCE"),
    outputs=("compare",),
    exercises=(
        Exercise("3.1", "your reference against the optimum", ("REFERENCE", "my_gaps"), check_gap),
    ),
)
