"""What a robustness sweep produced: one row per episode, the success rule, the scores; ``sweep.json``.

A leaf (no plant, controller or simulator) below the sweep that makes these, the report
(:mod:`workbench.report.robustness`) that draws them and the comparison (its robustness column,
:data:`COMPATIBLE_KEYS`) that reads ``sweep.json``.

**Success** (:func:`judge`): an episode succeeds when it finished ``ok`` (nothing diverged or
turned singular, the reference did not fail), its peak ``|q2|`` reached ``fraction`` (default
:data:`DEFAULT_SUCCESS_FRACTION`) of the *same reference's* nominal peak from the same initial
angle, and task 1 stayed within its goals (:data:`~workbench.sim.env_config.TASK1_GOALS`:
y_e max 0.5 mm, orientation max 2 mrad, yaw max 2 mrad).

**Score** (RealAIGym style, :func:`scores`): per family and level the success ratio is the mean
success over seeds; a family's score is the mean of its levels' ratios; a reference's
robustness score is the mean of its family scores (each family weighs the same).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

#: the fraction of the nominal peak |q2| an episode must reach to succeed
DEFAULT_SUCCESS_FRACTION = 0.8
#: ``format`` of sweep.json
SWEEP_FORMAT = "workbench-sweep-1"
#: the family name of the nominal episodes' rows (not scored)
NOMINAL = "nominal"
#: the task-1 metrics checked against the goals, in the order of TASK1_GOALS (y_e, orientation, yaw)
TASK1_CHECKS = (("y_e_max_mm", "y_e max", "mm"), ("orientation_max_mrad", "orientation max", "mrad"),
                ("yaw_max_mrad", "yaw max", "mrad"))


def _num(value: Any) -> float:
    """A float from the metrics (``None``, how the JSON writes NaN, is NaN)."""
    return math.nan if value is None else float(value)


def task1_goals() -> tuple[float, float, float]:
    """The task-1 goals (y_e [mm], orientation [mrad], yaw [mrad]), from their one home."""
    from workbench.sim.env_config import TASK1_GOALS

    return tuple(float(g) for g in TASK1_GOALS)  # type: ignore[return-value]


def judge(metrics: Mapping[str, Any], nominal_peak: float | None, fraction: float = DEFAULT_SUCCESS_FRACTION,
          goals: Sequence[float] | None = None) -> tuple[bool, str]:
    """Whether an episode (its metrics, ``EpisodeMetrics.to_dict``) succeeded, and why not (one line; ``""``)."""
    goals = task1_goals() if goals is None else tuple(goals)
    status = metrics.get("status")
    if status != "ok":
        reason = metrics.get("reason") or ""
        return False, f"status {status}" + (f": {reason}" if reason else "")
    nominal = _num(nominal_peak)
    if not (math.isfinite(nominal) and nominal > 0):
        return False, "no nominal peak to compare with (the nominal episode did not finish ok)"
    peak = _num(metrics.get("peak_q2_rad"))
    if not (math.isfinite(peak) and peak >= fraction * nominal):
        return False, f"peak |q2| {peak:.3g} rad < {fraction:g} x the nominal {nominal:.3g} rad"
    task1 = metrics.get("task1") or {}
    for (key, what, unit), goal in zip(TASK1_CHECKS, goals, strict=True):
        v = _num(task1.get(key))
        if not (math.isfinite(v) and v <= goal):
            return False, f"task 1: {what} {v:.3g} {unit} > {goal:g} {unit}"
    return True, ""


# ---------------------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class SweepRow:
    """One episode of a sweep: where it sits (family, level, seed, reference), its metrics, its verdict.

    ``level``: a number, the pair ``[q2_0, q2dot_0]`` (``initial_state``), or the initial angle
    of a nominal episode (family :data:`NOMINAL`); ``label``: the level as shown; ``metrics``:
    ``EpisodeMetrics.to_dict`` (NaN as ``None``); ``nominal_peak_rad``: the peak this episode
    is judged against; ``key``: its cache key; ``cached``: whether it came from the cache.
    """

    family: str
    level: Any
    label: str
    seed: int
    reference: str
    metrics: dict[str, Any]
    nominal_peak_rad: float | None
    success: bool
    why: str
    key: str = ""
    cached: bool = False

    @property
    def peak(self) -> float:
        return _num(self.metrics.get("peak_q2_rad"))

    @property
    def status(self) -> str:
        return str(self.metrics.get("status", ""))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _ordered(rows: Iterable[SweepRow], attr: str) -> list[str]:
    out: list[str] = []
    for r in rows:
        v = getattr(r, attr)
        if v not in out:
            out.append(v)
    return out


def success_ratios(rows: Iterable[SweepRow]) -> dict[str, dict[str, dict[str, float]]]:
    """``{reference: {family: {level label: mean success over seeds}}}`` (nominal rows left out)."""
    acc: dict[str, dict[str, dict[str, list[bool]]]] = {}
    for r in rows:
        if r.family == NOMINAL:
            continue
        acc.setdefault(r.reference, {}).setdefault(r.family, {}).setdefault(r.label, []).append(bool(r.success))
    return {ref: {fam: {lv: sum(v) / len(v) for lv, v in levels.items()} for fam, levels in fams.items()}
            for ref, fams in acc.items()}


def family_scores(ratios: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, float]]:
    """``{reference: {family: mean over its levels of the success ratio}}``."""
    return {ref: {fam: sum(levels.values()) / len(levels) for fam, levels in fams.items() if levels}
            for ref, fams in ratios.items()}


def robustness_scores(per_family: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """``{reference: mean over families of the family score}`` (each family weighs the same)."""
    return {ref: sum(fams.values()) / len(fams) for ref, fams in per_family.items() if fams}


def swing_succeeded(row: SweepRow, fraction: float) -> bool:
    """The swing-up part of the rule alone: finished ``ok`` and reached ``fraction`` of the nominal peak
    (task 1 not judged)."""
    nominal = _num(row.nominal_peak_rad)
    return (row.status == "ok" and math.isfinite(nominal) and nominal > 0 and math.isfinite(row.peak)
            and row.peak >= fraction * nominal)


def swing_scores(rows: Sequence[SweepRow], fraction: float) -> dict[str, float]:
    """The robustness score with the swing-up part of the rule alone (:func:`swing_succeeded`): what a
    reference swings up through, where the full score also asks task 1 to keep its goals (which a
    model mismatch breaks first: the controller keeps the nominal model)."""
    judged = [replace(r, success=swing_succeeded(r, fraction)) for r in rows]
    return scores(judged)[2]


def scores(rows: Sequence[SweepRow]) -> tuple[dict[str, dict[str, dict[str, float]]], dict[str, dict[str, float]],
                                               dict[str, float]]:
    """The success ratios, the family scores and the robustness scores of ``rows``."""
    ratios = success_ratios(rows)
    per_family = family_scores(ratios)
    return ratios, per_family, robustness_scores(per_family)


def peak_stats(rows: Iterable[SweepRow]) -> dict[str, dict[str, dict[str, tuple[float, float, float]]]]:
    """``{reference: {family: {level label: (mean, min, max) peak |q2| over seeds}}}`` (finite peaks only)."""
    acc: dict[str, dict[str, dict[str, list[float]]]] = {}
    for r in rows:
        if r.family == NOMINAL:
            continue
        acc.setdefault(r.reference, {}).setdefault(r.family, {}).setdefault(r.label, [])
        if math.isfinite(r.peak):
            acc[r.reference][r.family][r.label].append(r.peak)
    return {ref: {fam: {lv: ((sum(v) / len(v), min(v), max(v)) if v else (math.nan,) * 3)
                        for lv, v in levels.items()} for fam, levels in fams.items()} for ref, fams in acc.items()}


# ---------------------------------------------------------------------------------------- what failed
#: statuses that say a reference (or its process) broke, not the plant: the sweep then exits 1
BROKEN_STATUSES = ("failed", "crashed", "timeout")
#: a status as a verb ("2 of 6 episodes timed out")
_VERB = {"timeout": "timed out"}


def not_ok(rows: Sequence[SweepRow]) -> dict[str, str]:
    """``{reference: why}`` of each reference that failed, in the rows' order (one line each).

    A reference failed where one of its nominal episodes did not finish ``ok`` (none of its
    episodes can succeed then: there is no peak to judge them against), or where an episode of
    it failed (the reference raised, returned NaN), crashed (its process died) or timed out.
    A divergence under a perturbation is a result, not a failure.
    """
    out: dict[str, str] = {}
    for ref in _ordered(rows, "reference"):
        mine = [r for r in rows if r.reference == ref]
        parts: list[str] = []
        told: set[str] = set()
        for r in mine:
            if r.family == NOMINAL and r.status != "ok":
                reason = r.metrics.get("reason") or ""
                parts.append(f"its nominal episode from q2_0 = {r.label} {_VERB.get(r.status, r.status)}"
                             + (f": {reason}" if reason else ""))
                told.add(r.status)
        others = [r for r in mine if r.family != NOMINAL]
        for status in BROKEN_STATUSES:
            hit = [r for r in others if r.status == status]
            if hit:
                reason = hit[0].metrics.get("reason") or ""
                parts.append(f"{len(hit)} of {len(others)} episodes {_VERB.get(status, status)}"
                             + (f" (first: {reason})" if reason and status not in told else ""))
        if parts:
            out[ref] = "; ".join(parts)
    return out


# ---------------------------------------------------------------------------------------- the result
@dataclass(frozen=True)
class FamilyInfo:
    """A family as the sweep ran it: its scenario keys, unit, levels (in order, with their labels)."""

    name: str
    keys: tuple[str, ...]
    unit: str
    random: bool
    description: str
    levels: tuple[Any, ...]
    labels: tuple[str, ...]
    pair: bool = False

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["levels"] = [list(lv) if isinstance(lv, tuple) else lv for lv in self.levels]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FamilyInfo:
        levels = tuple(tuple(lv) if isinstance(lv, list) else lv for lv in d["levels"])
        return cls(name=d["name"], keys=tuple(d["keys"]), unit=d["unit"], random=bool(d["random"]),
                   description=d.get("description", ""), levels=levels, labels=tuple(d["labels"]),
                   pair=bool(d.get("pair", False)))


@dataclass
class SweepResult:
    """Everything ``sweep.json``, ``sweep.csv`` and ``sweep.pdf`` are made of."""

    families: list[FamilyInfo]
    references: list[str]
    rows: list[SweepRow]
    settings: dict[str, Any]  # success fraction, task-1 goals, base scenario, seeds, scheduler, ...
    skipped: dict[str, str] = field(default_factory=dict)  # reference -> why it did not run
    provenance: dict[str, Any] = field(default_factory=dict)
    wall_s: float = math.nan
    computed: int = 0  # episodes run (the others came from the cache)
    cached: int = 0

    def scores(self) -> tuple[dict[str, dict[str, dict[str, float]]], dict[str, dict[str, float]], dict[str, float]]:
        """Success ratios, family scores and robustness scores (:func:`scores`)."""
        return scores(self.rows)

    def swing_scores(self) -> dict[str, float]:
        """The scores of the swing-up part of the rule alone (:func:`swing_scores`)."""
        return swing_scores(self.rows, float(self.settings.get("success_fraction", DEFAULT_SUCCESS_FRACTION)))

    def not_ok(self) -> dict[str, str]:
        """The references that failed, and why (:func:`not_ok`): the sweep exits 1 where there is one."""
        return not_ok(self.rows)

    def to_json(self) -> dict[str, Any]:
        """The ``sweep.json`` object (NaN written as ``null`` by the caller's sanitising)."""
        ratios, per_family, total = self.scores()
        return {
            "format": SWEEP_FORMAT,
            "settings": self.settings,
            "families": [f.to_dict() for f in self.families],
            "references": list(self.references),
            "skipped_references": dict(self.skipped),
            "scores": total,
            "swing_scores": self.swing_scores(),
            "family_scores": per_family,
            "success": ratios,
            "not_ok": self.not_ok(),
            "episodes": [r.to_dict() for r in self.rows],
            "wall_s": self.wall_s,
            "computed": self.computed,
            "cached": self.cached,
            "provenance": self.provenance,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> SweepResult:
        """The inverse of :meth:`to_json` (scores are recomputed from the rows)."""
        if data.get("format") != SWEEP_FORMAT:
            raise ValueError(f"not a sweep result (format {data.get('format')!r}, expected {SWEEP_FORMAT!r})")
        rows = [SweepRow(**{k: (tuple(v) if k == "level" and isinstance(v, list) else v) for k, v in r.items()})
                for r in data["episodes"]]
        return cls(families=[FamilyInfo.from_dict(f) for f in data["families"]], references=list(data["references"]),
                   rows=rows, settings=dict(data["settings"]), skipped=dict(data.get("skipped_references", {})),
                   provenance=dict(data.get("provenance", {})), wall_s=_num(data.get("wall_s")),
                   computed=int(data.get("computed", 0)), cached=int(data.get("cached", 0)))


# ---------------------------------------------------------------------------------------- for the comparison
#: the settings of the base scenario a comparison must share with a sweep for its score to apply
COMPATIBLE_KEYS = ("duration_s", "mode", "limits", "ref_min", "ref_max", "rate_limit", "accel_limit",
                   "platform_force_N", "platform_torque_Nm")


@dataclass(frozen=True)
class RobustnessScores:
    """A sweep's robustness score per reference, as a comparison reads it from ``sweep.json``."""

    path: str
    scores: dict[str, float]
    base: dict[str, Any]  # the sweep's base scenario
    success_fraction: float

    def applies_to(self, base: Mapping[str, Any]) -> bool:
        """Whether the sweep ran with the horizon, shaping, limits and mode of a comparison's ``base`` scenario."""
        return all(self.base.get(k) == base.get(k) for k in COMPATIBLE_KEYS if k in self.base and k in base)


def load_scores(path: str | Path) -> RobustnessScores:
    """The robustness scores of the sweep result at ``path``; ``ValueError``/``OSError`` if it cannot be read."""
    path = Path(path)
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or data.get("format") != SWEEP_FORMAT:
        raise ValueError(f"{path}: not a sweep result (expected format {SWEEP_FORMAT!r})")
    settings = data.get("settings") or {}
    return RobustnessScores(path=str(path), scores={str(k): _num(v) for k, v in (data.get("scores") or {}).items()},
                            base=dict(settings.get("base_scenario") or {}),
                            success_fraction=_num(settings.get("success_fraction")))
