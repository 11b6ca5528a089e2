"""The paper's figure set, one column per reference: platform swing, task-1 behaviour, arm joints,
the commanded elbow references."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from matplotlib.figure import Figure

from workbench.report.format import (
    MAX_COLUMNS,
    PALETTE,
    chunks,
    first,
    fmt_q2,
    new_page,
    no_data,
    no_trace_text,
    panel_title,
    plot_line,
    qcol,
    tidy,
)
from workbench.report.format import colours as ref_colours

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult, EpisodeOutcome

Q1, Q2, Q3, Q4, Q5, Q6, Q7, Q8, Q9, Q10 = (qcol(k) for k in range(1, 11))
#: the page families of :func:`figure_set`, in order
FIGURE_SET = ("Platform swing", "Task-1 behaviour", "Manipulator joints", "Commanded q5_ref, q7_ref")


def column_pages(result: CompareResult, title: str, subtitle: str, rows: list[str],
                 draw: Any, sharey: bool = True) -> list[Figure]:
    """One page per group of references: a column each, the rows drawn by ``draw(ax, row, ref, eps)``.

    Each panel is titled with its row (left) and carries its legend above it (right); the
    reference's name heads its column; a reference without any trace gets one panel saying why.
    ``sharey``: a row's panels share the first one's y axis (else each panel is scaled to its own data).
    """
    pages = []
    refs = result.references
    by = result.by_reference()
    colours = ref_colours(result)
    for chunk in chunks(refs, MAX_COLUMNS):
        fig = new_page(title, subtitle)
        grid = fig.add_gridspec(len(rows), len(chunk), left=0.055, right=0.9, top=0.845, bottom=0.07,
                                hspace=0.42 if len(rows) < 5 else 0.36, wspace=0.12 if sharey else 0.3)
        axes: list[list[Any]] = [[] for _ in rows]
        for j, r in enumerate(chunk):
            if not any(e.has_trace for e in by[r.name]):
                ax = fig.add_subplot(grid[:, j])
                no_data(ax, no_trace_text(first(by[r.name])), width=max(24, 100 // len(chunk)))
                ax.set_facecolor("#f6f6f6")
                for side in ax.spines.values():
                    side.set_visible(False)
            for i, row in enumerate(rows):
                if not any(e.has_trace for e in by[r.name]):
                    break
                share = axes[i][0] if (sharey and axes[i]) else None
                ax = fig.add_subplot(grid[i, j], sharey=share)
                draw(ax, row, r, by[r.name])
                panel_title(ax, row, fontsize=8, pad=3)
                tidy(ax)
                if axes[i] and sharey:
                    ax.tick_params(labelleft=False)
                if i == len(rows) - 1:
                    ax.set_xlabel("t [s]", fontsize=8)
                else:
                    ax.tick_params(labelbottom=False)
                axes[i].append(ax)
            box = grid[0, j].get_position(fig)
            fig.text((box.x0 + box.x1) / 2, 0.875, r.name, ha="center", va="bottom", fontsize=11.5,
                     weight="bold", color=colours[r.name])
        for i, row_axes in enumerate(axes):  # one legend per row in the right margin (the same in every column)
            if row_axes:
                handles, labels = row_axes[-1].get_legend_handles_labels()
                if len(labels) > 1:
                    box = grid[i, 0].get_position(fig)
                    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(0.905, (box.y0 + box.y1) / 2),
                               fontsize=6.8, frameon=False, handlelength=1.6)
        pages.append(fig)
    return pages


def plot_rows(ax: Any, e: EpisodeOutcome | None, series: list[tuple[str, Any, dict[str, Any]]],
              duration: float, legend: bool) -> None:
    tr = e.trace() if e is not None else None
    if tr is None or not len(tr.t):
        no_data(ax, no_trace_text(e))
        return
    for label, f, style in series:
        plot_line(ax, tr.t, f(tr), label=label, **({"lw": 0.9} | style))
    ax.set_xlim(0, duration)
    if e is not None and e.status != "ok":
        ax.text(0.99, 0.04, e.status, transform=ax.transAxes, ha="right", fontsize=7, color="#b00")
    del legend  # the page draws one legend per row


def figure_set(result: CompareResult, titles: Sequence[str] | None = None) -> list[Figure]:
    """The paper's figures, one page family per title of :data:`FIGURE_SET` (``titles``: only those)."""
    wanted = FIGURE_SET if titles is None else tuple(titles)
    dur = result.config.base.duration_s
    q0 = fmt_q2(result.config.q2_0[0])
    pages: list[Figure] = []
    cyc = list(PALETTE)

    def platform(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = first(eps)
        if row.startswith("q1, q2, q3"):
            plot_rows(ax, e, [("q1", lambda tr: tr.q[:, Q1], {"color": cyc[0]}),
                              ("q2", lambda tr: tr.q[:, Q2], {"color": cyc[1]}),
                              ("q3", lambda tr: tr.q[:, Q3], {"color": cyc[2]})], dur, True)
        elif row.startswith("q1, q3"):
            plot_rows(ax, e, [("q1", lambda tr: tr.q[:, Q1] * 1e3, {"color": cyc[0]}),
                              ("q3", lambda tr: tr.q[:, Q3] * 1e3, {"color": cyc[2]})], dur, True)
        else:
            shown = False
            for k, ep in enumerate(eps):
                tr = ep.trace()
                if tr is None or not len(tr.t):
                    continue
                label = f"q2(0) = {fmt_q2(ep.scenario.q2_0)}" + ("" if ep.status == "ok" else f" ({ep.status})")
                plot_line(ax, tr.t, tr.q[:, Q2], lw=0.9, color=cyc[(k + 3) % len(cyc)], label=label)
                shown = True
            if shown:
                ax.set_xlim(0, dur)
            else:
                no_data(ax, no_trace_text(first(eps)))

    if "Platform swing" in wanted:
        pages += column_pages(result, "Platform swing",
                              f"The paper's figure 'swing-up behaviour of the platform' for each reference, "
                              f"q2(0) = {q0} rad (rows 1-2), and q2 from every initial angle (row 3, the paper's "
                              "last figure).",
                              ["q1, q2, q3 [rad]", "q1, q3 [mrad]", "q2 [rad] from every q2(0)"], platform)

    def task1(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = first(eps)
        f = {"y_e [mm]": lambda tr: tr.e1[:, 0] * 1e3, "phi [mrad]": lambda tr: tr.euler[:, 0] * 1e3,
             "theta [mrad]": lambda tr: tr.euler[:, 1] * 1e3, "psi [mrad]": lambda tr: tr.euler[:, 2] * 1e3,
             "q1 [mrad]": lambda tr: tr.q[:, Q1] * 1e3}[row]
        plot_rows(ax, e, [(row, f, {"color": "0.15"})], dur, False)

    if "Task-1 behaviour" in wanted:
        pages += column_pages(result, "Task-1 behaviour",
                              f"The first-priority task the swing must not disturb, q2(0) = {q0} rad: end-effector y "
                              "error, end-effector Euler angles about x, y, z (phi, theta, psi) of its deviation "
                              "R R_ref^T from the held home orientation (the absolute angles sit at the gimbal lock "
                              "theta = -pi/2), and platform yaw q1; each panel on its own y scale.",
                              ["y_e [mm]", "phi [mrad]", "theta [mrad]", "psi [mrad]", "q1 [mrad]"],
                              task1, sharey=False)

    def arm(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = first(eps)
        joints = (Q4, Q5, Q6, Q7) if row.startswith("q4") else (Q8, Q9, Q10)
        plot_rows(ax, e, [(f"q{j + 1}", (lambda tr, j=j: tr.q[:, j]), {"color": cyc[(j - Q4) % len(cyc)]})
                          for j in joints], dur, True)

    if "Manipulator joints" in wanted:
        pages += column_pages(result, "Manipulator joints",
                              f"Kinova joints q4..q7 (the swing is driven by q5 and q7) and the wrist q8..q10 (which "
                              f"keeps the end-effector's orientation), q2(0) = {q0} rad.",
                              ["q4..q7 [rad]", "q8..q10 [rad]"], arm)

    def commanded(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = first(eps)
        k, j = (0, Q5) if row.startswith("q5") else (1, Q7)
        name = "q5" if k == 0 else "q7"
        plot_rows(ax, e, [(f"{name}_ref\n(limited)", lambda tr: tr.ref[:, k], {"color": "#1f77b4"}),
                          ("asked for", lambda tr: tr.ref_raw[:, k], {"color": "0.55", "ls": "--", "lw": 0.8}),
                          (f"{name}\nmeasured", lambda tr: tr.q[:, j], {"color": "0.1", "ls": ":", "lw": 0.9})],
                  dur, True)
        base = result.config.base
        ax.axhline(base.ref_max, color="0.7", lw=0.6)
        ax.axhline(base.ref_min, color="0.7", lw=0.6)

    if "Commanded q5_ref, q7_ref" in wanted:
        pages += column_pages(result, "Commanded q5_ref, q7_ref",
                              "What each reference commanded (after the workbench's clamp to the bounds and its rate "
                              f"limit), what it asked for, and the joint's response; q2(0) = {q0} rad.",
                              ["q5 [rad]", "q7 [rad]"], commanded)
    return pages
