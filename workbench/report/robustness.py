"""The robustness report of a sweep (``sweep.pdf``): the scores, then the robustness curves.

It reads a :class:`~workbench.results.sweep.SweepResult` (the rows of ``sweep.json``) and
nothing else.  Pages:

1. the scores: one row per reference (best first), one column per rule (``RULE_HEADERS``:
   all, swing, task 1, survival, and the earlier relative rule), its nominal peak; why episodes
   did not succeed, counted by kind; the rules, the shared target and the settings;
2. each reference's score per family, swing and all, as heatmaps (:func:`family_page`, also a
   page of a comparison that read the sweep);
3. and 4. the success ratio at each level, swing and all: one panel per family, a row of cells
   per reference (no reference can hide another, however many coincide);
5. the peak ``|q2|`` against the level (the mean over seeds; the bar: their range), the
   references side by side at each level (a colour per reference, a marker and dashes per
   controller variant), with the shared target dashed;
6. the task-1 error against the level, one panel per family, one line per controller variant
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
from workbench.report.sweep_scores import FAMILY_TITLE, family_page, target_text
from workbench.report.tables import draw_table
from workbench.results.sweep import NOMINAL, RULES, FamilyInfo, SweepResult, peak_stats

SCORES_TITLE = "Robustness sweep: scores"
SUCCESS_TITLES = {"swing": "Robustness curves: swing success (the shared target)",
                  "combined": "Robustness curves: success, all (target, task 1, survival)"}
PEAK_TITLE = "Robustness curves: peak |q2|"
TASK1_TITLE = "Robustness curves: task-1 error per controller"


def colours(result: SweepResult) -> dict[str, str]:
    """One colour per reference, in the sweep's order; a reference under another controller variant
    (``NAME@VARIANT``) keeps its own colour (the variant has its marker and dashes: :func:`styles`)."""
    bases: list[str] = []
    for name in result.references:
        if name.split("@")[0] not in bases:
            bases.append(name.split("@")[0])
    return {name: PALETTE[bases.index(name.split("@")[0]) % len(PALETTE)] for name in result.references}


#: the marker and the line style of each controller variant (a reference's ``@VARIANT``)
VARIANT_STYLE = {"nominal": ("o", "-"), "robust": ("s", "--"), "observer": ("^", "-."), "estimator": ("D", ":")}


def styles(name: str) -> tuple[str, str]:
    """The marker and line style of the reference ``name`` (by its controller variant)."""
    variant = name.split("@")[1] if "@" in name else "nominal"
    return VARIANT_STYLE.get(variant, ("v", "-"))


def _why_kind(why: str) -> str:
    if not why:
        return ""
    if why.startswith("status"):
        return why.split(":")[0].removeprefix("status ").strip()
    if why.startswith("peak"):
        return "below target"
    if why.startswith("task 1"):
        return "task 1"
    return "no target"


#: the score table's columns: (rule, header)
RULE_HEADERS = (("combined", "robustness\n(all)"), ("swing", "swing\n(target)"), ("task1", "task 1\nkept"),
                ("survival", "survival"), ("relative", "earlier rule\n(own nominal)"),
                ("relative_swing", "earlier rule,\nswing alone"))


def _rule(result: SweepResult) -> str:
    s = result.settings
    g = s.get("task1_goals", {})
    return (f"One target for every reference and controller: {target_text(result.target())}. "
            "swing: an episode finished ok and its peak |q2| reached the target; task 1 kept: finished ok with task 1 "
            f"within its goals (y_e max <= {g.get('y_e_max_mm', math.nan):g} mm, orientation max <= "
            f"{g.get('orientation_max_mrad', math.nan):g} mrad, yaw max <= {g.get('yaw_max_mrad', math.nan):g} mrad); "
            "survival: finished ok (no divergence, no failure); all: the three. Earlier rule: the peak against "
            f"{s.get('success_fraction', math.nan):g} x the same reference's own nominal peak (it favours a reference "
            "that swings little). Score (RealAIGym style): the success ratio (mean over seeds) per family and level; "
            "a family's score is the mean over its levels; the score the mean over families.")


def _settings_lines(result: SweepResult) -> list[str]:
    s = result.settings
    wall = (f"{result.wall_s:.0f} s, every episode from the cache" if result.computed == 0
            else f"{result.wall_s:.0f} s on {s.get('scheduler', '?')}")
    items = [("base scenario", ", ".join(f"{k} = {v}" for k, v in s.get("base_scenario", {}).items())),
             ("seeds", f"{s.get('seeds')} (random families; a deterministic one runs the first)"),
             ("controllers", ", ".join(s.get("controllers") or ["nominal"])
              + " (a reference under a variant other than nominal is named NAME@VARIANT)"),
             ("episodes", f"{len(result.rows)} rows, {result.computed} run, {result.cached} from the cache"),
             ("wall", wall)]
    items += [("skipped", f"{name}: {why}") for name, why in result.skipped.items()]
    lines = []
    for label, value in items:
        wrapped = textwrap.wrap(value, 62, break_on_hyphens=False) or [""]
        lines += [f"{label:<14}{wrapped[0]}", *[" " * 14 + w for w in wrapped[1:]]]
    return lines


def scores_page(result: SweepResult) -> Figure:
    """Page 1: the score table (one column per rule), why episodes failed, the settings."""
    by_rule = result.rule_scores()
    total = by_rule["combined"]
    fig = new_page(SCORES_TITLE, _rule(result))
    refs = sorted(result.references, key=lambda r: (-total.get(r, -1.0), -by_rule["swing"].get(r, -1.0)))
    base_q2 = result.settings.get("base_scenario", {}).get("q2_0")
    nominal = {r.reference: r.peak for r in result.rows if r.family == NOMINAL and r.level == base_q2}
    target = (result.target().get("target_rad") or {}).get(f"{base_q2:g}") if base_q2 is not None else None
    peak_head = (f"nominal peak\n|q2| [rad]\nq2(0) = {base_q2:g}" if base_q2 is not None else "nominal peak\n[rad]")
    header = ["reference", *[h for _, h in RULE_HEADERS], peak_head]
    rows, best = [], {}
    for ref in refs:
        rows.append([ref, *[fmt(by_rule[rule].get(ref)) for rule, _ in RULE_HEADERS], fmt(nominal.get(ref))])
    for j in range(1, len(header)):  # the best of each column, bold
        vals = [float(r[j]) if r[j] != "n/a" else -1.0 for r in rows]
        if vals:
            top = max(vals)
            best[j] = {i for i, v in enumerate(vals) if v == top and v >= 0}
    widths = [1.8] + [1.0] * len(RULE_HEADERS) + [1.1]
    h = min(0.40, 0.045 * (len(rows) + 3.5))
    top = 0.83
    ax = fig.add_axes((0.03, top - h, 0.94, h))
    note = f"target from q2(0) = {base_q2:g}: {fmt(target)} rad" if target is not None else ""
    draw_table(ax, "Scores (1: every episode of every level succeeded); the rule of each column in the header",
               header, rows, ["white"] * len(rows), widths, best, fontsize=7.4, row_in=0.26, note=note)
    top -= h + 0.05
    # why not: the kinds of failure of the combined rule, counted per reference over the scored episodes
    kinds: dict[str, dict[str, int]] = {}
    for r in result.rows:
        if r.family != NOMINAL and not r.success:
            counts = kinds.setdefault(r.reference, {})
            counts[_why_kind(r.why)] = counts.get(_why_kind(r.why), 0) + 1
    all_kinds = sorted({k for v in kinds.values() for k in v})
    scored = {ref: sum(1 for r in result.rows if r.reference == ref and r.family != NOMINAL) for ref in refs}
    h2 = min(top - 0.06, 0.04 * (len(refs) + 3.5))
    ax2 = fig.add_axes((0.03, top - h2, 0.55, h2))
    draw_table(ax2, "Episodes that did not succeed (all), by the first check they failed",
               ["reference", "episodes\nscored", *all_kinds],
               [[ref, str(scored[ref]), *[str(kinds.get(ref, {}).get(k, 0)) for k in all_kinds]] for ref in refs],
               ["white"] * len(refs), [1.8, 0.9] + [1.0] * len(all_kinds), fontsize=7.2, row_in=0.22)
    fig.text(0.61, top, "Settings", fontsize=9.5, weight="bold", va="top")
    fig.text(0.61, top - 0.035, "\n".join(_settings_lines(result)), fontsize=6.6, va="top", family=MONO,
             linespacing=1.4, usetex=False, parse_math=False)
    return fig


def _x(family: FamilyInfo) -> tuple[list[int], list[str]]:
    """The x positions of a family's levels (their index: the levels are chosen, not evenly spaced) and labels."""
    return list(range(len(family.labels))), list(family.labels)


def _grid(n: int) -> tuple[int, int]:
    cols = 3 if n <= 9 else 4
    return max(1, math.ceil(n / cols)), cols


def _dx(i: int, n: int, width: float = 0.5) -> float:
    """The sideways offset of the ``i``-th of ``n`` lines, so that equal values sit side by side."""
    return 0.0 if n <= 1 else (i - (n - 1) / 2) * width / (n - 1)


def _legend(fig: Figure, result: SweepResult, extra: list[Line2D] | None = None) -> None:
    """One entry per reference (its colour, its variant's marker and dashes), in the right margin."""
    col = colours(result)
    handles = [Line2D([], [], color=col[r], marker=styles(r)[0], ls=styles(r)[1], ms=4, lw=1.0, label=r)
               for r in result.references]
    fig.legend(handles=handles + (extra or []), loc="upper left", fontsize=7.6, frameon=False,
               bbox_to_anchor=(0.855, 0.84), handlelength=2.6)


def success_page(result: SweepResult, rule: str) -> Figure:
    """The success ratio under ``rule`` (``"swing"`` or ``"combined"``) of each reference at each level of each
    family: one panel per family, a row per reference and a cell per level, so that no reference hides
    another (each row is its own)."""
    import numpy as np
    from matplotlib import colormaps

    ratios, _, _ = result.scores(rule)
    what = "reached the target" if rule == "swing" else "reached the target, kept task 1 and survived"
    fig = new_page(SUCCESS_TITLES[rule], f"The share of seeds whose episode {what}, per reference (rows) and level "
                   "(columns; one seed for a deterministic family): green 1, red 0, grey: not run. A family's score "
                   f"is the mean of its row. Target: {target_text(result.target())}.")
    refs = list(result.references)
    rows, cols = _grid(len(result.families))
    grid = fig.add_gridspec(rows, cols, left=0.12, right=0.98, top=0.84, bottom=0.07, hspace=0.55, wspace=0.08)
    cmap = colormaps["RdYlGn"]
    for k, fam in enumerate(result.families):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        cells = np.array([[ratios.get(r, {}).get(fam.name, {}).get(lb, math.nan) for lb in fam.labels] for r in refs],
                         dtype=float)
        ax.imshow(np.ma.masked_invalid(cells), cmap=cmap, vmin=-0.25, vmax=1.25, aspect="auto",
                  interpolation="nearest")
        ax.set_facecolor("0.85")
        ax.set_xticks(range(len(fam.labels)), fam.labels, fontsize=5.8, rotation=40 if fam.pair else 0)
        ax.set_yticks(range(len(refs)), refs if k % cols == 0 else [""] * len(refs), fontsize=6.2)
        ax.set_xticks(np.arange(len(fam.labels) + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(len(refs) + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="white", lw=0.6)
        ax.tick_params(which="both", length=0)
        for side in ax.spines.values():
            side.set_visible(False)
        unit = "q2_0 [rad], q2dot_0 [rad/s]" if fam.pair else f"[{fam.unit}]"
        ax.set_xlabel(unit, fontsize=6.8, labelpad=1)
        ax.set_title(f"{fam.name}{', random' if fam.random else ''}", fontsize=8.4, loc="left")
    return fig


def curves_page(result: SweepResult) -> Figure:
    """The peak ``|q2|`` against the level, one panel per family, one line per reference: each drawn a little
    to the side of its level (the references side by side), its colour its reference's, its marker and
    dashes its controller variant's; the target shared by all dashed black."""
    peaks = peak_stats(result.rows)
    col = colours(result)
    fig = new_page(PEAK_TITLE, "The peak |q2| over the episode (the mean over seeds; the bar: their range), the "
                   "references side by side at each level (a colour per reference, a marker per controller). Black "
                   f"dashes: the target shared by all ({target_text(result.target())}); an x marks a level with "
                   "no finished episode.")
    rows, cols = _grid(len(result.families))
    grid = fig.add_gridspec(rows, cols, left=0.05, right=0.84, top=0.84, bottom=0.08, hspace=0.75, wspace=0.25)
    target: dict[tuple[str, str], float] = {}
    for r in result.rows:
        if r.target_rad is not None:
            target[(r.family, r.label)] = r.target_rad
    n = len(result.references)
    for k, fam in enumerate(result.families):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        xs, ticks = _x(fam)
        for i, ref in enumerate(result.references):
            c, (mk, ls) = col[ref], styles(ref)
            x = [v + _dx(i, n) for v in xs]
            st = [peaks.get(ref, {}).get(fam.name, {}).get(lb, (math.nan,) * 3) for lb in fam.labels]
            mean = [v[0] for v in st]
            ax.plot(x, mean, ls=ls, color=c, lw=0.8, alpha=0.8, marker=mk, ms=3.4, mfc=c, mec="white", mew=0.3)
            if fam.random:
                ax.vlines(x, [v[1] for v in st], [v[2] for v in st], color=c, lw=0.7, alpha=0.6)
            for xb, m in zip(x, mean, strict=True):
                if not math.isfinite(m):
                    ax.plot(xb, 0, marker="x", color=c, ms=5, mew=1.3, clip_on=False)
        thr = [target.get((fam.name, lb), math.nan) for lb in fam.labels]
        ax.hlines(thr, [v - 0.45 for v in xs], [v + 0.45 for v in xs], colors="black", linestyles="--", lw=0.9)
        ax.set_ylim(bottom=0)
        ax.set_xlim(-0.6, len(xs) - 0.4)
        unit = "q2_0 [rad], q2dot_0 [rad/s]" if fam.pair else f"{fam.name} [{fam.unit}]"
        ax.set_xlabel(unit, fontsize=7.2, labelpad=1)
        ax.set_title(f"{fam.name}{', random' if fam.random else ''}", fontsize=8.6, loc="left")
        tidy(ax)
        ax.set_xticks(xs, ticks, fontsize=6.0, rotation=40 if fam.pair else 0)
    _legend(fig, result, [Line2D([], [], color="black", ls="--", lw=0.9, label="target")])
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
    return [scores_page(result), family_page(result.references, {rule: result.scores(rule)[1] for rule in RULES},
                                             result.target(), "this sweep"),
            success_page(result, "swing"), success_page(result, "combined"), curves_page(result), task1_page(result)]


def page_titles() -> list[str]:
    """The titles of the report's pages, in order."""
    return [SCORES_TITLE, FAMILY_TITLE, *SUCCESS_TITLES.values(), PEAK_TITLE, TASK1_TITLE]


def build_sweep_report(result: SweepResult, path: str | Path) -> int:
    """Write ``sweep.pdf`` at ``path`` atomically; returns the number of pages."""
    from workbench.report.build import write_pdf

    return write_pdf(path, sweep_pages(result), "Robustness sweep", ", ".join(result.references), result)
