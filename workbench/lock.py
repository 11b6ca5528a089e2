"""Folder locks: two runs that would write the same folder never do so at once.

A run takes the lock of each folder it writes (``compare --out``, a sweep's ``--out`` and its
cache, ``train --out`` and ``--run-dir``) before any work; a second run on the same folder is
refused with one line naming the holder (exit code 2).  The lock is an advisory ``flock`` on
``FOLDER/.workbench.lock``: the kernel drops it when the holding process ends in any way (a
crash or ``kill -9`` included), so a lock is never stale, and the file's text only says who
holds it.  Children that inherit the descriptor hold the lock with their parent; that is what
a run's worker processes should do.  They end with it (:mod:`workbench.worker`), but not in the
same instant: a run that finds the lock held by a process of this host that has ended waits up
to :data:`ENDING_GRACE_S` for its children to let go.  Where the platform has no ``flock`` (Windows) the lock is
not taken, and the run proceeds without it.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path
from types import TracebackType

from workbench.errors import UsageError

#: the lock file inside a locked folder
LOCK_FILE = ".workbench.lock"


#: how long a run waits for the lock of a run that has ended (its children, which hold it too, end with it)
ENDING_GRACE_S = 2.0


def _holder_ended(holder: str) -> bool:
    """Whether the holder text names a process on this host that no longer runs."""
    parts = holder.split()
    if len(parts) < 4 or parts[0] != "pid" or parts[2] != "on" or parts[3] != socket.gethostname():
        return False
    try:
        os.kill(int(parts[1]), 0)
    except ProcessLookupError:
        return True
    except (ValueError, OSError):
        return False
    return False


class FolderBusy(UsageError):
    """Another run holds the folder's lock (one line naming it, exit code 2)."""


def _holder_text() -> str:
    command = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv)) or "python"
    started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
    return f"pid {os.getpid()} on {socket.gethostname()} ({command}), since {started}"


class FolderLock:
    """An exclusive lock on ``folder`` (made if missing) for as long as the ``with`` block runs.

    ``option`` names the folder in the message (``--out``).  Re-entrant within one process for
    the same folder (a run locking ``--out`` and a cache inside it twice is not refused).
    """

    #: folders this process holds: their lock's descriptor and how many ``FolderLock`` hold it
    _held: dict[str, list[int]] = {}

    def __init__(self, folder: str | Path, option: str) -> None:
        self.folder = Path(folder)
        self.option = option
        self._key = ""

    def acquire(self) -> FolderLock:
        try:
            import fcntl
        except ImportError:  # no flock here: proceed unlocked
            return self
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._key = str(self.folder.resolve())
        except OSError as exc:
            raise UsageError(f"{self.option} {str(self.folder)!r}: cannot make the folder: "
                             f"{exc.strerror or exc}") from None
        if self._key in FolderLock._held:
            FolderLock._held[self._key][1] += 1
            return self
        path = self.folder / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise UsageError(f"{self.option} {str(self.folder)!r}: cannot lock it ({exc.strerror or exc}): "
                             "expected a writable folder") from None
        deadline = time.monotonic() + ENDING_GRACE_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
                if _holder_ended(holder) and time.monotonic() < deadline:
                    time.sleep(0.02)  # the run is gone; its children, which inherited the lock, are ending
                    continue
                os.close(fd)
                raise FolderBusy(f"{self.option} {str(self.folder)!r} is in use by {holder}: "
                                 "wait for that run to end, or choose another folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, (_holder_text() + "\n").encode(), 0)
        FolderLock._held[self._key] = [fd, 1]
        return self

    def release(self) -> None:
        held = FolderLock._held.get(self._key)
        key, self._key = self._key, ""
        if held is None:
            return
        held[1] -= 1
        if held[1] > 0:
            return
        del FolderLock._held[key]
        try:
            os.ftruncate(held[0], 0)
        except OSError:
            pass
        os.close(held[0])  # closing the last descriptor drops the flock

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
