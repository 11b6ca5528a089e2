"""A page per predictive reference: the swing its plans predicted at a few instants against the realised one.

A reference whose ``episode_stats()`` holds ``predictions`` (a list of ``{"t_s", "interval_s", "q2_rad"}``:
the instant of a plan, its node spacing and its predicted ``q2`` at the nodes; ``mpc`` does) gets one
page: per initial angle, the realised ``q2`` with each predicted horizon drawn over it (row 1), and the
realised minus predicted ``q2`` against the time ahead (row 2).  Row 2 holds the model's error and the
later plans' departures from this one together: the realised motion follows each plan for one period only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from workbench.report.format import fmt_q2, new_page, no_data, panel_title, plot_line, qcol, tidy

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult, EpisodeOutcome

Q2 = qcol(2)
#: the colours of the successive instants
INSTANT_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e")


def predictions_of(episode: EpisodeOutcome) -> list[dict[str, Any]]:
    """The well-formed predictions an episode's reference reported (others are skipped)."""
    stats = episode.metrics.reference_stats or {}
    out = []
    for p in stats.get("predictions") or []:
        try:
            t0, h, q2 = float(p["t_s"]), float(p["interval_s"]), np.asarray(p["q2_rad"], dtype=float)
        except (KeyError, TypeError, ValueError):
            continue
        if h > 0 and q2.ndim == 1 and q2.size >= 2 and np.all(np.isfinite(q2)):
            out.append({"t_s": t0, "interval_s": h, "q2_rad": q2})
    return out


def predicting_references(result: CompareResult) -> list[str]:
    """The references of the comparison with predictions in at least one episode, in the comparison's order."""
    names = {e.reference.name for e in result.episodes if predictions_of(e)}
    return [r.name for r in result.references if r.name in names]


def page_title(name: str) -> str:
    return f"{name}: predicted against realised swing"


def prediction_page(result: CompareResult, name: str) -> Figure:
    """The page of reference ``name`` (module docstring)."""
    eps = [e for e in result.episodes if e.reference.name == name]
    fig = new_page(page_title(name),
                   "Row 1: the realised q2 (grey) and the q2 each plan predicted from its instant (colour, dashed; "
                   "a dot where it starts). Row 2: realised minus predicted q2 against the time ahead of the plan; "
                   "it holds the model's error and the later plans' changes (a plan is replaced one period after "
                   "it starts).")
    n = max(1, len(eps))
    grid = fig.add_gridspec(2, n, left=0.07, right=0.985, top=0.8, bottom=0.08, hspace=0.38, wspace=0.25)
    for col, e in enumerate(eps):
        top, bottom = fig.add_subplot(grid[0, col]), fig.add_subplot(grid[1, col])
        panel_title(top, f"q2(0) = {fmt_q2(e.scenario.q2_0)} rad", fontsize=9)
        panel_title(bottom, "realised - predicted q2 [rad]", fontsize=9)
        tr = e.trace()
        preds = predictions_of(e)
        if tr is None or not len(tr.t) or not preds:
            for ax in (top, bottom):
                no_data(ax, "no trace or no predictions for this episode")
            continue
        plot_line(top, tr.t, tr.q[:, Q2], color="0.55", lw=0.9)
        for i, p in enumerate(preds):
            colour = INSTANT_COLOURS[i % len(INSTANT_COLOURS)]
            ahead = np.arange(p["q2_rad"].size) * p["interval_s"]
            t = p["t_s"] + ahead
            top.plot(t, p["q2_rad"], ls="--", lw=1.4, color=colour)
            top.plot(t[:1], p["q2_rad"][:1], "o", ms=3.5, color=colour)
            inside = t <= tr.t[-1]
            realised = np.interp(t[inside], tr.t, tr.q[:, Q2])
            bottom.plot(ahead[inside], realised - p["q2_rad"][inside], lw=1.2, color=colour, marker=".", ms=3)
        bottom.axhline(0.0, color="0.3", lw=0.6)
        top.set_xlim(0, result.config.base.duration_s)
        top.set_xlabel("t [s]", fontsize=8)
        bottom.set_xlabel("time ahead of the plan [s]", fontsize=8)
        if col == 0:
            top.set_ylabel("q2 [rad]", fontsize=8)
        tidy(top)
        tidy(bottom)
    instants = sorted({round(p["t_s"], 3) for e in eps for p in predictions_of(e)})
    handles = [Line2D([], [], color="0.55", lw=1.2, label="realised q2")]
    handles += [Line2D([], [], color=INSTANT_COLOURS[i % len(INSTANT_COLOURS)], ls="--", lw=1.4,
                       label=f"plan from t = {t:g} s") for i, t in enumerate(instants)]
    fig.legend(handles=handles, loc="upper left", ncol=len(handles), fontsize=8.5, frameon=False,
               bbox_to_anchor=(0.025, 0.885))
    return fig


__all__ = ["predicting_references", "prediction_page", "predictions_of", "page_title"]
