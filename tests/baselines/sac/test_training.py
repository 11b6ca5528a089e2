"""SAC training (:mod:`baselines.sac.training`): policy save/load, the curve, metadata, checkpoints, resume,
interrupts and signals, and when the set is replaced."""

import hashlib
import json
import os
import shlex
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.actor import Actor
from baselines.sac.reference import SACReference
from baselines.sac.training import (
    CURVE_COLUMNS,
    EVAL_COLUMNS,
    SACConfig,
    deployed_actor,
    policy_bytes,
    train,
)
from tests.support.sac_runs import (
    CLI_TINY,
    RATE,
    SET_FILES,
    TINY,
    csv_rows,
    quiet,
    set_bytes,
    set_recorded_score,
    train_process,
    wait_for,
)
from workbench.cli import main
from workbench.plant.model import NV
from workbench.sim.env import observation


def test_policy_round_trip(tmp_path: Path, small_model) -> None:
    from stable_baselines3 import SAC

    path = tmp_path / "policy.zip"
    path.write_bytes(policy_bytes(small_model))
    full = tmp_path / "full.zip"
    small_model.save(full)
    assert path.stat().st_size < full.stat().st_size  # no optimiser state
    ref = SACReference(path, rate_hz=RATE)
    assert isinstance(ref.actor, Actor)  # a plain MLP policy runs in numpy
    loaded = SAC.load(path, device="cpu")
    deployed = deployed_actor(small_model)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, qdot = rng.normal(0, 0.5, NV), rng.normal(0, 1.0, NV)
        expected = small_model.predict(observation(q, qdot), deterministic=True)[0]
        assert np.array_equal(loaded.predict(observation(q, qdot), deterministic=True)[0], expected)
        # torch's float32 arithmetic, summed in another order: equal to float32 rounding
        np.testing.assert_allclose(ref(0.0, q, qdot), expected, rtol=0, atol=1e-5)
        # what training evaluates is exactly what the reference runs
        assert ref(0.0, q, qdot) == tuple(map(float, deployed(observation(q, qdot))))
    # the optimiser still works after saving (the fresh optimisers were swapped back)
    small_model.learn(5, reset_num_timesteps=False)


def test_training_machinery(tmp_path: Path) -> None:
    out, run = tmp_path / "out", tmp_path / "run"
    cfg = SACConfig(total_timesteps=100, **TINY)
    res = train(cfg, out, run, progress=False, log=lambda s: None)
    assert not res.interrupted and res.timesteps == 100
    episode_steps = round(0.2 * RATE)
    assert res.episodes == 100 // episode_steps
    # the whole run's record lies beside its checkpoint
    cols, rows = csv_rows(run / "reward_curve.csv")
    assert cols == list(CURVE_COLUMNS)
    assert len(rows) == res.episodes
    assert [int(r["episodes"]) for r in rows] == list(range(1, res.episodes + 1))
    assert all(int(r["timesteps"]) == episode_steps * int(r["episodes"]) for r in rows)
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    ecols, erows = csv_rows(run / "eval.csv")
    assert ecols == list(EVAL_COLUMNS)
    assert {float(r["q2_0"]) for r in erows} == {0.1, 0.0}
    assert len(erows) == 2 * 3  # at steps 40, 80 and the final 100
    meta = json.loads((run / "metadata.json").read_text())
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
    # the set in --out: that policy, with the record of the training up to its evaluation
    set_meta = json.loads((out / "metadata.json").read_text())
    assert set_meta["policy"]["best"] == best and set_meta["steps"] == best["timesteps"]
    assert set_meta["policy"]["sha256"] == hashlib.sha256((out / "policy.zip").read_bytes()).hexdigest()
    assert csv_rows(out / "reward_curve.csv")[1] == [r for r in rows if int(r["timesteps"]) <= best["timesteps"]]
    assert csv_rows(out / "eval.csv")[1] == [r for r in erows if int(r["timesteps"]) <= best["timesteps"]]
    ref = SACReference(out / "policy.zip")
    assert ref.rate_hz == RATE  # read from the metadata beside it

    # resume raises the total; the curve continues
    res2 = train(SACConfig(total_timesteps=140, **TINY), out, run, resume=True, progress=False, log=lambda s: None)
    assert res2.timesteps == 140 and res2.episodes == 140 // episode_steps
    _, rows2 = csv_rows(run / "reward_curve.csv")
    assert rows2[:len(rows)] == rows and len(rows2) == res2.episodes
    meta2 = json.loads((run / "metadata.json").read_text())
    assert len(meta2["sessions"]) == 2 and meta2["wall_s"] > meta["wall_s"]
    assert meta2["gradient_steps"] == 140 - 20
    assert meta2["run_id"] == meta["run_id"]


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
    assert json.loads((run / "metadata.json").read_text())["interrupted"] is True
    res2 = train(cfg, out, run, resume=True, progress=False, log=lambda s: None)
    assert not res2.interrupted and res2.timesteps == 80
    assert json.loads((run / "metadata.json").read_text())["steps"] == 80


def test_wall_time_limit_stops_training(tmp_path: Path) -> None:
    cfg = SACConfig(total_timesteps=1_000_000, max_wall_s=3.0, **TINY)
    res = train(cfg, tmp_path / "o", tmp_path / "r", progress=False, log=lambda s: None)
    assert not res.interrupted and 0 < res.timesteps < 1_000_000
    meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
    assert meta["stopped_by"] == "max_wall_s" and meta["steps"] == res.timesteps
    assert meta["wall_s"] >= 3.0


def test_interrupt_before_an_evaluation_leaves_the_set_alone(tmp_path: Path) -> None:
    """Stopped before its first evaluation, a run at another agent rate changes none of the four files."""
    out = tmp_path / "out"
    train(SACConfig(total_timesteps=40, **TINY), out, tmp_path / "r1", progress=False, log=quiet)
    before = set_bytes(out)

    def stop(step: int) -> None:
        if step == 15:
            raise KeyboardInterrupt

    res = train(SACConfig(total_timesteps=400, **{**TINY, "agent_rate_hz": 2 * RATE}), out, tmp_path / "r2",
                progress=False, log=quiet, on_step=stop)
    assert res.interrupted and res.timesteps == 15
    assert set_bytes(out) == before
    assert SACReference(out / "policy.zip").rate_hz == RATE  # the old policy still runs at its own rate
    assert res.written is None


def test_set_is_replaced_only_by_a_better_evaluation(tmp_path: Path) -> None:
    out = tmp_path / "out"
    train(SACConfig(total_timesteps=40, **TINY), out, tmp_path / "r1", progress=False, log=quiet)
    set_recorded_score(out, 10.0)  # no policy peaks at 10 rad
    before = set_bytes(out)
    res = train(SACConfig(total_timesteps=80, **TINY), out, tmp_path / "r2", progress=False, log=quiet)
    assert set_bytes(out) == before and res.written is None
    assert res.baseline_score == 10.0
    # a set that records a worse score is replaced, all four files together, by one consistent set
    set_recorded_score(out, -10.0)
    before = set_bytes(out)
    res = train(SACConfig(total_timesteps=80, **TINY), out, tmp_path / "r3", progress=False, log=quiet)
    after = set_bytes(out)
    assert all(after[name] != before[name] for name in SET_FILES)
    meta = json.loads(after["metadata.json"])
    best = meta["policy"]["best"]
    assert res.written is not None and res.written["step"] == best["timesteps"] and best["score"] > -10.0
    assert meta["policy"]["sha256"] == hashlib.sha256(after["policy.zip"]).hexdigest()
    assert meta["steps"] == best["timesteps"]  # the metadata describes the training that made this policy
    _, evals = csv_rows(out / "eval.csv")
    _, curve = csv_rows(out / "reward_curve.csv")
    assert int(evals[-1]["timesteps"]) == best["timesteps"]
    assert curve and int(curve[-1]["timesteps"]) <= best["timesteps"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left behind


def test_run_dir_inside_out_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = main(["train", "sac", "--steps", "30", *CLI_TINY, "--out", str(tmp_path / "o"),
                 "--run-dir", str(tmp_path / "o" / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "--run-dir" in err and len(err.strip().splitlines()) == 1


def test_resume_refuses_fewer_steps_than_the_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    dirs = ["--out", str(tmp_path / "o"), "--run-dir", str(tmp_path / "r")]
    assert main(["train", "sac", "--steps", "30", *CLI_TINY, *dirs]) == 0
    capsys.readouterr()
    code = main(["train", "sac", "--resume", "--steps", "20", "--no-progress", *dirs])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--steps 20" in err and "30" in err
    assert json.loads((tmp_path / "r" / "last_state.json").read_text())["timesteps"] == 30


# ---------------------------------------------------------------------- References IV: presets, parallel envs
def test_vectorised_training_counts_every_environment(tmp_path: Path) -> None:
    """Two environment processes: every finished episode of either is counted, each agent step once."""
    cfg = SACConfig(total_timesteps=80, **{**TINY, "n_envs": 2, "eval_every": 1000})
    res = train(cfg, tmp_path / "o", tmp_path / "r", progress=False, log=lambda s: None)
    assert res.timesteps == 80
    assert res.episodes == 80 // round(0.2 * RATE)  # 10-step episodes, in both environments
    meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
    assert meta["throughput"]["n_envs"] == 2 and meta["env"]["n_envs"] == 2
    # one gradient step per vectorised step (two transitions) once learning starts at 20 transitions
    assert meta["gradient_steps"] == (80 - 20) // 2
    assert meta["throughput"]["agent_steps_per_s"] == pytest.approx(80 / meta["wall_s"], rel=1e-6)


def test_sample_efficiency_is_the_first_evaluation_past_the_paper() -> None:
    from baselines.sac.training import sample_efficiency

    def row(step: int, q: float, peak: float, y: float = 0.0) -> dict:
        return {"timesteps": step, "episodes": step // 150, "wall_s": step / 10.0, "q2_0": q, "peak_q2_rad": peak,
                "status": "ok", "y_e_max_mm": y, "orientation_max_mrad": 0.0, "yaw_max_mrad": 0.0}

    evals = [row(300, 0.1, 0.2), row(300, 0.0, 0.1),
             row(600, 0.1, 0.35, y=0.9),  # past 0.32 rad but task 1 missed: does not count
             row(600, 0.0, 0.2),
             row(900, 0.1, 0.33), row(900, 0.0, 0.1)]
    first = sample_efficiency(evals, [0.1, 0.0], threshold=0.32)
    assert first[0] == {"q2_0": 0.1, "episodes": 6, "timesteps": 900, "wall_s": 90.0}
    assert first[1] == {"q2_0": 0.0, "episodes": None, "timesteps": None, "wall_s": None}


def test_a_run_from_a_trained_policy_selects_only_what_it_trained(tmp_path: Path, small_model) -> None:
    """init_policy (the sac-dr preset's start): steps count from 0, and the evaluations before the first
    gradient step are recorded but never selected (they evaluate the given policy, not this run's)."""
    start = tmp_path / "start.zip"
    start.write_bytes(policy_bytes(small_model))
    cfg = SACConfig(total_timesteps=60, **{**TINY, "init_policy": str(start), "eval_every": 15,
                                           "learning_starts": 30})
    res = train(cfg, tmp_path / "o", tmp_path / "r", progress=False, log=lambda s: None)
    meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
    assert res.timesteps == 60 and meta["sessions"][0]["from_step"] == 0
    assert meta["gradient_steps"] == 60 - 30
    _, erows = csv_rows(tmp_path / "r" / "eval.csv")
    assert {int(r["timesteps"]) for r in erows} == {15, 30, 45, 60}  # all recorded
    assert meta["policy"]["best"]["timesteps"] > 30  # selected among the trained policies only


# ---------------------------------------------------------------------- Reliability III: training loses nothing
def _children() -> dict[int, list[int]]:
    """Every process's children, from /proc (Linux)."""
    kids: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        kids.setdefault(ppid, []).append(int(entry.name))
    return kids


def _descendants(pid: int) -> list[int]:
    kids, out, todo = _children(), [], [pid]
    while todo:
        for child in kids.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _episodes(run: Path) -> int:
    try:
        return len(csv_rows(run / "reward_curve.csv")[1])
    except OSError:
        return 0


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the environment processes in /proc")
@pytest.mark.parametrize(("signum", "code", "workers_first"),
                         [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)],
                         ids=["SIGINT-workers-first", "SIGTERM-group"])
def test_signal_to_the_process_group_saves_a_checkpoint_that_resumes(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                                     signum: int, code: int,
                                                                     workers_first: bool) -> None:
    """Ctrl-C in a terminal reaches the environment processes too (here first, a second before the rest of
    the group), SIGTERM to the process group all of them at once: the run still saves a checkpoint (model
    and replay buffer, both loadable), says in one line how to resume, exits 128 + the signal without a
    traceback, and ``--resume`` continues from that checkpoint."""
    from stable_baselines3 import SAC

    out, run = tmp_path / "o", tmp_path / "r"
    proc = train_process(tmp_path, "--out", str(out), "--run-dir", str(run))
    wait_for(proc, lambda: _episodes(run) >= 3, "three episodes")
    workers = _descendants(proc.pid)
    assert len(workers) >= 2  # the two environment processes (and the forkserver they came from)
    if workers_first:
        for pid in workers:
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass
        time.sleep(1.0)
    os.killpg(proc.pid, signum)  # the whole group, as a terminal's Ctrl-C or ``kill -TERM -- -PGID``
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr and "Error" not in stderr, stderr
    state = json.loads((run / "last_state.json").read_text())
    steps = state["timesteps"]
    assert steps > 0 and state["episodes"] >= 3
    model = SAC.load(run / "last.zip", device="cpu")
    assert model.num_timesteps == steps
    model.load_replay_buffer(run / "last_replay_buffer.pkl")
    # every transition of both environments kept (but the step the signal cut short, if it did so before SB3
    # stored it)
    assert steps - 2 <= model.replay_buffer.size() * 2 <= steps
    assert not [p.name for p in run.iterdir() if p.name.endswith(".tmp")]
    lines = [line for line in stdout.splitlines() if "--resume" in line]
    assert len(lines) == 1 and str(run) in lines[0] and signal.Signals(signum).name in lines[0], stdout
    command = shlex.split(lines[0].split("`")[1])
    assert command[:3] == ["workbench", "train", "sac"]
    capsys.readouterr()
    # what that line says to run continues the run (for one more step: the wall-time limit is spent)
    assert main([*command[1:], "--max-wall", "1", "--no-progress"]) == 0
    assert f"resuming at step {steps}" in capsys.readouterr().out
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["sessions"][-1]["from_step"] == steps and meta["steps"] > steps and len(meta["sessions"]) == 2


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the environment processes in /proc")
def test_a_dead_environment_process_still_leaves_a_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture) -> None:
    """An environment process killed under the run (the OOM killer, say): the run saves its checkpoint, says
    so in one line with how to resume, and exits 1; the processes left are closed quietly."""
    import baselines.sac.training as training

    real = training.train

    def killing(*args, **kwargs):
        def kill(step: int) -> None:
            if step == 30:
                os.kill(max(_descendants(os.getpid())), signal.SIGKILL)  # the youngest: an environment process

        return real(*args, on_step=kill, **kwargs)

    monkeypatch.setattr(training, "train", killing)
    out, run = tmp_path / "o", tmp_path / "r"
    code = main(["train", "sac", "--steps", "400", *CLI_TINY, "--n-envs", "2", "--out", str(out),
                 "--run-dir", str(run)])
    captured = capsys.readouterr()
    assert code == 1, captured.err
    assert "Traceback" not in captured.err
    state = json.loads((run / "last_state.json").read_text())
    assert 30 <= state["timesteps"] < 400
    assert json.loads((run / "metadata.json").read_text())["stopped_by"] == "environment process died"
    lines = [line for line in captured.out.splitlines() if "--resume" in line]
    assert len(lines) == 1 and "environment process" in lines[0]
