"""One overlay page per initial angle: every reference on the same axes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from workbench.paper import PAPER_AMPLITUDE
from workbench.report.format import colours as ref_colours
from workbench.report.format import fmt_q2, new_page, no_data, panel_title, plot_line, qcol, tidy

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult, EpisodeOutcome

Q1, Q2 = qcol(1), qcol(2)


def legend(fig: Figure, result: CompareResult, episodes: Sequence[EpisodeOutcome], y: float = 0.91) -> None:
    colours = ref_colours(result)
    handles = []
    for e in episodes:
        label = e.reference.name if e.status == "ok" else f"{e.reference.name} ({e.status})"
        handles.append(Line2D([], [], color=colours[e.reference.name], lw=2,
                              ls="-" if e.has_trace else ":", label=label))
    fig.legend(handles=handles, loc="upper left", ncol=min(7, len(handles)), fontsize=8.5, frameon=False,
               bbox_to_anchor=(0.025, y))


def overlay_page(result: CompareResult, q2_0: float) -> Figure:
    eps = [e for e in result.episodes if e.scenario.q2_0 == q2_0]
    fig = new_page(f"Overlays, q2(0) = {fmt_q2(q2_0)} rad",
                   "Every reference on the same axes: the swing (row 1), the task-1 error the swing must not "
                   "disturb (row 2), the platform wrench it costs (row 3).")
    colours = ref_colours(result)
    grid = fig.add_gridspec(3, 3, left=0.065, right=0.985, top=0.845, bottom=0.07, hspace=0.42, wspace=0.24)
    spec = [
        ("q2 [rad]", lambda tr: tr.q[:, Q2]),
        ("swing energy [J]", lambda tr: tr.energy),
        ("|q2| envelope [rad]", None),
        ("y_e [mm]", lambda tr: tr.e1[:, 0] * 1e3),
        ("orientation error |rotvec| [mrad]", lambda tr: np.linalg.norm(tr.e1[:, 1:4], axis=1) * 1e3),
        ("yaw q1 [mrad]", lambda tr: tr.q[:, Q1] * 1e3),
        ("F_x [N]", lambda tr: tr.u_p_applied[:, 0]),
        ("F_y [N]", lambda tr: tr.u_p_applied[:, 1]),
        ("tau_z [N m]", lambda tr: tr.u_p_applied[:, 2]),
    ]
    any_trace = any(e.has_trace for e in eps)
    for k, (label, f) in enumerate(spec):
        ax = fig.add_subplot(grid[k // 3, k % 3])
        panel_title(ax, label, fontsize=9)
        if not any_trace:
            no_data(ax, "no reference produced a trace for this initial angle")
            continue
        for e in eps:
            tr = e.trace()
            if tr is None or not len(tr.t):
                continue
            if f is None:
                env = np.maximum.accumulate(np.abs(tr.q[:, Q2]))
                plot_line(ax, tr.t, env, color=colours[e.reference.name], lw=1.2)
            else:
                plot_line(ax, tr.t, f(tr), color=colours[e.reference.name], lw=0.9, alpha=0.9)
        if f is None:
            ax.axhline(PAPER_AMPLITUDE, color="0.3", ls="--", lw=0.8)
            ax.text(0.01, PAPER_AMPLITUDE, f"{PAPER_AMPLITUDE:g} rad (paper)", transform=ax.get_yaxis_transform(),
                    fontsize=6.5, va="bottom", color="0.3")
        tidy(ax)
        ax.set_xlim(0, result.config.base.duration_s)
        if k >= 6:
            ax.set_xlabel("t [s]", fontsize=8)
    legend(fig, result, eps)
    return fig
