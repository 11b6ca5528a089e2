"""The SAC reference (:mod:`baselines.sac.reference`): it reproduces the environment, runs a shipped policy without
torch, and the shipped policies swing up as recorded."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.reference import DEFAULT_POLICY, SACReference
from baselines.sac.training import (
    CURVE_COLUMNS,
    deployed_actor,
    evaluate,
    policy_bytes,
)
from tests.support.sac_runs import RATE, SHIPPED, csv_rows, shipped_dir
from workbench.analysis.metrics import episode_metrics
from workbench.paper import INITIAL_ANGLES, PAPER_AMPLITUDE
from workbench.plant.model import NV, Q2
from workbench.references import check_protocol
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv
from workbench.sim.runner import Episode


def test_reference_reproduces_the_environment(tmp_path: Path, small_model) -> None:
    """Through Episode.run, the SAC reference sees and does exactly what the policy did in the env."""
    path = tmp_path / "policy.zip"
    path.write_bytes(policy_bytes(small_model))
    ref = SACReference(path, rate_hz=RATE)
    check_protocol(ref, "sac")
    sc = Scenario(duration_s=0.2, q2_0=0.05)
    env = SwingUpEnv(sc, agent_rate_hz=RATE)
    result = evaluate(small_model, env, [0.05])[0]
    trace = Episode(sc, env.plant, env.controller).run(ref, "sac")
    m = episode_metrics(trace, sc, "sac")
    assert m.status == "ok"
    assert m.peak_q2_rad == pytest.approx(result["peak_q2_rad"], rel=1e-12)
    act = deployed_actor(small_model)
    obs, _ = env.reset(options={"q2_0": 0.05})
    k = 0
    while True:
        assert np.array_equal(obs[:NV], trace.q[k].astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(act(obs))
        k += env.hold_steps
        if terminated or truncated:
            break


def test_running_a_shipped_policy_imports_no_torch() -> None:

    code = ("import sys, numpy as np; from baselines.sac.reference import SACReference; r = SACReference(); "
            "r(0.0, np.zeros(10), np.zeros(10)); "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_shipped_policy_artefacts() -> None:
    shipped = DEFAULT_POLICY.parent
    assert DEFAULT_POLICY.is_file()
    total = sum(p.stat().st_size for p in shipped.rglob("*") if p.is_file())
    assert total <= 10 * 2**20
    cols, rows = csv_rows(shipped / "reward_curve.csv")
    assert cols == list(CURVE_COLUMNS) and len(rows) > 10
    meta = json.loads((shipped / "metadata.json").read_text())
    assert meta["steps"] > 0 and meta["reward"] in ("paper", "energy")
    assert meta["episodes"] == int(rows[-1]["episodes"])


def _recorded_peak(q2_0: float) -> float:
    """The peak |q2| the shipped policy reached from ``q2_0`` in the evaluation that selected it."""
    meta = json.loads((DEFAULT_POLICY.parent / "metadata.json").read_text())
    (row,) = [r for r in meta["policy"]["best"]["eval"] if r["q2_0"] == q2_0]
    return float(row["peak_q2_rad"])


@pytest.mark.parametrize("q2_0", INITIAL_ANGLES)
def test_shipped_policy_swings_up(q2_0: float) -> None:
    """Measured as `workbench simulate --reference sac --q2-0 X` measures it: within 10 % of what the policy
    reached when training selected it (models/sac/metadata.json), and past the paper's amplitude."""
    sc = Scenario(q2_0=q2_0)
    trace = Episode(sc).run(SACReference(), "sac")
    m = episode_metrics(trace, sc, "sac")
    assert m.status == "ok"
    assert m.peak_q2_rad >= 0.9 * _recorded_peak(q2_0)
    assert m.peak_q2_rad >= PAPER_AMPLITUDE
    assert float(np.abs(trace.q[:, Q2]).max()) == m.peak_q2_rad
    assert m.task1.y_e_max_mm <= 0.5
    assert m.task1.orientation_max_mrad <= 2.0
    assert m.task1.yaw_max_mrad <= 2.0


@pytest.mark.parametrize("name", SHIPPED[1:])
@pytest.mark.parametrize("q2_0", INITIAL_ANGLES)
def test_other_shipped_policies_act_as_recorded(name: str, q2_0: float) -> None:
    """sac-paper and sac-dr through Episode.run: within 10 % of the peak their selecting evaluation recorded,
    task 1 kept."""
    from workbench.references.registry import make

    d = shipped_dir(name)
    if not (d / "policy.zip").is_file():
        pytest.skip(f"{name} is not shipped")
    meta = json.loads((d / "metadata.json").read_text())
    (row,) = [r for r in meta["policy"]["best"]["eval"] if r["q2_0"] == q2_0]
    sc = Scenario(q2_0=q2_0)
    ref = make(name)
    trace = Episode(sc).run(ref, name)
    m = episode_metrics(trace, sc, name)
    assert m.status == "ok" and ref.name == name
    assert m.peak_q2_rad >= 0.9 * float(row["peak_q2_rad"])
    assert m.task1.y_e_max_mm <= 0.5 and m.task1.orientation_max_mrad <= 2.0 and m.task1.yaw_max_mrad <= 2.0
