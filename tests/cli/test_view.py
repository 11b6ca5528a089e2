"""``workbench view`` (:mod:`workbench.cli.view`): without a display it says so; with one it drives the closed loop."""

from __future__ import annotations

import os

import pytest

from tests.support.comparison_outputs import run_cli


def test_view_without_a_display_says_so() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = run_cli("view", "--reference", "hold", env=env)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "display" in lines[0]


class FakeViewer:
    """Stands in for ``mujoco.viewer``'s passive handle: counts syncs, closes after the episode."""

    def __init__(self, model, data) -> None:
        self.data, self.syncs, self.open = data, 0, True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.open = False

    def is_running(self) -> bool:
        if self.syncs and self.data.time >= 0.3 - 1e-9:
            self.open = False  # the user closes the window once the episode is over
        return self.open

    def lock(self):
        import contextlib

        return contextlib.nullcontext()

    def sync(self) -> None:
        self.syncs += 1


def test_view_drives_the_closed_loop_in_the_viewer(capsys) -> None:
    import types

    from workbench.cli.view import _watch
    from workbench.references import Sine
    from workbench.scenario import Scenario

    handles = []

    def launch_passive(model, data):
        handles.append(FakeViewer(model, data))
        return handles[0]

    fake = types.SimpleNamespace(launch_passive=launch_passive)
    rc = _watch(fake, Scenario(q2_0=0.1, duration_s=0.3), Sine(), "sine", speed=5.0)
    assert rc == 0 and "sine: ok" in capsys.readouterr().out
    viewer = handles[0]
    assert viewer.data.time == pytest.approx(0.3, abs=1e-9)  # the whole episode ran, in the viewer's data
    assert viewer.syncs >= 2
