"""Running ``workbench sweep`` on a tiny sweep."""

from __future__ import annotations

import subprocess
import sys

from tests.support.sweeps import FIXED_TARGET

TINY = ["--reference", "hold", "--family", "delay", "--levels", "delay=0,2", "--duration", "0.05", "--workers", "1"]


def run_sweep(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", "sweep", *FIXED_TARGET,
                           *args], capture_output=True, text=True,
                          timeout=timeout)
