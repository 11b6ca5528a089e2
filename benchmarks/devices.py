"""What each speed device of ``workbench compare`` is worth: the end-to-end run with it, then without it.

Each device is switched off by a patch applied before the CLI runs (nothing in the package reads
a switch), in a fresh interpreter, and the default comparison is run end to end as a user runs it
(``workbench compare --out TMP``).  The variants are interleaved over ``--repeats`` rounds, so a
machine that slows down mid-run slows all of them alike; the worth of a device is the median of the
variant without it minus the median of the full run.  ``warm``: the machine's numba cache;
``fresh``: an empty ``NUMBA_CACHE_DIR`` for every run (a fresh clone's first compare).

Usage: ``python benchmarks/devices.py [--repeats N] [--json FILE] [--no-fresh]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: what runs the CLI after a variant's patch (``sys.argv`` set, the console script's entry)
_RUN = ("import sys; from workbench.cli.main import entry; "
        "sys.argv = ['workbench', 'compare', '--out', {out!r}]; entry()")

#: device -> the patch that switches it off
WARM = {
    "all devices": "",
    "report drawn by one process": "import workbench.report.build as b; b.report_parts = lambda result: 1",
    "heap not frozen at exit": "import gc; gc.freeze = lambda: None",
}
FRESH = {
    "all devices": "",
    "no compile helper": "import workbench.sim.warmup as w; w.start_helper = lambda *a, **k: None",
    "helper without hand-ordered callees": (
        "import workbench.control.kernels.hierarchy as h; h.late_callees = lambda: []"),
}


def run_once(patch: str, cold: bool) -> float:
    """Wall time [s] of one end-to-end default comparison with ``patch`` applied first."""
    with tempfile.TemporaryDirectory(prefix="devices-") as tmp:
        env = {**os.environ}
        if cold:
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba")
        code = (patch + "\n" if patch else "") + _RUN.format(out=str(Path(tmp) / "out"))
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if p.returncode not in (0, 1) or not (Path(tmp) / "out" / "report.pdf").is_file():
            raise RuntimeError(f"compare failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
        return wall


def measure(variants: dict[str, str], repeats: int, cold: bool) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {name: [] for name in variants}
    run_once("", cold)  # byte-compile, warm the file cache (and, warm, numba's)
    for _ in range(repeats):
        for name, patch in variants.items():
            out[name].append(run_once(patch, cold))
    return out


def table(title: str, walls: dict[str, list[float]]) -> list[str]:
    base = statistics.median(walls["all devices"])
    lines = [f"{title}", f"  {'variant':34s} {'median s':>9s} {'worth s':>8s}  runs"]
    for name, w in walls.items():
        med = statistics.median(w)
        worth = "" if name == "all devices" else f"{med - base:+8.2f}"
        lines.append(f"  {name:34s} {med:9.2f} {worth:>8s}  {' '.join(f'{x:.2f}' for x in w)}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-fresh", action="store_true")
    args = ap.parse_args()
    result = {"warm": measure(WARM, args.repeats, cold=False)}
    if not args.no_fresh:
        result["fresh"] = measure(FRESH, args.repeats, cold=True)
    for kind, walls in result.items():
        print("\n".join(table(f"{kind} (end to end, {args.repeats} runs each, interleaved)", walls)))
    print(f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
