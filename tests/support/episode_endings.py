"""References that end their episode in every way an episode can end, and the comparison's outputs
before and after, for the tests of the comparison and its command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

#: references that end their episode in every way an episode can end (test-only tricks: the last
#: two reach into the closed loop from the stack, which a real reference never does)
STATUS_REFERENCES = '''
import os
import signal
import sys
import threading
import time
from pathlib import Path


def _closed_loop():
    from workbench.sim.closed_loop import ClosedLoop

    f = sys._getframe(1)
    while f is not None:
        for v in list(f.f_locals.values()):
            if isinstance(v, ClosedLoop):
                return v
            if isinstance(getattr(v, "loop", None), ClosedLoop):
                return v.loop
        f = f.f_back
    raise RuntimeError("no closed loop on the stack")


class _Ref:
    def reset(self, scenario):
        pass


class Sleepy(_Ref):
    """Never returns (writes its pid to $WB_TEST_PIDFILE first, where that is set)."""

    def __call__(self, t, q, qdot):
        pidfile = os.environ.get("WB_TEST_PIDFILE")
        if pidfile:
            Path(pidfile).write_text(str(os.getpid()))
        time.sleep(3600)
        return 0.0, 0.0


class Raises(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            raise RuntimeError("raised on purpose after 0.05 s")
        return 0.0, 0.0


class Killed(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os.kill(os.getpid(), signal.SIGKILL)
        return 0.0, 0.0


class Exits(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os._exit(3)
        return 0.0, 0.0


class Blows(_Ref):
    """Throws the plant's velocities beyond the divergence limit at t = 0.1 s."""

    def reset(self, scenario):
        self.loop = _closed_loop()

    def __call__(self, t, q, qdot):
        if t >= 0.1:
            self.loop.data.qvel[:] = 1e3
        return 0.0, 0.0


class Singular(_Ref):
    """Makes the controller report a singular hierarchy from t = 0.1 s."""

    def reset(self, scenario):
        from workbench.control.types import SingularJacobian

        loop = _closed_loop()
        inner = loop.controller

        class Wrapped:
            kernel_call = None  # no compiled kernel to call directly: the loop calls compute_ctrl below

            def __getattr__(self, name):
                return getattr(inner, name)

            def compute_ctrl(self, d, cmd, ctrl):
                if d.time >= 0.1:
                    raise SingularJacobian("cond(J_bar) beyond the limit (forced)")
                return inner.compute_ctrl(d, cmd, ctrl)

        loop.controller = Wrapped()

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class SelfInterrupt(_Ref):
    """Ctrl-C delivered to this episode's process only."""

    def __call__(self, t, q, qdot):
        if t > 0.05:
            os.kill(os.getpid(), signal.SIGINT)
        return 0.0, 0.0


class GroupInterrupt(_Ref):
    """Ctrl-C delivered, once, to the whole process group (the comparison and every episode)."""

    sent = False

    def __call__(self, t, q, qdot):
        if t > 0.05 and not GroupInterrupt.sent:
            GroupInterrupt.sent = True
            os.killpg(os.getpgid(0), signal.SIGINT)
            time.sleep(0.2)
        return 0.0, 0.0
'''


def stub_report(result, path) -> None:
    Path(path).write_bytes(b"%PDF-1.4 stub")


def config(*references: str, **kw):
    from workbench.compare import CompareConfig
    from workbench.scenario import Scenario

    options = {"q2_0": (0.1,), "base": Scenario(duration_s=0.2), "jobs": 2, "render": False, "progress": False,
               "analysis": False} | kw
    return CompareConfig(references=tuple(references), **options)


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, **kw)


def single_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def previous_set(out: Path, video: bool = True) -> None:
    """An earlier comparison's outputs, every piece marked ``old``."""
    (out / "traces").mkdir(parents=True)
    (out / "traces" / "old.npz").write_bytes(b"old")
    if video:
        (out / "videos").mkdir()
        (out / "videos" / "old.mp4").write_bytes(b"old")
    for name in ("report.pdf", "metrics.json", "metrics.csv"):
        (out / name).write_bytes(b"old")


def is_previous_set(out: Path) -> bool:
    return all((out / n).read_bytes() == b"old" for n in ("report.pdf", "metrics.json", "metrics.csv")) and \
        sorted(p.name for p in (out / "traces").iterdir()) == ["old.npz"]
