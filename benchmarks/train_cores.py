"""SAC training throughput of the shipped ``sac`` configuration on one core against two.

Trains the ``sac`` preset (:data:`baselines.sac.config.PRESETS`) for ``--steps`` agent steps
after the same warm-up, in one run, three ways:

* ``one_core``: one environment in the training process, one torch thread;
* ``two_envs`` (the shipped setting): two environment processes stepped in parallel, the
  gradient steps on one torch thread;
* ``two_envs_two_threads``: the same with two torch threads.

Each prints agent steps/s and gradient steps/s (one gradient step per transition in all three)
and its ratio to ``one_core``.  Nothing else should run meanwhile (the ratios are of one run).

Usage: ``python benchmarks/train_cores.py [--steps N] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from baselines.sac.config import SACConfig  # noqa: E402
from baselines.sac.training import train  # noqa: E402
from workbench.io import atomic_write_json  # noqa: E402

SETTINGS = {
    "one_core": {"n_envs": 1, "threads": 1, "gradient_steps": 1},
    "two_envs": {"n_envs": 2, "threads": 1, "gradient_steps": 2},
    "two_envs_two_threads": {"n_envs": 2, "threads": 2, "gradient_steps": 2},
}


def measure(name: str, steps: int, warmup: int) -> dict[str, float]:
    base = SACConfig.preset("sac").to_dict()
    cfg = SACConfig(**{**base, **SETTINGS[name], "total_timesteps": warmup + steps, "learning_starts": warmup,
                       "eval_every": 10 * (warmup + steps), "checkpoint_every": 10 * (warmup + steps),
                       "max_wall_s": None})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = train(cfg, Path(tmp) / "out", Path(tmp) / "run", progress=False, log=lambda s: None)
        wall = time.perf_counter() - t0
    grads = int(res.metadata["gradient_steps"])
    return {"agent_steps_per_s": res.timesteps / wall, "gradient_steps_per_s": grads / wall, "wall_s": wall,
            "agent_steps": res.timesteps, "gradient_steps": grads}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1500, help="agent steps after the warm-up (default 1500)")
    ap.add_argument("--warmup", type=int, default=300, help="random-action steps first (default 300)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    out = {name: measure(name, args.steps, args.warmup) for name in SETTINGS}
    one = out["one_core"]
    for name, r in out.items():
        r["ratio_agent_steps"] = r["agent_steps_per_s"] / one["agent_steps_per_s"]
        r["ratio_gradient_steps"] = r["gradient_steps_per_s"] / one["gradient_steps_per_s"]
        print(f"{name:<22} {r['agent_steps_per_s']:7.1f} agent steps/s  {r['gradient_steps_per_s']:7.1f} gradient "
              f"steps/s  ({r['ratio_agent_steps']:.2f}x one core)")
    if args.json:
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
