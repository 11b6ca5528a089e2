"""The phase pages (:mod:`workbench.report.phase`), drawn from typed results built here (no simulation)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.support.report_results import DT, OMEGA, make_result, page_texts, swinging_trace
from workbench.compare import ReferenceInfo
from workbench.report import build_pages, page_plan
from workbench.report.figures import figure_set
from workbench.report.format import colours
from workbench.report.overlays import overlay_page
from workbench.report.phase import (
    PHASE_TITLE,
    first_swing,
    phase_pages,
    swing_centre,
    swing_constants,
    swing_phase,
)


# ----------------------------------------------------------------------------- the phase
def test_the_phase_counts_swings_from_the_positive_extreme() -> None:
    t = np.arange(0, 10, DT)
    q2_eq, a = 0.02, 0.3
    psi = swing_phase(q2_eq + a * np.cos(OMEGA * t), -a * OMEGA * np.sin(OMEGA * t), q2_eq, OMEGA)
    assert np.allclose(psi, OMEGA * t, atol=1e-9)  # 2 pi a swing, 0 at the positive extreme
    # with the wrong frequency the extremes and zero crossings still sit at multiples of pi / 2
    quarter = np.round(np.arange(1, 12) * (math.pi / 2) / OMEGA / DT).astype(int)
    wrong = swing_phase(q2_eq + a * np.cos(OMEGA * t), -a * OMEGA * np.sin(OMEGA * t), q2_eq, 1.7 * OMEGA)
    assert np.allclose(wrong[quarter], np.arange(1, 12) * math.pi / 2, atol=2e-3)
    assert np.all(np.diff(wrong) > 0)
    # at rest there is no phase
    assert np.isnan(swing_phase(np.full(5, q2_eq), np.zeros(5), q2_eq, OMEGA)).all()


def test_a_swing_about_a_shifted_centre_still_counts_its_swings() -> None:
    """A held elbow posture shifts the centre the platform swings about (0.12 rad here, a swing of 0.07 rad
    about it, like sac-paper's from rest): about the home pose's q2_eq the phase would stand still; about the
    centre (the mean over a period) it advances one swing per period, also for a growing swing."""
    t = np.arange(0, 15, DT)
    for a in (0.07 + 0 * t, 0.05 + 0.03 * t):  # steady, and growing
        q2 = 0.12 + a * np.cos(OMEGA * t)
        q2dot = np.gradient(q2, t)
        centre = swing_centre(t, q2, OMEGA)
        assert np.allclose(centre, 0.12, atol=0.1 * a.max())
        psi = swing_phase(q2, q2dot, centre, OMEGA)
        assert psi[-1] - psi[0] == pytest.approx(OMEGA * (t[-1] - t[0]), rel=0.02)
        if a.max() < 0.12:  # about the home pose's q2_eq, a swing that never crosses it has no phase
            stuck = swing_phase(q2, q2dot, 0.0, OMEGA)
            assert abs(stuck[-1] - stuck[0]) < 0.5


def test_the_swing_constants_come_from_the_analysis_else_a_first_swing(tmp_path) -> None:
    t = np.arange(0, 8, DT)
    eq, omega = first_swing(t, 0.05 + 0.2 * np.cos(OMEGA * t))
    assert eq == pytest.approx(0.05, abs=1e-3) and omega == pytest.approx(OMEGA, rel=1e-3)
    assert first_swing(t, np.full(len(t), 0.05)) is None
    opt = ReferenceInfo("best", "best", is_optimum=True)
    traces = {("best", 0): swinging_trace(6.0, 0.2, 0.0)}
    result = make_result(tmp_path, [opt], traces, q2_0=(0.1,))
    eq, omega, where = swing_constants(result)
    assert omega == pytest.approx(OMEGA, rel=1e-3) and "first swing of best" in where
    analysis = {"q2_eq_rad": -4e-4, "swing_mode": {"frequency_hz": 0.4}}
    result.analysis = analysis
    assert swing_constants(result) == (-4e-4, 2 * math.pi * 0.4, "the linearised swing mode")


# ----------------------------------------------------------------------------- the page
def test_the_phase_page_follows_the_figure_set_and_draws_each_reference_beside_the_optimum(tmp_path) -> None:
    opt, other = ReferenceInfo("planner", "planner", is_optimum=True), ReferenceInfo("law", "law")
    traces = {(r, i): swinging_trace(6.0, 0.3, lead) for r, lead in (("planner", 0.3), ("law", -0.2))
              for i in range(2)}
    result = make_result(tmp_path, [other, opt], traces,
                         analysis={"q2_eq_rad": 0.0, "swing_mode": {"frequency_hz": OMEGA / (2 * math.pi)}})
    plan = page_plan(result)
    assert plan.count(PHASE_TITLE) == 1
    assert plan[plan.index(PHASE_TITLE) - 1] == "Commanded q5_ref, q7_ref"
    assert len(build_pages(replace(result, analysis=None))) == len(plan)  # (a partial analysis here)
    (page,) = phase_pages(result)
    c = colours(result)
    panels = [ax for ax in page.axes if {ln.get_color() for ln in ax.lines} >= {c["law"], c["planner"]}]
    assert len(panels) == 2  # one per initial angle: the law's references and the planner's, on one axis
    # the abscissa is the swing's phase in swings: t / period for q2 = a cos(omega t)
    law = next(ln for ln in panels[0].lines if ln.get_color() == c["law"])
    x, y = np.asarray(law.get_xdata()), np.asarray(law.get_ydata())
    t = x * 2 * math.pi / OMEGA
    assert np.allclose(y, 0.7 * np.sin(OMEGA * t - 0.2), atol=1e-6)
    assert x[-1] == pytest.approx(6.0 * OMEGA / (2 * math.pi), abs=1e-2)
    assert any("law" in s and "planner" in s for s in page_texts(page))


def test_the_phase_page_without_an_optimum_says_so(tmp_path) -> None:
    a, b = ReferenceInfo("hold", "hold"), ReferenceInfo("law", "law")
    traces = {("hold", 0): swinging_trace(5.0, 0.1, 0.0), ("law", 0): swinging_trace(5.0, 0.2, 0.1)}
    result = make_result(tmp_path, [a, b], traces, q2_0=(0.1,), duration=5.0)
    assert page_plan(result).count(PHASE_TITLE) == 1
    (page,) = phase_pages(result)
    assert any("declares itself the optimum" in s and "alone" in s for s in page_texts(page))


def test_the_phase_page_survives_failed_episodes(tmp_path) -> None:
    """No trace, a trace cut short, the optimum failed on one angle: each panel says which."""
    opt, cut, gone = (ReferenceInfo("planner", "planner", is_optimum=True), ReferenceInfo("cut", "cut"),
                      ReferenceInfo("gone", "gone"))
    traces = {("planner", 0): swinging_trace(6.0, 0.3, 0.3), ("cut", 0): swinging_trace(6.0, 0.3, 0.0).truncated(200),
              ("cut", 1): swinging_trace(6.0, 0.3, 0.0)}
    status = {("planner", 1): "failed", ("cut", 0): "failed", ("gone", 0): "crashed", ("gone", 1): "crashed"}
    result = make_result(tmp_path, [opt, cut, gone], traces, status=status)
    plan = page_plan(result)
    pages = build_pages(result)
    assert len(pages) == len(plan)
    text = " | ".join(page_texts(pages[plan.index(PHASE_TITLE)]))
    assert "cut: failed" in text and "planner: failed, no trace" in text and "no trace: crashed" in text


def test_the_phase_page_with_only_the_optimum_or_many_references(tmp_path) -> None:
    opt = ReferenceInfo("planner", "planner", is_optimum=True)
    alone = make_result(tmp_path, [opt], {("planner", 0): swinging_trace(6.0, 0.3, 0.3)}, q2_0=(0.1,))
    assert len(phase_pages(alone)) == page_plan(alone).count(PHASE_TITLE) == 1
    many = [ReferenceInfo(f"r{k}", f"r{k}") for k in range(4)] + [opt]
    crowd = make_result(tmp_path, many, {}, q2_0=(0.1, 0.0, -0.05, 0.2, 0.3))
    assert len(phase_pages(crowd)) == page_plan(crowd).count(PHASE_TITLE) == 4  # 2 x 2 rows, 2 + 3 angles


# ----------------------------------------------------------------------------- the drawn lines
def test_the_drawn_lines_keep_every_peak_of_the_trace(tmp_path) -> None:
    """Lines are drawn from a few samples a column of their axes (``format.envelope``), none of their peaks lost."""
    trace = swinging_trace(15.0, 0.3, 0.1)
    trace.q[7_780, 1] = 0.9  # one sample's spike
    result = make_result(tmp_path, [ReferenceInfo("law", "law")], {("law", 0): trace}, q2_0=(0.1,), duration=15.0)
    q2 = result.episodes[0].trace().q[:, 1]
    overlay = overlay_page(result, 0.1)
    platform = figure_set(result)[0]
    drawn = [overlay.axes[0].lines[0], next(ln for ln in platform.axes[0].lines if ln.get_label() == "q2")]
    for line in drawn:
        y = np.asarray(line.get_ydata())
        assert y.max() == q2.max() == 0.9 and y.min() == q2.min()
        assert len(y) < len(q2) / 4
        assert np.all(np.diff(np.asarray(line.get_xdata())) > 0)
    envelope = np.asarray(overlay.axes[2].lines[0].get_ydata())  # |q2| so far: it ends at the peak
    assert envelope[-1] == np.abs(q2).max()
