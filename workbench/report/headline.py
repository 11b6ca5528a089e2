"""The headline page: amplitude, task-1 error and thrust as bars, grouped by initial angle."""

from __future__ import annotations

from typing import TYPE_CHECKING

from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from workbench.analysis.metrics import finite
from workbench.paper import PAPER_AMPLITUDE
from workbench.report.format import colours as ref_colours
from workbench.report.format import fmt, fmt_q2, new_page, panel_title, tidy
from workbench.report.tables import Column

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult

#: the four panels; the first also shows the paper's amplitude
PANELS = (
    Column("peak |q2| [rad]  (larger is better)", lambda m: m.peak_q2_rad, best="max"),
    Column("task-1 error: y_e max [mm]", lambda m: m.task1.y_e_max_mm),
    Column("task-1 error: orientation max [mrad]", lambda m: m.task1.orientation_max_mrad),
    Column("platform thrust: impulse of |F| [N s]", lambda m: m.thrust.impulse_Ns),
)


def bars_page(result: CompareResult) -> Figure:
    fig = new_page("Headline: amplitude, task-1 error, thrust",
                   "Grouped by initial angle, one bar per reference; x: no result (the table gives the reason).")
    colours = ref_colours(result)
    refs = result.references
    q2s = list(result.config.q2_0)
    width = 0.8 / max(1, len(refs))
    grid = fig.add_gridspec(2, 2, left=0.07, right=0.98, top=0.83, bottom=0.08, hspace=0.38, wspace=0.18)
    by = {(e.reference.name, e.scenario.q2_0): e for e in result.episodes}
    for k, panel in enumerate(PANELS):
        ax = fig.add_subplot(grid[k // 2, k % 2])
        top = 0.0
        for i, r in enumerate(refs):
            for g, q in enumerate(q2s):
                e = by.get((r.name, q))
                v = panel.value(e.metrics) if e else None
                x = g - 0.4 + width * (i + 0.5)
                if finite(v):
                    hatch = None if e is not None and e.status == "ok" else "//"
                    ax.bar(x, v, width * 0.92, color=colours[r.name], hatch=hatch, edgecolor="white", lw=0.3)
                    ax.text(x, v, fmt(v), ha="center", va="bottom", fontsize=6.3, rotation=90 if len(refs) > 3 else 0)
                    top = max(top, v)
                else:
                    ax.plot(x, 0, marker="x", color=colours[r.name], ms=7, mew=1.8, clip_on=False)
        if k == 0:
            ax.axhline(PAPER_AMPLITUDE, color="0.3", ls="--", lw=0.9)
            top = max(top, PAPER_AMPLITUDE)
        ax.set_ylim(0, top * 1.18 if top > 0 else 1)
        ax.set_xticks(range(len(q2s)), [f"q2(0) = {fmt_q2(q)} rad" for q in q2s], fontsize=8)
        panel_title(ax, panel.header, fontsize=9.5)
        tidy(ax)
        ax.grid(axis="x", visible=False)
        ax.set_axisbelow(True)
    handles = [Patch(color=colours[r.name], label=r.name + ("" if r.error is None else " (not loaded)")) for r in refs]
    handles.append(Patch(facecolor="0.8", hatch="//", edgecolor="white", label="episode not ok (partial)"))
    handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9, label=f"paper's SAC: {PAPER_AMPLITUDE:g} rad"))
    fig.legend(handles=handles, loc="upper left", ncol=min(7, len(handles)), fontsize=8, frameon=False,
               bbox_to_anchor=(0.025, 0.91))
    return fig
