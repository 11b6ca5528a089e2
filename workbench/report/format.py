"""What every page shares: the page, the palette, number formatting, small drawing helpers."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, Locator, NullLocator

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult, EpisodeOutcome

PAGE = (11.69, 8.27)  # A4 landscape [in]
MAX_COLUMNS = 4  # references side by side on one page
#: a drawn line's resolution [columns per inch of its axes' width]: each column keeps its extremes
#: (:func:`envelope`), so that no peak is lost and, shown at up to this many dots per inch, the line
#: is the one all its samples draw to within a pixel
LINE_COLUMNS_PER_INCH = 150
OK_COLOUR, BAD_COLOUR, WARN_COLOUR = "#d9f2d9", "#f8d0d0", "#fbeccb"
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
MONO = "DejaVu Sans Mono"


# ----------------------------------------------------------------------------- numbers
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


def qcol(k: int) -> int:
    """The column of ``q_k`` (the paper's numbering q1..q10) in a trace's ``q`` and ``qdot``.

    A trace stores the generalised coordinates in the paper's order (:mod:`workbench.sim.trace`).
    """
    return k - 1


# ----------------------------------------------------------------------------- what the thrust means
#: below this static wrench [N] the plant hangs level: the thrust columns are the swing-up's own cost
LEVEL_REST_N = 1e-3


def _sci(v: float) -> str:
    return f"{v:.0e}".replace("e-0", "e-").replace("e+0", "e")


def thrust_basis(result: CompareResult, short: bool = False) -> str:
    """What the thrust columns are measured against: one sentence (``short``: for the table page).

    The basis is the captured static wrench that holds the home pose at rest (``RunSettings.rest_wrench``).
    """
    rest = result.settings.rest_wrench
    if not rest:
        return ("The delivered wrench (the static wrench at rest was not captured)." if short else
                "the delivered wrench u_p_applied (the static wrench at rest was not captured)")
    force = math.hypot(rest[0], rest[1])
    if force < LEVEL_REST_N:
        if short:
            return (f"Against a level hang (holding the home pose at rest takes |F| = {_sci(force)} N): "
                    "the wrench the swing-up itself costs.")
        return (f"the delivered wrench u_p_applied, against a level hang (holding the home pose at rest takes "
                f"|F|\u00a0=\u00a0{_sci(force)}\u00a0N): F_x, F_y, tau_z and the impulse are what the swing-up "
                "itself costs")
    return (f"The delivered wrench, of which {force:.3g} N holds the home pose at rest." if short else
            f"the delivered wrench u_p_applied, of which a static {force:.3g} N holds the home pose at rest")


# ----------------------------------------------------------------------------- the page
def new_page(title: str, subtitle: str = "") -> Figure:
    fig = Figure(figsize=PAGE)
    fig.text(0.03, 0.965, title, fontsize=15, weight="bold", va="top")
    if subtitle:
        fig.text(0.03, 0.928, "\n".join(textwrap.wrap(subtitle, 175)), fontsize=8.6, va="top", color="0.3",
                 linespacing=1.3)
    return fig


def footer(fig: Figure, result: Any, page: int) -> None:
    """The page's footer: version, commit and date of ``result.provenance`` (a comparison's or a sweep's)."""
    p = result.provenance
    fig.text(0.03, 0.012, f"swing-up workbench {p.get('project_version', '')} · commit "
             f"{str(p.get('git_commit', ''))[:10]} · {p.get('date_utc', '')}", fontsize=6.5, color="0.45")
    fig.text(0.97, 0.012, f"page {page}", fontsize=6.5, color="0.45", ha="right")


def chunks(seq: Sequence[Any], n: int) -> list[Sequence[Any]]:
    """``seq`` in as few pieces of at most ``n`` as possible, of balanced sizes."""
    if not seq:
        return [seq]
    pages = math.ceil(len(seq) / n)
    size = math.ceil(len(seq) / pages)
    return [seq[i:i + size] for i in range(0, len(seq), size)]


# ----------------------------------------------------------------------------- drawing
def envelope(y: np.ndarray, columns: int, x: np.ndarray | None = None) -> np.ndarray:
    """The indices of the samples of ``y`` that draw it as all of them do, in ``columns`` columns.

    The samples fall into ``columns`` runs of consecutive ones (the last may be shorter); each
    run keeps its first and last sample, the first and the last of its maxima and of its minima
    of ``y`` (the M4 envelope, plateaus kept flat) and of ``x`` where given (a curve that turns
    back keeps its extent); the samples on either side of each edge of a gap (NaN or infinite in
    either) are kept too, so that a gap stays the same gap.  Sorted and unique; all of them where
    the runs would be at most eight samples long.  Only drawing reads it: metrics and annotated
    values come from the full series.
    """
    y = np.asarray(y, dtype=float)
    n, columns = len(y), max(columns, 1)
    if n <= 8 * columns:
        return np.arange(n)
    k = -(-n // columns)  # samples per run
    m = -(-n // k)  # runs
    series = [y] if x is None else [y, np.asarray(x, dtype=float)]
    ok = np.logical_and.reduce([np.isfinite(s) for s in series])
    drawable = bool(ok.all())
    if x is not None and drawable and np.all(series[1][1:] >= series[1][:-1]):
        series.pop()  # x rising: its extremes are each run's ends
    start = np.arange(m) * k
    keep = [start, np.minimum(start + k, n) - 1]
    for s in series:
        for high in (s, -s):  # its maxima, then its minima
            runs = _by_column(high if drawable else np.where(ok, high, -np.inf), m, k, -np.inf)
            keep += [start + runs.argmax(axis=1), np.minimum(start + k - 1 - runs[:, ::-1].argmax(axis=1), n - 1)]
    if not drawable:  # both sides of each edge of a gap
        edges = np.flatnonzero(ok[1:] != ok[:-1])
        keep += [edges, edges + 1]
    return np.unique(np.concatenate(keep))


def _by_column(a: np.ndarray, m: int, k: int, fill: Any) -> np.ndarray:
    """``a`` as ``m`` rows of ``k`` consecutive samples, the last row filled up with ``fill``."""
    return np.pad(a, (0, m * k - len(a)), constant_values=fill).reshape(m, k)


def line_columns(ax: Any) -> int:
    """The columns a line drawn across ``ax`` needs (:data:`LINE_COLUMNS_PER_INCH` of its width)."""
    width_in = ax.get_position().width * ax.get_figure(root=True).get_figwidth()
    return max(1, math.ceil(width_in * LINE_COLUMNS_PER_INCH))


def plot_line(ax: Any, x: np.ndarray, y: np.ndarray, **style: Any) -> list[Any]:
    """``ax.plot(x, y, **style)`` of the samples that draw the same line (:func:`envelope`)."""
    keep = envelope(y, line_columns(ax), x)
    return ax.plot(np.asarray(x)[keep], np.asarray(y)[keep], **style)


def panel_title(ax: Any, text: str, loc: str = "left", **kw: Any) -> Any:
    """A panel's title, placed once at the top of the axes (``ax.set_title`` with ``y = 1``).

    For panels whose ticks and labels are all below or beside the axes and that have no offset
    text (:func:`tidy`'s, or no ticks at all), this is where matplotlib's automatic placement puts
    it; that placement measures every tick label again at each draw.
    """
    return ax.set_title(text, loc=loc, y=1.0, **kw)


def colours(result: CompareResult) -> dict[str, str]:
    return {r.name: PALETTE[i % len(PALETTE)] for i, r in enumerate(result.references)}


def status_colour(status: str) -> str:
    return OK_COLOUR if status == "ok" else (WARN_COLOUR if status in ("diverged", "singular") else BAD_COLOUR)


def no_data(ax: Any, text: str, width: int = 40) -> None:
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(text, width)), transform=ax.transAxes, ha="center", va="center",
            fontsize=8, color="0.35")
    ax.set_xticks([])
    ax.set_yticks([])


class InView(Locator):
    """Another locator's ticks, less those beyond the axis' view.

    matplotlib makes a tick (three lines, two texts) for every location its locator gives and
    draws those in view (within a relative 1e-10); its default locators give one or two more
    beyond each end.  The labels stay the same where two or more ticks are in view (a
    ``ScalarFormatter`` takes its decimals from the ticks' step and its offset from those in
    view); with fewer, every location is kept.
    """

    def __init__(self, base: Locator) -> None:
        self.base = base

    def set_axis(self, axis: Any) -> None:
        super().set_axis(axis)
        self.base.set_axis(axis)

    def __call__(self) -> Any:
        locs = np.asarray(self.base(), dtype=float)
        scale = self.axis.get_transform()
        lo, hi = sorted(scale.transform(np.asarray(self.axis.get_view_interval(), dtype=float)))
        slack = 1e-9 * (hi - lo)
        with np.errstate(invalid="ignore"):
            t = scale.transform(locs)
            kept = locs[(t >= lo - slack) & (t <= hi + slack)]
        return kept if len(kept) >= 2 else locs

    def tick_values(self, vmin: float, vmax: float) -> Any:
        return self.base.tick_values(vmin, vmax)

    def nonsingular(self, v0: float, v1: float) -> tuple[float, float]:
        return self.base.nonsingular(v0, v1)

    def view_limits(self, vmin: float, vmax: float) -> tuple[float, float]:
        return self.base.view_limits(vmin, vmax)


def in_view_ticks(axis: Any) -> None:
    """Make only the ticks of ``axis`` that are drawn (:class:`InView`), major and minor."""
    for get, put in ((axis.get_major_locator, axis.set_major_locator),
                     (axis.get_minor_locator, axis.set_minor_locator)):
        locator = get()
        if not isinstance(locator, (InView, NullLocator, FixedLocator)):
            put(InView(locator))


def tidy(ax: Any) -> None:
    """Plain y tick labels (three significant digits, no offset text that would hit the titles);
    only the ticks in view are made."""
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: "0" if v == 0 else f"{v:.3g}"))
    ax.tick_params(labelsize=7.2)
    ax.grid(alpha=0.3)
    in_view_ticks(ax.xaxis)
    in_view_ticks(ax.yaxis)


# ----------------------------------------------------------------------------- episodes
def reason_text(e: EpisodeOutcome) -> str:
    reason = e.metrics.reason
    return f"{e.status}: {reason}" if reason else e.status


def no_trace_text(e: EpisodeOutcome | None) -> str:
    if e is None:
        return "not run"
    return f"no trace: {reason_text(e)}"


def first(eps: Sequence[EpisodeOutcome]) -> EpisodeOutcome | None:
    """The episode of the first initial angle."""
    return next((e for e in eps if e.scenario_index == 0), None)


def frames_ok(result: CompareResult) -> bool:
    return result.render.requested and result.render.unavailable is None
