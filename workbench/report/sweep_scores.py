"""A sweep's scores per family as heatmaps, and its shared target in words: a page of the sweep's report
and, where a comparison read a sweep, of the comparison's (:func:`family_page`)."""

from __future__ import annotations

import math

from matplotlib.figure import Figure

from workbench.report.format import fmt, new_page

FAMILY_TITLE = "Robustness per family (sweep)"


def target_text(target: dict, short: bool = False) -> str:
    """The shared target in words (``settings["target"]`` of a sweep); ``short``: without its values."""
    if target.get("rule") == "optimum":
        if short:
            return f"{target.get('fraction'):g} x {target.get('reference')}'s nominal peak |q2| from the same q2(0)"
        bars = ", ".join(f"{fmt(v)} rad from {q}" for q, v in (target.get("target_rad") or {}).items())
        return (f"{target.get('fraction'):g} x the nominal peak |q2| of the optimum ({target.get('reference')}) from "
                f"the same initial angle: {bars}")
    if target.get("rule") == "fixed":
        vals = ", ".join(sorted({fmt(v) for v in (target.get("target_rad") or {}).values()}))
        return f"a fixed |q2| of {vals} rad" if short else f"a fixed peak |q2| of {vals} rad from every initial angle"
    return "the shared target"


def heatmap(ax, title: str, refs: list[str], families: list[str], scores: dict[str, dict[str, float]]) -> None:
    """``scores[ref][family]`` as coloured cells (0 red, 1 green), each with its value; a missing one grey."""
    import numpy as np
    from matplotlib import colormaps

    cmap = colormaps["RdYlGn"]
    grid = np.array([[scores.get(r, {}).get(f, math.nan) for f in families] for r in refs], dtype=float)
    shown = np.ma.masked_invalid(grid)
    ax.imshow(shown, cmap=cmap, vmin=-0.25, vmax=1.25, aspect="auto")  # pale ends: the values stay legible
    ax.set_facecolor("0.85")
    for i in range(len(refs)):
        for j in range(len(families)):
            v = grid[i, j]
            ax.text(j, i, fmt(v) if math.isfinite(v) else "n/a", ha="center", va="center", fontsize=7.2,
                    color="black")
    ax.set_xticks(range(len(families)), [f.replace("_", "\n", 1) for f in families], fontsize=6.8)
    ax.set_yticks(range(len(refs)), refs, fontsize=7.6)
    ax.tick_params(length=0)
    for side in ax.spines.values():
        side.set_visible(False)
    ax.set_title(title, fontsize=9.2, loc="left")


def family_page(refs: list[str], families: dict[str, dict[str, dict[str, float]]], target: dict,
                source: str) -> Figure:
    """Each reference's score per family and rule (a sweep's ``family_scores``), as heatmaps: the swing score
    (the shared target reached) and the combined one (also task 1 kept, no divergence)."""
    fig = new_page(FAMILY_TITLE, f"From {source}. Each cell: the family's score, the mean over its levels of the "
                   "share of seeds that succeeded (1: every perturbed episode of that family succeeded). The target, "
                   f"shared by all references: {target_text(target)}. Left: the swing alone; right: also task 1 kept "
                   "within its goals and nothing diverged.")
    fams: list[str] = []
    for rule in ("swing", "combined"):
        for ref in refs:
            for f in families.get(rule, {}).get(ref, {}):
                if f not in fams:
                    fams.append(f)
    h = min(0.7, 0.07 * (len(refs) + 2))
    for k, (rule, title) in enumerate((("swing", "swing: reached the target"),
                                       ("combined", "all: reached it, kept task 1, survived"))):
        ax = fig.add_axes((0.09 + 0.47 * k, 0.84 - h, 0.41, h))
        heatmap(ax, title, refs, fams, families.get(rule, {}))
        if k:
            ax.set_yticks(range(len(refs)), [""] * len(refs))
    return fig
