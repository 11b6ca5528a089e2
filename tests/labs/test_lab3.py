"""Lab 3's check (:mod:`workbench.labs.lab3`, :mod:`workbench.labs.replay`): a reference that raises is reported
with its own error, file and line; the replay runs in the student's folder, under the cells' time limit."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.labs import lab3
from workbench.labs.replay import replay
from workbench.labs.types import Context

HOME = """class MyReference:
    rate_hz = 100

    def reset(self, scenario):
        self.scenario = scenario

    def __call__(self, t, q, qdot):
        return 0.0, 0.0
"""
#: references that raise at t = 0: in __call__, in reset
RAISES = {
    "__call__": HOME.replace("        return 0.0, 0.0", "        raise ValueError(f'my own bug at t = {t}')"),
    "reset": HOME.replace("        self.scenario = scenario", "        raise KeyError('no gain for this scenario')"),
}
SAYS = {"__call__": "ValueError: my own bug at t = 0.0", "reset": "KeyError: 'no gain for this scenario'"}


def _write(folder: Path, source: str) -> int:
    """``my_reference.py`` in ``folder``; the line its ``raise`` is on (0: none)."""
    (folder / "my_reference.py").write_text(source)
    return next((i for i, line in enumerate(source.splitlines(), 1) if "raise " in line), 0)


def _ctx(folder: Path, timeout_s: float = 120.0, **answers: object) -> Context:
    base = {"REFERENCE": "my_reference.py:MyReference", "ANGLES": [0.1], "my_gaps": {"0.1": None}}
    return Context({**base, **answers}, folder.resolve(), quick=True, timeout_s=timeout_s)


@pytest.mark.parametrize("where", sorted(RAISES))
def test_a_reference_that_raises_at_t0_is_reported_with_its_own_error_file_and_line(tmp_path, where: str) -> None:
    line = _write(tmp_path, RAISES[where])
    out = lab3.check_gap(_ctx(tmp_path))
    assert out.status == "fail"
    assert f"raised in {where}" in out.text and SAYS[where] in out.text, out.text
    assert f"(my_reference.py:{line})" in out.text, out.text
    assert "reshape" not in out.text and "zero-size" not in out.text and "trace.py" not in out.text


def test_lab_check_names_the_students_error_not_the_workbenchs(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """End to end: the notebook runs (its first cell prints the reason), the check's line is the student's error."""
    assert main(["lab", "start", "3", str(tmp_path)]) == 0
    line = _write(tmp_path, RAISES["__call__"])
    capsys.readouterr()
    assert main(["lab", "check", "3", str(tmp_path), "--quick"]) == 1
    out = capsys.readouterr().out
    assert "does not run" not in out, out  # no cell of the notebook raised on the empty trace
    fail = [ln for ln in out.splitlines() if ln.startswith("  FAIL  3.1")]
    assert len(fail) == 1 and SAYS["__call__"] in fail[0] and f"(my_reference.py:{line})" in fail[0], out


def test_the_replay_runs_in_the_students_folder(tmp_path) -> None:
    """A reference that reads a file beside it by a relative path passes in the checker as in the notebook."""
    (tmp_path / "gains.npy").write_bytes(b"")
    np.save(tmp_path / "gains.npy", np.array([0.4, 0.4]))
    _write(tmp_path, HOME.replace("        self.scenario = scenario",
                                  "        import numpy as np\n        self.q5, self.q7 = np.load('gains.npy')")
           .replace("        return 0.0, 0.0", "        return float(self.q5), float(self.q7)"))
    assert not Path("gains.npy").exists() and not os.path.samefile(os.getcwd(), tmp_path)
    rows = replay(f"{tmp_path / 'my_reference.py'}:MyReference", [0.1], tmp_path, limit_s=120)
    assert rows[0.1]["status"] == "ok", rows
    assert math.isfinite(rows[0.1]["peak"]) and rows[0.1]["peak"] >= 0.1
    out = lab3.check_gap(_ctx(tmp_path, my_gaps={"0.1": 0.1}))  # the check replays it there too
    assert "your reference reaches" in out.text and "raised" not in out.text, out.text


def _replays_running(marker: str) -> list[int]:
    """The pids of processes whose command line holds ``marker`` (a replay of this test's reference)."""
    out = []
    for cmd in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if marker.encode() in cmd.read_bytes():
                out.append(int(cmd.parent.name))
        except OSError:
            continue
    return out


def test_a_replay_past_the_cell_limit_is_stopped_with_a_clear_line(tmp_path) -> None:
    _write(tmp_path, "import time\n" + HOME.replace("        return 0.0, 0.0", "        time.sleep(600)\n"
                                                                              "        return 0.0, 0.0"))
    t0 = time.perf_counter()
    out = lab3.check_gap(_ctx(tmp_path, timeout_s=3))
    assert time.perf_counter() - t0 < 40.0
    assert out.status == "fail" and "ran past the 3 s limit of a cell" in out.text, out.text
    if Path("/proc/self/cmdline").exists():
        assert not _replays_running(str(tmp_path / "my_reference.py"))  # killed, not left running
