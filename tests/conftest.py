from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from tests.support.episode_endings import STATUS_REFERENCES
from tests.support.failing_references import REFERENCES
from tests.support.sweeps import BROKEN
from workbench.control import HierarchicalController
from workbench.plant.model import Plant
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C's tests send SIGINT to this process and its children.  A shell without job control starts a
    background command (``pytest &``, ``nohup``) with SIGINT ignored, which a training keeps ignored (as
    nohup asks) and every child inherits; the suite restores Python's own handler so that it tests
    what a terminal's Ctrl-C does however it was launched."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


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


@pytest.fixture(scope="module")
def failing_refs(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("failing_refs") / "user_refs.py"
    f.write_text(REFERENCES)
    return f


@pytest.fixture()
def stubbed_report(monkeypatch):
    """The report as a stub PDF (these tests are about which files are written, not what the PDF shows)."""
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", lambda result, path: Path(path).write_bytes(b"%PDF stub"))


@pytest.fixture(scope="module")
def status_refs(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("status_refs") / "status_refs.py"
    f.write_text(STATUS_REFERENCES)
    return f


@pytest.fixture(scope="module")
def broken_refs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("broken")
    for name, text in BROKEN.items():
        (folder / name).write_text(text)
    return folder
