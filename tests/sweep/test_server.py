"""The sweep's worker processes (:mod:`workbench.sweep.server`): how each job ended, and dying with the parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from workbench.scenario import Scenario


def test_a_worker_process_says_how_each_job_ended_and_the_next_job_gets_a_new_one(broken_refs) -> None:
    from workbench.sweep.server import RunEpisode, Setup
    from workbench.worker import DIED, FAILED, FINISHED, TIMEOUT, WorkerProcess

    sc = Scenario(duration_s=0.05).to_dict()
    with WorkerProcess("workbench.sweep.server", Setup(("hold",)), stdout=subprocess.DEVNULL) as child:
        ok = child.run(RunEpisode("hold", "hold", sc), 60)
        assert ok.end == FINISHED and ok.value["metrics"]["status"] == "ok" and ok.value["cacheable"]
        first = ok.pid
        assert child.run(RunEpisode("hold", "hold", sc), 60).pid == first  # one process serves job after job
        printed = child.run(RunEpisode(f"{broken_refs / 'prints.py'}:Prints", "Prints", sc), 60)
        assert printed.end == FINISHED and printed.value["metrics"]["status"] == "ok"  # stdout is not the pipe
        dies = child.run(RunEpisode(f"{broken_refs / 'dies.py'}:Dies", "Dies", sc), 60)
        assert (dies.end, dies.detail, dies.pid) == (DIED, "exit code 3", first)
        segv = child.run(RunEpisode(f"{broken_refs / 'segv.py'}:ResetDies", "ResetDies", sc), 60)
        assert (segv.end, segv.detail) == (DIED, "killed by SIGSEGV") and segv.pid != first
        t0 = time.monotonic()
        blocks = child.run(RunEpisode(f"{broken_refs / 'blocks.py'}:Blocks", "Blocks", sc), 2.0)
        assert blocks.end == TIMEOUT and "2 s" in blocks.detail and time.monotonic() - t0 < 60
        with pytest.raises(ProcessLookupError):  # killed
            os.kill(blocks.pid, 0)
        again = child.run(RunEpisode("hold", "hold", sc), 60)
        assert again.end == FINISHED and again.pid not in (first, segv.pid, blocks.pid)
        wrong = child.run("not a job", 60)
        assert wrong.end == FAILED and "not a sweep job" in wrong.detail and wrong.pid == again.pid
        assert child.run(RunEpisode("hold", "hold", sc), 60).pid == again.pid  # an error costs no process
        assert child.starts == 4
    assert child.pid is None


PARENT = '''
import signal, sys, time
from workbench.sweep.server import RunEpisode, Setup
from workbench.scenario import Scenario
from workbench.worker import WorkerProcess

if sys.argv[2] == "ignore":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
child = WorkerProcess("workbench.sweep.server", Setup(warm=False, construct=False))
child.start()
print(child.pid, flush=True)
child.run(RunEpisode(sys.argv[1], "x", Scenario(duration_s=0.05).to_dict()), 600)
'''


def _gone(pid: int, within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:  # a child of ours that exited: reap it
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return False


#: blocks in its first step, once it has said so in the file $WB_TEST_READY names
BLOCKS_READY = '''import os
import time
from pathlib import Path


class BlocksReady:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        Path(os.environ["WB_TEST_READY"]).write_text(str(os.getpid()))
        time.sleep(1e6)
'''


def test_a_worker_process_dies_with_its_parent_and_keeps_its_ignored_sigint(tmp_path) -> None:
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    (tmp_path / "blocks_ready.py").write_text(BLOCKS_READY)
    blocks = f"{tmp_path / 'blocks_ready.py'}:BlocksReady"
    ready = tmp_path / "ready"
    # the parent ignores SIGINT: so does the child, in the middle of its (blocked) job
    parent = subprocess.Popen([sys.executable, str(script), blocks, "ignore"], stdout=subprocess.PIPE, text=True,
                              env=os.environ | {"WB_TEST_READY": str(ready)})
    try:
        pid = int(parent.stdout.readline())
        deadline = time.monotonic() + 60
        while not (ready.exists() and ready.read_text()):  # the child has taken the job and blocks in it
            assert parent.poll() is None and time.monotonic() < deadline, "the child never took the job"
            time.sleep(0.05)
        os.kill(pid, signal.SIGINT)
        assert not _gone(pid, 1.0), "the child did not keep the parent's ignored SIGINT"
        with open(f"/proc/{pid}/status") as fh:
            ignored = int(next(ln for ln in fh if ln.startswith("SigIgn:")).split()[1], 16)
        assert ignored & (1 << (signal.SIGINT - 1))
        parent.kill()  # SIGKILL: no clean-up of its own; the child ends with it
        parent.wait()
        assert _gone(pid, 10.0), "the child outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
