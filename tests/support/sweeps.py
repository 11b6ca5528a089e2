"""Sweep rows, broken references for sweeps, and reading a sweep's output."""

from __future__ import annotations

import re
import subprocess
import sys

from workbench.results.sweep import SweepRow

#: the target of the tests' short sweeps: the optimum has no plan at their horizons (its nominal episodes could
#: not set the target), so a fixed one, below every initial angle they use: the swing part then never decides
FIXED_TARGET = ("--target-rad", "0.05")


# ------------------------------------------------------------------------------ the score formula
def row(ref: str, family: str, label: str, seed: int, success: bool) -> SweepRow:
    return SweepRow(family=family, level=label, label=label, seed=seed, reference=ref, metrics={},
                    nominal_peak_rad=1.0, success=success, why="")


def cached_line(out: str) -> tuple[int, int]:
    m = re.search(r"(\d+) cached, (\d+) to run", out)
    assert m, out
    return int(m.group(1)), int(m.group(2))


# ------------------------------------------------------------------------------ the command line
def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------------------ the episode children (workbench.worker)
BROKEN = {
    "dies.py": "import os\n\n\nclass Dies:\n    def reset(self, scenario):\n        pass\n\n"
               "    def __call__(self, t, q, qdot):\n        os._exit(3)\n",
    "segv.py": "import os\nimport signal\n\n\nclass ResetDies:\n    def reset(self, scenario):\n"
               "        os.kill(os.getpid(), signal.SIGSEGV)\n\n    def __call__(self, t, q, qdot):\n"
               "        return 0.0, 0.0\n",
    "blocks.py": "import time\n\n\nclass Blocks:\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        time.sleep(1e6)\n",
    "raises.py": "class Raises:\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        raise RuntimeError('boom in step')\n",
    "nan.py": "class Nan:\n    def reset(self, scenario):\n        pass\n\n"
              "    def __call__(self, t, q, qdot):\n        return float('nan'), float('nan')\n",
    "prints.py": "import sys\n\n\nclass Prints:\n    def reset(self, scenario):\n"
                 "        print('x' * 100000)\n        sys.stdout.flush()\n\n    def __call__(self, t, q, qdot):\n"
                 "        print('step', t)\n        return 0.0, 0.0\n",
}
