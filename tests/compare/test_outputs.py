"""The comparison's output set (:mod:`workbench.compare.outputs`): replaced as one, OS errors while installing,
stale staging folders, and a killed run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.support.episode_endings import config, is_previous_set, previous_set, single_line, stub_report
from workbench.cli import main


def test_os_errors_while_installing_are_one_line_exit_2_and_leave_the_previous_set(tmp_path, monkeypatch,
                                                                                    capsys) -> None:
    import workbench.compare.outputs as outputs
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", stub_report)

    out = tmp_path / "out"
    previous_set(out)
    real = os.replace
    calls = []

    def failing(src, dst):
        calls.append((src, dst))
        if len(calls) == 4:  # halfway through the swap
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(outputs, "_replace", failing)
    rc = main(["compare", "--reference", "hold", "--q2-0", "0.1", "--duration", "0.2", "--no-render",
               "--out", str(out), "--json", str(tmp_path / "copy.json")])
    err = single_line(capsys.readouterr().err)
    assert rc == 2 and "No space left on device" in err and str(out) in err
    assert len(calls) >= 4
    assert is_previous_set(out) and sorted(p.name for p in out.iterdir()) == [
        ".workbench.lock", "metrics.csv", "metrics.json", "report.pdf", "traces", "videos"]
    assert not (tmp_path / "copy.json").exists()


# ------------------------------------------------------------------------------ the output set, replaced as one
def test_the_output_set_is_replaced_as_one(tmp_path, monkeypatch) -> None:
    import workbench.compare.outputs as outputs
    from workbench.compare import compare

    out = tmp_path / "out"
    previous_set(out)
    (out / "notes.txt").write_text("mine")  # not ours: left alone
    real = os.replace
    seen = []

    def kinds() -> set[str]:
        """Which set each of our entries in ``out`` belongs to: old, new."""
        found = set()
        for name in ("report.pdf", "metrics.json", "metrics.csv"):
            if (out / name).exists():
                found.add("old" if (out / name).read_bytes() == b"old" else "new")
        for name in ("traces", "videos"):
            if (out / name).is_dir():
                found.add("old" if any(p.name.startswith("old.") for p in (out / name).iterdir()) else "new")
        return found

    def watching(src, dst):
        r = real(src, dst)
        seen.append(kinds())
        return r

    monkeypatch.setattr(outputs, "_replace", watching)
    compare(config("hold"), out, build_report=stub_report)
    assert seen and all(s != {"old", "new"} for s in seen), seen  # a reader never sees a mix
    # exactly the new set (no videos/ left from the earlier --video run), and the user's file
    assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.csv", "metrics.json", "notes.txt",
                                                     "report.pdf", "traces"]
    assert [p.name for p in (out / "traces").iterdir()] == ["hold_q2_+0.100.npz"]
    assert (out / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------------------ a killed run
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purpose
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_stale_staging_folders_are_removed_by_the_next_run_live_ones_kept(tmp_path) -> None:
    from workbench.compare import compare
    from workbench.compare.outputs import OWNER_FILE

    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / ".compare-dead").mkdir()
    (out / ".compare-dead" / OWNER_FILE).write_text(f"{dead.pid}\n")
    (out / ".compare-live").mkdir()
    (out / ".compare-live" / OWNER_FILE).write_text(f"{os.getpid()}\n")  # this process: alive
    (out / ".compare-starting").mkdir()  # no owner yet, just made: a run that is starting
    compare(config("hold"), out, build_report=stub_report)
    hidden = sorted(p.name for p in out.iterdir() if p.name.startswith("."))
    assert hidden == [".compare-live", ".compare-starting", ".workbench.lock"]


def test_a_killed_run_leaves_nothing_behind_after_the_next(status_refs, tmp_path) -> None:
    from workbench.compare import compare

    out = tmp_path / "out"
    pidfile = tmp_path / "episode.pid"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "compare", "--reference", f"{status_refs}:Sleepy",
                             "--q2-0", "0.1", "--duration", "0.2", "--no-render", "--out", str(out)],
                            env=os.environ | {"WB_TEST_PIDFILE": str(pidfile)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    child = None
    try:
        deadline = time.monotonic() + 60
        while not (pidfile.exists() and pidfile.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int(pidfile.read_text())
        proc.kill()
        proc.wait()
        assert [p.name for p in out.iterdir() if p.name.startswith(".compare-")]  # left by the killed run
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child)  # the episode died with the comparison
        compare(config("hold"), out, build_report=stub_report)
        assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.csv", "metrics.json", "report.pdf",
                                                         "traces"]
    finally:
        if proc.poll() is None:
            proc.kill()
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)
