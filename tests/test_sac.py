"""SAC: policy save/load, the training machinery (curve, metadata, checkpoints, resume), the reference, the CLI."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.reference import DEFAULT_POLICY, SACReference
from baselines.sac.training import CURVE_COLUMNS, EVAL_COLUMNS, SACConfig, evaluate, policy_bytes, train
from workbench.analysis.metrics import episode_metrics
from workbench.cli import main
from workbench.paper import INITIAL_ANGLES, PAPER_AMPLITUDE
from workbench.plant.model import NV, Q2
from workbench.references import check_protocol
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv, observation
from workbench.sim.runner import Episode

RATE = 50.0  # a fast agent over short episodes keeps the smoke runs quick
TINY = {"net_arch": [16, 16], "agent_rate_hz": RATE, "duration_s": 0.2, "learning_starts": 20, "batch_size": 16,
        "buffer_size": 1000, "eval_every": 40, "checkpoint_every": 30, "eval_q2_0": [0.1, 0.0], "curve_window": 3}


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


@pytest.fixture(scope="module")
def small_model():
    from stable_baselines3 import SAC

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, learning_starts=10, batch_size=16,
                buffer_size=500, seed=0, device="cpu")
    model.learn(30)
    return model


def test_policy_round_trip(tmp_path: Path, small_model) -> None:
    from stable_baselines3 import SAC

    path = tmp_path / "policy.zip"
    path.write_bytes(policy_bytes(small_model))
    full = tmp_path / "full.zip"
    small_model.save(full)
    assert path.stat().st_size < full.stat().st_size  # no optimiser state
    ref = SACReference(path, rate_hz=RATE)
    loaded = SAC.load(path, device="cpu")
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, qdot = rng.normal(0, 0.5, NV), rng.normal(0, 1.0, NV)
        expected = small_model.predict(observation(q, qdot), deterministic=True)[0]
        assert np.array_equal(loaded.predict(observation(q, qdot), deterministic=True)[0], expected)
        assert ref(0.0, q, qdot) == (float(expected[0]), float(expected[1]))
    # the optimiser still works after saving (the fresh optimisers were swapped back)
    small_model.learn(5, reset_num_timesteps=False)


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
    obs, _ = env.reset(options={"q2_0": 0.05})
    k = 0
    while True:
        assert np.array_equal(obs[:NV], trace.q[k].astype(np.float32))
        obs, _, terminated, truncated, _ = env.step(small_model.predict(obs, deterministic=True)[0])
        k += env.hold_steps
        if terminated or truncated:
            break


def test_training_machinery(tmp_path: Path) -> None:
    out, run = tmp_path / "out", tmp_path / "run"
    cfg = SACConfig(total_timesteps=100, **TINY)
    res = train(cfg, out, run, progress=False, log=lambda s: None)
    assert not res.interrupted and res.timesteps == 100
    episode_steps = round(0.2 * RATE)
    assert res.episodes == 100 // episode_steps
    cols, rows = _rows(out / "reward_curve.csv")
    assert cols == list(CURVE_COLUMNS)
    assert len(rows) == res.episodes
    assert [int(r["episodes"]) for r in rows] == list(range(1, res.episodes + 1))
    assert all(int(r["timesteps"]) == episode_steps * int(r["episodes"]) for r in rows)
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    ecols, erows = _rows(out / "eval.csv")
    assert ecols == list(EVAL_COLUMNS)
    assert {float(r["q2_0"]) for r in erows} == {0.1, 0.0}
    assert len(erows) == 2 * 3  # at steps 40, 80 and the final 100
    meta = json.loads((out / "metadata.json").read_text())
    for key in ("steps", "episodes", "wall_s", "machine", "packages", "config", "reward", "env", "policy"):
        assert key in meta
    assert meta["steps"] == 100 and meta["episodes"] == res.episodes and meta["reward"] == "energy"
    assert meta["gradient_steps"] == 100 - 20
    assert meta["config"]["net_arch"] == [16, 16] and meta["env"]["agent_rate_hz"] == RATE
    assert "stable-baselines3" in meta["packages"]
    assert (out / "policy.zip").is_file() and (run / "last.zip").is_file()
    assert (run / "last_replay_buffer.pkl").is_file()
    # the kept policy is the best evaluation's
    best = meta["policy"]["best"]
    groups: dict[int, list[dict[str, str]]] = {}
    for r in erows:
        groups.setdefault(int(r["timesteps"]), []).append(r)

    def score(rows: list[dict[str, str]]) -> float:
        worst = min(float(r["peak_q2_rad"]) for r in rows)
        ok = all(float(r["y_e_max_mm"]) <= 0.5 and float(r["orientation_max_mrad"]) <= 2.0
                 and float(r["yaw_max_mrad"]) <= 2.0 for r in rows)
        return worst if ok else worst - 1.0

    assert best["score"] == pytest.approx(max(score(v) for v in groups.values()), rel=1e-5)
    ref = SACReference(out / "policy.zip")
    assert ref.rate_hz == RATE  # read from the metadata beside it

    # resume raises the total; the curve continues
    res2 = train(SACConfig(total_timesteps=140, **TINY), out, run, resume=True, progress=False, log=lambda s: None)
    assert res2.timesteps == 140 and res2.episodes == 140 // episode_steps
    _, rows2 = _rows(out / "reward_curve.csv")
    assert rows2[:len(rows)] == rows and len(rows2) == res2.episodes
    meta2 = json.loads((out / "metadata.json").read_text())
    assert len(meta2["sessions"]) == 2 and meta2["wall_s"] > meta["wall_s"]
    assert meta2["gradient_steps"] == 140 - 20


def test_interrupt_saves_and_resume_finishes(tmp_path: Path) -> None:
    out, run = tmp_path / "out", tmp_path / "run"

    def stop(step: int) -> None:
        if step == 55:
            raise KeyboardInterrupt

    cfg = SACConfig(total_timesteps=80, **TINY)
    res = train(cfg, out, run, progress=False, log=lambda s: None, on_step=stop)
    assert res.interrupted and res.timesteps == 55
    state = json.loads((run / "last_state.json").read_text())
    assert state["timesteps"] == 55
    assert json.loads((out / "metadata.json").read_text())["interrupted"] is True
    res2 = train(cfg, out, run, resume=True, progress=False, log=lambda s: None)
    assert not res2.interrupted and res2.timesteps == 80
    assert json.loads((out / "metadata.json").read_text())["steps"] == 80


def test_cli_train_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "sac", "--reward", "bogus"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["train", "sac", "--net", "256,x"])
    assert exc.value.code == 2
    capsys.readouterr()
    code = main(["train", "sac", "--resume", "--run-dir", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "no checkpoint" in err and len(err.strip().splitlines()) == 1


def test_cli_train_smoke(tmp_path: Path) -> None:
    code = main(["train", "sac", "--steps", "30", "--learning-starts", "10", "--net", "8,8", "--agent-rate", "50",
                 "--duration", "0.2", "--batch-size", "8", "--buffer-size", "100", "--eval-q2-0", "0.1",
                 "--out", str(tmp_path / "o"), "--run-dir", str(tmp_path / "r"), "--no-progress",
                 "--reward", "paper"])
    assert code == 0
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["reward"] == "paper" and meta["steps"] == 30


def test_shipped_policy_artefacts() -> None:
    shipped = DEFAULT_POLICY.parent
    assert DEFAULT_POLICY.is_file()
    total = sum(p.stat().st_size for p in shipped.rglob("*") if p.is_file())
    assert total <= 10 * 2**20
    cols, rows = _rows(shipped / "reward_curve.csv")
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


def test_wall_time_limit_stops_training(tmp_path: Path) -> None:
    cfg = SACConfig(total_timesteps=1_000_000, max_wall_s=3.0, **TINY)
    res = train(cfg, tmp_path / "o", tmp_path / "r", progress=False, log=lambda s: None)
    assert not res.interrupted and 0 < res.timesteps < 1_000_000
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["stopped_by"] == "max_wall_s" and meta["steps"] == res.timesteps
    assert meta["wall_s"] >= 3.0
