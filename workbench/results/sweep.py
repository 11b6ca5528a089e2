"""What a robustness sweep produced: one row per episode, the success rules, the scores; ``sweep.json``.

A leaf (no plant, controller or simulator) below the sweep that makes these, the report
(:mod:`workbench.report.robustness`) that draws them and the comparison (its robustness column,
:data:`COMPATIBLE_KEYS`) that reads ``sweep.json``.

**The target** (``docs/sweep.md``): one swing amplitude per initial angle, shared by every
reference and controller of the sweep: ``fraction`` (default :data:`DEFAULT_SUCCESS_FRACTION`)
x the peak ``|q2|`` of the optimum's nominal episode from that angle (the reference that
declares ``is_optimum``, under the nominal controller), or a fixed amplitude (``--target-rad``).

**The rules** (:func:`checks`, one verdict each per episode, :data:`RULES`):

* ``survival``: the episode finished ``ok`` (nothing diverged or turned singular, the
  reference did not fail, its process did not die or time out);
* ``swing``: it survived and its peak ``|q2|`` reached the target;
* ``task1``: it survived and task 1 stayed within its goals
  (:data:`~workbench.sim.env_config.TASK1_GOALS`: y_e max 0.5 mm, orientation max 2 mrad, yaw max 2 mrad);
* ``combined``: all three (an episode's ``success``);
* ``relative`` and ``relative_swing``: the rule of earlier sweeps, kept as a named column: the
  peak against ``fraction`` x the *same reference's* nominal peak from the same angle (with and
  without task 1).  It rewards a reference that swings little: its bar is low.

**Score** (RealAIGym style, :func:`scores`): per family and level the success ratio is the mean
success over seeds; a family's score is the mean of its levels' ratios; a reference's
robustness score is the mean of its family scores (each family weighs the same).  One score per
rule.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

#: the fraction of the nominal peak |q2| an episode must reach to succeed
DEFAULT_SUCCESS_FRACTION = 0.8
#: ``format`` of sweep.json
SWEEP_FORMAT = "workbench-sweep-2"
#: formats of earlier sweeps (judged by the relative rule alone): refused with a word on why
OLD_FORMATS = ("workbench-sweep-1",)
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


#: the success rules, in the order the report shows them (``combined`` is an episode's ``success``)
RULES = ("combined", "swing", "task1", "survival", "relative", "relative_swing")
#: what each rule asks, in a few words (the report's column headers say which rule made a number)
RULE_TEXT = {
    "combined": "survived, reached the shared target and kept task 1",
    "swing": "survived and reached the shared target",
    "task1": "survived and kept task 1 within its goals",
    "survival": "finished ok (no divergence, no failure)",
    "relative": "earlier rule: reached the fraction of its own nominal peak and kept task 1",
    "relative_swing": "earlier rule, swing alone: reached the fraction of its own nominal peak",
}
#: the default: judged against the optimum's nominal peak (``--target-rad`` fixes it instead)
TARGET_OPTIMUM, TARGET_FIXED = "optimum", "fixed"


def survived(metrics: Mapping[str, Any]) -> tuple[bool, str]:
    """Whether an episode finished ``ok``, and why not (one line; ``""``)."""
    status = metrics.get("status")
    if status == "ok":
        return True, ""
    reason = metrics.get("reason") or ""
    return False, f"status {status}" + (f": {reason}" if reason else "")


def reached(metrics: Mapping[str, Any], threshold: float | None, what: str) -> tuple[bool, str]:
    """Whether an episode's peak ``|q2|`` reached ``threshold`` [rad] (``what``: the threshold in words, for
    the why), and why not; no finite positive threshold: nothing reaches it."""
    bar = _num(threshold)
    if not (math.isfinite(bar) and bar > 0):
        return False, f"no {what} to compare with"
    peak = _num(metrics.get("peak_q2_rad"))
    if math.isfinite(peak) and peak >= bar:
        return True, ""
    return False, f"peak |q2| {peak:.3g} rad < {what} {bar:.3g} rad"


def task1_kept(metrics: Mapping[str, Any], goals: Sequence[float] | None = None) -> tuple[bool, str]:
    """Whether task 1 stayed within its goals (each error at most its goal; NaN fails), and why not."""
    goals = task1_goals() if goals is None else tuple(goals)
    task1 = metrics.get("task1") or {}
    for (key, what, unit), goal in zip(TASK1_CHECKS, goals, strict=True):
        v = _num(task1.get(key))
        if not (math.isfinite(v) and v <= goal):
            return False, f"task 1: {what} {v:.3g} {unit} > {goal:g} {unit}"
    return True, ""


def judge(metrics: Mapping[str, Any], threshold: float | None, goals: Sequence[float] | None = None,
          what: str = "the target") -> tuple[bool, str]:
    """One rule's verdict: survived, peak ``|q2|`` >= ``threshold`` [rad] and task 1 within its goals; and why
    not (the first check that failed, one line; ``""``)."""
    for ok, why in (survived(metrics), reached(metrics, threshold, what), task1_kept(metrics, goals)):
        if not ok:
            return False, why
    return True, ""


def checks(metrics: Mapping[str, Any], target_rad: float | None, nominal_peak: float | None,
           fraction: float = DEFAULT_SUCCESS_FRACTION, goals: Sequence[float] | None = None) -> tuple[
        dict[str, bool], str]:
    """Every rule's verdict on one episode (:data:`RULES`), and why it did not succeed (``combined``).

    ``target_rad``: the shared target from the episode's initial angle; ``nominal_peak``: the same
    reference's nominal peak from that angle (for the relative rules, ``fraction`` x it).
    """
    parts = (survived(metrics), reached(metrics, target_rad, "the target"), task1_kept(metrics, goals))
    (alive, _), (swing, _), (task1, _) = parts
    nominal = _num(nominal_peak)
    relative, _ = reached(metrics, fraction * nominal if math.isfinite(nominal) else None,
                          f"{fraction:g} x its nominal")
    verdicts = {"combined": alive and swing and task1, "swing": alive and swing, "task1": alive and task1,
                "survival": alive, "relative": alive and relative and task1, "relative_swing": alive and relative}
    return verdicts, next((why for ok, why in parts if not ok), "")  # judge's why: the first check that failed


# ---------------------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class SweepRow:
    """One episode of a sweep: where it sits (family, level, seed, reference), its metrics, its verdict.

    ``level``: a number, the pair ``[q2_0, q2dot_0]`` (``initial_state``), or the initial angle
    of a nominal episode (family :data:`NOMINAL`); ``label``: the level as shown; ``metrics``:
    ``EpisodeMetrics.to_dict`` (NaN as ``None``); ``target_rad``: the shared target it is judged
    against; ``nominal_peak_rad``: the same reference's nominal peak from its initial angle (the
    relative rules); ``success``: the ``combined`` rule, ``why``: why not; ``checks``: every rule's
    verdict (:data:`RULES`); ``key``: its cache key; ``cached``: whether it came from the cache.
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
    target_rad: float | None = None
    checks: dict[str, bool] = field(default_factory=dict)

    def passed(self, rule: str = "combined") -> bool:
        """Its verdict under ``rule`` (:data:`RULES`; ``combined`` is ``success``)."""
        if rule == "combined":
            return bool(self.success)
        if rule not in self.checks:
            raise KeyError(f"rule {rule!r}: this row has {', '.join(self.checks) or 'no rule but combined'}")
        return bool(self.checks[rule])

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


def success_ratios(rows: Iterable[SweepRow], rule: str = "combined") -> dict[str, dict[str, dict[str, float]]]:
    """``{reference: {family: {level label: mean success over seeds}}}`` under ``rule`` (nominal rows left out)."""
    acc: dict[str, dict[str, dict[str, list[bool]]]] = {}
    for r in rows:
        if r.family == NOMINAL:
            continue
        acc.setdefault(r.reference, {}).setdefault(r.family, {}).setdefault(r.label, []).append(r.passed(rule))
    return {ref: {fam: {lv: sum(v) / len(v) for lv, v in levels.items()} for fam, levels in fams.items()}
            for ref, fams in acc.items()}


def family_scores(ratios: Mapping[str, Mapping[str, Mapping[str, float]]]) -> dict[str, dict[str, float]]:
    """``{reference: {family: mean over its levels of the success ratio}}``."""
    return {ref: {fam: sum(levels.values()) / len(levels) for fam, levels in fams.items() if levels}
            for ref, fams in ratios.items()}


def robustness_scores(per_family: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """``{reference: mean over families of the family score}`` (each family weighs the same)."""
    return {ref: sum(fams.values()) / len(fams) for ref, fams in per_family.items() if fams}


def scores(rows: Sequence[SweepRow], rule: str = "combined") -> tuple[
        dict[str, dict[str, dict[str, float]]], dict[str, dict[str, float]], dict[str, float]]:
    """The success ratios, the family scores and the robustness scores of ``rows`` under ``rule``."""
    ratios = success_ratios(rows, rule)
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


def check_format(fmt: Any) -> None:
    """``ValueError`` (why, in words) unless ``fmt`` is :data:`SWEEP_FORMAT`."""
    if fmt == SWEEP_FORMAT:
        return
    if fmt in OLD_FORMATS:
        raise ValueError(f"was written by an earlier workbench (format {fmt!r}, judged by each reference's own "
                         "nominal peak): run `workbench sweep` again for the shared target's scores")
    raise ValueError(f"is not a sweep result (format {fmt!r}, expected {SWEEP_FORMAT!r}): expected the sweep.json "
                     "that `workbench sweep` writes")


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

    def scores(self, rule: str = "combined") -> tuple[dict[str, dict[str, dict[str, float]]],
                                                      dict[str, dict[str, float]], dict[str, float]]:
        """Success ratios, family scores and robustness scores under ``rule`` (:func:`scores`)."""
        return scores(self.rows, rule)

    def rule_scores(self) -> dict[str, dict[str, float]]:
        """``{rule: {reference: robustness score}}`` for every rule (:data:`RULES`)."""
        return {rule: scores(self.rows, rule)[2] for rule in RULES}

    def target(self) -> dict[str, Any]:
        """How the shared target was set (``settings["target"]``): ``rule`` (:data:`TARGET_OPTIMUM` or
        :data:`TARGET_FIXED`), ``fraction``, ``reference`` (the optimum), ``target_rad`` per initial angle."""
        return dict(self.settings.get("target") or {})

    def not_ok(self) -> dict[str, str]:
        """The references that failed, and why (:func:`not_ok`): the sweep exits 1 where there is one."""
        return not_ok(self.rows)

    def to_json(self) -> dict[str, Any]:
        """The ``sweep.json`` object (NaN written as ``null`` by the caller's sanitising).

        ``scores``: the ``combined`` rule's robustness score per reference (what a comparison
        reads); ``rule_scores``: every rule's; ``family_scores``: ``{rule: {reference: {family:
        score}}}``; ``success``: the ``combined`` rule's success ratio per family and level.
        """
        by_rule = {rule: scores(self.rows, rule) for rule in RULES}  # (ratios, per family, total) each
        return {
            "format": SWEEP_FORMAT,
            "settings": self.settings,
            "families": [f.to_dict() for f in self.families],
            "references": list(self.references),
            "skipped_references": dict(self.skipped),
            "scores": by_rule["combined"][2],
            "rule_scores": {rule: sc[2] for rule, sc in by_rule.items()},
            "family_scores": {rule: sc[1] for rule, sc in by_rule.items()},
            "success": by_rule["combined"][0],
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
        check_format(data.get("format"))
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
    """A sweep's scores per reference, as a comparison reads them from ``sweep.json``.

    ``scores``: the ``combined`` rule's; ``rules``: ``{rule: {reference: score}}``;
    ``families``: ``{rule: {reference: {family: score}}}``; ``target``: how the shared target was set.
    """

    path: str
    scores: dict[str, float]
    base: dict[str, Any]  # the sweep's base scenario
    success_fraction: float
    rules: dict[str, dict[str, float]] = field(default_factory=dict)
    families: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    target: dict[str, Any] = field(default_factory=dict)

    def applies_to(self, base: Mapping[str, Any]) -> bool:
        """Whether the sweep ran with the horizon, shaping, limits and mode of a comparison's ``base`` scenario."""
        return all(self.base.get(k) == base.get(k) for k in COMPATIBLE_KEYS if k in self.base and k in base)


def scores_from(data: Mapping[str, Any], path: str) -> RobustnessScores:
    """The scores of a parsed ``sweep.json`` (``data``, read from ``path``), numbers as floats (``None``: NaN)."""
    settings = data.get("settings") or {}
    return RobustnessScores(path=path, scores={str(k): _num(v) for k, v in (data.get("scores") or {}).items()},
                            base=dict(settings.get("base_scenario") or {}),
                            success_fraction=_num(settings.get("success_fraction")),
                            rules={str(r): {str(k): _num(v) for k, v in sc.items()}
                                   for r, sc in (data.get("rule_scores") or {}).items()},
                            families={str(r): {str(k): {str(f): _num(x) for f, x in fam.items()}
                                               for k, fam in sc.items()}
                                      for r, sc in (data.get("family_scores") or {}).items()},
                            target=dict(settings.get("target") or {}))


def load_scores(path: str | Path) -> RobustnessScores:
    """The robustness scores of the sweep result at ``path``; ``ValueError``/``OSError`` if it cannot be read."""
    path = Path(path)
    data = json.loads(path.read_text())
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a sweep result (expected format {SWEEP_FORMAT!r})")
    try:
        check_format(data.get("format"))
    except ValueError as exc:
        raise ValueError(f"{path} {exc}") from None
    return scores_from(data, str(path))
