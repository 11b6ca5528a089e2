"""Lab 2 (:mod:`workbench.labs.lab2`): its sweep is that of ``validate``."""

from __future__ import annotations

import pytest


# --------------------------------------------------------------------------- the tools the labs use
def test_lab2_sweep_is_that_of_validate() -> None:
    from workbench.analysis.validation import decoupling
    from workbench.labs.lab2 import ratio, sweep_errors

    sw = {"duration_s": 1.5, "frequency_hz": 2.0, "amplitude": 0.3}
    mine = ratio(sweep_errors(False, "tau_u", **sw), sweep_errors(True, "tau_u", **sw))
    assert mine == pytest.approx(decoupling(**sw)["ratio"], rel=1e-12)
