"""The drawing helpers (:mod:`workbench.report.format`): the envelope keeps every extreme, lines, ticks and panel
titles draw as matplotlib would."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Text
from matplotlib.ticker import MultipleLocator

import workbench.report.format as fmt
from tests.support.drawing import render
from workbench.report.format import LINE_COLUMNS_PER_INCH, envelope, line_columns, panel_title, plot_line, tidy

N = 15_000  # 15 s at 1 kHz


RNG = np.random.default_rng(3)


T = np.arange(N) * 1e-3


SERIES = {
    "smooth": 0.1 * np.exp(T / 8) * np.cos(2.5 * T),
    "noise": RNG.normal(size=N),
    "walk": np.cumsum(RNG.normal(size=N)),
    "steps": np.repeat(RNG.uniform(-1, 1, N // 20), 20),  # a policy holding its action 20 ms
    "spike": np.where(np.arange(N) == 7_777, 5.0, 0.0),
}


def runs(n: int, columns: int) -> list[slice]:
    """The runs of consecutive samples :func:`envelope` keeps the extremes of (``ceil(n / columns)`` each)."""
    k = -(-n // columns)
    return [slice(i, min(i + k, n)) for i in range(0, n, k)]


# ----------------------------------------------------------------------------- the envelope
@pytest.mark.parametrize("kind", sorted(SERIES))
@pytest.mark.parametrize("columns", [1, 7, 450, 1874])
def test_the_envelope_keeps_every_runs_extremes_and_both_ends(kind: str, columns: int) -> None:
    y = SERIES[kind]
    keep = envelope(y, columns)
    assert keep[0] == 0 and keep[-1] == N - 1
    assert np.all(np.diff(keep) > 0)  # sorted, each sample once: time runs forward
    for run in runs(N, columns):
        mine = keep[(keep >= run.start) & (keep < run.stop)]
        assert y[mine].max() == y[run].max() and y[mine].min() == y[run].min()
        assert {run.start, run.stop - 1} <= set(mine.tolist())
    assert len(keep) <= 6 * len(runs(N, columns))  # first, last, first and last maximum and minimum
    assert len(keep) < N


def test_the_envelope_keeps_the_global_peak_and_plateaus_flat() -> None:
    keep = envelope(SERIES["spike"], 300)
    assert 7_777 in keep
    y = np.repeat(RNG.uniform(-1, 1, N // 100), 100)  # held 100 ms: at most one step in a run of 50
    keep = envelope(y, 300)
    assert len(keep) < N / 10
    # the line through the kept samples is the line through all of them
    assert np.array_equal(np.interp(T, T[keep], y[keep]), y)


@pytest.mark.parametrize("n", [0, 1, 2, 100, 8 * 500])
def test_the_envelope_of_a_short_series_is_every_sample(n: int) -> None:
    assert np.array_equal(envelope(np.sin(np.arange(n)), 500), np.arange(n))


def test_a_gap_stays_a_gap_and_extremes_are_the_drawable_ones() -> None:
    y = SERIES["smooth"].copy()
    y[5_000:5_003] = np.nan  # inside one run
    y[9_000] = np.inf
    keep = envelope(y, 300)
    for bad in (slice(5_000, 5_003), slice(9_000, 9_001)):
        assert {bad.start - 1, bad.start, bad.stop - 1, bad.stop} <= set(keep.tolist())  # the same break
        run = next(r for r in runs(N, 300) if r.start <= bad.start < r.stop)
        mine = keep[(keep >= run.start) & (keep < run.stop)]
        finite = y[run][np.isfinite(y[run])]
        drawn = y[mine][np.isfinite(y[mine])]
        assert drawn.max() == finite.max() and drawn.min() == finite.min()


def test_an_undrawable_abscissa_breaks_the_line_too() -> None:
    """A swing's phase is NaN while it rests: the line starts where the phase does."""
    x = T.copy()
    x[:1_234] = np.nan
    keep = envelope(SERIES["smooth"], 300, x)
    assert np.isnan(x[keep[0]]) and 1_234 in keep
    assert np.all(np.diff(x[keep][np.isfinite(x[keep])]) > 0)


def test_a_curve_that_turns_back_keeps_its_extent() -> None:
    x = np.cumsum(np.where(np.sin(np.arange(N) / 3.0) > 0, 1.0, -0.9)) * 1e-3  # forward and back in every run
    y = np.cos(np.arange(N) / 50.0)
    keep = envelope(y, 200, x)
    for run in runs(N, 200):
        mine = keep[(keep >= run.start) & (keep < run.stop)]
        assert x[mine].max() == x[run].max() and x[mine].min() == x[run].min()
        assert y[mine].max() == y[run].max() and y[mine].min() == y[run].min()


# ----------------------------------------------------------------------------- the drawn line
@pytest.mark.parametrize("kind", sorted(SERIES))
def test_plot_line_draws_what_all_samples_draw(kind: str) -> None:
    y = SERIES[kind]
    axes = {}

    def draw(decimate: bool):
        def fill(fig: Figure) -> None:
            ax = axes[decimate] = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            if decimate:
                plot_line(ax, T, y, color="k", lw=1, antialiased=False)
            else:
                ax.plot(T, y, color="k", lw=1, antialiased=False)
        return fill

    with mpl.rc_context({"path.simplify": False}):
        full, mine = render(draw(False)), render(draw(True))
    ax = axes[True]
    assert np.array_equal(ax.dataLim.get_points(), axes[False].dataLim.get_points())  # the same autoscaled view
    assert len(ax.lines[0].get_xdata()) <= 6 * line_columns(ax)
    a, b = full[..., 0] < 128, mine[..., 0] < 128
    assert (a != b).sum() <= 0.04 * a.sum()
    # and where they differ, by at most a column: each inked pixel has ink in the other beside it
    assert not (b & ~widened(a)).any() and not (a & ~widened(b)).any()


def widened(ink: np.ndarray) -> np.ndarray:
    """``ink`` and its neighbours one pixel to the left and to the right."""
    out = ink.copy()
    out[:, 1:] |= ink[:, :-1]
    out[:, :-1] |= ink[:, 1:]
    return out


def test_line_columns_follow_the_axes_width() -> None:
    fig = Figure(figsize=(10.0, 4.0))
    assert line_columns(fig.add_axes((0.1, 0.1, 0.6, 0.8))) == 6 * LINE_COLUMNS_PER_INCH


# ----------------------------------------------------------------------------- ticks, titles, labels
def _panel(fig: Figure, y: np.ndarray, minor: bool, title: str = "", auto_title: bool = True):
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(np.linspace(0.0, 15.0, len(y)) if minor else y[::-1], y)  # x: a swing's time, else y's range
    if minor:
        ax.xaxis.set_major_locator(MultipleLocator(1.0))
        ax.xaxis.set_minor_locator(MultipleLocator(0.25))
        ax.grid(which="minor", alpha=0.15)
    if title and auto_title:
        ax.set_title(title, loc="left", fontsize=8, pad=3)
    elif title:
        panel_title(ax, title, fontsize=8, pad=3)
    tidy(ax)
    return ax


@pytest.mark.parametrize("y", [np.linspace(-0.73, 1.04, 5), np.linspace(0.0, 0.95, 5), np.linspace(3e-6, 4e-5, 5),
                               np.linspace(1000.0, 1000.02, 5), np.linspace(-7.0, -6.1, 5), np.full(5, 0.2)])
@pytest.mark.parametrize("minor", [False, True])
def test_only_the_ticks_in_view_are_made_and_they_draw_the_same_axes(monkeypatch, y: np.ndarray, minor: bool) -> None:
    made = {}

    def fill(key: str):
        def draw(fig: Figure) -> None:
            made[key] = _panel(fig, y, minor)
        return draw

    mine = render(fill("in view"), dpi=100)
    monkeypatch.setattr(fmt, "in_view_ticks", lambda axis: None)
    every = render(fill("every"), dpi=100)
    assert np.array_equal(mine, every)
    fewer = 0
    for axis in ("xaxis", "yaxis"):
        a, b = getattr(made["in view"], axis), getattr(made["every"], axis)
        lo, hi = sorted(a.get_view_interval())
        assert all(lo - 1e-9 * (hi - lo) <= v <= hi + 1e-9 * (hi - lo) for v in a.get_majorticklocs())
        assert len(a.majorTicks) <= len(b.majorTicks)
        fewer += len(b.majorTicks) - len(a.majorTicks)
    assert fewer > 0


def test_a_panel_title_sits_where_matplotlib_would_place_it() -> None:
    boxes = {}
    for auto in (True, False):
        def draw(fig: Figure, auto: bool = auto) -> None:
            ax = _panel(fig, np.linspace(-0.5, 0.9, 5), False, "q1, q2, q3 [rad]", auto_title=auto)
            ax.tick_params(labelbottom=False)
            boxes[auto] = ax
        render(draw, dpi=100)
    where = {}
    for auto, ax in boxes.items():
        (title,) = [c for c in ax.get_children() if isinstance(c, Text) and c.get_text() == "q1, q2, q3 [rad]"]
        where[auto] = title.get_window_extent(ax.get_figure().canvas.get_renderer()).bounds
    assert where[False] == pytest.approx(where[True])
