"""The one process layer: a child that serves typed jobs one at a time under a time limit (:class:`WorkerProcess`).

Where a job runs code that may crash the interpreter (``os._exit``, a segfault), block forever or
leak state, it runs in a child of its own, started once and reused, so that such a job costs
only itself.  A *server module* defines ``setup(payload)`` (called once in the child: imports,
warm-up, a GL context) and ``handle(job) -> result``; a job is a dataclass of that module.

* **Start**, one of two ways: ``fork=True`` forks this process (nothing is imported twice: the
  comparison's episodes, the report's parts, the compile helper; the payload is not pickled) --
  only from a process that runs no other thread of its own, since a fork copies every lock in
  whatever state it is; or, by default, ``python -m SERVER`` in a fresh interpreter (``env``
  added to its environment: ``MUJOCO_GL`` for a render child; safe from a multi-threaded
  process such as a Dask worker).  Either way the child talks over its own pair of pipes, never
  stdout or stderr, which it inherits and a job may print to, and answers ``ready`` once set up.
* **Jobs**: :meth:`WorkerProcess.run` waits for one; :meth:`~WorkerProcess.submit` and
  :meth:`~WorkerProcess.poll` let one caller keep several children busy (:func:`wait` blocks
  until one of them has something to say).  A job's wall-clock limit counts from when a ready
  child gets it; the start-up has its own (``start_limit_s``).
* **How a job ended** (:class:`Outcome`): :data:`FINISHED` (``value`` is the result),
  :data:`FAILED` (``handle`` raised; the child lives on; ``detail`` says what), :data:`DIED`
  (the child ended: ``exit code N`` or ``killed by SIGNAME``) or :data:`TIMEOUT` (no result in
  time: the child was killed).  After a death or a time-out the next job starts a new child.
* **Signals and the parent's death**: an exec'd child keeps the parent's ignored SIGINT
  (``ignore_sigint=True`` ignores it whatever the parent does); a forked one also gets the
  default action for a SIGINT or SIGTERM the parent handles in Python, so that Ctrl-C stops it
  quietly while the parent cleans up.  Every child ends when the parent does: a thread of the
  child waits for its job pipe to hang up (the parent holds its only write end: a forked child
  closes the other children's), then exits at once, even in the middle of a job.

Frames are an 8-byte big-endian length and that many bytes of pickle.  Not thread-safe: one
:class:`WorkerProcess` serves one caller at a time (a pool holds one per thread).
"""

from __future__ import annotations

import contextlib
import faulthandler
import importlib
import math
import multiprocessing as mp
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Any

from workbench.errors import one_line

#: how a job ended
FINISHED, FAILED, DIED, TIMEOUT = "finished", "failed", "died", "timeout"
#: how long a child may take to start (its imports and ``setup``) [s]
DEFAULT_START_LIMIT_S = 120.0
#: how long a child that hung up is given to exit before it is killed [s]
REAP_S = 5.0
#: signals that stop a run from outside (Ctrl-C, kill, a closed terminal, Ctrl-\\), not a crash of its own
INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)

_HEADER = struct.Struct(">Q")
#: the parent's ends of every live child's pipes: a forked child closes those of the others
_PARENT_FDS: set[int] = set()


# ---------------------------------------------------------------------------------------- shared helpers
def signal_name(number: int) -> str:
    """``SIGSEGV``, or ``signal 99`` for a number no signal has."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def exit_text(returncode: int | None) -> str:
    """How a process ended, in words: ``exit code 1``, ``killed by SIGSEGV``."""
    if returncode is None:
        return "closed its pipe"
    if returncode < 0:
        return f"killed by {signal_name(-returncode)}"
    return f"exit code {returncode}"


def interrupted(returncode: int | None) -> bool:
    """Whether a child was killed by one of the :data:`INTERRUPTS` (stopped from outside, not a crash)."""
    return returncode is not None and returncode < 0 and -returncode in INTERRUPTS


def can_fork() -> bool:
    """Whether this platform can fork a process (POSIX)."""
    return "fork" in mp.get_all_start_methods()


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


# ---------------------------------------------------------------------------------------- frames
def _send(fd: int, data: bytes) -> None:
    """One frame: ``data``'s length, then ``data``, all of it (a short write on a pipe continues)."""
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:  # a non-blocking pipe that is full: wait until it drains
            select.select([], [fd], [])


def _write_frame(fd: int, obj: Any) -> None:
    _send(fd, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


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


@dataclass(frozen=True)
class Outcome:
    """How a job ended: ``end`` (:data:`FINISHED`, :data:`FAILED`, :data:`DIED`, :data:`TIMEOUT`), its
    ``value`` (the result, where it finished), ``detail`` (one line: the error, ``exit code 1``,
    ``killed by SIGSEGV``, ``no result within 5 s``), the wall time from the call, the child's pid, its
    exit code (where it ended), and whether the child ended before it was ready (``starting``)."""

    end: str
    value: Any = None
    detail: str = ""
    wall_s: float = 0.0
    pid: int | None = None
    starting: bool = False
    returncode: int | None = None

    @property
    def finished(self) -> bool:
        return self.end == FINISHED


@dataclass(frozen=True)
class _Hello:
    """The first frame to an exec'd child: its ``sys.path``, whether it ignores SIGINT, its setup payload."""

    sys_path: list[str]
    ignore_sigint: bool
    setup: Any


class _Forked:
    """A forked child, with the part of :class:`subprocess.Popen`'s interface used here."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            if time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(str(self.pid), timeout or 0.0)
            time.sleep(delay)
            delay = min(2 * delay, 0.05)
        return self.returncode  # type: ignore[return-value]

    def kill(self) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)


class WorkerProcess:
    """A child that runs jobs of the server module ``server`` one at a time; restarted after a death or a time-out.

    ``setup``: the payload of the server's ``setup`` (read at each start: change it for the next
    child); ``fork``: fork this process rather than start ``python -m server``; ``env``: added to an
    exec'd child's environment; ``start_limit_s``: how long a start may take; ``ignore_sigint``: the
    child ignores SIGINT (the parent stops it itself); ``stdout``/``stderr``: an exec'd child's
    (default: inherited).
    """

    def __init__(self, server: str, setup: Any = None, *, fork: bool = False, env: dict[str, str] | None = None,
                 start_limit_s: float = DEFAULT_START_LIMIT_S, ignore_sigint: bool = False,
                 stdout: int | IO[Any] | None = None, stderr: int | IO[Any] | None = None) -> None:
        self.server = server
        self.setup = setup
        self.fork = fork
        self.env = env
        self.start_limit_s = float(start_limit_s)
        self.ignore_sigint = ignore_sigint
        self.stdout = stdout
        self.stderr = stderr
        self._proc: subprocess.Popen[bytes] | _Forked | None = None
        self._job_fd = -1
        self._result_fd = -1
        self._buf = bytearray()
        self._ready = False
        self._started = 0.0
        self._job: tuple[Any, float, float] | None = None  # (job, limit_s, when submitted)
        self._deadline = math.inf
        self._start_failed: Outcome | None = None
        self.starts = 0  # children started so far

    # ------------------------------------------------------------------ life
    @property
    def pid(self) -> int | None:
        """The running child's pid (``None`` when there is none)."""
        return None if self._proc is None else self._proc.pid

    @property
    def is_ready(self) -> bool:
        """A child runs and is set up."""
        return self._proc is not None and self._ready

    @property
    def busy(self) -> bool:
        """A job was submitted and its outcome not yet taken by :meth:`poll`."""
        return self._job is not None

    def start(self) -> None:
        """Start a child if none runs (it sets itself up while the caller goes on)."""
        if self._proc is not None:
            return
        job_r, job_w = os.pipe()
        result_r, result_w = os.pipe()
        try:
            with sigint_ignored(self.ignore_sigint):
                if self.fork:
                    self._proc = self._fork(job_r, job_w, result_r, result_w)
                else:
                    self._proc = subprocess.Popen(
                        [sys.executable, "-m", self.server, str(job_r), str(result_w)], pass_fds=(job_r, result_w),
                        stdin=subprocess.DEVNULL, stdout=self.stdout, stderr=self.stderr,
                        env=None if self.env is None else {**os.environ, **self.env})
        except BaseException:
            for fd in (job_r, job_w, result_r, result_w):
                os.close(fd)
            raise
        os.close(job_r)
        os.close(result_w)
        os.set_blocking(result_r, False)
        _PARENT_FDS.update((job_w, result_r))
        self.starts += 1
        self._job_fd, self._result_fd = job_w, result_r
        self._buf = bytearray()
        self._ready = False
        self._started = time.monotonic()
        self._deadline = self._started + self.start_limit_s
        if not self.fork:
            try:
                _write_frame(self._job_fd, _Hello(list(sys.path), self.ignore_sigint, self.setup))
            except OSError:  # it died at once: the next poll reports how
                pass

    def _fork(self, job_r: int, job_w: int, result_r: int, result_w: int) -> _Forked:
        module = importlib.import_module(self.server)
        for stream in (sys.stdout, sys.stderr):  # nothing buffered here is written twice
            with contextlib.suppress(Exception):
                stream.flush()
        pid = os.fork()
        if pid:
            return _Forked(pid)
        try:  # the child: never returns
            for fd in {job_w, result_r} | _PARENT_FDS:
                with contextlib.suppress(OSError):
                    os.close(fd)
            _PARENT_FDS.clear()
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    signal.signal(sig, signal.SIG_DFL)
            _loop(module.setup, module.handle, job_r, result_w, self.setup, self.ignore_sigint)
        finally:
            os._exit(1)

    def stop(self, grace_s: float = 2.0) -> None:
        """End the child: its job pipe is closed (it exits at once), then it is killed past ``grace_s``; one still
        setting itself up is killed at once (it has nothing to finish)."""
        proc = self._proc
        if proc is None:
            return
        if not self._ready:
            self.kill()
            return
        self._close_fd("_job_fd")
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        self._forget()

    def kill(self) -> None:
        """Kill the child now (a job in flight is dropped)."""
        proc = self._proc
        if proc is not None:
            proc.kill()
            proc.wait()
        self._forget()

    def __enter__(self) -> WorkerProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # ------------------------------------------------------------------ jobs
    def submit(self, job: Any, limit_s: float = math.inf) -> None:
        """Send ``job`` to the child (started if need be); its outcome comes from :meth:`poll`."""
        if self._job is not None:
            raise RuntimeError("a job is already in flight")
        self._job = (job, float(limit_s), time.monotonic())
        try:
            self.start()
        except OSError as exc:
            self._start_failed = Outcome(DIED, detail=f"its process could not start: {exc.strerror or exc}",
                                         starting=True)
            return
        self._start_failed = None
        if self._ready:
            self._deadline = time.monotonic() + self._job[1]
        try:
            _write_frame(self._job_fd, job)  # read by the child once it is set up
        except OSError:  # it died: the next poll reports how
            pass

    def fileno(self) -> int:
        """What to wait on for this child's next frame or its end (``-1`` where none runs)."""
        return self._result_fd

    @property
    def deadline(self) -> float:
        """When (``time.monotonic()``) the child is past its limit: the start-up's, then the job's."""
        return self._deadline if self._proc is not None and (self._job is not None or not self._ready) else math.inf

    def poll(self) -> Outcome | None:
        """What the child said since: the submitted job's :class:`Outcome` once it ended (or the start-up's,
        where it failed), else ``None``.  Never blocks."""
        if self._start_failed is not None:
            out, self._start_failed, self._job = self._start_failed, None, None
            return out
        if self._proc is None:
            return None
        pid, t0 = self.pid, (self._job[2] if self._job is not None else self._started)
        while True:
            frame = self._next_frame()
            if frame is _GONE:
                return self._ended(self._died(t0, pid, starting=not self._ready))
            if frame is None:
                break
            kind, value = frame
            if kind == "ready":
                self._ready = True
                self._deadline = time.monotonic() + self._job[1] if self._job is not None else math.inf
            elif kind == "setup-failed":
                died = self._died(t0, pid, starting=True)
                return self._ended(Outcome(DIED, detail=f"its process could not be set up: {value} ({died.detail})",
                                           wall_s=died.wall_s, pid=pid, starting=True, returncode=died.returncode))
            elif kind in ("done", "error"):
                wall = time.monotonic() - t0
                self._deadline = math.inf
                if kind == "done":
                    return self._ended(Outcome(FINISHED, value=value, wall_s=wall, pid=pid))
                return self._ended(Outcome(FAILED, detail=str(value), wall_s=wall, pid=pid))
        if time.monotonic() > self.deadline:
            starting = not self._ready
            limit = self.start_limit_s if starting else self._job[1] if self._job is not None else 0.0
            self.kill()
            what = (f"its process did not start within {limit:g} s" if starting
                    else f"no result within {limit:g} s (its process was stopped)")
            return self._ended(Outcome(TIMEOUT, detail=what, wall_s=time.monotonic() - t0, pid=pid, starting=starting))
        return None

    def collect(self) -> Outcome:
        """Wait for the submitted job's :class:`Outcome` (within its limit)."""
        try:
            while (out := self.poll()) is None:
                wait([self])
        except BaseException:  # Ctrl-C, or a result that cannot be read: the job in flight cannot be resumed
            self.kill()
            self._job = None
            raise
        return out

    def run(self, job: Any, limit_s: float = math.inf) -> Outcome:
        """Run ``job`` in the child (started if need be) and wait at most ``limit_s`` for its result."""
        self.submit(job, limit_s)
        return self.collect()

    def ready(self) -> Outcome | None:
        """Start the child if need be and wait until it is set up: ``None``, or how it ended (``starting``)."""
        try:
            self.start()
        except OSError as exc:
            return Outcome(DIED, detail=f"its process could not start: {exc.strerror or exc}", starting=True)
        try:
            while True:
                if (out := self.poll()) is not None:
                    return out
                if self._ready:  # (told by that poll: nothing more comes until a job is sent)
                    return None
                if self._proc is None:
                    return Outcome(DIED, detail="its process ended", starting=True)
                wait([self])
        except BaseException:
            self.kill()
            raise

    # ------------------------------------------------------------------ internals
    def _ended(self, out: Outcome) -> Outcome:
        self._job = None
        return out

    def _next_frame(self) -> Any:
        """The next complete frame (``(kind, value)``), ``None`` where none has come whole yet, ``_GONE`` at EOF."""
        while True:
            if len(self._buf) >= _HEADER.size:
                (n,) = _HEADER.unpack_from(self._buf)
                if len(self._buf) >= _HEADER.size + n:
                    data = bytes(self._buf[_HEADER.size:_HEADER.size + n])
                    del self._buf[:_HEADER.size + n]
                    return pickle.loads(data)
            try:
                chunk = os.read(self._result_fd, 1 << 20)
            except (BlockingIOError, InterruptedError):
                return None
            if not chunk:
                return _GONE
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
                code = proc.wait()
        self._forget()
        return Outcome(DIED, detail=exit_text(code), wall_s=time.monotonic() - t0, pid=pid, starting=starting,
                       returncode=code)

    def _close_fd(self, attr: str) -> None:
        fd = getattr(self, attr)
        if fd >= 0:
            setattr(self, attr, -1)
            _PARENT_FDS.discard(fd)
            with contextlib.suppress(OSError):
                os.close(fd)

    def _forget(self) -> None:
        self._close_fd("_job_fd")
        self._close_fd("_result_fd")
        self._proc = None
        self._ready = False
        self._buf = bytearray()


_GONE = object()


def wait(workers: Iterable[WorkerProcess], extra: Iterable[int] = (), timeout: float = math.inf) -> None:
    """Block until one of ``workers`` (or a descriptor of ``extra``) has something to read, the earliest of
    their deadlines passes, or ``timeout`` [s] does."""
    workers = list(workers)
    fds = [w.fileno() for w in workers if w.fileno() >= 0] + list(extra)
    until = min([w.deadline for w in workers] + [time.monotonic() + timeout])
    remaining = max(0.0, until - time.monotonic())
    if fds:
        select.select(fds, [], [], None if math.isinf(remaining) else remaining)
    elif not math.isinf(remaining):
        time.sleep(remaining)


# ---------------------------------------------------------------------------------------- the child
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
        with contextlib.suppress(Exception):  # a closed or broken stream: nothing to flush
            stream.flush()
    os._exit(code)


def _loop(setup: Callable[[Any], Any], handle: Callable[[Any], Any], job_fd: int, result_fd: int, payload: Any,
          ignore_sigint: bool) -> None:
    """Set up once, then answer each job in turn until the job pipe closes; never returns."""
    global _WATCH
    code = 0
    try:
        faulthandler.disable()  # a crash is reported by the parent, from the exit signal
        if ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        _WATCH = _Watch(job_fd)
        _WATCH.start()
        try:
            setup(payload)
        except Exception as exc:
            _write_frame(result_fd, ("setup-failed", one_line(exc)))
            _exit(1)
        _write_frame(result_fd, ("ready", os.getpid()))
        while (raw := _read_bytes(job_fd)) is not None:
            try:
                data = pickle.dumps(("done", handle(pickle.loads(raw))), protocol=pickle.HIGHEST_PROTOCOL)
            except Exception as exc:  # the server's own error (a job it cannot read, a result it cannot send)
                data = pickle.dumps(("error", one_line(exc)), protocol=pickle.HIGHEST_PROTOCOL)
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


def serve(setup: Callable[[Any], Any], handle: Callable[[Any], Any], argv: list[str] | None = None) -> None:
    """An exec'd child's main loop (a server module's ``__main__``): read the hello, then :func:`_loop`.

    ``argv``: the job and result descriptors (default ``sys.argv[1:3]``).  A job whose ``handle``
    raises is answered with the error (the child lives on); ``SystemExit`` or a signal ends the
    child, and the parent reports how.  Never returns.
    """
    try:
        args = sys.argv[1:3] if argv is None else argv
        job_fd, result_fd = int(args[0]), int(args[1])
        raw = _read_bytes(job_fd)
        hello = None if raw is None else pickle.loads(raw)
    except BaseException:
        _exit(1)
    if not isinstance(hello, _Hello):
        _exit(0)
    sys.path[:] = hello.sys_path
    _loop(setup, handle, job_fd, result_fd, hello.setup, hello.ignore_sigint)
