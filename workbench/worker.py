"""A child process that serves typed jobs one at a time under a time limit: :class:`WorkerProcess`.

Where a job runs code that may crash the interpreter (``os._exit``, a segfault), block forever or
leak state, it runs in a child of its own, started once and reused, so that such a job costs
only itself.  The parent side is :class:`WorkerProcess`; the child side is :func:`serve`, the
main loop of a *server module* (run as ``python -m SERVER``) that defines ``setup(payload)``
(called once: imports, warm-up, whatever every job needs) and ``handle(job) -> result``.

* **Start**: ``subprocess.Popen([sys.executable, "-m", SERVER, JOB_FD, RESULT_FD], pass_fds=...)``:
  a fresh interpreter (never a fork: a Dask worker, say, is multi-threaded, and a daemonic
  process may not have multiprocessing children), talking over a dedicated pair of pipes --
  never stdout or stderr, which the child inherits and a job may print to.  The first frame is
  the parent's ``sys.path`` and the setup payload; the child answers ``ready`` once set up.
* **Jobs**: any picklable object (a dataclass of the server module), one at a time
  (:meth:`WorkerProcess.run`), under a wall-clock limit counted from when a ready child gets it
  (the start-up has its own, :data:`DEFAULT_START_LIMIT_S`).
* **How a job ended** (:class:`Outcome`): :data:`FINISHED` (``value`` is the result),
  :data:`FAILED` (the server's ``handle`` raised; the child lives on; ``detail`` says what),
  :data:`DIED` (the child ended: ``detail`` is ``exit code N`` or ``killed by SIGNAME``) or
  :data:`TIMEOUT` (no result in time: the child was killed).  After a death or a time-out the
  next job starts a new child.
* **Signals and the parent's death**: the child keeps the parent's ignored SIGINT (an ignored
  disposition survives ``exec``, and Python leaves an inherited ignored SIGINT alone;
  ``ignore_sigint=True`` ignores it in the child whatever the parent does), and it ends when
  the parent does: a thread of the child waits for the job pipe to hang up (its only writer
  is the parent), then exits at once, even in the middle of a job.

Frames are an 8-byte big-endian length and that many bytes of pickle.  Not thread-safe: one
:class:`WorkerProcess` serves one caller at a time (a pool holds one per thread).
"""

from __future__ import annotations

import contextlib
import faulthandler
import math
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any

#: how a job ended
FINISHED, FAILED, DIED, TIMEOUT = "finished", "failed", "died", "timeout"
#: how long a child may take to start (its imports and ``setup``) [s]
DEFAULT_START_LIMIT_S = 120.0
#: how long a child that hung up is given to exit before it is killed [s]
REAP_S = 5.0

_HEADER = struct.Struct(">Q")


@dataclass(frozen=True)
class Outcome:
    """How a job ended: ``end`` (:data:`FINISHED`, :data:`FAILED`, :data:`DIED`, :data:`TIMEOUT`), its
    ``value`` (the result, where it finished), ``detail`` (one line: the error, ``exit code 1``,
    ``killed by SIGSEGV``, ``no result within 5 s``), the wall time from the call, the child's pid, and
    whether the child ended before it was ready (``starting``)."""

    end: str
    value: Any = None
    detail: str = ""
    wall_s: float = 0.0
    pid: int | None = None
    starting: bool = False

    @property
    def finished(self) -> bool:
        return self.end == FINISHED


@dataclass(frozen=True)
class _Hello:
    """The first frame to a child: what its ``sys.path`` is, whether it ignores SIGINT, its setup payload."""

    sys_path: list[str]
    ignore_sigint: bool
    setup: Any


class _Gone(Exception):
    """The child's end of a pipe closed (it died)."""


class _Late(Exception):
    """No frame before the deadline."""


def exit_text(returncode: int | None) -> str:
    """How a process ended, in words: ``exit code 1``, ``killed by SIGSEGV``."""
    if returncode is None:
        return "closed its pipe"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


@contextlib.contextmanager
def sigint_ignored(active: bool = True) -> Iterator[None]:
    """SIGINT ignored while children are started: they inherit it (through ``fork`` and ``exec``; a terminal's
    Ctrl-C reaches the whole process group, and the parent alone decides what it does), and Python and asyncio
    leave an inherited ignored SIGINT alone.  A no-op outside the main thread or where ``active`` is false."""
    if not active or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _send(fd: int, data: bytes) -> None:
    """One frame: ``data``'s length, then ``data``, all of it (a short write on a pipe continues)."""
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _write_frame(fd: int, obj: Any) -> None:
    _send(fd, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


class WorkerProcess:
    """A child (``python -m server``) that runs jobs one at a time; restarted after a death or a time-out.

    ``setup``: the payload of the server's ``setup`` (read at each start: change it for the next
    child); ``start_limit_s``: how long a start may take; ``ignore_sigint``: the child ignores
    SIGINT (the parent stops it itself); ``stdout``/``stderr``: the child's (default: inherited).
    """

    def __init__(self, server: str, setup: Any = None, *, start_limit_s: float = DEFAULT_START_LIMIT_S,
                 ignore_sigint: bool = False, stdout: int | IO[Any] | None = None,
                 stderr: int | IO[Any] | None = None) -> None:
        self.server = server
        self.setup = setup
        self.start_limit_s = float(start_limit_s)
        self.ignore_sigint = ignore_sigint
        self.stdout = stdout
        self.stderr = stderr
        self._proc: subprocess.Popen[bytes] | None = None
        self._job_fd = -1
        self._result_fd = -1
        self._buf = bytearray()
        self._ready = False
        self.starts = 0  # children started so far

    # ------------------------------------------------------------------ life
    @property
    def pid(self) -> int | None:
        """The running child's pid (``None`` when there is none)."""
        return None if self._proc is None else self._proc.pid

    def start(self) -> None:
        """Start a child if none runs (it sets itself up while the caller goes on)."""
        if self._proc is not None:
            return
        job_r, job_w = os.pipe()
        result_r, result_w = os.pipe()
        try:
            with sigint_ignored(self.ignore_sigint):
                self._proc = subprocess.Popen(
                    [sys.executable, "-m", self.server, str(job_r), str(result_w)], pass_fds=(job_r, result_w),
                    stdin=subprocess.DEVNULL, stdout=self.stdout, stderr=self.stderr)
        except BaseException:
            for fd in (job_r, job_w, result_r, result_w):
                os.close(fd)
            raise
        finally:
            if self._proc is not None:
                os.close(job_r)
                os.close(result_w)
        self.starts += 1
        self._job_fd, self._result_fd = job_w, result_r
        self._buf = bytearray()
        self._ready = False
        try:
            _write_frame(self._job_fd, _Hello(list(sys.path), self.ignore_sigint, self.setup))
        except OSError:  # it died at once: the next run() reports how
            pass

    def stop(self, grace_s: float = 2.0) -> None:
        """End the child: its job pipe is closed (it exits between jobs), then it is killed past ``grace_s``;
        one still setting itself up (it never took a job) is killed at once: it has nothing to finish."""
        proc = self._proc
        if proc is None:
            return
        if not self._ready:
            self._kill()
            return
        self._close_fd("_job_fd")
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        self._forget()

    def __enter__(self) -> WorkerProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # ------------------------------------------------------------------ jobs
    def run(self, job: Any, limit_s: float = math.inf) -> Outcome:
        """Run ``job`` in the child (started if need be) and wait at most ``limit_s`` for its result."""
        t0 = time.monotonic()
        try:
            self.start()
        except OSError as exc:
            return Outcome(DIED, detail=f"its process could not start: {exc.strerror or exc}", starting=True)
        pid = self.pid
        try:
            failed = self._await_ready(t0)
            if failed is not None:
                return failed
            try:
                _write_frame(self._job_fd, job)
            except OSError:
                return self._died(t0, pid)
            sent = time.monotonic()
            try:
                kind, value = self._read(sent + limit_s)
            except _Gone:
                return self._died(t0, pid)
            except _Late:
                self._kill()
                return Outcome(TIMEOUT, detail=f"no result within {limit_s:g} s (its process was stopped)",
                               wall_s=time.monotonic() - t0, pid=pid)
        except BaseException:  # Ctrl-C, or a result that cannot be read: the job in flight cannot be resumed
            self._kill()
            raise
        wall = time.monotonic() - t0
        if kind == "done":
            return Outcome(FINISHED, value=value, wall_s=wall, pid=pid)
        return Outcome(FAILED, detail=str(value), wall_s=wall, pid=pid)

    def ready(self) -> Outcome | None:
        """Start the child if need be and wait until it is set up: ``None``, or how it ended (``starting``)."""
        t0 = time.monotonic()
        try:
            self.start()
        except OSError as exc:
            return Outcome(DIED, detail=f"its process could not start: {exc.strerror or exc}", starting=True)
        try:
            return self._await_ready(t0)
        except BaseException:
            self._kill()
            raise

    # ------------------------------------------------------------------ internals
    def _await_ready(self, t0: float) -> Outcome | None:
        """Wait (up to the start limit) for the started child's ``ready``; ``None``, or how it ended."""
        if self._ready:
            return None
        pid = self.pid
        try:
            kind, value = self._read(t0 + self.start_limit_s)
        except _Gone:
            return self._died(t0, pid, starting=True)
        except _Late:
            self._kill()
            return Outcome(TIMEOUT, detail=f"its process did not start within {self.start_limit_s:g} s",
                           wall_s=time.monotonic() - t0, pid=pid, starting=True)
        if kind != "ready":
            died = self._died(t0, pid, starting=True)
            return Outcome(DIED, detail=f"its process could not be set up: {value} ({died.detail})",
                           wall_s=died.wall_s, pid=pid, starting=True)
        self._ready = True
        return None

    def _read(self, deadline: float) -> tuple[str, Any]:
        """The next frame from the child: ``(kind, value)``; :class:`_Gone` at EOF, :class:`_Late` past ``deadline``."""
        while True:
            if len(self._buf) >= _HEADER.size:
                (n,) = _HEADER.unpack_from(self._buf)
                if len(self._buf) >= _HEADER.size + n:
                    data = bytes(self._buf[_HEADER.size:_HEADER.size + n])
                    del self._buf[:_HEADER.size + n]
                    return pickle.loads(data)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise _Late
            ready, _, _ = select.select([self._result_fd], [], [], None if math.isinf(remaining) else remaining)
            if not ready:
                continue
            chunk = os.read(self._result_fd, 1 << 16)
            if not chunk:
                raise _Gone
            self._buf += chunk

    def _died(self, t0: float, pid: int | None, starting: bool = False) -> Outcome:
        """The child hung up: reap it (killed if it lingers) and say how it ended."""
        proc = self._proc
        code: int | None = None
        if proc is not None:
            try:
                code = proc.wait(timeout=REAP_S)
            except subprocess.TimeoutExpired:  # it closed its pipe but runs on
                proc.kill()
                proc.wait()
        self._forget()
        return Outcome(DIED, detail=exit_text(code), wall_s=time.monotonic() - t0, pid=pid, starting=starting)

    def _kill(self) -> None:
        proc = self._proc
        if proc is not None:
            proc.kill()
            proc.wait()
        self._forget()

    def _close_fd(self, attr: str) -> None:
        fd = getattr(self, attr)
        if fd >= 0:
            setattr(self, attr, -1)
            try:
                os.close(fd)
            except OSError:
                pass

    def _forget(self) -> None:
        self._close_fd("_job_fd")
        self._close_fd("_result_fd")
        self._proc = None
        self._ready = False
        self._buf = bytearray()


# ---------------------------------------------------------------------------------------- the child
def _read_bytes(fd: int) -> bytes | None:
    """The next frame's bytes on ``fd`` (blocking); ``None`` at EOF."""
    buf = bytearray()
    need = _HEADER.size
    n: int | None = None
    while True:
        while len(buf) < need:
            chunk = os.read(fd, need - len(buf))  # never past this frame: the next is the next call's
            if not chunk:
                return None
            buf += chunk
        if n is None:
            (n,) = _HEADER.unpack_from(buf)
            need = _HEADER.size + n
            continue
        return bytes(buf[_HEADER.size:need])


class _Watch:
    """A thread of the child that exits the process at once when the job pipe hangs up (the parent, its only
    writer, is gone or stopped it); it can be stopped and started again (:func:`unwatched`)."""

    def __init__(self, job_fd: int) -> None:
        self.job_fd = job_fd
        self.thread: threading.Thread | None = None
        self.wake = (-1, -1)

    def start(self) -> None:
        if self.thread is not None:
            return
        self.wake = os.pipe()
        self.thread = threading.Thread(target=self._run, args=(self.wake[0],), name="workbench-worker-watch",
                                       daemon=True)
        self.thread.start()

    def stop(self) -> None:
        if self.thread is None:
            return
        os.write(self.wake[1], b"x")
        self.thread.join()
        for fd in self.wake:
            os.close(fd)
        self.thread, self.wake = None, (-1, -1)

    def _run(self, wake_fd: int) -> None:
        poller = select.poll()
        poller.register(self.job_fd, 0)  # no events asked for: only a hang-up (or an error) wakes it for this one
        poller.register(wake_fd, select.POLLIN)
        while True:
            try:
                events = poller.poll()
            except InterruptedError:
                continue
            if any(fd == wake_fd for fd, _ in events):
                return
            if events:
                _exit(0)


_WATCH: _Watch | None = None


@contextlib.contextmanager
def unwatched() -> Iterator[None]:
    """In a child: no thread of ours runs while the block does (for a job that forks, as the warm-up's helper
    does: a fork copies other threads' locks in whatever state they are).  The parent's death is then seen
    at the next read or write of a pipe, after the block."""
    watch = _WATCH
    if watch is not None:
        watch.stop()
    try:
        yield
    finally:
        if watch is not None:
            watch.start()


def _exit(code: int) -> None:
    """Leave now (no atexit, no thread joins: a job may have left threads behind), streams flushed."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed or broken stream: nothing to flush
            pass
    os._exit(code)


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def serve(setup: Callable[[Any], Any], handle: Callable[[Any], Any], argv: list[str] | None = None) -> None:
    """The child's main loop (a server module's ``__main__``): set up once, then answer each job in turn.

    ``argv``: the job and result descriptors (default ``sys.argv[1:3]``).  A job whose ``handle``
    raises is answered with the error (the child lives on); ``SystemExit`` or a signal ends the
    child, and the parent reports how.  Never returns.
    """
    code = 0
    try:
        faulthandler.disable()  # a crash is reported by the parent, from the exit signal
        args = sys.argv[1:3] if argv is None else argv
        job_fd, result_fd = int(args[0]), int(args[1])
        raw = _read_bytes(job_fd)
        hello = None if raw is None else pickle.loads(raw)
        if not isinstance(hello, _Hello):
            _exit(0)
        sys.path[:] = hello.sys_path
        if hello.ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        global _WATCH
        _WATCH = _Watch(job_fd)
        _WATCH.start()
        try:
            setup(hello.setup)
        except Exception as exc:
            _write_frame(result_fd, ("setup-failed", _one_line(exc)))
            _exit(1)
        _write_frame(result_fd, ("ready", os.getpid()))
        while True:
            raw = _read_bytes(job_fd)
            if raw is None:
                break
            try:
                frame: tuple[str, Any] = ("done", handle(pickle.loads(raw)))
                data = pickle.dumps(frame, protocol=pickle.HIGHEST_PROTOCOL)
            except Exception as exc:  # the server's own error (a job it cannot read, a result it cannot send)
                frame = ("error", _one_line(exc))
                data = pickle.dumps(frame, protocol=pickle.HIGHEST_PROTOCOL)
            try:
                _send(result_fd, data)
            except OSError:  # the parent is gone
                break
    except SystemExit as exc:  # a job called sys.exit(): the process ends, as it asked
        code = 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 1
    except KeyboardInterrupt:
        code = 130
    except BaseException:  # anything else ends the child; the parent reports the exit code
        code = 1
    _exit(code)
