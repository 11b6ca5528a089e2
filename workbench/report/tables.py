"""The comparison tables: one row per reference and initial angle, the numbers of ``metrics.json``.

Every cell is formatted by :func:`~workbench.report.format.fmt` from the very metrics the
JSON is written from; the columns are :data:`TABLES`.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from workbench.paper import PAPER_AMPLITUDE
from workbench.report.format import MONO, chunks, fmt, fmt_q2, new_page, reason_text, status_colour, thrust_basis
from workbench.report.sweep_scores import target_text

if TYPE_CHECKING:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.results.compare import CompareResult

MAX_TABLE_ROWS = 12  # rows of one table on the comparison page before it is split
ROW_HEADERS = ("reference", "q2(0)\n[rad]")


@dataclass(frozen=True)
class Column:
    """One numeric column: its header, its value in an episode's metrics, how it is ranked.

    ``best``: ``"max"`` or ``"min"`` is drawn bold per initial angle, ``None`` is not ranked;
    ``limit_ratio``: a value above 1 (a Kinova limit exceeded) is drawn red.
    """

    header: str
    value: Callable[[EpisodeMetrics], float | None]
    best: str | None = "min"
    limit_ratio: bool = False


THRUST_TABLE = "Platform thrust (delivered wrench)"

#: the comparison tables: (title, columns); ``{optimum}`` in a header is the optimum reference's name
TABLES: list[tuple[str, list[Column]]] = [
    ("Swing and limits", [
        Column("peak |q2|\n[rad]", lambda m: m.peak_q2_rad, best="max"),
        Column(f"time to {PAPER_AMPLITUDE:g} rad\n[s]",
               lambda m: m.time_to_reach.t_s if m.time_to_reach is not None else None),
        Column("optimality gap\n(peak / {optimum})", lambda m: m.optimality_gap, best="max"),
        Column("q2(end)\n[rad]", lambda m: m.q2_at_end_rad, best=None),
        Column("energy gain\n[J]", lambda m: m.energy_gain_J, best="max"),
        Column("torque peak\n/ Kinova limit", lambda m: m.limits.torque_peak_ratio, best=None, limit_ratio=True),
        Column("speed peak\n/ Kinova limit", lambda m: m.limits.speed_peak_ratio, best=None, limit_ratio=True),
        Column("saturated\nfraction", lambda m: m.limits.saturated_fraction, best=None),
    ]),
    ("Task-1 error (priority 1: end-effector y, orientation, platform yaw)", [
        Column("y_e max\n[mm]", lambda m: m.task1.y_e_max_mm),
        Column("y_e RMS\n[mm]", lambda m: m.task1.y_e_rms_mm),
        Column("orientation max\n[mrad]", lambda m: m.task1.orientation_max_mrad),
        Column("orientation RMS\n[mrad]", lambda m: m.task1.orientation_rms_mrad),
        Column("yaw max\n[mrad]", lambda m: m.task1.yaw_max_mrad),
        Column("yaw RMS\n[mrad]", lambda m: m.task1.yaw_rms_mrad),
    ]),
    (THRUST_TABLE, [
        Column("F_x RMS\n[N]", lambda m: m.thrust.Fx_rms_N),
        Column("F_x peak\n[N]", lambda m: m.thrust.Fx_peak_N),
        Column("F_y RMS\n[N]", lambda m: m.thrust.Fy_rms_N),
        Column("F_y peak\n[N]", lambda m: m.thrust.Fy_peak_N),
        Column("tau_z RMS\n[N m]", lambda m: m.thrust.tau_z_rms_Nm),
        Column("tau_z peak\n[N m]", lambda m: m.thrust.tau_z_peak_Nm),
        Column("impulse |F|\n[N s]", lambda m: m.thrust.impulse_Ns),
    ]),
]


def table_rows(result: CompareResult, columns: Sequence[Column], status: bool,
               notes: dict[str, int]) -> tuple[list[str], list[list[str]], list[str]]:
    """Header, cell strings and row colours of one comparison table."""
    optimum = result.optimum()
    names = {"optimum": optimum.name if optimum is not None else "optimum"}
    header = list(ROW_HEADERS) + (["status"] if status else []) + [c.header.format(**names) for c in columns]
    rows, colours = [], []
    for e in result.episodes:
        row = [e.reference.name, fmt_q2(e.scenario.q2_0)]
        if status:
            label = e.status
            if e.status != "ok":
                key = f"{e.reference.name}: {reason_text(e)}"
                notes.setdefault(key, len(notes) + 1)
                label += f" [{notes[key]}]"
            row.append(label)
        row += [fmt(c.value(e.metrics)) for c in columns]
        rows.append(row)
        colours.append(status_colour(e.status))
    return header, rows, colours


def _best(rows: list[list[str]], col: int, groups: list[float], larger: bool) -> set[int]:
    """Rows holding the best value of column ``col`` within each initial angle."""
    best: dict[float, tuple[float, int]] = {}
    for i, (row, g) in enumerate(zip(rows, groups, strict=True)):
        try:
            v = float(row[col])
        except ValueError:
            continue
        key = -v if larger else v
        if g not in best or key < best[g][0]:
            best[g] = (key, i)
    return {i for _, i in best.values()}


def draw_table(ax: Any, title: str, header: list[str], rows: list[list[str]], status_colours: list[str],
               widths: list[float], best: dict[int, set[int]] | None = None, status_col: int | None = None,
               fontsize: float = 7.2, warn: dict[int, set[int]] | None = None, row_in: float = 0.24,
               note: str = "") -> None:
    """A plain table in axes coordinates; text drawn row by row (the PDF keeps that order).

    ``best``: cells drawn bold; ``warn``: cells drawn red; rows at most ``row_in`` inches high;
    ``note``: one line on the title's line, right-aligned.
    """
    ax.set_axis_off()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    n = len(rows)
    head_h = 2.3
    height_in = ax.get_position().height * ax.figure.get_figheight()
    unit = min(1.0 / (n + head_h + 1.2), row_in / height_in)
    ax.text(0.0, 1.0, title, fontsize=9.5, weight="bold", va="top")
    if note:
        ax.text(1.0, 1.0, note, fontsize=7.6, va="top", ha="right", color="0.25", style="italic")
    top = 1.0 - 1.2 * unit
    xs = np.concatenate([[0.0], np.cumsum(widths) / np.sum(widths)])
    ax.add_patch(Rectangle((0, top - head_h * unit), 1, head_h * unit, facecolor="#e6e6ee", edgecolor="none"))
    for j, h in enumerate(header):
        ax.text((xs[j] + xs[j + 1]) / 2, top - head_h * unit / 2, h, ha="center", va="center",
                fontsize=fontsize * 0.95, weight="bold", linespacing=1.1)
    y = top - head_h * unit
    for i, row in enumerate(rows):
        if i % 2:
            ax.add_patch(Rectangle((0, y - unit), 1, unit, facecolor="#f5f5f5", edgecolor="none"))
        if status_col is not None:
            ax.add_patch(Rectangle((xs[status_col], y - unit), xs[status_col + 1] - xs[status_col], unit,
                                   facecolor=status_colours[i], edgecolor="none"))
        for j, cell in enumerate(row):
            bold = best is not None and j in best and i in best[j]
            red = warn is not None and j in warn and i in warn[j]
            ax.text((xs[j] + xs[j + 1]) / 2 if j else xs[0] + 0.005, y - unit / 2, cell,
                    ha="center" if j else "left", va="center", fontsize=fontsize,
                    weight="bold" if bold else "normal", color="#c00000" if red else "black")
        y -= unit
    ax.plot([0, 1], [top, top], color="0.3", lw=0.8)
    ax.plot([0, 1], [top - head_h * unit] * 2, color="0.3", lw=0.6)
    ax.plot([0, 1], [y, y], color="0.3", lw=0.8)


def robustness_columns(result: CompareResult) -> list[Column]:
    """The sweep's scores of each row's reference (``workbench sweep``; bold: the best): its swing score (the
    shared target reached) and its robustness score (the combined rule: survived, reached the target, kept
    task 1)."""
    scores = result.robustness or {}
    cols = [Column("robustness\n(sweep, all)", lambda m: scores.get(m.reference), best="max")]
    sweep = getattr(result, "sweep", None)
    swing = sweep.rules.get("swing") if sweep is not None else None
    if swing:
        cols.insert(0, Column("swing score\n(sweep)", lambda m: swing.get(m.reference), best="max"))
    return cols


def sweep_note(result: CompareResult) -> str:
    """Which rule made the sweep's columns (the shared target, in words)."""
    if not getattr(result, "robustness", None):
        return ""
    sweep = getattr(result, "sweep", None)
    bar = target_text(sweep.target if sweep is not None else {}, short=True)
    return (f"sweep columns: one target for all ({bar}); swing: share of perturbed episodes that reached it; "
            "all: also kept task 1, no divergence")


def tables_of(result: CompareResult) -> list[tuple[str, list[Column]]]:
    """:data:`TABLES`, the first with the sweep's columns where the comparison found a sweep's scores."""
    if not getattr(result, "robustness", None):
        return TABLES
    (title, columns), *rest = TABLES
    return [(title, [*columns, *robustness_columns(result)]), *rest]


def table_page_count(result: CompareResult) -> int:
    """One page for a few rows; else each table on its own pages of at most twice ``MAX_TABLE_ROWS``."""
    rows = len(result.episodes)
    return 1 if rows <= MAX_TABLE_ROWS else len(TABLES) * len(chunks(range(rows), 2 * MAX_TABLE_ROWS))


def table_pages(result: CompareResult) -> list[Figure]:
    notes: dict[str, int] = {}
    groups = [e.scenario.q2_0 for e in result.episodes]
    built = []
    for k, (title, columns) in enumerate(tables_of(result)):
        header, rows, colours = table_rows(result, columns, status=(k == 0), notes=notes)
        offset = len(ROW_HEADERS) + (1 if k == 0 else 0)
        best = {offset + j: _best(rows, offset + j, groups, c.best == "max")
                for j, c in enumerate(columns) if c.best is not None}
        widths = [1.5, 0.8] + ([1.25] if k == 0 else []) + [1.0] * len(columns)
        warn = {offset + j: {i for i, e in enumerate(result.episodes)
                             if (v := c.value(e.metrics)) is not None and v > 1.0}
                for j, c in enumerate(columns) if c.limit_ratio}
        built.append((title, header, rows, colours, widths, best, 2 if k == 0 else None, warn))
    controller = getattr(result.config.base, "controller", "nominal")
    subtitle = (f"One row per reference and initial angle, each under the {controller} controller; the numbers are "
                "those of metrics.json. Bold: best of that initial angle (largest swing, smallest error or thrust). "
                "Red: a Kinova torque or speed limit exceeded.")
    notes_of = {THRUST_TABLE: thrust_basis(result, short=True), TABLES[0][0]: sweep_note(result)}
    pages: list[Figure] = []
    n = len(result.episodes)
    if n <= MAX_TABLE_ROWS:
        fig = new_page("Comparison table", subtitle)
        heights = [n + 3.5] * 3
        total = sum(heights)
        top = 0.89
        avail = 0.89 - (0.2 if notes else 0.06)
        for title, header, rows, colours, widths, best, sc, warn in built:
            h = avail * (n + 3.5) / total
            ax = fig.add_axes((0.03, top - h, 0.94, h - 0.012))
            draw_table(ax, title, header, rows, colours, widths, best, sc, warn=warn, note=notes_of.get(title, ""))
            top -= h
        pages.append(fig)
    else:
        for title, header, rows, colours, widths, best, sc, warn in built:
            for start in range(0, n, 2 * MAX_TABLE_ROWS):
                sl = slice(start, start + 2 * MAX_TABLE_ROWS)
                fig = new_page("Comparison table", subtitle)
                ax = fig.add_axes((0.03, 0.2 if notes else 0.06, 0.94, 0.69 if notes else 0.83))
                b = {j: {i - start for i in s if start <= i < start + 2 * MAX_TABLE_ROWS} for j, s in best.items()}
                w = {j: {i - start for i in s if start <= i < start + 2 * MAX_TABLE_ROWS} for j, s in warn.items()}
                draw_table(ax, title, header, rows[sl], colours[sl], widths, b, sc, warn=w,
                           note=notes_of.get(title, ""))
                pages.append(fig)
    if notes:
        lines = []
        for text, i in sorted(notes.items(), key=lambda kv: kv[1]):
            lines += textwrap.wrap(f"[{i}] {text}", 190, subsequent_indent="     ")
        body = "\n".join(lines[:14] + (["..."] if len(lines) > 14 else []))
        for fig in pages:
            fig.text(0.03, 0.175, "Not ok:", fontsize=8, weight="bold", va="top")
            fig.text(0.03, 0.15, body, fontsize=6.8, va="top", family=MONO, linespacing=1.35)
    return pages
