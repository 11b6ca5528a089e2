import numpy as np
import pytest

from workbench.control import HierarchicalController
from workbench.plant.model import Plant
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


@pytest.fixture(scope="session")
def plant() -> Plant:
    return Plant.load()


@pytest.fixture(scope="session")
def controller(plant: Plant) -> HierarchicalController:
    return HierarchicalController(plant)


@pytest.fixture(scope="session")
def episode() -> Episode:
    return Episode(Scenario())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
