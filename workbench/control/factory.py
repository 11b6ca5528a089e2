"""``make_controller``: the controller the episode runner and the environment use."""

from __future__ import annotations

from typing import Literal

from workbench.control.clear import HierarchicalController
from workbench.control.types import Controller, Mode
from workbench.plant.model import Plant


def make_controller(plant: Plant, mode: Mode = "passive", impl: Literal["fast", "clear"] = "fast",
                    **options) -> Controller:
    """The controller the episode loop and the environment use by default.

    ``impl="fast"`` (default): :class:`workbench.control.compiled.FastHierarchicalController`, the compiled
    implementation of the same equations (equal to this module's to ~1e-11 relative,
    ``tests/test_fast.py``); ``impl="clear"``: :class:`HierarchicalController`, the oracle.
    """
    if impl == "clear":
        return HierarchicalController(plant, mode=mode, **options)
    if impl != "fast":
        raise ValueError(f"impl {impl!r} is not one of ('fast', 'clear')")
    from workbench.control.compiled import FastHierarchicalController  # numba: imported on use

    return FastHierarchicalController(plant, mode=mode, **options)
