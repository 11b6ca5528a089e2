"""Tiny SAC runs and the policy sets they write, for the tests of :mod:`baselines.sac`."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RATE = 50.0  # a fast agent over short episodes keeps the smoke runs quick


TINY = {"net_arch": [16, 16], "agent_rate_hz": RATE, "duration_s": 0.2, "learning_starts": 20, "batch_size": 16,
        "buffer_size": 1000, "eval_every": 40, "checkpoint_every": 30, "eval_q2_0": [0.1, 0.0], "curve_window": 3,
        "n_envs": 1, "threads": 1, "gradient_steps": 1}


def csv_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


# ---------------------------------------------------------------------- the output set (policy, metadata, curve, eval)
SET_FILES = ("policy.zip", "metadata.json", "reward_curve.csv", "eval.csv")


CLI_TINY = ["--learning-starts", "10", "--net", "8,8", "--agent-rate", "50", "--duration", "0.2", "--batch-size", "8",
            "--buffer-size", "100", "--eval-q2-0", "0.1", "--eval-every", "20", "--no-progress", "--n-envs", "1",
            "--threads", "1"]


def quiet(_: str) -> None:
    pass


def set_bytes(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in SET_FILES}


def set_recorded_score(folder: Path, score: float) -> None:
    """Pretend the set in ``folder`` was selected with ``score`` (an unbeatable or a hopeless one)."""
    path = folder / "metadata.json"
    meta = json.loads(path.read_text())
    meta["policy"]["best"]["score"] = score
    path.write_text(json.dumps(meta))


SHIPPED = ("sac", "sac-paper", "sac-dr")


def shipped_dir(name: str) -> Path:
    from baselines.sac.training import SHIPPED_SETS

    return SHIPPED_SETS[name]


def train_process(tmp_path: Path, *extra: str, n_envs: int = 2) -> subprocess.Popen[str]:
    """``workbench train sac`` (a long tiny run) in a process group of its own, as a terminal starts it."""
    argv = [sys.executable, "-m", "workbench", "train", "sac", "--steps", "200000", *CLI_TINY, "--n-envs", str(n_envs),
            "--checkpoint-every", "100000", "--buffer-size", "100000", *extra]
    return subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def wait_for(proc: subprocess.Popen[str], ready, what: str, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the training ended (exit {proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() - t0 > timeout:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"no {what} within {timeout:.0f} s")
        time.sleep(0.2)
