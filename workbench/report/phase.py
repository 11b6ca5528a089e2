"""The elbow references in phase with the swing: each reference's commanded q5_ref, q7_ref beside
the optimum's, against the phase of the swing they pump.

A reference pumps by the timing of its elbows' reversals relative to the swing, and the optimum
ends with a final shot (docs/energy_law.md, sections 3 and 4): on a time axis two episodes drift
apart as their swings grow at different rates; on the swing's own phase a reversal at the same
abscissa is at the same point of the swing.  The phase is read from the trace alone,
``psi = atan2(-q2dot / omega, q2 - q2_c)``, with ``omega`` from the linearised analysis when the
comparison ran it, else from the first swing of a trace, and ``q2_c`` the centre the episode
swings about (:func:`swing_centre`): a reference that holds its elbows away from the home pose
shifts the platform's centre of mass and with it the swing's centre, and about the home pose's
``q2_eq`` such a swing would have no phase.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, MultipleLocator

from workbench.report.format import (
    chunks,
    fmt,
    fmt_q2,
    in_view_ticks,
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
    from workbench.results.compare import CompareResult, EpisodeOutcome, ReferenceInfo

PHASE_TITLE = "Elbow references in phase with the swing"
MAX_ROWS = 3  # references (rows) on one page
MAX_ANGLES = 4  # initial angles (columns) on one page
PHASE_FLOOR_RAD = 1e-3  # below this swing radius the phase is undefined (an episode at rest)
Q2 = qcol(2)
GREY = "0.55"
FINAL_SHADE = "#f0c04a"


# ----------------------------------------------------------------------------- the phase
def swing_phase(q2: np.ndarray, q2dot: np.ndarray, q2_eq: float, omega: float,
                floor: float = PHASE_FLOOR_RAD) -> np.ndarray:
    """The swing's phase ``psi = atan2(-q2dot / omega, q2 - q2_eq)`` [rad], unwrapped.

    ``psi`` is 0 (mod 2 pi) at a positive extreme of q2 and pi at a negative one, and advances by
    2 pi a swing; ``NaN`` where the swing's radius ``hypot(q2 - q2_eq, q2dot / omega)`` is below
    ``floor`` (no phase to speak of).  ``omega`` only shapes the phase between the extremes and
    the zero crossings, which sit at multiples of pi / 2 whatever it is.
    """
    x = np.asarray(q2, dtype=float) - q2_eq
    v = np.asarray(q2dot, dtype=float) / omega
    psi = np.full(x.shape, np.nan)
    ok = np.hypot(x, v) > floor
    if np.count_nonzero(ok) >= 2:
        psi[ok] = np.unwrap(np.arctan2(-v[ok], x[ok]))
    return psi


def swing_centre(t: np.ndarray, q2: np.ndarray, omega: float) -> np.ndarray:
    """The centre ``q2_c(t)`` the swing is about: the time average of q2 over one linearised period
    ``T = 2 pi / omega`` centred on ``t`` (trapezoidal, for a trace's uneven samples), held at the first
    (last) whole period's average within half a period of the start (the end).

    The mean of a swing over a whole period is its centre, whatever its amplitude; a swing that
    grows is averaged over a period in which it grew a little (a small bias).
    """
    t = np.asarray(t, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    period = 2 * math.pi / omega if omega > 0 else math.inf
    if q2.size < 2 or not t[-1] - t[0] > period:
        return np.full(q2.shape, float(np.mean(q2)) if q2.size else math.nan)
    area = np.concatenate(([0.0], np.cumsum(0.5 * (q2[1:] + q2[:-1]) * np.diff(t))))  # the integral of q2 to t
    mid = np.clip(t, t[0] + period / 2, t[-1] - period / 2)
    return (np.interp(mid + period / 2, t, area) - np.interp(mid - period / 2, t, area)) / period


def reached_horizon(t: np.ndarray, duration_s: float) -> bool:
    """Whether a trace ran to its scenario's horizon (the last step starts within one step of it)."""
    return len(t) > 1 and t[-1] >= duration_s - 1.5 * (t[1] - t[0])


def first_swing(t: np.ndarray, q2: np.ndarray) -> tuple[float, float] | None:
    """``(q2_eq, omega)`` from a trace's first full swing: its mean and its period; ``None`` without one."""
    if len(t) < 3:
        return None
    x = q2 - np.mean(q2)
    up = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    if len(up) < 2 or t[up[1]] <= t[up[0]]:
        return None
    return float(np.mean(q2[up[0]:up[1] + 1])), float(2 * math.pi / (t[up[1]] - t[up[0]]))


def swing_constants(result: CompareResult) -> tuple[float, float, str] | None:
    """``(q2_eq, omega, where from)``: the linearised swing mode, else the first swing of a trace."""
    a = result.analysis
    if a and "error" not in a:
        eq, f = a.get("q2_eq_rad"), (a.get("swing_mode") or {}).get("frequency_hz")
        if isinstance(eq, float) and isinstance(f, float) and math.isfinite(eq) and math.isfinite(f) and f > 0:
            return eq, 2 * math.pi * f, "the linearised swing mode"
    for e in sorted(result.episodes, key=lambda e: e.scenario_index):
        tr = e.trace()
        if tr is not None and (found := first_swing(tr.t, tr.q[:, Q2])) is not None:
            return (*found, f"the first swing of {e.reference.name}, q2(0) = {fmt_q2(e.scenario.q2_0)} rad")
    return None


# ----------------------------------------------------------------------------- the pages
def phase_rows(result: CompareResult) -> list[ReferenceInfo]:
    """The references drawn beside the optimum (the optimum itself only when it is alone)."""
    opt = result.optimum()
    rows = [r for r in result.references if r is not opt]
    return rows or ([opt] if opt is not None else [])


def phase_page_count(result: CompareResult) -> int:
    return len(chunks(phase_rows(result), MAX_ROWS)) * len(chunks(result.config.q2_0, MAX_ANGLES))


def _episode(result: CompareResult, name: str, q2_0: float) -> EpisodeOutcome | None:
    return next((e for e in result.episodes if e.reference.name == name and e.scenario.q2_0 == q2_0), None)


def _trace(e: EpisodeOutcome | None) -> Any:
    tr = e.trace() if e is not None else None
    return tr if tr is not None and len(tr.t) > 1 else None


def _subtitle(opt: ReferenceInfo | None, constants: tuple[float, float, str] | None) -> str:
    text = ("What each reference commanded after the workbench's shaping (q5_ref solid, q7_ref dashed)"
            + (f" beside the optimum's ({opt.name}: wide pale lines)" if opt is not None else "")
            + ", against the phase of each episode's own swing, psi = atan2(-q2dot/omega, q2 - q2_c) (q2_c: its "
            "centre, the mean of q2 over a period): the axis "
            "counts swings, integers are the positive extremes of q2 (grey, right axis), halves the negative ones, "
            "so a reversal at the same abscissa is at the same point of the swing. Shaded: the last half swing "
            "before the horizon T (dotted), where "
            + ("the optimum drives" if opt is not None else "a final shot (docs/energy_law.md) drives")
            + " the elbows to a bound and holds them through the final extreme"
            + (" (the final shot)." if opt is not None else "."))
    if constants is not None:
        _, omega, where = constants
        text += f" omega = {fmt(omega)} rad/s ({where})."
    return text


def phase_pages(result: CompareResult) -> list[Figure]:
    """The elbow references against the swing's phase: a row per reference, a column per initial angle."""
    opt = result.optimum()
    constants = swing_constants(result)
    colours = ref_colours(result)
    base = result.config.base
    pages = []
    for rows in chunks(phase_rows(result), MAX_ROWS):
        for angles in chunks(result.config.q2_0, MAX_ANGLES):
            fig = new_page(PHASE_TITLE, _subtitle(opt, constants))
            if not rows:
                no_data(fig.add_axes((0.1, 0.2, 0.8, 0.5)), "no reference ran", width=80)
                pages.append(fig)
                continue
            if opt is None:
                fig.text(0.03, 0.828, "No reference in this comparison declares itself the optimum "
                         "(is_optimum): each reference is shown alone.", va="top", fontsize=8.5, color="#b00")
            grid = fig.add_gridspec(len(rows), len(angles), left=0.075, right=0.94, top=0.765, bottom=0.075,
                                    hspace=0.32, wspace=0.2)
            twins: list[Any] = []
            q2_peak = 0.0
            for i, r in enumerate(rows):
                for j, q2_0 in enumerate(angles):
                    ax = fig.add_subplot(grid[i, j])
                    twin, peak = _panel(ax, _episode(result, r.name, q2_0),
                                        None if opt is None or r is opt else _episode(result, opt.name, q2_0),
                                        constants, colours)
                    q2_peak = max(q2_peak, peak)
                    if twin is None:
                        continue
                    twins.append(twin)
                    ax.set_ylim(base.ref_min - 0.15 * (base.ref_max - base.ref_min),
                                base.ref_max + 0.15 * (base.ref_max - base.ref_min))
                    if j:
                        ax.tick_params(labelleft=False)
                    else:
                        ax.set_ylabel("q5_ref, q7_ref [rad]", fontsize=8)
                    if j == len(angles) - 1:
                        twin.set_ylabel("q2 [rad]", fontsize=8, color=GREY)
                    else:
                        twin.tick_params(labelright=False)
                    if i == len(rows) - 1:
                        ax.set_xlabel("swing phase psi / 2 pi  [swings]", fontsize=8)
                box = grid[i, 0].get_position(fig)
                label = r.name + (f"  vs  {opt.name}" if opt is not None and r is not opt else "")
                fig.text(0.022, (box.y0 + box.y1) / 2, label, ha="center", va="center", rotation=90, fontsize=11,
                         weight="bold", color=colours[r.name])
            lim = 1.1 * q2_peak if q2_peak > 0 else 1.0
            for twin in twins:
                twin.set_ylim(-lim, lim)
            for j, q2_0 in enumerate(angles):
                box = grid[0, j].get_position(fig)
                fig.text((box.x0 + box.x1) / 2, 0.785, f"q2(0) = {fmt_q2(q2_0)} rad", ha="center", va="bottom",
                         fontsize=10, weight="bold")
            _legend(fig, opt, colours)
            pages.append(fig)
    return pages


def _panel(ax: Any, e: EpisodeOutcome | None, o: EpisodeOutcome | None,
           constants: tuple[float, float, str] | None, colours: dict[str, str]) -> tuple[Any, float]:
    """One reference's episode (``e``) beside the optimum's (``o``); the twin q2 axis and the peak |q2| drawn."""
    tr = _trace(e)
    if tr is None:
        no_data(ax, no_trace_text(e), width=34)
        return None, 0.0
    if constants is None:
        no_data(ax, "no swing phase: no trace has a full swing to measure q2_eq and omega from", width=34)
        return None, 0.0
    eq, omega, _ = constants
    twin = ax.twinx()
    ax.set_zorder(twin.get_zorder() + 1)  # the references over the grey swing
    ax.patch.set_visible(False)
    peak = 0.0
    drawn, horizons = False, []
    for ep, is_opt in ([(o, True), (e, False)] if o is not None else [(e, False)]):
        t = _trace(ep)
        if t is None or ep is None:
            continue
        psi = swing_phase(t.q[:, Q2], t.qdot[:, Q2], swing_centre(t.t, t.q[:, Q2], omega), omega) / (2 * math.pi)
        if not np.any(np.isfinite(psi)):
            continue
        c = colours[ep.reference.name]
        if is_opt:
            plot_line(ax, psi, t.ref[:, 0], color=c, lw=3.2, alpha=0.33, solid_capstyle="butt")
            plot_line(ax, psi, t.ref[:, 1], color=c, lw=1.6, alpha=0.45, ls="--")
            plot_line(twin, psi, t.q[:, Q2], color=GREY, lw=0.7, ls=":")
        else:
            plot_line(ax, psi, t.ref[:, 0], color=c, lw=1.05)
            plot_line(ax, psi, t.ref[:, 1], color=c, lw=0.8, ls="--")
            plot_line(twin, psi, t.q[:, Q2], color=GREY, lw=0.7)
        drawn = True
        peak = max(peak, float(np.nanmax(np.abs(t.q[:, Q2]))))
        if reached_horizon(t.t, ep.scenario.duration_s):  # a trace cut short has no horizon to mark
            end = float(psi[np.isfinite(psi)][-1])
            ax.axvline(end, color=c, lw=0.9, alpha=0.5 if is_opt else 0.9, ls=(0, (1.5, 1.5)))
            horizons.append(end)
    if not drawn:
        twin.remove()
        no_data(ax, "no swing phase: q2 did not leave its equilibrium", width=34)
        return None, 0.0
    if horizons:  # the optimum's last half swing where it ran to the horizon, else the reference's
        ax.axvspan(horizons[0] - 0.5, horizons[0], color=FINAL_SHADE, alpha=0.22, lw=0, zorder=0)
    ax.xaxis.set_major_locator(MultipleLocator(1.0))
    ax.xaxis.set_minor_locator(MultipleLocator(0.25))
    ax.grid(which="minor", alpha=0.15)
    tidy(ax)
    twin.tick_params(labelsize=7.2, colors=GREY)
    twin.yaxis.set_major_formatter(FuncFormatter(lambda v, _: "0" if v == 0 else f"{v:.3g}"))
    in_view_ticks(twin.yaxis)
    ax.tick_params(axis="x", which="minor", length=2)
    panel_title(ax, _peaks(e, o), fontsize=7.2, pad=3)
    if e is not None and e.status != "ok":
        ax.text(0.99, 0.97, f"{e.reference.name}: {e.status}", transform=ax.transAxes, ha="right", va="top",
                fontsize=7, color="#b00")
    if o is not None and (o.status != "ok" or _trace(o) is None):
        ax.text(0.99, 0.03, f"{o.reference.name}: {o.status}" + ("" if _trace(o) is not None else ", no trace"),
                transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="#b00")
    return twin, peak


def _peaks(e: EpisodeOutcome | None, o: EpisodeOutcome | None) -> str:
    """The panel's title: the peak |q2| each episode reached."""
    parts = [f"{ep.reference.name} {fmt(ep.metrics.peak_q2_rad)}" for ep in (e, o) if ep is not None]
    return "peak |q2| [rad]: " + ", ".join(parts)


def _legend(fig: Figure, opt: ReferenceInfo | None, colours: dict[str, str]) -> None:
    handles: Sequence[Any] = [
        Line2D([], [], color="0.15", lw=1.05, label="q5_ref"),
        Line2D([], [], color="0.15", lw=0.8, ls="--", label="q7_ref"),
    ]
    if opt is not None:
        handles += [Line2D([], [], color=colours[opt.name], lw=3.2, alpha=0.33, label=f"{opt.name} q5_ref"),
                    Line2D([], [], color=colours[opt.name], lw=1.6, alpha=0.45, ls="--", label=f"{opt.name} q7_ref")]
    handles += [Line2D([], [], color=GREY, lw=0.8, label="q2 (right axis)")]
    if opt is not None:
        handles += [Line2D([], [], color=GREY, lw=0.8, ls=":", label=f"q2 of {opt.name}")]
    handles += [Line2D([], [], color="0.3", lw=0.9, ls=(0, (1.5, 1.5)), label="horizon T"),
                Patch(color=FINAL_SHADE, alpha=0.3, label="last half swing before T")]
    fig.legend(handles=handles, loc="upper left", ncol=len(handles), fontsize=7.6, frameon=False,
               bbox_to_anchor=(0.025, 0.852), handlelength=2.2, columnspacing=1.4)
