"""What every page shares: the page, the palette, number formatting, small drawing helpers."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

if TYPE_CHECKING:
    from workbench.compare.results import CompareResult, EpisodeOutcome

PAGE = (11.69, 8.27)  # A4 landscape [in]
MAX_COLUMNS = 4  # references side by side on one page
PLOT_POINTS = 2000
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
def ds(n: int, points: int = PLOT_POINTS) -> slice:
    """Every k-th sample, so that a plot has about ``points`` of ``n``."""
    return slice(None, None, max(1, n // points))


def colours(result: CompareResult) -> dict[str, str]:
    return {r.name: PALETTE[i % len(PALETTE)] for i, r in enumerate(result.references)}


def status_colour(status: str) -> str:
    return OK_COLOUR if status == "ok" else (WARN_COLOUR if status in ("diverged", "singular") else BAD_COLOUR)


def no_data(ax: Any, text: str, width: int = 40) -> None:
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(text, width)), transform=ax.transAxes, ha="center", va="center",
            fontsize=8, color="0.35")
    ax.set_xticks([])
    ax.set_yticks([])


def tidy(ax: Any) -> None:
    """Plain y tick labels (three significant digits, no offset text that would hit the titles)."""
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: "0" if v == 0 else f"{v:.3g}"))
    ax.tick_params(labelsize=7.2)
    ax.grid(alpha=0.3)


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
