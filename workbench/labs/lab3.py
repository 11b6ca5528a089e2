"""Lab 3, your own swing-up reference: ranked against the shipped ones, the optimum as the bar.

The checker replays the student's reference (the file beside the notebook) and the reference
that declares itself the optimum (``trajopt``, by its registered name) on the same scenarios,
and compares: the peak over the optimum's must reach :data:`BAR_GAP`, and the gaps the
notebook reports (from ``workbench compare``'s ``metrics.json``) must be the replay's.
"""

from __future__ import annotations

from pathlib import Path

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
    """Peak |q2| of one 15 s episode of ``spec`` from ``q2_0`` and its status (the comparison's scenario)."""
    from workbench import references as refmod
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    tr = Episode(Scenario(q2_0=q2_0)).run(refmod.make(spec), refmod.reference_name(spec))
    status = tr.status if not tr.reason else f"{tr.status}: {tr.reason}"
    return float(abs(tr.q[:, 1]).max()) if len(tr.t) else float("nan"), status


def _replay(ctx: Context) -> dict[float, dict[str, float | str]]:
    spec = reference_spec(ctx)

    def measure() -> dict[float, dict[str, float | str]]:
        out: dict[float, dict[str, float | str]] = {}
        for a in angles(ctx):
            mine, status = peak(spec, a)
            best, _ = ctx.memo(("optimum", a), lambda a=a: peak(OPTIMUM, a))
            out[a] = {"peak": mine, "optimum": best, "gap": mine / best, "status": status}
        return out

    return ctx.memo(("replay", spec), measure)


def _reported(ctx: Context) -> dict[float, float]:
    value = ctx.value("my_gaps")
    if not isinstance(value, dict):
        raise Wrong(f"my_gaps = {value!r}: expected {{q2_0: gap}} from the comparison's metrics.json")
    try:
        return {float(k): float(v) for k, v in value.items()}
    except (TypeError, ValueError):
        raise Wrong(f"my_gaps = {value!r}: expected numbers {{q2_0: gap}}") from None


def check_gap(ctx: Context) -> Outcome:
    """The replay's gap from every angle against the bar, and the notebook's report (compare's) against the replay."""
    ctx.need("REFERENCE", "my_gaps")
    reported = _reported(ctx)
    rows = _replay(ctx)
    parts, ok = [], True
    for a, r in rows.items():
        mine = next((v for k, v in reported.items() if abs(k - a) < 1e-9), None)
        agrees = mine is not None and abs(mine / r["gap"] - 1.0) <= BAR_REPORT
        ok = ok and r["gap"] >= BAR_GAP and r["status"] == "ok" and agrees
        note = "" if r["status"] == "ok" else f", {r['status']}"
        said = ("not reported by your notebook" if mine is None else
                f"compare's gap {mine:.3f}" + ("" if agrees else f" is not the replay's (bar {100 * BAR_REPORT:g} %)"))
        parts.append(f"from {a:+g} rad your reference reaches {r['peak']:.3f} rad, {100 * r['gap']:.0f} % of the "
                     f"optimum's {r['optimum']:.3f}{note} ({said})")
    return Outcome.judge(ok, "; ".join(parts) + f"; the bar is {100 * BAR_GAP:.0f} %")


def solution_reference() -> Path:
    """The solved reference (tests and teachers)."""
    return LAB.solution_files / "my_reference.py"


LAB = Lab(
    number=3, slug="3_reference", title="Your own swing-up reference",
    summary="write reset(scenario) and __call__(t, q, qdot); workbench compare ranks it, the optimum as the bar",
    settings=("QUICK", "ANGLES", "REFERENCE"),
    exercises=(
        Exercise("3.1", "your reference against the optimum", ("REFERENCE", "my_gaps"), check_gap),
    ),
)
