"""Folder locks: a second run on a held folder is refused at once, naming the holder; a run whose holder has
ended waits for the children that still hold the lock with it, and then proceeds."""

from __future__ import annotations

import fcntl
import os
import socket
import time

import pytest

from workbench.lock import ENDING_GRACE_S, LOCK_FILE, FolderBusy, FolderLock


def _hold_in_child(folder, holder_text: str, seconds: float) -> int:
    """A forked child takes the folder's flock with ``holder_text`` in the file and lets go after ``seconds``."""
    folder.mkdir(parents=True, exist_ok=True)
    ready_r, ready_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: hold, say so, wait, exit
        try:
            fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.ftruncate(fd, 0)
            os.pwrite(fd, holder_text.encode(), 0)
            os.write(ready_w, b"x")
            time.sleep(seconds)
        finally:
            os._exit(0)
    os.close(ready_w)
    os.read(ready_r, 1)
    os.close(ready_r)
    return pid


def _dead_pid() -> int:
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    return pid


def test_a_live_holder_is_refused_at_once_by_name(tmp_path) -> None:
    holder = f"pid {os.getpid()} on {socket.gethostname()} (workbench compare), since now"
    child = _hold_in_child(tmp_path / "out", holder, 5.0)
    try:
        t0 = time.monotonic()
        with pytest.raises(FolderBusy, match=f"in use by pid {os.getpid()}"):
            FolderLock(tmp_path / "out", "--out").acquire()
        assert time.monotonic() - t0 < 0.5 * ENDING_GRACE_S
    finally:
        os.kill(child, 9)
        os.waitpid(child, 0)


def test_the_lock_of_an_ended_run_is_waited_for_while_its_children_let_go(tmp_path) -> None:
    holder = f"pid {_dead_pid()} on {socket.gethostname()} (workbench compare), since then"
    child = _hold_in_child(tmp_path / "out", holder, 0.3)
    try:
        lock = FolderLock(tmp_path / "out", "--out").acquire()
        lock.release()
    finally:
        os.waitpid(child, 0)


def test_an_ended_runs_children_that_do_not_let_go_are_refused_after_the_grace(tmp_path) -> None:
    holder = f"pid {_dead_pid()} on {socket.gethostname()} (workbench compare), since then"
    child = _hold_in_child(tmp_path / "out", holder, 30.0)
    try:
        t0 = time.monotonic()
        with pytest.raises(FolderBusy):
            FolderLock(tmp_path / "out", "--out").acquire()
        assert ENDING_GRACE_S <= time.monotonic() - t0 < ENDING_GRACE_S + 1.0
    finally:
        os.kill(child, 9)
        os.waitpid(child, 0)
