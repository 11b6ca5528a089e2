"""Lab 4, learning against optimisation: a short SAC run beside the optimum, and robustness to model mismatch.

The checker replays, in its own process, the policy the notebook trained (the file it names),
the shipped policy and the optimum on the nominal plant, and the study's references on the
perturbed plants (the platform's mass scaled in a copy of the MJCF, the controller and the
references keeping the nominal model: :func:`workbench.labs.tools.mismatch_episode`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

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
    ref_short = ctx.memo(("sac", str(path)), lambda: _peak("sac", policy=str(path))) / best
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


LAB = Lab(
    number=4, slug="4_learning", title="Learning against optimisation",
    summary="a short SAC run against the optimum; each reference under model mismatch (the platform's mass)",
    settings=("QUICK", "MASS_SCALES", "POLICY_FILE"),
    exercises=(
        Exercise("4.1", "a short SAC run against the optimum", ("POLICY_FILE", "gap_short", "gap_shipped"),
                 check_training),
        Exercise("4.2", "robustness under model mismatch", ("MASS_SCALES", "study", "most_robust", "least_robust"),
                 check_study),
    ),
)
