"""Lab 4, learning against optimisation: a short SAC run beside the optimum, and robustness to model mismatch.

The checker replays the policy the notebook trained (the file it names:
``runs/lab4/policy/policy.zip``, in quick mode ``runs/lab4-quick/...``; the file is loaded in a
child process only, the plant simulated in the checker's: :mod:`workbench.labs.replay`),
the shipped policy and the optimum on the nominal plant, and the study's references on the
perturbed plants (the platform's mass scaled in a copy of the MJCF, the controller and the
references keeping the nominal model: :func:`workbench.labs.tools.mismatch_episode`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from workbench.labs.types import Context, Exercise, Lab, Outcome, Wrong

#: the study's references (registered names) and the initial angle of every run here
STUDY_REFERENCES = ("energy", "trajopt", "sac")
Q2_0 = 0.1
#: the student's numbers within this (relative) of the checker's replay
BAR = 0.01


def _peak(spec: str, model: str | None = None, **options: object) -> float:
    from workbench import references as refmod
    from workbench.labs.tools import mismatch_episode
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    sc = Scenario(q2_0=Q2_0)
    ep = Episode(sc) if model is None else mismatch_episode(model, sc)
    tr = ep.run(refmod.make(spec, **options), refmod.reference_name(spec))
    if tr.status != "ok":
        raise Wrong(f"{spec} ended {tr.status} ({tr.reason}) in the checker's replay")
    return float(abs(tr.q[:, 1]).max())


def _students_policy_peak(ctx: Context, path: Path) -> float:
    """Peak |q2| of the student's policy on the nominal plant: the policy file is loaded (unpickled) in a child.

    The plant runs here; the child, in the student's folder, holds the ``sac`` reference built on
    the student's ``policy.zip`` and answers each call as plain numbers
    (:func:`workbench.labs.replay.replay_scenarios`): the student's file is never loaded in the
    checker's process.
    """
    from workbench.labs.replay import replay_scenarios
    from workbench.scenario import Scenario

    row = replay_scenarios("sac", [Scenario(q2_0=Q2_0)], ctx.folder, ctx.timeout_s, options={"policy": str(path)})[0]
    if row["status"] != "ok" or row["peak"] is None:
        raise Wrong(f"sac with {path.name} ended {row['status']} in the checker's replay")
    return float(row["peak"])


def _optimum(ctx: Context) -> float:
    return ctx.memo("optimum", lambda: _peak("trajopt"))


def policy_file(ctx: Context) -> Path:
    value = ctx.value("POLICY_FILE")
    if not isinstance(value, str):
        raise Wrong(f"POLICY_FILE = {value!r}: expected the path of the policy.zip the run wrote")
    path = (ctx.folder / value).resolve()
    if not path.is_file():
        raise Wrong(f"POLICY_FILE = {value!r}: {path} does not exist (did the training write a policy set?)")
    return path


def scales(ctx: Context) -> list[float]:
    value = ctx.value("MASS_SCALES")
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(s, (int, float)) and not isinstance(s, bool) and 0.25 <= s <= 4 for s in value)):
        raise Wrong(f"MASS_SCALES = {value!r}: expected a list of scales in [0.25, 4]")
    if not any(abs(s - 1.0) < 1e-12 for s in value):
        raise Wrong(f"MASS_SCALES = {value!r}: include 1.0, the nominal plant (robustness is relative to it)")
    return [float(s) for s in value]


def study(ctx: Context) -> dict[str, dict[float, float]]:
    """The checker's study: peak |q2| of each reference at each platform-mass scale."""
    from workbench.labs.tools import perturbed_model

    sc = scales(ctx)

    def measure() -> dict[str, dict[float, float]]:
        out: dict[str, dict[float, float]] = {name: {} for name in STUDY_REFERENCES}
        with tempfile.TemporaryDirectory(prefix="lab4-") as tmp:
            for s in sc:
                model = str(perturbed_model(Path(tmp) / f"sam_platform_x{s:g}.xml", platform_mass_scale=s))
                for name in STUDY_REFERENCES:
                    out[name][s] = _peak(name, model)
        return out

    return ctx.memo(("study", tuple(sc)), measure)


def robustness(table: dict[float, float]) -> float:
    """The worst peak over the scales relative to the nominal one."""
    nominal = next(v for s, v in table.items() if abs(s - 1.0) < 1e-12)
    return min(table.values()) / nominal


# --------------------------------------------------------------------------- the checks
def check_training(ctx: Context) -> Outcome:
    ctx.need("POLICY_FILE", "gap_short", "gap_shipped")
    short, shipped = ctx.number("gap_short"), ctx.number("gap_shipped")
    path = policy_file(ctx)
    best = _optimum(ctx)
    ref_short = ctx.memo(("sac", str(path)), lambda: _students_policy_peak(ctx, path)) / best
    ref_shipped = ctx.memo("sac-shipped", lambda: _peak("sac")) / best
    ok = abs(short / ref_short - 1.0) <= BAR and abs(shipped / ref_shipped - 1.0) <= BAR
    return Outcome.judge(ok, f"your short run's gap {short:.3f}, the shipped policy's {shipped:.3f}; the checker's "
                         f"replays {ref_short:.3f} and {ref_shipped:.3f} against the optimum's {best:.3f} rad "
                         f"(bar: within {100 * BAR:g} %)")


def check_study(ctx: Context) -> Outcome:
    ctx.need("MASS_SCALES", "study", "most_robust", "least_robust")
    value = ctx.value("study")
    names = tuple(STUDY_REFERENCES)
    most, least = ctx.choice("most_robust", names), ctx.choice("least_robust", names)
    if not isinstance(value, dict) or set(value) != set(names):
        raise Wrong(f"study: expected {{reference: {{scale: peak}}}} for {', '.join(names)}")
    ref = study(ctx)
    worst = 0.0
    for name in names:
        row = value[name]
        if not isinstance(row, dict):
            raise Wrong(f"study[{name!r}] = {row!r}: expected {{scale: peak}}")
        got = {float(k): float(v) for k, v in row.items()}
        for s, peak in ref[name].items():
            mine = next((v for k, v in got.items() if abs(k - s) < 1e-9), None)
            if mine is None:
                raise Wrong(f"study[{name!r}] has no entry for the scale {s:g}")
            worst = max(worst, abs(mine / peak - 1.0))
    rob = {name: robustness(ref[name]) for name in names}
    truth_most, truth_least = max(rob, key=rob.__getitem__), min(rob, key=rob.__getitem__)
    ok = worst <= BAR and most == truth_most and least == truth_least
    shown = ", ".join(f"{n} {rob[n]:.3f}" for n in names)
    return Outcome.judge(ok, f"your table is within {100 * worst:.2g} % of the checker's (bar {100 * BAR:g} %); you "
                         f"name {most} the most robust and {least} the least; the checker's worst peak over "
                         f"nominal: {shown} (over platform-mass scales {', '.join(f'{s:g}' for s in scales(ctx))})")


def grade_settings(quick: bool) -> dict[str, Any]:
    """What ``lab grade`` fixes whatever the notebook says: the handout's scales and the run's own policy file."""
    run = "runs/lab4-quick" if quick else "runs/lab4"
    return {"MASS_SCALES": [1.0, 2.0] if quick else [0.5, 1.0, 1.5, 2.0], "POLICY_FILE": f"{run}/policy/policy.zip"}


def grade(ctx: Context, key: dict[str, Any], answers: dict[str, Any]) -> dict[str, Any]:
    """``lab grade``'s flags: settings the notebook changed; a policy file that is the shipped one, byte for byte."""
    import hashlib

    from workbench.labs.integrity import Flag
    from workbench.paths import SAC_DIR

    DEFAULT_POLICY = SAC_DIR / "policy.zip"  # the shipped policy (baselines.sac.reference's default)

    flags = [Flag("settings-changed", f"the notebook sets {n} = {answers[n]!r}; the grade uses {v!r}")
             for n, v in grade_settings(ctx.quick).items() if n in answers and answers[n] != v]
    mine = ctx.folder / grade_settings(ctx.quick)["POLICY_FILE"]
    if mine.is_file() and DEFAULT_POLICY.is_file() and (
            hashlib.sha256(mine.read_bytes()).digest() == hashlib.sha256(DEFAULT_POLICY.read_bytes()).digest()):
        flags.append(Flag("copy-shipped", f"{mine.name} is the shipped policy ({DEFAULT_POLICY.name}), byte for byte"))
    return {"flags": flags}


LAB = Lab(
    number=4, slug="4_learning", title="Learning against optimisation",
    summary="a short SAC run against the optimum; each reference under model mismatch (the platform's mass)",
    settings=("QUICK", "MASS_SCALES", "POLICY_FILE"),
    outputs=("runs/lab4",),
    exercises=(
        Exercise("4.1", "a short SAC run against the optimum", ("POLICY_FILE", "gap_short", "gap_shipped"),
                 check_training),
        Exercise("4.2", "robustness under model mismatch", ("MASS_SCALES", "study", "most_robust", "least_robust"),
                 check_study),
    ),
)
