"""Sweep throughput: the same small sweep on a Dask ``LocalCluster`` and one by one in one process.

Both run the same episodes (a small sweep of the shipped ``energy`` and ``trajopt`` references:
model mismatch and pushes, 15 s each), uncached.  One by one: this process imports, loads the
kernels and constructs the references first (not timed), then runs every episode in turn.  On
the cluster: from starting it (its worker processes import, load the kernels and construct the
references once each, the :class:`~workbench.sweep.tasks.Preload` plugin) to the last result;
and the same without the start-up (from the first result on: the cluster's steady state).
It prints episodes per minute of each and the ratio::

    speed-up = cluster episodes per minute / one-by-one episodes per minute

Usage: ``nice -n 19 python benchmarks/sweep.py [--workers N] [--duration S] [--reference NAME ...] [--json FILE]``.
JSON keys: ``episodes``, ``workers``, ``serial_s``, ``serial_per_min``, ``cluster_s``, ``cluster_per_min``,
``cluster_startup_s``, ``steady_per_min``, ``speedup``, ``speedup_steady``.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from workbench.io import atomic_write_json, dumps  # noqa: E402
from workbench.scenario import Scenario  # noqa: E402
from workbench.sweep.cache import ResultCache  # noqa: E402
from workbench.sweep.config import SweepConfig, default_workers  # noqa: E402
from workbench.sweep.run import prepare, run_episodes  # noqa: E402

#: the benchmark's sweep: levels of three families (each reference also runs its nominal episode)
LEVELS = {"mass_scale": (0.9, 1.1, 1.25), "cable_length": (0.9, 1.1, 1.25), "push": (-2.0, 2.0, 10.0)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=default_workers(), help="local cluster processes (default: CPUs)")
    ap.add_argument("--duration", type=float, default=15.0, help="episode length [s] (trajopt needs 15)")
    ap.add_argument("--reference", action="append", help="references (default energy trajopt)")
    ap.add_argument("--json", help="write the numbers here")
    args = ap.parse_args(argv)
    config = SweepConfig(references=tuple(args.reference or ("energy", "trajopt")), families=tuple(LEVELS),
                         levels=LEVELS, seeds=(0,), base=Scenario(duration_s=args.duration), workers=args.workers,
                         progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        plan = prepare(config, ResultCache(tmp, enabled=False), warn=lambda text: print(f"warning: {text}"))
        todo = plan.todo
        n = len(todo)
        specs = tuple(dict.fromkeys(e.reference.spec for e in todo))
        print(f"{n} episodes ({', '.join(specs)}; {', '.join(LEVELS)}; {args.duration:g} s each)")

        from workbench.sweep.tasks import preload, run_episode

        t0 = time.perf_counter()
        preload(specs)
        setup_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for e in todo:
            run_episode(e.reference.spec, e.reference.name, e.scenario.to_dict())
        serial_s = time.perf_counter() - t0
        print(f"one by one, one process: {serial_s:.1f} s, {60 * n / serial_s:.1f} episodes/min "
              f"(+ {setup_s:.1f} s set-up, not timed)")

        ready: list[float] = []  # when the cluster is up and every worker set up (it says "running on ...")

        def log(text: str) -> None:
            if text.startswith("running on"):
                ready.append(time.perf_counter())

        t0 = time.perf_counter()
        results, what = run_episodes(config, todo, ResultCache(Path(tmp) / "cluster"), io.StringIO(), log)
        cluster_s = time.perf_counter() - t0
        assert len(results) == n
    startup_s = (ready[0] - t0) if ready else 0.0
    steady_s = cluster_s - startup_s
    out = {"episodes": n, "workers": args.workers, "duration_s": args.duration, "references": list(specs),
           "serial_s": serial_s, "serial_setup_s": setup_s, "serial_per_min": 60 * n / serial_s,
           "cluster_s": cluster_s, "cluster_per_min": 60 * n / cluster_s, "cluster_startup_s": startup_s,
           "steady_per_min": 60 * n / steady_s}
    out["speedup"] = out["cluster_per_min"] / out["serial_per_min"]
    out["speedup_steady"] = out["steady_per_min"] / out["serial_per_min"]
    print(f"{what}: {cluster_s:.1f} s, {out['cluster_per_min']:.1f} episodes/min end to end; without its "
          f"{startup_s:.1f} s start-up (workers importing, loading the kernels and references), "
          f"{out['steady_per_min']:.1f} episodes/min")
    print(f"speed-up {out['speedup']:.2f}x end to end, {out['speedup_steady']:.2f}x steady, on {args.workers} workers")
    if args.json:
        atomic_write_json(args.json, out)
    else:
        print(dumps(out), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
