"""Choosing a controller (:mod:`workbench.control.factory`): the default is the compiled one."""

from __future__ import annotations

import pytest

from workbench.control import HierarchicalController, make_controller
from workbench.control.compiled import FastHierarchicalController
from workbench.plant.model import Plant


def test_make_controller_default_is_fast(plant: Plant) -> None:
    assert type(make_controller(plant)) is FastHierarchicalController
    assert type(make_controller(plant, impl="clear")) is HierarchicalController
    assert make_controller(plant, mode="paper", cond_limit=50.0).cond_limit == 50.0
    with pytest.raises(ValueError, match="impl"):
        make_controller(plant, impl="numpy")
