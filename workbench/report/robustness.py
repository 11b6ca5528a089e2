"""The robustness report of a sweep (``sweep.pdf``): the scores, then the robustness curves.

It reads a :class:`~workbench.results.sweep.SweepResult` (the rows of ``sweep.json``) and
nothing else.  Pages:

1. the scores: one row per reference (best first): its robustness score (the mean over
   families of each family's mean success ratio over levels), each family's score, its
   nominal peak; why episodes did not succeed, counted by kind; the success rule and the settings;
2. the success ratio against the level, one panel per family, one line per reference;
3. the peak ``|q2|`` against the level (the mean over seeds; the band: their range), one panel
   per family, one line per reference, with each reference's success threshold (the fraction
   of its nominal peak) dashed;
4. the task-1 error against the level, one panel per family, one line per controller variant
   (the worst of the three task-1 errors over its goal, the median over the references; the
   band: their range): where task 1 breaks, and which controller keeps it.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from workbench.report.format import MONO, PALETTE, fmt, new_page, tidy
from workbench.report.tables import draw_table
from workbench.results.sweep import NOMINAL, FamilyInfo, SweepResult, peak_stats

SCORES_TITLE = "Robustness sweep: scores"
SUCCESS_TITLE = "Robustness curves: success ratio"
PEAK_TITLE = "Robustness curves: peak |q2|"
TASK1_TITLE = "Robustness curves: task-1 error per controller"


def colours(result: SweepResult) -> dict[str, str]:
    """One colour per reference, in the sweep's order."""
    return {name: PALETTE[i % len(PALETTE)] for i, name in enumerate(result.references)}


def _why_kind(why: str) -> str:
    if not why:
        return ""
    if why.startswith("status"):
        return why.split(":")[0].removeprefix("status ").strip()
    if why.startswith("peak"):
        return "peak below"
    if why.startswith("task 1"):
        return "task 1"
    return "no nominal"


def _rule(result: SweepResult) -> str:
    s = result.settings
    g = s.get("task1_goals", {})
    return (f"Success: status ok (nothing diverged or turned singular, the reference did not fail), peak |q2| >= "
            f"{s.get('success_fraction', math.nan):g} x the same reference's nominal peak from the same initial angle, "
            f"and task 1 within its goals (y_e max <= {g.get('y_e_max_mm', math.nan):g} mm, orientation max <= "
            f"{g.get('orientation_max_mrad', math.nan):g} mrad, yaw max <= {g.get('yaw_max_mrad', math.nan):g} mrad). "
            "Score (RealAIGym style): the success ratio (mean over seeds) per family and level; a family's score is "
            "the mean over its levels; the robustness score the mean over families.")


def scores_page(result: SweepResult) -> Figure:
    """Page 1: the score table, why episodes failed, the settings."""
    _, per_family, total = result.scores()
    fams = [f.name for f in result.families]
    fig = new_page(SCORES_TITLE, _rule(result))
    refs = sorted(result.references, key=lambda r: -total.get(r, -1.0))
    base_q2 = result.settings.get("base_scenario", {}).get("q2_0")
    nominal = {r.reference: r.peak for r in result.rows if r.family == NOMINAL and r.level == base_q2}
    swing = result.swing_scores()
    header = ["reference", "robustness\nscore", "swing-up\nalone", *[f.replace("_", "\n", 1) for f in fams],
              f"nominal peak\n|q2| [rad]\nq2(0) = {base_q2:g}" if base_q2 is not None else "nominal peak\n[rad]"]
    rows, best = [], {}
    for ref in refs:
        rows.append([ref, fmt(total.get(ref)), fmt(swing.get(ref)),
                     *[fmt(per_family.get(ref, {}).get(f)) for f in fams], fmt(nominal.get(ref))])
    for j in range(1, len(header) - 1):  # the best of each score column, bold
        vals = [float(r[j]) if r[j] != "n/a" else -1.0 for r in rows]
        if vals:
            top = max(vals)
            best[j] = {i for i, v in enumerate(vals) if v == top and v >= 0}
    widths = [1.6, 1.0, 1.0] + [1.0] * len(fams) + [1.1]
    h = min(0.40, 0.045 * (len(rows) + 3.5))
    top = 0.865
    ax = fig.add_axes((0.03, top - h, 0.94, h))
    draw_table(ax, "Scores (1: every episode of every level succeeded)", header, rows, ["white"] * len(rows), widths,
               best, fontsize=7.4, row_in=0.26)
    top -= h + 0.05
    # why not: the kinds of failure, counted per reference over the scored episodes
    kinds: dict[str, dict[str, int]] = {}
    for r in result.rows:
        if r.family != NOMINAL and not r.success:
            counts = kinds.setdefault(r.reference, {})
            counts[_why_kind(r.why)] = counts.get(_why_kind(r.why), 0) + 1
    all_kinds = sorted({k for v in kinds.values() for k in v})
    scored = {ref: sum(1 for r in result.rows if r.reference == ref and r.family != NOMINAL) for ref in refs}
    h2 = min(top - 0.06, 0.04 * (len(refs) + 3.5))
    ax2 = fig.add_axes((0.03, top - h2, 0.55, h2))
    draw_table(ax2, "Episodes that did not succeed, by why", ["reference", "episodes\nscored", *all_kinds],
               [[ref, str(scored[ref]), *[str(kinds.get(ref, {}).get(k, 0)) for k in all_kinds]] for ref in refs],
               ["white"] * len(refs), [1.6, 0.9] + [1.0] * len(all_kinds), fontsize=7.2, row_in=0.22)
    s = result.settings
    items = [("base scenario", ", ".join(f"{k} {v}" for k, v in s.get("base_scenario", {}).items())),
             ("seeds", f"{s.get('seeds')} (random families; a deterministic one runs the first)"),
             ("controllers", ", ".join(s.get("controllers") or ["nominal"])
              + " (a reference under a variant other than nominal is named NAME@VARIANT)"),
             ("episodes", f"{len(result.rows)} rows, {result.computed} run, {result.cached} from the cache"),
             ("wall", f"{result.wall_s:.0f} s on {s.get('scheduler', '?')}")]
    items += [("skipped", f"{name}: {why}") for name, why in result.skipped.items()]
    lines = []
    for label, value in items:
        wrapped = textwrap.wrap(value, 62) or [""]
        lines += [f"{label:<14}{wrapped[0]}", *[" " * 14 + w for w in wrapped[1:]]]
    fig.text(0.61, top, "Settings", fontsize=9.5, weight="bold", va="top")
    fig.text(0.61, top - 0.035, "\n".join(lines), fontsize=6.6, va="top", family=MONO, linespacing=1.4)
    return fig


def _x(family: FamilyInfo) -> tuple[list[int], list[str]]:
    """The x positions of a family's levels (their index: the levels are chosen, not evenly spaced) and labels."""
    return list(range(len(family.labels))), list(family.labels)


def _grid(n: int) -> tuple[int, int]:
    cols = 3 if n <= 9 else 4
    return max(1, math.ceil(n / cols)), cols


def curves_page(result: SweepResult, what: str) -> Figure:
    """A page of robustness curves, one panel per family: ``what`` = ``"success"`` or ``"peak"``."""
    ratios, _, _ = result.scores()
    peaks = peak_stats(result.rows)
    col = colours(result)
    frac = result.settings.get("success_fraction", math.nan)
    if what == "success":
        fig = new_page(SUCCESS_TITLE, "The fraction of seeds whose episode succeeded, per level (one seed for a "
                       "deterministic family); the family's score is the mean of the curve's points.")
    else:
        fig = new_page(PEAK_TITLE, f"The peak |q2| over the episode (the mean over seeds; the band: their range). "
                       f"Dashed: each reference's threshold, {frac:g} x its nominal peak from that level's initial "
                       "angle; an x marks a level with no finished episode.")
    rows, cols = _grid(len(result.families))
    grid = fig.add_gridspec(rows, cols, left=0.06, right=0.98, top=0.82, bottom=0.08, hspace=0.75, wspace=0.22)
    threshold: dict[tuple[str, str, str], float] = {}
    for r in result.rows:
        if r.nominal_peak_rad is not None:
            threshold[(r.reference, r.family, r.label)] = frac * r.nominal_peak_rad
    for k, fam in enumerate(result.families):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        xs, ticks = _x(fam)
        for ref in result.references:
            c = col[ref]
            if what == "success":
                ys = [ratios.get(ref, {}).get(fam.name, {}).get(lb, math.nan) for lb in fam.labels]
                ax.plot(xs, ys, "-o", color=c, ms=3.2, lw=1.2)
            else:
                st = [peaks.get(ref, {}).get(fam.name, {}).get(lb, (math.nan,) * 3) for lb in fam.labels]
                mean = [s[0] for s in st]
                ax.plot(xs, mean, "-o", color=c, ms=3.2, lw=1.2)
                if fam.random:
                    ax.fill_between(xs, [s[1] for s in st], [s[2] for s in st], color=c, alpha=0.15, lw=0)
                thr = [threshold.get((ref, fam.name, lb), math.nan) for lb in fam.labels]
                ax.plot(xs, thr, "--", color=c, lw=0.8, alpha=0.8)
                for x, m in zip(xs, mean, strict=True):
                    if not math.isfinite(m):
                        ax.plot(x, 0, marker="x", color=c, ms=6, mew=1.5, clip_on=False)
        if what == "success":
            ax.set_ylim(-0.05, 1.05)
        else:
            ax.set_ylim(bottom=0)
        unit = "q2_0 [rad], q2dot_0 [rad/s]" if fam.pair else f"{fam.name} [{fam.unit}]"
        ax.set_xlabel(unit, fontsize=7.6, labelpad=1)
        rnd = ", random" if fam.random else ""
        ax.set_title(f"{fam.name}{rnd}", fontsize=8.8, loc="left")
        tidy(ax)
        ax.set_xticks(xs, ticks, fontsize=6.3, rotation=40 if fam.pair else 0)
    handles = [Line2D([], [], color=col[r], marker="o", ms=3.2, label=r) for r in result.references]
    if what == "peak":
        handles.append(Line2D([], [], color="0.4", ls="--", lw=0.8, label=f"threshold ({frac:g} x nominal)"))
    fig.legend(handles=handles, loc="upper left", ncol=min(8, len(handles)), fontsize=8, frameon=False,
               bbox_to_anchor=(0.025, 0.89))
    return fig


def task1_ratio(metrics: dict, goals: dict) -> float:
    """The worst of an episode's three task-1 errors over its goal (1: at the goal), NaN without a trace."""
    t1 = metrics.get("task1") or {}
    worst = math.nan
    for key, goal in (("y_e_max_mm", "y_e_max_mm"), ("orientation_max_mrad", "orientation_max_mrad"),
                      ("yaw_max_mrad", "yaw_max_mrad")):
        v, g = t1.get(key), goals.get(goal)
        if isinstance(v, (int, float)) and isinstance(g, (int, float)) and math.isfinite(v) and g > 0:
            worst = v / g if not math.isfinite(worst) else max(worst, v / g)
    return worst


def task1_page(result: SweepResult) -> Figure:
    """Task-1 error against the level per family, one line per controller (median over references, band: range)."""
    goals = result.settings.get("task1_goals", {})
    controllers: list[str] = []
    acc: dict[tuple[str, str, str], dict[str, list[float]]] = {}
    for r in result.rows:
        c = str(r.metrics.get("controller") or "nominal")
        if c not in controllers:
            controllers.append(c)
        if r.family == NOMINAL:
            continue
        v = task1_ratio(r.metrics, goals)
        if not math.isfinite(v) and str(r.metrics.get("status")) in ("diverged", "singular"):
            v = math.inf  # broke: drawn at the top
        acc.setdefault((c, r.family, r.label), {}).setdefault(r.reference, []).append(v)
    fig = new_page(TASK1_TITLE, "The worst of the three task-1 errors over its goal (y_e max / "
                   f"{goals.get('y_e_max_mm', math.nan):g} mm, orientation max / "
                   f"{goals.get('orientation_max_mrad', math.nan):g} mrad, yaw max / "
                   f"{goals.get('yaw_max_mrad', math.nan):g} mrad): below the dotted line task 1 kept its goals. "
                   "One line per controller: the median over the references (each the mean over seeds); the "
                   "band: their range; a triangle at the top: an episode diverged or turned singular.")
    rows, cols = _grid(len(result.families))
    grid = fig.add_gridspec(rows, cols, left=0.06, right=0.98, top=0.82, bottom=0.08, hspace=0.75, wspace=0.22)
    col = {c: PALETTE[i % len(PALETTE)] for i, c in enumerate(controllers)}
    for k, fam in enumerate(result.families):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        xs, ticks = _x(fam)
        top = 1.0
        for i, c in enumerate(controllers):
            med, lo, hi, broke = [], [], [], []
            for lb in fam.labels:
                per_ref = [sum(v) / len(v) for v in acc.get((c, fam.name, lb), {}).values() if v]
                finite = sorted(x for x in per_ref if math.isfinite(x))
                broke.append(any(math.isinf(x) for x in per_ref))
                if finite:
                    med.append(finite[len(finite) // 2] if len(finite) % 2 else
                               0.5 * (finite[len(finite) // 2 - 1] + finite[len(finite) // 2]))
                    lo.append(finite[0])
                    hi.append(finite[-1])
                else:
                    med.append(math.nan)
                    lo.append(math.nan)
                    hi.append(math.nan)
            dx = (i - (len(controllers) - 1) / 2) * 0.06  # side by side where they coincide
            x = [v + dx for v in xs]
            ax.plot(x, med, "-o", color=col[c], ms=3.2, lw=1.2)
            ax.fill_between(x, lo, hi, color=col[c], alpha=0.15, lw=0)
            top = max([top, *[v for v in hi if math.isfinite(v)]])
            for xb, b in zip(x, broke, strict=True):
                if b:
                    ax.plot(xb, 1.0, marker="^", color=col[c], ms=5, transform=ax.get_xaxis_transform(),
                            clip_on=False)
        ax.axhline(1.0, color="0.3", ls=":", lw=0.9)
        ax.set_yscale("log")
        ax.set_ylim(1e-3, max(10.0, top * 1.5))
        unit = "q2_0 [rad], q2dot_0 [rad/s]" if fam.pair else f"{fam.name} [{fam.unit}]"
        ax.set_xlabel(unit, fontsize=7.6, labelpad=1)
        ax.set_title(f"{fam.name}{', random' if fam.random else ''}", fontsize=8.8, loc="left")
        tidy(ax)
        ax.set_xticks(xs, ticks, fontsize=6.3, rotation=40 if fam.pair else 0)
    handles = [Line2D([], [], color=col[c], marker="o", ms=3.2, label=f"controller {c}") for c in controllers]
    handles.append(Line2D([], [], color="0.3", ls=":", lw=0.9, label="the goal"))
    fig.legend(handles=handles, loc="upper left", ncol=min(8, len(handles)), fontsize=8, frameon=False,
               bbox_to_anchor=(0.025, 0.89))
    return fig


def sweep_pages(result: SweepResult) -> list[Figure]:
    """Every page of the robustness report, in order."""
    return [scores_page(result), curves_page(result, "success"), curves_page(result, "peak"), task1_page(result)]


def page_titles() -> list[str]:
    """The titles of the report's pages, in order."""
    return [SCORES_TITLE, SUCCESS_TITLE, PEAK_TITLE, TASK1_TITLE]


def build_sweep_report(result: SweepResult, path: str | Path) -> int:
    """Write ``sweep.pdf`` at ``path`` atomically; returns the number of pages."""
    from workbench.report.build import write_pdf

    return write_pdf(path, sweep_pages(result), "Robustness sweep", ", ".join(result.references), result)
