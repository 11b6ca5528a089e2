"""The one process layer (:mod:`workbench.worker`): a child, forked or exec'd, that runs typed jobs, under time
limits, and says how each ended.  Every case runs in both start modes unless it is about one of them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests._worker_server import Echo, Exit, Kill, Raise, Setup, Sleep
from workbench.worker import DIED, FAILED, FINISHED, TIMEOUT, WorkerProcess, can_fork, exit_text, wait

SERVER = "tests._worker_server"
ROOT = str(Path(__file__).resolve().parent.parent)  # where ``python -m tests._worker_server`` finds it


MODES = [pytest.param(False, id="exec"), pytest.param(True, id="fork")]


def _worker(fork: bool, setup: object = None, **kw: object) -> WorkerProcess:
    if fork and not can_fork():
        pytest.skip("no fork on this platform")
    if fork:
        return WorkerProcess(SERVER, setup, fork=True, **kw)
    return WorkerProcess(SERVER, setup, env={"PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])},
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)


@pytest.mark.parametrize("fork", MODES)
def test_each_way_a_job_ends_is_told_apart_and_the_next_job_gets_a_new_child(fork: bool) -> None:
    with _worker(fork, "payload") as w:
        ok = w.run(Echo(3))
        assert ok.end == FINISHED and ok.value == (3, ok.pid, "payload") and ok.pid != os.getpid()
        failed = w.run(Raise("no"))
        assert (failed.end, failed.detail) == (FAILED, "ValueError: no") and failed.pid == ok.pid  # it lives on
        died = w.run(Exit(3))
        assert (died.end, died.detail, died.returncode, died.pid) == (DIED, "exit code 3", 3, ok.pid)
        segv = w.run(Kill(signal.SIGSEGV))
        assert (segv.end, segv.detail) == (DIED, "killed by SIGSEGV") and segv.pid != ok.pid
        late = w.run(Sleep(10), limit_s=0.3)
        assert late.end == TIMEOUT and late.detail == "no result within 0.3 s (its process was stopped)"
        assert late.wall_s < 5
        again = w.run(Echo(4))
        assert again.finished and again.pid not in (ok.pid, segv.pid, late.pid) and w.starts == 4


@pytest.mark.parametrize("fork", MODES)
def test_the_time_limit_counts_from_when_a_ready_child_gets_the_job(fork: bool) -> None:
    with _worker(fork, Setup(sleep_s=0.6)) as w:
        out = w.run(Sleep(0.1), limit_s=0.4)  # its start-up (0.6 s) is not the job's
        assert out.finished and out.wall_s > 0.6


@pytest.mark.parametrize("fork", MODES)
def test_a_setup_that_fails_or_takes_too_long_is_a_failed_start(fork: bool) -> None:
    with _worker(fork, Setup(fail="no GL here")) as w:
        out = w.run(Echo(1))
        assert out.end == DIED and out.starting and "RuntimeError: no GL here" in out.detail
    with _worker(fork, Setup(sleep_s=5), start_limit_s=0.3) as w:
        out = w.ready()
        assert out is not None and out.end == TIMEOUT and out.starting
        assert out.detail == "its process did not start within 0.3 s"


@pytest.mark.parametrize("fork", MODES)
def test_ready_returns_once_the_child_is_set_up_and_then_it_takes_jobs(fork: bool) -> None:
    with _worker(fork, Setup(sleep_s=0.3), start_limit_s=30) as w:
        t0 = time.monotonic()
        assert w.ready() is None and w.is_ready and not w.busy
        assert 0.3 <= time.monotonic() - t0 < 10  # waited for the setup, not for its start limit
        assert w.ready() is None  # already set up: at once
        out = w.run(Echo(1))
        assert out.finished and w.starts == 1


@pytest.mark.parametrize("fork", MODES)
def test_one_caller_keeps_several_children_busy(fork: bool) -> None:
    workers = [_worker(fork) for _ in range(3)]
    try:
        t0 = time.monotonic()
        for w in workers:
            w.submit(Sleep(0.5))
        done: dict[int, float] = {}
        while len(done) < 3:
            wait(workers, timeout=5)
            for i, w in enumerate(workers):
                if i not in done and (out := w.poll()) is not None:
                    assert out.finished
                    done[i] = time.monotonic() - t0
        assert max(done.values()) < 1.4  # side by side, not one after the other (3 x 0.5 s)
        assert not any(w.busy for w in workers)
    finally:
        for w in workers:
            w.stop()


def test_a_forked_child_holds_no_other_childs_pipe_so_each_stops_at_once() -> None:
    first = _worker(True)
    second = _worker(True)  # forked while the first runs: it must not keep the first's job pipe open
    try:
        assert first.run(Echo(1)).finished and second.run(Echo(2)).finished
        pid = first.pid
        t0 = time.monotonic()
        first.stop(grace_s=5)
        assert time.monotonic() - t0 < 2  # it saw its pipe hang up: no kill after the grace
        assert pid is not None
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)  # reaped
    finally:
        second.stop()


_ORPHAN = """
import sys, time
sys.path.insert(0, {root!r})
from workbench.worker import WorkerProcess
from tests._worker_server import Sleep
w = WorkerProcess("tests._worker_server", fork={fork}, env={{"PYTHONPATH": {root!r}}})
w.submit(Sleep(60))
while not w.is_ready:
    w.poll(); time.sleep(0.01)
print(w.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("fork", MODES)
def test_a_child_ends_with_its_parent_even_in_the_middle_of_a_job(fork: bool, tmp_path: Path) -> None:
    code = _ORPHAN.format(root=ROOT, fork=fork)
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail("the child outlived its parent")
    finally:
        parent.kill()
        parent.wait()


def test_exit_text_names_codes_and_signals() -> None:
    assert exit_text(0) == "exit code 0" and exit_text(-signal.SIGKILL) == "killed by SIGKILL"
    assert exit_text(-99) == "killed by signal 99" and exit_text(None) == "closed its pipe"
