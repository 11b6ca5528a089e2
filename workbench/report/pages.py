"""The comparison report: a multi-page PDF made with matplotlib, written atomically.

Pages (:func:`page_plan` lists them for a given result):

1. title: what ran; plant, controller and limit settings; swing-axis mode; provenance;
2. comparison tables (one row per reference and initial angle): swing and limits, task-1
   error, platform thrust; status and the reasons of failures;
3. the headline bar chart: amplitude, task-1 error (y_e, orientation), thrust impulse;
4. one overlay page per initial angle: q2(t) and swing energy; task-1 errors; platform wrench;
5. the paper's figure set with one column per reference: platform swing (q1, q2, q3 and q2
   from every initial angle), task-1 behaviour (y_e, phi, theta, psi, q1), arm joints
   (q4..q10), the commanded q5_ref/q7_ref;
6. for SAC, the mean episodic reward during training (``models/sac/reward_curve.csv``);
7. the filmstrip: MuJoCo frames at t = 0, 5.3, 8.1, 9.2, 12.9, 14.2 s (the paper's sequence);
8. the linearised analysis: the hanging equilibrium's modes (python-control) beside the
   simulated swing period.

Every number in the tables is formatted by :func:`fmt` from the very metrics objects written
to ``metrics.json`` (the columns are :data:`TABLES`).
"""

from __future__ import annotations

import csv
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter

from workbench.io import atomic_path

if TYPE_CHECKING:
    from workbench.compare import CompareResult, EpisodeOutcome

PAGE = (11.69, 8.27)  # A4 landscape [in]
MAX_COLUMNS = 4  # references side by side on one page
MAX_TABLE_ROWS = 12  # rows of one table on the comparison page before it is split
PLOT_POINTS = 2000
OK_COLOUR, BAD_COLOUR, WARN_COLOUR = "#d9f2d9", "#f8d0d0", "#fbeccb"
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
MONO = "DejaVu Sans Mono"

#: the comparison tables: (title, [(header, key path in the metrics object)])
TABLES: list[tuple[str, list[tuple[str, str]]]] = [
    ("Swing and limits", [
        ("peak |q2|\n[rad]", "peak_q2_rad"),
        ("time to 0.32 rad\n[s]", "time_to_reach.t_s"),
        ("optimality gap\n(peak / trajopt)", "optimality_gap"),
        ("q2(end)\n[rad]", "q2_at_end_rad"),
        ("energy gain\n[J]", "energy_gain_J"),
        ("torque peak\n/ Kinova limit", "limits.torque_peak_ratio"),
        ("speed peak\n/ Kinova limit", "limits.speed_peak_ratio"),
        ("saturated\nfraction", "limits.saturated_fraction"),
    ]),
    ("Task-1 error (priority 1: end-effector y, orientation, platform yaw)", [
        ("y_e max\n[mm]", "task1.y_e_max_mm"),
        ("y_e RMS\n[mm]", "task1.y_e_rms_mm"),
        ("orientation max\n[mrad]", "task1.orientation_max_mrad"),
        ("orientation RMS\n[mrad]", "task1.orientation_rms_mrad"),
        ("yaw max\n[mrad]", "task1.yaw_max_mrad"),
        ("yaw RMS\n[mrad]", "task1.yaw_rms_mrad"),
    ]),
    ("Platform thrust (delivered wrench)", [
        ("F_x RMS\n[N]", "thrust.Fx_rms_N"),
        ("F_x peak\n[N]", "thrust.Fx_peak_N"),
        ("F_y RMS\n[N]", "thrust.Fy_rms_N"),
        ("F_y peak\n[N]", "thrust.Fy_peak_N"),
        ("tau_z RMS\n[N m]", "thrust.tau_z_rms_Nm"),
        ("tau_z peak\n[N m]", "thrust.tau_z_peak_Nm"),
        ("impulse |F|\n[N s]", "thrust.impulse_Ns"),
    ]),
]
ROW_HEADERS = ("reference", "q2(0)\n[rad]")


# ----------------------------------------------------------------------------- formatting
def fmt(value: Any) -> str:
    """A table cell: three significant digits; ``n/a`` for missing or non-finite values."""
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return "n/a" if value is None or isinstance(value, (int, float)) else str(value)
    v = float(value)
    if not math.isfinite(v):
        return "n/a"
    if v == 0.0:
        return "0"
    if abs(v) >= 1e4 or abs(v) < 1e-3:
        return f"{v:.2e}"
    return f"{v:.3g}"


def fmt_q2(q2_0: float) -> str:
    """The initial angle as the row label shows it."""
    return f"{q2_0:g}"


def _get(m: dict[str, Any], path: str) -> Any:
    cur: Any = m
    for part in path.split("."):
        if not isinstance(cur, dict):
            return None
        cur = cur.get(part)
    return cur


def _ds(n: int, points: int = PLOT_POINTS) -> slice:
    return slice(None, None, max(1, n // points))


def _colours(result: CompareResult) -> dict[str, str]:
    return {r.name: PALETTE[i % len(PALETTE)] for i, r in enumerate(result.references)}


def _status_colour(status: str) -> str:
    return OK_COLOUR if status == "ok" else (WARN_COLOUR if status in ("diverged", "singular") else BAD_COLOUR)


def _new_page(title: str, subtitle: str = "") -> Figure:
    fig = Figure(figsize=PAGE)
    fig.text(0.03, 0.965, title, fontsize=15, weight="bold", va="top")
    if subtitle:
        fig.text(0.03, 0.928, "\n".join(textwrap.wrap(subtitle, 175)), fontsize=8.6, va="top", color="0.3",
                 linespacing=1.3)
    return fig


def _footer(fig: Figure, result: CompareResult, page: int) -> None:
    p = result.provenance
    fig.text(0.03, 0.012, f"swing-up workbench {p.get('project_version', '')} · commit "
             f"{str(p.get('git_commit', ''))[:10]} · {p.get('date_utc', '')}", fontsize=6.5, color="0.45")
    fig.text(0.97, 0.012, f"page {page}", fontsize=6.5, color="0.45", ha="right")


def _no_data(ax: Any, text: str, width: int = 40) -> None:
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(text, width)), transform=ax.transAxes, ha="center", va="center",
            fontsize=8, color="0.35")
    ax.set_xticks([])
    ax.set_yticks([])


def _reason_text(e: EpisodeOutcome) -> str:
    reason = e.metrics.get("reason") or ""
    return f"{e.status}: {reason}" if reason else e.status


# ----------------------------------------------------------------------------- page plan
def _chunks(seq: Sequence[Any], n: int) -> list[Sequence[Any]]:
    """``seq`` in as few pieces of at most ``n`` as possible, of balanced sizes."""
    if not seq:
        return [seq]
    pages = math.ceil(len(seq) / n)
    size = math.ceil(len(seq) / pages)
    return [seq[i:i + size] for i in range(0, len(seq), size)]


def page_plan(result: CompareResult) -> list[str]:
    """The titles of the report's pages, in order (what :func:`build_report` draws)."""
    n_refs = len(result.references)
    ref_pages = len(_chunks(range(n_refs), MAX_COLUMNS))
    rows = len(result.episodes)
    table_pages = 1 if rows <= MAX_TABLE_ROWS else len(TABLES) * len(_chunks(range(rows), 2 * MAX_TABLE_ROWS))
    plan = ["Swing-up comparison"]
    plan += ["Comparison table"] * table_pages
    plan += ["Headline: amplitude, task-1 error, thrust"]
    plan += [f"Overlays, q2(0) = {fmt_q2(q)} rad" for q in result.config.q2_0]
    for title in ("Platform swing", "Task-1 behaviour", "Manipulator joints", "Commanded q5_ref, q7_ref"):
        plan += [title] * ref_pages
    if any(r.is_sac for r in result.references):
        plan.append("SAC: mean episodic reward during training")
    film = result.filmstrip_episodes()
    plan += ["Filmstrip"] * (len(_chunks(film, MAX_COLUMNS)) if _frames_ok(result) else 1)
    plan.append("Linearised analysis")
    return plan


def _frames_ok(result: CompareResult) -> bool:
    return result.render.requested and result.render.unavailable is None


# ----------------------------------------------------------------------------- title page
def _settings(result: CompareResult) -> dict[str, Any]:
    from workbench.control import make_controller
    from workbench.plant.model import KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT, Plant, PlatformLimits

    base = result.config.base
    plant = Plant.load(platform_limits=PlatformLimits(base.platform_force_N, base.platform_torque_Nm))
    try:
        ctrl = make_controller(plant, mode=base.mode)
        gains = getattr(ctrl, "gains", None)
        cond = getattr(ctrl, "cond_limit", None)
        ctrl_name = type(ctrl).__name__
    except Exception:  # the settings page should never fail on an introspection detail
        gains, cond, ctrl_name = None, None, "?"
    model_path = Path(getattr(plant, "path", "") or "models/sam.xml")
    return {"plant": plant, "gains": gains, "cond_limit": cond, "controller": ctrl_name, "model": model_path,
            "torque_limit": KINOVA_TORQUE_LIMIT, "speed_limit": KINOVA_SPEED_LIMIT}


def _title_page(result: CompareResult) -> Figure:
    cfg, p = result.config, result.provenance
    base = cfg.base
    fig = _new_page("Swing-up comparison",
                    "References x initial angles on one plant: a cable-suspended aerial platform with a "
                    "Kinova Gen3, under the hierarchical whole-body controller (Das, Vu & Ott).")
    n_ok = sum(e.status == "ok" for e in result.episodes)
    ran = [
        "WHAT RAN",
        f"references     {', '.join(r.name for r in result.references)}",
        f"q2(0) [rad]    {', '.join(fmt_q2(q) for q in cfg.q2_0)}",
        f"episodes       {len(result.episodes)} ({n_ok} ok, {len(result.episodes) - n_ok} not ok)",
        f"duration       {base.duration_s:g} s at 1 kHz",
        f"swing axis     {base.mode}"
        + ("  (tau[q2] = 0 exactly)" if base.mode == "passive" else "  (F2[q2] = -(g2 + tau_u,2))"),
        f"limit profile  {base.limits}",
        f"seed           {base.seed}",
        f"jobs           {cfg.jobs} processes",
        f"wall time      {result.wall_s:.1f} s (episodes, analysis, frames)",
        "",
    ]
    for r in result.references:
        ran.append(f"{r.name:<14} {r.target or r.spec}")
        ran.append(f"{'':<14} {('rate ' + fmt(r.rate_hz) + ' Hz') if r.rate_hz else 'every 1 kHz step'}"
                   + (f"; NOT LOADED: {r.error}" if r.error else ""))
    s = _settings(result)
    plant, gains = s["plant"], s["gains"]
    setup = [
        "PLANT, CONTROLLER, LIMITS",
        f"model          {s['model'].name}, timestep {plant.dt * 1e3:g} ms",
        f"mass           {plant.total_mass():.3f} kg total, arm {plant.arm_mass():.3f} kg",
        f"platform       |F_x|,|F_y| <= {base.platform_force_N:g} N, |tau_z| <= {base.platform_torque_Nm:g} N m",
        f"controller     {s['controller']}, mode {base.mode}",
    ]
    if gains is not None:
        setup.append(f"gains          w1 {gains.omega1:g} rad/s (task 1), w2 {gains.omega2:g} rad/s "
                     f"(task 2), zeta {gains.zeta:g}")
    if s["cond_limit"]:
        setup.append(f"singular stop  cond(J_bar) > {s['cond_limit']:g}")
    setup += [
        f"references     q5_ref, q7_ref in [{base.ref_min:g}, {base.ref_max:g}] rad, "
        f"rate <= {base.rate_limit:g} rad/s",
        f"Kinova torque  {', '.join(f'{v:g}' for v in s['torque_limit'])} N m (q4..q10, saturated)",
        f"Kinova speed   {', '.join(f'{v:g}' for v in s['speed_limit'])} rad/s "
        + ("(reported)" if base.limits == "paper" else "(enforced where planned)"),
        f"paper's target {0.32:g} rad in 15 s (time-to-reach column)",
        "",
        "RENDERING",
    ]
    rend = result.render
    if not rend.requested:
        setup.append("skipped (--no-render)")
    elif rend.unavailable:
        setup += textwrap.wrap(f"no frames: {rend.unavailable}", 64)
    else:
        from workbench.sim.render import describe_backend

        setup.append(f"MUJOCO_GL={rend.backend}: {describe_backend(rend.backend or '')}")
        if rend.failures:
            setup += textwrap.wrap("tried first: " + "; ".join(f"{b}: {w}" for b, w in rend.failures.items()), 64)
    prov = ["PROVENANCE",
            f"project        swing-up-workbench {p.get('project_version')}",
            f"commit         {p.get('git_commit')}" + (" (uncommitted changes)" if p.get("git_dirty") else ""),
            f"date           {p.get('date_utc')}",
            f"host           {p['machine']['host']}",
            f"platform       {p['machine']['platform']}"]
    prov += textwrap.wrap(f"cpu            {p['machine']['cpu']} ({p['machine']['cpus']} usable)", 64,
                          subsequent_indent=" " * 15)
    if p.get("command"):
        prov += textwrap.wrap(f"command        {p['command']}", 64, subsequent_indent=" " * 15)
    prov.append("")
    prov.append("PACKAGES")
    prov += [f"{k:<18} {v}" for k, v in p["packages"].items()]
    fig.text(0.03, 0.87, "\n".join(ran), family=MONO, fontsize=7.6, va="top", linespacing=1.45)
    fig.text(0.03, 0.40, "\n".join(setup), family=MONO, fontsize=7.6, va="top", linespacing=1.45)
    fig.text(0.56, 0.87, "\n".join(prov), family=MONO, fontsize=7.6, va="top", linespacing=1.45)
    return fig


# ----------------------------------------------------------------------------- tables
def table_rows(result: CompareResult, columns: Sequence[tuple[str, str]], status: bool,
               notes: dict[str, int]) -> tuple[list[str], list[list[str]], list[str]]:
    """Header, cell strings and row colours of one comparison table."""
    header = list(ROW_HEADERS) + (["status"] if status else []) + [h for h, _ in columns]
    rows, colours = [], []
    for e in result.episodes:
        m = e.metrics
        row = [e.reference.name, fmt_q2(e.scenario.q2_0)]
        if status:
            label = e.status
            if e.status != "ok":
                key = f"{e.reference.name}: {_reason_text(e)}"
                notes.setdefault(key, len(notes) + 1)
                label += f" [{notes[key]}]"
            row.append(label)
        row += [fmt(_get(m, path)) for _, path in columns]
        rows.append(row)
        colours.append(_status_colour(e.status))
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
               fontsize: float = 7.2, warn: dict[int, set[int]] | None = None, row_in: float = 0.24) -> None:
    """A plain table in axes coordinates; text drawn row by row (the PDF keeps that order).

    ``best``: cells drawn bold; ``warn``: cells drawn red; rows at most ``row_in`` inches high.
    """
    ax.set_axis_off()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    n = len(rows)
    head_h = 2.3
    height_in = ax.get_position().height * ax.figure.get_figheight()
    unit = min(1.0 / (n + head_h + 1.2), row_in / height_in)
    ax.text(0.0, 1.0, title, fontsize=9.5, weight="bold", va="top")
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


#: larger is better (bold) for these columns; smaller for every other numeric column
_LARGER_BETTER = {"peak_q2_rad", "optimality_gap", "energy_gain_J"}
_NO_BEST = {"q2_at_end_rad", "limits.torque_peak_ratio", "limits.speed_peak_ratio", "limits.saturated_fraction"}
#: drawn red above 1 (a Kinova limit exceeded)
_LIMIT_RATIOS = {"limits.torque_peak_ratio", "limits.speed_peak_ratio"}


def _table_pages(result: CompareResult) -> list[Figure]:
    notes: dict[str, int] = {}
    groups = [e.scenario.q2_0 for e in result.episodes]
    built = []
    for k, (title, columns) in enumerate(TABLES):
        header, rows, colours = table_rows(result, columns, status=(k == 0), notes=notes)
        offset = len(ROW_HEADERS) + (1 if k == 0 else 0)
        best = {}
        for j, (_, path) in enumerate(columns):
            if path in _NO_BEST:
                continue
            best[offset + j] = _best(rows, offset + j, groups, path in _LARGER_BETTER)
        widths = [1.5, 0.8] + ([1.25] if k == 0 else []) + [1.0] * len(columns)
        warn = {offset + j: {i for i, e in enumerate(result.episodes)
                             if (v := _get(e.metrics, path)) is not None and isinstance(v, (int, float)) and v > 1.0}
                for j, (_, path) in enumerate(columns) if path in _LIMIT_RATIOS}
        built.append((title, header, rows, colours, widths, best, 2 if k == 0 else None, warn))
    subtitle = ("One row per reference and initial angle; the numbers are those of metrics.json. "
                "Bold: best of that initial angle (largest swing, smallest error or thrust). "
                "Red: a Kinova torque or speed limit exceeded.")
    pages: list[Figure] = []
    n = len(result.episodes)
    if n <= MAX_TABLE_ROWS:
        fig = _new_page("Comparison table", subtitle)
        heights = [n + 3.5] * 3
        total = sum(heights)
        top = 0.89
        avail = 0.89 - (0.2 if notes else 0.06)
        for title, header, rows, colours, widths, best, sc, warn in built:
            h = avail * (n + 3.5) / total
            ax = fig.add_axes((0.03, top - h, 0.94, h - 0.012))
            draw_table(ax, title, header, rows, colours, widths, best, sc, warn=warn)
            top -= h
        pages.append(fig)
    else:
        for title, header, rows, colours, widths, best, sc, warn in built:
            for start in range(0, n, 2 * MAX_TABLE_ROWS):
                sl = slice(start, start + 2 * MAX_TABLE_ROWS)
                fig = _new_page("Comparison table", subtitle)
                ax = fig.add_axes((0.03, 0.2 if notes else 0.06, 0.94, 0.69 if notes else 0.83))
                b = {j: {i - start for i in s if start <= i < start + 2 * MAX_TABLE_ROWS} for j, s in best.items()}
                w = {j: {i - start for i in s if start <= i < start + 2 * MAX_TABLE_ROWS} for j, s in warn.items()}
                draw_table(ax, title, header, rows[sl], colours[sl], widths, b, sc, warn=w)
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


# ----------------------------------------------------------------------------- headline bars
def _bars_page(result: CompareResult) -> Figure:
    fig = _new_page("Headline: amplitude, task-1 error, thrust",
                    "Grouped by initial angle, one bar per reference; x: no result (the table gives the reason).")
    colours = _colours(result)
    panels = [("peak |q2| [rad]  (larger is better)", "peak_q2_rad"),
              ("task-1 error: y_e max [mm]", "task1.y_e_max_mm"),
              ("task-1 error: orientation max [mrad]", "task1.orientation_max_mrad"),
              ("platform thrust: impulse of |F| [N s]", "thrust.impulse_Ns")]
    refs = result.references
    q2s = list(result.config.q2_0)
    width = 0.8 / max(1, len(refs))
    grid = fig.add_gridspec(2, 2, left=0.07, right=0.98, top=0.83, bottom=0.08, hspace=0.38, wspace=0.18)
    by = {(e.reference.name, e.scenario.q2_0): e for e in result.episodes}
    for k, (label, path) in enumerate(panels):
        ax = fig.add_subplot(grid[k // 2, k % 2])
        top = 0.0
        for i, r in enumerate(refs):
            for g, q in enumerate(q2s):
                e = by.get((r.name, q))
                v = _get(e.metrics, path) if e else None
                x = g - 0.4 + width * (i + 0.5)
                if isinstance(v, (int, float)) and math.isfinite(v):
                    hatch = None if e is not None and e.status == "ok" else "//"
                    ax.bar(x, v, width * 0.92, color=colours[r.name], hatch=hatch, edgecolor="white", lw=0.3)
                    ax.text(x, v, fmt(v), ha="center", va="bottom", fontsize=6.3, rotation=90 if len(refs) > 3 else 0)
                    top = max(top, v)
                else:
                    ax.plot(x, 0, marker="x", color=colours[r.name], ms=7, mew=1.8, clip_on=False)
        if path == "peak_q2_rad":
            ax.axhline(0.32, color="0.3", ls="--", lw=0.9)
            top = max(top, 0.32)
        ax.set_ylim(0, top * 1.18 if top > 0 else 1)
        ax.set_xticks(range(len(q2s)), [f"q2(0) = {fmt_q2(q)} rad" for q in q2s], fontsize=8)
        ax.set_title(label, fontsize=9.5, loc="left")
        _tidy(ax)
        ax.grid(axis="x", visible=False)
        ax.set_axisbelow(True)
    handles = [Patch(color=colours[r.name], label=r.name + ("" if r.error is None else " (not loaded)")) for r in refs]
    handles.append(Patch(facecolor="0.8", hatch="//", edgecolor="white", label="episode not ok (partial)"))
    handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9, label="paper's SAC: 0.32 rad"))
    fig.legend(handles=handles, loc="upper left", ncol=min(7, len(handles)), fontsize=8, frameon=False,
               bbox_to_anchor=(0.025, 0.91))
    return fig


# ----------------------------------------------------------------------------- overlays
def _legend(fig: Figure, result: CompareResult, episodes: Sequence[EpisodeOutcome], y: float = 0.91) -> None:
    colours = _colours(result)
    handles = []
    for e in episodes:
        label = e.reference.name if e.status == "ok" else f"{e.reference.name} ({e.status})"
        handles.append(Line2D([], [], color=colours[e.reference.name], lw=2,
                              ls="-" if e.has_trace else ":", label=label))
    fig.legend(handles=handles, loc="upper left", ncol=min(7, len(handles)), fontsize=8.5, frameon=False,
               bbox_to_anchor=(0.025, y))


def _overlay_page(result: CompareResult, q2_0: float) -> Figure:
    from workbench.plant.model import Q1, Q2

    eps = [e for e in result.episodes if e.scenario.q2_0 == q2_0]
    fig = _new_page(f"Overlays, q2(0) = {fmt_q2(q2_0)} rad",
                    "Every reference on the same axes: the swing (row 1), the task-1 error the swing must not "
                    "disturb (row 2), the platform wrench it costs (row 3).")
    colours = _colours(result)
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
        ax.set_title(label, fontsize=9, loc="left")
        if not any_trace:
            _no_data(ax, "no reference produced a trace for this initial angle")
            continue
        for e in eps:
            tr = e.trace()
            if tr is None or not len(tr.t):
                continue
            s = _ds(len(tr.t))
            if f is None:
                env = np.maximum.accumulate(np.abs(tr.q[:, Q2]))
                ax.plot(tr.t[s], env[s], color=colours[e.reference.name], lw=1.2)
            else:
                ax.plot(tr.t[s], f(tr)[s], color=colours[e.reference.name], lw=0.9, alpha=0.9)
        if f is None:
            ax.axhline(0.32, color="0.3", ls="--", lw=0.8)
            ax.text(0.01, 0.32, "0.32 rad (paper)", transform=ax.get_yaxis_transform(), fontsize=6.5,
                    va="bottom", color="0.3")
        _tidy(ax)
        ax.set_xlim(0, result.config.base.duration_s)
        if k >= 6:
            ax.set_xlabel("t [s]", fontsize=8)
    _legend(fig, result, eps)
    return fig


# ----------------------------------------------------------------------------- figure set
def _tidy(ax: Any) -> None:
    """Plain y tick labels (three significant digits, no offset text that would hit the titles)."""
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: "0" if v == 0 else f"{v:.3g}"))
    ax.tick_params(labelsize=7.2)
    ax.grid(alpha=0.3)


def _column_pages(result: CompareResult, title: str, subtitle: str, rows: list[str],
                  draw: Any, sharey: bool = True) -> list[Figure]:
    """One page per group of references: a column each, the rows drawn by ``draw(ax, row, ref, eps)``.

    Each panel is titled with its row (left) and carries its legend above it (right); the
    reference's name heads its column; a reference without any trace gets one panel saying why.
    """
    pages = []
    refs = result.references
    by = result.by_reference()
    colours = _colours(result)
    for chunk in _chunks(refs, MAX_COLUMNS):
        fig = _new_page(title, subtitle)
        grid = fig.add_gridspec(len(rows), len(chunk), left=0.055, right=0.9, top=0.845, bottom=0.07,
                                hspace=0.42 if len(rows) < 5 else 0.36, wspace=0.12)
        axes: list[list[Any]] = [[] for _ in rows]
        for j, r in enumerate(chunk):
            if not any(e.has_trace for e in by[r.name]):
                ax = fig.add_subplot(grid[:, j])
                _no_data(ax, _no_trace_text(_first(by[r.name])), width=max(24, 100 // len(chunk)))
                ax.set_facecolor("#f6f6f6")
                for side in ax.spines.values():
                    side.set_visible(False)
            for i, row in enumerate(rows):
                if not any(e.has_trace for e in by[r.name]):
                    break
                share = axes[i][0] if (sharey and axes[i]) else None
                ax = fig.add_subplot(grid[i, j], sharey=share)
                draw(ax, row, r, by[r.name])
                ax.set_title(row, fontsize=8, loc="left", pad=3)
                _tidy(ax)
                if axes[i]:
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


def _first(eps: Sequence[EpisodeOutcome]) -> EpisodeOutcome | None:
    return next((e for e in eps if e.scenario_index == 0), None)


def _no_trace_text(e: EpisodeOutcome | None) -> str:
    if e is None:
        return "not run"
    return f"no trace: {_reason_text(e)}"


def _plot_rows(ax: Any, e: EpisodeOutcome | None, series: list[tuple[str, Any, dict[str, Any]]],
               duration: float, legend: bool) -> None:
    tr = e.trace() if e is not None else None
    if tr is None or not len(tr.t):
        _no_data(ax, _no_trace_text(e))
        return
    s = _ds(len(tr.t))
    for label, f, style in series:
        ax.plot(tr.t[s], f(tr)[s], label=label, **({"lw": 0.9} | style))
    ax.set_xlim(0, duration)
    if e is not None and e.status != "ok":
        ax.text(0.99, 0.04, e.status, transform=ax.transAxes, ha="right", fontsize=7, color="#b00")
    del legend  # the page draws one legend per row


def _figure_set(result: CompareResult) -> list[Figure]:
    from workbench.plant.model import Q1, Q2, Q3, Q4, Q5, Q6, Q7, Q8, Q9, Q10

    dur = result.config.base.duration_s
    q0 = fmt_q2(result.config.q2_0[0])
    pages: list[Figure] = []
    cyc = list(PALETTE)

    def platform(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = _first(eps)
        if row.startswith("q1, q2, q3"):
            _plot_rows(ax, e, [("q1", lambda tr: tr.q[:, Q1], {"color": cyc[0]}),
                               ("q2", lambda tr: tr.q[:, Q2], {"color": cyc[1]}),
                               ("q3", lambda tr: tr.q[:, Q3], {"color": cyc[2]})], dur, True)
        elif row.startswith("q1, q3"):
            _plot_rows(ax, e, [("q1", lambda tr: tr.q[:, Q1] * 1e3, {"color": cyc[0]}),
                               ("q3", lambda tr: tr.q[:, Q3] * 1e3, {"color": cyc[2]})], dur, True)
        else:
            shown = False
            for k, ep in enumerate(eps):
                tr = ep.trace()
                if tr is None or not len(tr.t):
                    continue
                s = _ds(len(tr.t))
                ax.plot(tr.t[s], tr.q[s, Q2], lw=0.9, color=cyc[(k + 3) % len(cyc)],
                        label=f"q2(0) = {fmt_q2(ep.scenario.q2_0)}" + ("" if ep.status == "ok" else f" ({ep.status})"))
                shown = True
            if shown:
                ax.set_xlim(0, dur)
            else:
                _no_data(ax, _no_trace_text(_first(eps)))

    pages += _column_pages(result, "Platform swing",
                           f"The paper's figure 'swing-up behaviour of the platform' for each reference, q2(0) = {q0} "
                           "rad (rows 1-2), and q2 from every initial angle (row 3, the paper's last figure).",
                           ["q1, q2, q3 [rad]", "q1, q3 [mrad]", "q2 [rad] from every q2(0)"], platform)

    def task1(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = _first(eps)
        f = {"y_e [mm]": lambda tr: tr.e1[:, 0] * 1e3, "phi [mrad]": lambda tr: tr.euler[:, 0] * 1e3,
             "theta [mrad]": lambda tr: tr.euler[:, 1] * 1e3, "psi [mrad]": lambda tr: tr.euler[:, 2] * 1e3,
             "q1 [mrad]": lambda tr: tr.q[:, Q1] * 1e3}[row]
        _plot_rows(ax, e, [(row, f, {"color": "0.15"})], dur, False)

    pages += _column_pages(result, "Task-1 behaviour",
                           f"The first-priority task the swing must not disturb, q2(0) = {q0} rad: end-effector y "
                           "error, end-effector Euler angles about x, y, z (phi, theta, psi) of its deviation "
                           "R R_ref^T from the held home orientation (the absolute angles sit at the gimbal lock "
                           "theta = -pi/2), and platform yaw q1.",
                           ["y_e [mm]", "phi [mrad]", "theta [mrad]", "psi [mrad]", "q1 [mrad]"],
                           task1)

    def arm(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = _first(eps)
        joints = (Q4, Q5, Q6, Q7) if row.startswith("q4") else (Q8, Q9, Q10)
        _plot_rows(ax, e, [(f"q{j + 1}", (lambda tr, j=j: tr.q[:, j]), {"color": cyc[(j - Q4) % len(cyc)]})
                           for j in joints], dur, True)

    pages += _column_pages(result, "Manipulator joints",
                           f"Kinova joints q4..q7 (the swing is driven by q5 and q7) and the wrist q8..q10 (which "
                           f"keeps the end-effector's orientation), q2(0) = {q0} rad.",
                           ["q4..q7 [rad]", "q8..q10 [rad]"], arm)

    def commanded(ax: Any, row: str, r: Any, eps: list[EpisodeOutcome]) -> None:
        e = _first(eps)
        k, j = (0, Q5) if row.startswith("q5") else (1, Q7)
        name = "q5" if k == 0 else "q7"
        _plot_rows(ax, e, [(f"{name}_ref\n(limited)", lambda tr: tr.ref[:, k], {"color": "#1f77b4"}),
                           ("asked for", lambda tr: tr.ref_raw[:, k], {"color": "0.55", "ls": "--", "lw": 0.8}),
                           (f"{name}\nmeasured", lambda tr: tr.q[:, j], {"color": "0.1", "ls": ":", "lw": 0.9})],
                   dur, True)
        base = result.config.base
        ax.axhline(base.ref_max, color="0.7", lw=0.6)
        ax.axhline(base.ref_min, color="0.7", lw=0.6)

    pages += _column_pages(result, "Commanded q5_ref, q7_ref",
                           "What each reference commanded (after the workbench's clamp to the bounds and its rate "
                           f"limit), what it asked for, and the joint's response; q2(0) = {q0} rad.",
                           ["q5 [rad]", "q7 [rad]"], commanded)
    return pages


# ----------------------------------------------------------------------------- SAC reward
def reward_curve_path() -> Path:
    from workbench.paths import MODELS_DIR

    return MODELS_DIR / "sac" / "reward_curve.csv"


def read_reward_curve(path: Path) -> dict[str, np.ndarray]:
    """``timesteps, episodes, wall_s, mean_episode_reward`` columns of the training curve."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = ("timesteps", "episodes", "wall_s", "mean_episode_reward")
    missing = [c for c in cols if rows and c not in rows[0]]
    if not rows or missing:
        raise ValueError(f"{path.name}: {'no rows' if not rows else 'missing columns ' + ', '.join(missing)}")
    return {c: np.array([float(r[c]) for r in rows]) for c in cols}


def _sac_metadata() -> list[str]:
    import json

    d = reward_curve_path().parent
    for name in ("metadata.json", "meta.json", "training.json"):
        f = d / name
        if f.exists():
            try:
                data = json.loads(f.read_text())
            except (OSError, ValueError):
                return [f"{name}: unreadable"]
            lines = []
            for k, v in data.items():
                if isinstance(v, (str, int, float, bool)):
                    lines.append(f"{k}: {v}")
                elif isinstance(v, (dict, list)) and len(str(v)) < 110:
                    lines.append(f"{k}: {v}")
            return lines[:18]
    return []


def _shown(path: Path) -> str:
    from workbench.paths import PROJECT_ROOT

    try:
        return str(path.resolve().relative_to(PROJECT_ROOT))
    except ValueError:
        return str(path)


def _sac_page(result: CompareResult) -> Figure:
    path = reward_curve_path()
    fig = _new_page("SAC: mean episodic reward during training",
                    f"The paper's figure of the agent's training, from {_shown(path)}.")
    try:
        curve = read_reward_curve(path)
    except FileNotFoundError:
        fig.text(0.5, 0.5, f"No training curve: {_shown(path)} does not exist\n"
                 "(the SAC policy was not trained here, or its curve was not shipped).",
                 ha="center", va="center", fontsize=12, color="0.3")
        return fig
    except (OSError, ValueError) as exc:
        fig.text(0.5, 0.5, f"The training curve could not be read: {exc}", ha="center", va="center",
                 fontsize=12, color="0.3")
        return fig
    ax = fig.add_axes((0.08, 0.1, 0.6, 0.74))
    ax.plot(curve["timesteps"], curve["mean_episode_reward"], color=PALETTE[0], lw=1.4, marker=".", ms=3)
    ax.set_xlabel("timesteps", fontsize=9)
    ax.set_ylabel("mean episodic reward", fontsize=9)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=8)
    top = ax.secondary_xaxis("top", functions=(
        lambda x: np.interp(x, curve["timesteps"], curve["episodes"]),
        lambda e: np.interp(e, curve["episodes"], curve["timesteps"])))
    top.set_xlabel("episodes", fontsize=9)
    top.tick_params(labelsize=8)
    info = [f"points         {len(curve['timesteps'])}",
            f"timesteps      {curve['timesteps'][-1]:.0f}",
            f"episodes       {curve['episodes'][-1]:.0f}",
            f"wall time      {curve['wall_s'][-1] / 60:.1f} min",
            f"final reward   {curve['mean_episode_reward'][-1]:.4g}",
            f"best reward    {np.max(curve['mean_episode_reward']):.4g}", ""]
    meta = _sac_metadata()
    if meta:
        info.append("metadata")
        for line in meta:
            info += textwrap.wrap(line, 44, subsequent_indent="  ")
    fig.text(0.72, 0.84, "\n".join(info), family=MONO, fontsize=7.5, va="top", linespacing=1.4)
    return fig


# ----------------------------------------------------------------------------- filmstrip
def _filmstrip_pages(result: CompareResult) -> list[Figure]:
    from workbench.plant.model import Q2

    times = list(result.config.filmstrip_times)
    q0 = fmt_q2(result.config.q2_0[0])
    subtitle = (f"MuJoCo frames rendered offscreen at the paper's instants (section 5), q2(0) = {q0} rad; "
                "one row per reference, seen along the swing axis.")
    rend = result.render
    if not rend.requested or rend.unavailable:
        fig = _new_page("Filmstrip", subtitle)
        if not rend.requested:
            msg = "Frames were not rendered: rendering was skipped (--no-render)."
        else:
            msg = "Frames could not be rendered: no offscreen OpenGL backend worked.\n\n" + "\n".join(
                textwrap.wrap(rend.unavailable or "", 110)) + (
                "\n\nOn Linux without a display MuJoCo renders with MUJOCO_GL=egl (Mesa's libEGL) or "
                "MUJOCO_GL=osmesa (Debian package libosmesa6).")
        fig.text(0.5, 0.55, msg, ha="center", va="center", fontsize=11, color="0.25", wrap=True)
        return [fig]
    pages = []
    film = result.filmstrip_episodes()
    for chunk in _chunks(film, MAX_COLUMNS):
        fig = _new_page("Filmstrip", subtitle + (f"  Backend: MUJOCO_GL={rend.backend}." if rend.backend else ""))
        n = len(chunk)
        grid = fig.add_gridspec(n, len(times), left=0.1, right=0.99, top=0.86, bottom=0.05,
                                hspace=0.28, wspace=0.03)
        for i, e in enumerate(chunk):
            fr = e.frames
            if fr is None:
                ax = fig.add_subplot(grid[i, :])
                why = f"render failed: {e.render_error}" if e.render_error else _no_trace_text(e)
                _no_data(ax, why, width=150)
                ax.set_facecolor("#f4f4f4")
                for side in ax.spines.values():
                    side.set_visible(False)
                ax.set_ylabel(e.reference.name, fontsize=10, weight="bold", color=_colours(result)[e.reference.name])
                if i == 0:
                    for j, t in enumerate(times):
                        fig.text(0.1 + (0.89 * (j + 0.5) / len(times)), 0.865, f"t = {t:g} s", ha="center",
                                 fontsize=9)
                continue
            for j, t in enumerate(times):
                ax = fig.add_subplot(grid[i, j])
                ax.set_xticks([])
                ax.set_yticks([])
                for side in ax.spines.values():
                    side.set_color("0.8")
                if i == 0:
                    ax.set_title(f"t = {t:g} s", fontsize=9)
                if j == 0:
                    ax.set_ylabel(e.reference.name, fontsize=10, weight="bold",
                                  color=_colours(result)[e.reference.name])
                if fr is not None and j < len(fr["present"]) and fr["present"][j]:
                    ax.imshow(fr["frames"][j], interpolation="antialiased")
                    q2 = fr["q"][j][Q2]
                    ax.text(0.03, 0.04, f"q2 = {q2:+.2f} rad", transform=ax.transAxes, fontsize=7,
                            color="white", bbox={"facecolor": "black", "alpha": 0.5, "pad": 1.5, "lw": 0})
                else:
                    shape = fr["frames"].shape[1:] if fr is not None and len(fr["frames"]) else (360, 480, 3)
                    ax.imshow(np.full(shape, 244, np.uint8))
                    if fr is not None:
                        why = "the episode ended before this time"
                    elif e.render_error:
                        why = f"render failed: {e.render_error}"
                    else:
                        why = _no_trace_text(e)
                    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(why, 24)[:5]), transform=ax.transAxes,
                            ha="center", va="center", fontsize=6.5, color="0.4")
                    ax.set_facecolor("#f4f4f4")
        pages.append(fig)
    return pages


# ----------------------------------------------------------------------------- analysis
def _analysis_page(result: CompareResult) -> Figure:
    fig = _new_page("Linearised analysis",
                    "The closed loop linearised about the hanging equilibrium (python-control state space, "
                    "inputs q5_ref, q7_ref): its modes, and the swing period it predicts beside the simulated one.")
    a = result.analysis
    if not a or "error" in a:
        why = (a or {}).get("error", "no episode ran, so the analysis was not run" if result.config.analysis
                            else "the analysis was switched off (CompareConfig.analysis = False)")
        fig.text(0.5, 0.5, "The linearised analysis is not available:\n" + "\n".join(textwrap.wrap(why, 100)),
                 ha="center", va="center", fontsize=11, color="0.3")
        return fig
    modes = a["modes"]
    header = ["mode", "poles", "main\ncoordinates", "natural freq.\n[rad/s]", "damping\nratio",
              "frequency\n[Hz]", "period\n[s]"]
    rows, colours = [], []
    gains = getattr(_settings(result)["gains"], "__dict__", None) or {}
    bands = {"task 1 (w1)": gains.get("omega1"), "task 2 (w2)": gains.get("omega2")}
    for m in modes:
        label = "swing" if m.get("swing") else ("oscillatory" if m["frequency_hz"] else "non-oscillatory")
        for what, w in bands.items():
            if not m.get("swing") and w and abs(m["natural_frequency_rad_s"] / w - 1) < 1e-3:
                label = what
        rows.append([label, str(m["poles"]), m["coordinates"], fmt(m["natural_frequency_rad_s"]),
                     fmt(m["damping_ratio"]), fmt(m["frequency_hz"]) if m["frequency_hz"] else "-",
                     fmt(m["period_s"]) if m["frequency_hz"] else "-"])
        colours.append(OK_COLOUR if m.get("swing") else "white")
    h = (len(rows) + 3.5) * 0.24 / PAGE[1]
    ax = fig.add_axes((0.03, 0.86 - h, 0.5, h))
    draw_table(ax, f"Modes of the closed loop ({a['mode']} swing axis), repeated poles grouped",
               header, rows, colours, [1.1, 0.55, 1.3, 0.9, 0.8, 0.8, 0.7], None, status_col=0, fontsize=7.5)
    swing = a["swing_mode"]
    sim, lin = a["period_sim_s"], a["period_linear_s"]
    diff = 100 * abs(sim / lin - 1) if isinstance(sim, float) and math.isfinite(sim) and lin else float("nan")
    text = [
        "SWING PERIOD",
        f"linearised        {fmt(lin)} s  ({fmt(swing['frequency_hz'])} Hz, damping {fmt(swing['damping_ratio'])})",
        f"simulated         {fmt(sim)} s  (small q2 oscillation over {a['period_run_s']:g} s, tasks held)",
        f"difference        {fmt(diff)} %",
        "",
        f"q2 at equilibrium {fmt(a['q2_eq_rad'])} rad;  |f(x_eq)| = {fmt(a['equilibrium_residual'])}",
        f"q2 share of the swing mode's eigenvector {fmt(swing.get('q2_share'))}",
        "",
        "The swing mode is the only lightly damped one: the controller places every",
        "other pair at its task bandwidths (critically damped), so the swing is what",
        "a reference has to excite through q5 and q7.",
    ]
    fig.text(0.03, 0.86 - h - 0.05, "\n".join(text), family=MONO, fontsize=7.8, va="top", linespacing=1.45)
    ax2 = fig.add_axes((0.62, 0.13, 0.35, 0.7))
    re_, im = np.array(a["poles_real"]), np.array(a["poles_imag"])
    ax2.scatter(re_, im, marker="x", color=PALETTE[0], s=30, label="closed-loop poles")
    sw = [m for m in modes if m.get("swing")]
    if sw:
        ax2.scatter([m["real"] for m in sw] * 2, [m["imag"] for m in sw] + [-m["imag"] for m in sw],
                    s=120, facecolors="none", edgecolors=PALETTE[1], label="swing mode")
    ax2.axvline(0, color="0.5", lw=0.7)
    ax2.axhline(0, color="0.5", lw=0.7)
    ax2.set_xscale("symlog", linthresh=1.0)
    ax2.set_xlabel("Re [1/s]  (symmetric log)", fontsize=8.5)
    ax2.set_ylabel("Im [rad/s]", fontsize=8.5)
    ax2.set_title("pole map", fontsize=9.5, loc="left")
    ax2.tick_params(labelsize=7.5)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7.5, loc="upper left")
    return fig


# ----------------------------------------------------------------------------- the PDF
def build_pages(result: CompareResult) -> list[Figure]:
    """Every page of the report as matplotlib figures (in :func:`page_plan`'s order)."""
    pages = [_title_page(result)]
    pages += _table_pages(result)
    pages.append(_bars_page(result))
    pages += [_overlay_page(result, q) for q in result.config.q2_0]
    pages += _figure_set(result)
    if any(r.is_sac for r in result.references):
        pages.append(_sac_page(result))
    pages += _filmstrip_pages(result)
    pages.append(_analysis_page(result))
    return pages


def build_report(result: CompareResult, path: str | Path) -> int:
    """Write the PDF at ``path`` atomically; returns the number of pages."""
    import datetime as dt

    with atomic_path(path) as tmp:
        with PdfPages(tmp, metadata={"Title": "Swing-up comparison", "Author": "swing-up workbench",
                                     "Subject": ", ".join(r.name for r in result.references),
                                     "CreationDate": dt.datetime.now(dt.UTC)}) as pdf:
            n = 0
            for fig in build_pages(result):
                n += 1
                _footer(fig, result, n)
                pdf.savefig(fig)
    return n
