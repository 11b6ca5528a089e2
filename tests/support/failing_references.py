"""References that fail in every way a user's file does, and one-line error checks, for the tests of
the commands that run references."""

from __future__ import annotations

#: references that fail in every way a user's file does (the line numbers are asserted below)
REFERENCES = '''\
import math
import os
import time
from pathlib import Path


class Raise0:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        raise RuntimeError("broken from the start")  # line 12


class RaiseInReset:
    def reset(self, scenario):
        raise KeyError("no such gain")  # line 17

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class CtorFails:
    def __init__(self):
        self.ratio = 1 / 0  # line 25

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class NaNAtHalf:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return (math.nan, 0.0) if t >= 0.5 else (0.0, 0.0)


class WaitsInReset:
    """Holds its episode in reset() until $WB_TEST_RELEASE exists (at most 60 s)."""

    def reset(self, scenario):
        release = Path(os.environ["WB_TEST_RELEASE"])
        deadline = time.monotonic() + 60
        while not release.exists() and time.monotonic() < deadline:
            time.sleep(0.05)

    def __call__(self, t, q, qdot):
        return 0.0, 0.0
'''


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]
