"""The checker's replay of a student's reference: the plant in the checker, the student's code in a child process.

The notebook runs the student's code in the student's folder (the kernel's working folder) and
each cell under a time limit (``lab check --timeout``).  The replay the checks compare with must
see the same (a reference that reads ``np.load("gains.npy")`` beside it passes here as in the
notebook; one that never returns is stopped at the limit with a clear line), and it must not be
the student's to forge: so the **simulation runs in the checker's process** and only the
student's object lives in a child (``python -P -m workbench.labs.replay``, in the student's
folder, this workbench first on the path).  :class:`RemoteReference` stands in for it in the
checker's :class:`~workbench.sim.runner.Episode`: each ``reset(scenario)`` and
``__call__(t, q, qdot)`` is one JSON line to the child and one JSON line back (plain numbers:
nothing of the child is unpickled or imported here).  Whatever the student's file does in its
process (patch the workbench, write to a file descriptor, sleep), the peak, the trace and the
bar are the checker's.

A reference that raises (in ``reset``, in ``__call__``, at import or in its constructor) ends its
episode with the child's one-line reason, which names the student's file and line
(:func:`workbench.sim.runner.reference_failure`); one past the limit is killed (its whole process
group) and its episode reported as ``timeout: ...``.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from workbench.paths import PROJECT_ROOT

#: the child's own start (Python, NumPy, the workbench's scenario, the student's file), before its first answer [s]
STARTUP_S = 120.0


def workbench_env() -> dict[str, str]:
    """The environment of a process that runs the student's code: this workbench first on ``PYTHONPATH``.

    (Not another checkout an editable install may point at: the one the checker imports.)
    """
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(PROJECT_ROOT), os.environ.get("PYTHONPATH", "")) if p)}


class ReplayTimeout(Exception):
    """The child did not answer within the limit (it was killed)."""


class ChildGone(Exception):
    """The child ended (or wrote something that is not the protocol's) before it answered."""


class RemoteReference:
    """A reference whose ``reset`` and ``__call__`` are answered by the student's object in a child process.

    ``failure``: the child's one-line reason where the student's code raised (the episode's
    reason then); ``timed_out``: the child ran past the deadline (``deadline`` is a
    :func:`time.monotonic` time the caller sets per episode).
    """

    def __init__(self, spec: str, folder: str | os.PathLike[str], options: dict[str, Any] | None = None,
                 startup_s: float = STARTUP_S) -> None:
        self.spec = spec
        self.failure: str | None = None
        self.timed_out = False
        self.gone: str | None = None
        self.deadline = time.monotonic() + startup_s
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        self._err = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-P", "-m", "workbench.labs.replay", spec, str(to_child_r), str(from_child_w),
                 json.dumps(options or {})],
                cwd=str(Path(folder)), env=workbench_env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=self._err, pass_fds=(to_child_r, from_child_w), start_new_session=True)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self._out = os.fdopen(to_child_w, "wb", buffering=0)
        self._in = os.fdopen(from_child_r, "rb", buffering=0)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._in, selectors.EVENT_READ)
        self._buffer = b""
        hello = self._receive()
        self.rate_hz = hello.get("rate_hz")
        if "error" in hello:
            self.failure = str(hello["error"])

    # ------------------------------------------------------------------ the pipe
    def _receive(self) -> dict[str, Any]:
        while b"\n" not in self._buffer:
            left = self.deadline - time.monotonic()
            if left <= 0:
                self.timed_out = True
                self.close()
                raise ReplayTimeout("past the limit")
            if not self._sel.select(timeout=left):
                continue
            chunk = self._in.read(65536)
            if not chunk:
                self.gone = self._last_stderr()
                self.close()
                raise ChildGone(self.gone)
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict):
            self.gone = "the replay's child wrote something that is not the protocol's"
            self.close()
            raise ChildGone(self.gone)
        return row

    def _ask(self, message: dict[str, Any]) -> dict[str, Any]:
        try:
            self._out.write((json.dumps(message) + "\n").encode())
        except (BrokenPipeError, ValueError, OSError):
            self.gone = self._last_stderr()
            self.close()
            raise ChildGone(self.gone) from None
        return self._receive()

    def _last_stderr(self) -> str:
        try:
            self._err.seek(0)
            lines = [ln.strip() for ln in self._err.read().decode(errors="replace").splitlines() if ln.strip()]
        except (OSError, ValueError):
            lines = []
        rc = self.proc.poll()
        return f"the replay's process ended (exit code {rc})" + (f": {lines[-1][:200]}" if lines else "")

    def close(self) -> None:
        """Kill the child's process group (if it still runs) and close the pipes."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)  # the child's own group (start_new_session)
            except ProcessLookupError:
                pass
        self.proc.wait()
        for f in (self._out, self._in, self._err):
            try:
                f.close()
            except OSError:
                pass
        try:
            self._sel.close()
        except (OSError, ValueError, KeyError):
            pass

    # ------------------------------------------------------------------ the reference protocol
    def reset(self, scenario: Any) -> None:
        row = self._ask({"op": "reset", "scenario": scenario.to_dict(full=True)})
        if "error" in row:
            self.failure = str(row["error"])
            raise RuntimeError(self.failure)

    def __call__(self, t: float, q: Any, qdot: Any) -> Any:
        row = self._ask({"op": "call", "t": float(t), "q": [float(v) for v in q], "qdot": [float(v) for v in qdot]})
        if "error" in row:
            self.failure = f"{row['error']} at t = {float(t):.3f} s"
            raise RuntimeError(self.failure)
        value = row.get("value")
        return tuple(value) if isinstance(value, list) else value


def _episode(ref: RemoteReference, name: str, scenario: Any, limit_s: float, keep_q2: bool) -> dict[str, Any]:
    """One episode of the checker's plant driven by ``ref``: ``{"peak", "status"}`` (and ``"q2"``)."""
    from workbench.errors import UsageError
    from workbench.sim.runner import Episode

    ref.deadline = time.monotonic() + limit_s
    try:
        tr = Episode(scenario).run(ref, name)
    except UsageError as exc:  # what it returned is not a reference's (not numbers, a bad rate_hz)
        return {"peak": None, "status": f"failed: {' '.join(str(exc).split())}"}
    except ReplayTimeout:
        return {"peak": None, "status": f"timeout: ran past the {limit_s:g} s limit of a cell (--timeout) and "
                                        "was stopped"}
    except ChildGone as exc:
        return {"peak": None, "status": f"failed: {exc} before this episode finished"}
    if ref.timed_out:  # the runner recorded the timeout as the reference's failure
        return {"peak": None, "status": f"timeout: ran past the {limit_s:g} s limit of a cell (--timeout) and "
                                        "was stopped"}
    if ref.gone:
        return {"peak": None, "status": f"failed: {ref.gone} before this episode finished"}
    reason = ref.failure if ref.failure and tr.status == "failed" else tr.reason
    ref.failure = None
    row: dict[str, Any] = {"peak": float(abs(tr.q[:, 1]).max()) if len(tr.t) else None,
                           "status": tr.status if not reason else f"{tr.status}: {reason}"}
    if keep_q2:
        row["q2"] = tr.q[:, 1].copy()
    return row


def replay_scenarios(spec: str, scenarios: Sequence[Any], folder: str | os.PathLike[str], limit_s: float,
                     startup_s: float = STARTUP_S, options: dict[str, Any] | None = None,
                     keep_q2: bool = False) -> list[dict[str, Any]]:
    """One row ``{"peak", "status"}`` (``"q2"``: the swing's trace, with ``keep_q2``) per scenario, in order.

    ``spec``'s object lives in a child process in ``folder`` (:class:`RemoteReference`); the
    plant is simulated here.  An episode past ``limit_s`` is reported as ``timeout: ...`` and the
    episodes after it as not replayed; a child that dies as ``failed: ...`` with the last line it
    wrote on stderr.
    """
    from workbench.references.registry import reference_name

    if not (isinstance(limit_s, (int, float)) and math.isfinite(limit_s) and limit_s > 0):
        raise ValueError(f"limit_s = {limit_s!r}: expected a positive number of seconds")
    name = reference_name(spec)
    rows: list[dict[str, Any]] = []
    try:
        ref = RemoteReference(spec, folder, options, startup_s)
    except ReplayTimeout:
        why = f"timeout: the replay did not start within {startup_s:g} s"
        return [{"peak": None, "status": why}] + [{"peak": None, "status": "not replayed: an earlier episode "
                                                   "ran past the time limit"} for _ in scenarios[1:]]
    except ChildGone as exc:
        return [{"peak": None, "status": f"failed: {exc}"} for _ in scenarios]
    try:
        if ref.failure:  # the file does not import, has no such class, its constructor raised
            return [{"peak": None, "status": f"failed: {ref.failure}"} for _ in scenarios]
        for sc in scenarios:
            if rows and str(rows[-1]["status"]).startswith(("timeout", "failed: the replay's process")):
                rows.append({"peak": None, "status": "not replayed: an earlier episode ran past the time limit"
                             if rows[-1]["status"].startswith("timeout") else rows[-1]["status"]})
                continue
            rows.append(_episode(ref, name, sc, limit_s, keep_q2))
    finally:
        ref.close()
    return rows


def replay(spec: str, angles: Sequence[float], folder: str | os.PathLike[str], limit_s: float,
           startup_s: float = STARTUP_S) -> dict[float, dict[str, Any]]:
    """``{q2_0: {"peak", "status"}}``: :func:`replay_scenarios` of the comparison's scenario from each of ``angles``."""
    from workbench.scenario import Scenario

    angles = [float(a) for a in angles]
    rows = replay_scenarios(spec, [Scenario(q2_0=a) for a in angles], folder, limit_s, startup_s)
    return dict(zip(angles, rows, strict=True))


def peak(spec: str, q2_0: float) -> dict[str, Any]:
    """One 15 s episode of a *shipped* reference ``spec`` from ``q2_0``, in this process: ``{"peak", "status"}``.

    For the workbench's own references only (the optimum's replay); a student's goes through
    :func:`replay`.
    """
    from workbench.references.registry import instantiate, reference_name, resolve
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode, reference_failure

    name = reference_name(spec)
    try:
        cls = resolve(spec)
    except Exception as exc:  # the file does not import, has no such class, ...
        return {"peak": None, "status": f"failed: {' '.join(str(exc).split())}"}
    try:
        reference = instantiate(spec, cls)
    except Exception as exc:  # its constructor raised
        return {"peak": None, "status": "failed: " + reference_failure(exc, cls, name, "__init__()")}
    tr = Episode(Scenario(q2_0=q2_0)).run(reference, name)
    status = tr.status if not tr.reason else f"{tr.status}: {tr.reason}"
    return {"peak": float(abs(tr.q[:, 1]).max()) if len(tr.t) else None, "status": status}


# --------------------------------------------------------------------------- the child
def _plain(value: Any) -> Any:
    if hasattr(value, "tolist") and callable(value.tolist):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)[:200]


def main(argv: Sequence[str] | None = None) -> int:
    """The child: ``SPEC IN_FD OUT_FD OPTIONS_JSON``; answers one JSON line per request (see the module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    spec, fd_in, fd_out, options = args[0], int(args[1]), int(args[2]), json.loads(args[3])
    import numpy as np

    from workbench.references.protocol import check_protocol
    from workbench.references.registry import instantiate, reference_name, resolve
    from workbench.scenario import Scenario
    from workbench.sim.runner import reference_failure

    sys.path.append(os.getcwd())  # the student's own modules beside it, after the workbench's (python -P)
    name = reference_name(spec)
    with os.fdopen(fd_in, "rb") as requests, os.fdopen(fd_out, "w", buffering=1) as out:
        def say(row: dict[str, Any]) -> None:
            out.write(json.dumps(row) + "\n")

        try:
            cls = resolve(spec)
        except Exception as exc:
            say({"error": " ".join(str(exc).split())})
            return 0
        try:
            obj = instantiate(spec, cls, options)
            check_protocol(obj, name)
        except Exception as exc:
            say({"error": reference_failure(exc, cls, name, "__init__()")})
            return 0
        say({"ready": True, "rate_hz": _plain(getattr(obj, "rate_hz", None))})
        for line in requests:
            msg = json.loads(line)
            try:
                if msg["op"] == "reset":
                    obj.reset(Scenario.from_dict(msg["scenario"]))
                    say({"ok": True})
                else:
                    value = obj(msg["t"], np.array(msg["q"]), np.array(msg["qdot"]))
                    say({"value": _plain(value)})
            except Exception as exc:
                during = "reset()" if msg.get("op") == "reset" else "__call__"
                say({"error": reference_failure(exc, obj, name, during)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
