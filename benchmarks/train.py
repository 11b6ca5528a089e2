"""SAC training speed on ``workbench/SwingUp-v0`` against a dummy environment of the same spaces.

Both runs train stable-baselines3's SAC (same networks, one gradient step per agent step, one
torch thread) for the same number of agent steps after the same warm-up; the dummy
environment returns random observations at no cost, so the gap is the environment's share of
training time::

    env_share = 1 - env_steps_per_s / dummy_steps_per_s

Usage: ``python benchmarks/train.py [--steps N] [--net 256,256,256,256] [--agent-rate HZ] [--impl fast|clear]
[--json FILE]``.
JSON keys: ``env_steps_per_s``, ``dummy_steps_per_s``, ``env_share`` (and the settings, the
environment's own steps per second without learning, and the closed loop's 1 kHz step time).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from workbench.io import atomic_write_json, dumps  # noqa: E402
from workbench.sim.env import SwingUpEnv  # noqa: E402


class DummyEnv(gym.Env):
    """Same spaces as SwingUp-v0, no physics: random observations, zero reward, same episode length."""

    metadata = {"render_modes": []}

    def __init__(self, like: SwingUpEnv) -> None:
        super().__init__()
        self.observation_space = like.observation_space
        self.action_space = like.action_space
        self.length = int(np.ceil(like.n_steps / like.hold_steps))
        self.k = 0

    def _obs(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, self.observation_space.shape).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.k = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.k += 1
        return self._obs(), 0.0, False, self.k >= self.length, {}


def sac_steps_per_s(env: gym.Env, steps: int, warmup: int, net: list[int], seed: int = 0) -> float:
    """Agent steps per second of SAC learning (after ``warmup`` steps, which include the first updates)."""
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": net}, learning_starts=warmup // 2,
                batch_size=256, buffer_size=max(10_000, 2 * (steps + warmup)), seed=seed, device="cpu", verbose=0)
    model.learn(warmup)
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def env_only_steps_per_s(env: SwingUpEnv, steps: int) -> float:
    """Agent steps per second of the environment alone (random actions, no learning)."""
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-0.3, 0.3, 2))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def run(steps: int, net: list[int], agent_rate_hz: float, impl: str | None = None) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    env = SwingUpEnv(reward="energy", agent_rate_hz=agent_rate_hz, impl=impl)
    warmup = 300
    env_sps = sac_steps_per_s(env, steps, warmup, net)
    dummy_sps = sac_steps_per_s(DummyEnv(env), steps, warmup, net)
    alone = env_only_steps_per_s(SwingUpEnv(reward="energy", agent_rate_hz=agent_rate_hz, impl=impl), min(steps, 300))
    return {"env_steps_per_s": env_sps, "dummy_steps_per_s": dummy_sps, "env_share": 1.0 - env_sps / dummy_sps,
            "env_only_steps_per_s": alone, "closed_loop_step_us": 1e6 / (alone * env.hold_steps),
            "steps": steps, "net_arch": net, "agent_rate_hz": agent_rate_hz, "torch_threads": torch.get_num_threads(),
            "controller": type(env.controller).__module__ + "." + type(env.controller).__name__}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=600, help="timed agent steps per run (default 600)")
    p.add_argument("--net", default="256,256,256,256", help="hidden layers (default 256,256,256,256)")
    p.add_argument("--agent-rate", type=float, default=10.0, help="agent rate [Hz] (default 10)")
    p.add_argument("--impl", choices=("fast", "clear"), default=None,
                   help="controller implementation (default: make_controller's default)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here (atomically)")
    args = p.parse_args(argv)
    if args.steps < 1:
        p.error(f"--steps {args.steps}: must be >= 1")
    try:
        net = [int(x) for x in args.net.split(",")]
    except ValueError:
        p.error(f"--net {args.net!r}: expected comma-separated layer widths")
    result = run(args.steps, net, args.agent_rate, args.impl)
    print(f"SAC on SwingUp-v0: {result['env_steps_per_s']:.1f} steps/s; on a dummy env: "
          f"{result['dummy_steps_per_s']:.1f} steps/s; environment share {100 * result['env_share']:.0f} %")
    print(f"environment alone: {result['env_only_steps_per_s']:.1f} agent steps/s "
          f"({result['closed_loop_step_us']:.0f} us per 1 kHz step, {result['controller']})")
    if args.json:
        atomic_write_json(args.json, result)
    else:
        print(dumps(result), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
