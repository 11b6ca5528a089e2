"""Building the report (:mod:`workbench.report.build`): the page families are the plan, empty labels, the collector."""

from __future__ import annotations

import gc

import numpy as np
import pytest
from matplotlib.figure import Figure

from tests.support.drawing import render
from workbench.report import page_plan
from workbench.report.build import collector_paused, page_families, still_empty_labels


def test_the_families_are_the_plan(result) -> None:
    fams = page_families(result)
    assert [t for f in fams for t in f.titles] == page_plan(result)
    assert all(f.cost > 0 for f in fams)


def test_still_empty_labels_change_nothing_drawn() -> None:
    axes = {}

    def draw(still: bool):
        def fill(fig: Figure) -> None:
            top, bottom = fig.subplots(2, 1)
            bottom.set_xlabel("t [s]")
            top.set_ylabel("q2 [rad]")
            for ax in (top, bottom):
                ax.plot([0, 1, 2], [3, 1, 2])
            if still:
                still_empty_labels(fig)
            axes[still] = bottom
        return fill

    assert np.array_equal(render(draw(False), dpi=100), render(draw(True), dpi=100))
    assert axes[True].xaxis.label.get_position() == axes[False].xaxis.label.get_position()  # placed as before


# ----------------------------------------------------------------------------- the collector
@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_paused_and_given_back_as_it_was(enabled: bool) -> None:
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        with pytest.raises(RuntimeError), collector_paused():
            assert not gc.isenabled()
            raise RuntimeError("a page failed")
        assert gc.isenabled() == enabled
    finally:
        (gc.enable if was else gc.disable)()
