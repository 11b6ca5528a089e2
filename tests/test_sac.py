"""SAC: policy save/load, the training machinery (curve, metadata, checkpoints, resume), the reference, the CLI."""

import csv
import hashlib
import io
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.actor import Actor, read_state_dict
from baselines.sac.reference import DEFAULT_POLICY, SACReference
from baselines.sac.training import (
    CURVE_COLUMNS,
    EVAL_COLUMNS,
    SACConfig,
    deployed_actor,
    evaluate,
    policy_bytes,
    train,
)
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
        "buffer_size": 1000, "eval_every": 40, "checkpoint_every": 30, "eval_q2_0": [0.1, 0.0], "curve_window": 3,
        "n_envs": 1, "threads": 1, "gradient_steps": 1}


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


# ---------------------------------------------------------------------- the numpy actor
def test_state_dict_reader_matches_torch_bit_for_bit(small_model) -> None:
    """baselines.sac.actor.read_state_dict reads torch's zip serialisation: every tensor, bit for bit."""
    import torch

    buf = io.BytesIO()
    torch.save(small_model.policy.state_dict(), buf)
    ours = read_state_dict(buf.getvalue())
    theirs = small_model.policy.state_dict()
    assert set(ours) == set(theirs)
    for key, tensor in theirs.items():
        expected = tensor.detach().cpu().numpy()
        assert ours[key].dtype == expected.dtype and ours[key].shape == expected.shape
        assert np.array_equal(ours[key], expected), key
    # a strided (transposed) tensor is rebuilt through its strides
    buf = io.BytesIO()
    w = small_model.actor.mu.weight.detach()
    torch.save({"t": w.t()}, buf)
    assert np.array_equal(read_state_dict(buf.getvalue())["t"], w.numpy().T)


def test_state_dict_reader_runs_no_code_from_the_file(tmp_path: Path) -> None:
    """A pickle naming any global but the state dict's few (here os.system) is refused, not run."""
    import pickle
    import zipfile

    from baselines.sac.actor import ArchiveError

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {tmp_path / 'ran'}",))

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("archive/data.pkl", pickle.dumps({"x": Evil()}, protocol=2))
    with pytest.raises(ArchiveError, match="system"):
        read_state_dict(buf.getvalue())
    assert not (tmp_path / "ran").exists()


@pytest.mark.parametrize("name", ["sac", "sac-paper", "sac-dr"])
def test_numpy_actor_is_the_policys_deterministic_action(name: str) -> None:
    """Against SB3's predict on the shipped policies: float32 rounding apart; a batch row for row."""
    from stable_baselines3 import SAC

    path = _shipped_dir(name) / "policy.zip"
    if not path.is_file():
        pytest.skip(f"{name} is not shipped")
    ref = SACReference(path)
    model = SAC.load(path, device="cpu", custom_objects={"buffer_size": 1, "learning_starts": 0})
    rng = np.random.default_rng(1)
    obs = np.stack([observation(rng.normal(0, 0.5, NV), rng.normal(0, 2.0, NV)) for _ in range(200)])
    expected = model.predict(obs, deterministic=True)[0]
    got = ref.actor(obs)
    assert got.dtype == np.float32 and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    assert np.all(np.abs(got) <= 1.0)
    np.testing.assert_allclose(np.stack([ref.actor(o) for o in obs[:20]]), got[:20], rtol=0, atol=1e-5)


def test_a_policy_the_numpy_actor_cannot_represent_runs_by_sb3(tmp_path: Path) -> None:
    """Another activation (tanh): run by SB3's predict, exactly."""
    import torch
    from stable_baselines3 import SAC

    from baselines.sac.actor import SB3Actor

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8], "activation_fn": torch.nn.Tanh}, device="cpu",
                seed=0)
    path = tmp_path / "tanh.zip"
    path.write_bytes(policy_bytes(model))
    ref = SACReference(path, rate_hz=RATE)
    assert isinstance(ref.actor, SB3Actor)
    q, qdot = np.full(NV, 0.1), np.full(NV, -0.2)
    expected = model.predict(observation(q, qdot), deterministic=True)[0]
    assert ref(0.0, q, qdot) == (float(expected[0]), float(expected[1]))


def test_running_a_shipped_policy_imports_no_torch() -> None:
    import subprocess
    import sys

    code = ("import sys, numpy as np; from baselines.sac.reference import SACReference; r = SACReference(); "
            "r(0.0, np.zeros(10), np.zeros(10)); "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_training_machinery(tmp_path: Path) -> None:
    out, run = tmp_path / "out", tmp_path / "run"
    cfg = SACConfig(total_timesteps=100, **TINY)
    res = train(cfg, out, run, progress=False, log=lambda s: None)
    assert not res.interrupted and res.timesteps == 100
    episode_steps = round(0.2 * RATE)
    assert res.episodes == 100 // episode_steps
    # the whole run's record lies beside its checkpoint
    cols, rows = _rows(run / "reward_curve.csv")
    assert cols == list(CURVE_COLUMNS)
    assert len(rows) == res.episodes
    assert [int(r["episodes"]) for r in rows] == list(range(1, res.episodes + 1))
    assert all(int(r["timesteps"]) == episode_steps * int(r["episodes"]) for r in rows)
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    ecols, erows = _rows(run / "eval.csv")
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
    assert _rows(out / "reward_curve.csv")[1] == [r for r in rows if int(r["timesteps"]) <= best["timesteps"]]
    assert _rows(out / "eval.csv")[1] == [r for r in erows if int(r["timesteps"]) <= best["timesteps"]]
    ref = SACReference(out / "policy.zip")
    assert ref.rate_hz == RATE  # read from the metadata beside it

    # resume raises the total; the curve continues
    res2 = train(SACConfig(total_timesteps=140, **TINY), out, run, resume=True, progress=False, log=lambda s: None)
    assert res2.timesteps == 140 and res2.episodes == 140 // episode_steps
    _, rows2 = _rows(run / "reward_curve.csv")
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
                 "--reward", "paper", "--n-envs", "1", "--threads", "1"])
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
    meta = json.loads((tmp_path / "r" / "metadata.json").read_text())
    assert meta["stopped_by"] == "max_wall_s" and meta["steps"] == res.timesteps
    assert meta["wall_s"] >= 3.0


# ---------------------------------------------------------------------- the output set (policy, metadata, curve, eval)
SET_FILES = ("policy.zip", "metadata.json", "reward_curve.csv", "eval.csv")
CLI_TINY = ["--learning-starts", "10", "--net", "8,8", "--agent-rate", "50", "--duration", "0.2", "--batch-size", "8",
            "--buffer-size", "100", "--eval-q2-0", "0.1", "--eval-every", "20", "--no-progress", "--n-envs", "1",
            "--threads", "1"]


def _quiet(_: str) -> None:
    pass


def _set_bytes(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in SET_FILES}


def _set_recorded_score(folder: Path, score: float) -> None:
    """Pretend the set in ``folder`` was selected with ``score`` (an unbeatable or a hopeless one)."""
    path = folder / "metadata.json"
    meta = json.loads(path.read_text())
    meta["policy"]["best"]["score"] = score
    path.write_text(json.dumps(meta))


def test_interrupt_before_an_evaluation_leaves_the_set_alone(tmp_path: Path) -> None:
    """Stopped before its first evaluation, a run at another agent rate changes none of the four files."""
    out = tmp_path / "out"
    train(SACConfig(total_timesteps=40, **TINY), out, tmp_path / "r1", progress=False, log=_quiet)
    before = _set_bytes(out)

    def stop(step: int) -> None:
        if step == 15:
            raise KeyboardInterrupt

    res = train(SACConfig(total_timesteps=400, **{**TINY, "agent_rate_hz": 2 * RATE}), out, tmp_path / "r2",
                progress=False, log=_quiet, on_step=stop)
    assert res.interrupted and res.timesteps == 15
    assert _set_bytes(out) == before
    assert SACReference(out / "policy.zip").rate_hz == RATE  # the old policy still runs at its own rate
    assert res.written is None


def test_set_is_replaced_only_by_a_better_evaluation(tmp_path: Path) -> None:
    out = tmp_path / "out"
    train(SACConfig(total_timesteps=40, **TINY), out, tmp_path / "r1", progress=False, log=_quiet)
    _set_recorded_score(out, 10.0)  # no policy peaks at 10 rad
    before = _set_bytes(out)
    res = train(SACConfig(total_timesteps=80, **TINY), out, tmp_path / "r2", progress=False, log=_quiet)
    assert _set_bytes(out) == before and res.written is None
    assert res.baseline_score == 10.0
    # a set that records a worse score is replaced, all four files together, by one consistent set
    _set_recorded_score(out, -10.0)
    before = _set_bytes(out)
    res = train(SACConfig(total_timesteps=80, **TINY), out, tmp_path / "r3", progress=False, log=_quiet)
    after = _set_bytes(out)
    assert all(after[name] != before[name] for name in SET_FILES)
    meta = json.loads(after["metadata.json"])
    best = meta["policy"]["best"]
    assert res.written is not None and res.written["step"] == best["timesteps"] and best["score"] > -10.0
    assert meta["policy"]["sha256"] == hashlib.sha256(after["policy.zip"]).hexdigest()
    assert meta["steps"] == best["timesteps"]  # the metadata describes the training that made this policy
    _, evals = _rows(out / "eval.csv")
    _, curve = _rows(out / "reward_curve.csv")
    assert int(evals[-1]["timesteps"]) == best["timesteps"]
    assert curve and int(curve[-1]["timesteps"]) <= best["timesteps"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left behind


def test_run_dir_inside_out_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = main(["train", "sac", "--steps", "30", *CLI_TINY, "--out", str(tmp_path / "o"),
                 "--run-dir", str(tmp_path / "o" / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "--run-dir" in err and len(err.strip().splitlines()) == 1


def test_cli_never_replaces_the_shipped_set_unless_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture) -> None:
    import baselines.sac.training as training
    from workbench.paths import SAC_DIR

    default = training.DEFAULT_OUT.resolve()
    assert default != SAC_DIR.resolve() and SAC_DIR.resolve() not in default.parents
    shipped, run = tmp_path / "shipped", tmp_path / "run"
    monkeypatch.setattr(training, "SHIPPED_DIR", shipped, raising=False)
    monkeypatch.setattr(training, "DEFAULT_OUT", tmp_path / "default")
    assert main(["train", "sac", "--steps", "20", *CLI_TINY, "--out", str(shipped), "--run-dir", str(run),
                 "--replace-shipped"]) == 0
    capsys.readouterr()
    _set_recorded_score(shipped, -10.0)
    before = _set_bytes(shipped)
    code = main(["train", "sac", "--steps", "20", *CLI_TINY, "--out", str(shipped), "--run-dir", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and "--replace-shipped" in err and len(err.strip().splitlines()) == 1
    assert _set_bytes(shipped) == before
    # the default output folder is not the shipped one
    assert main(["train", "sac", "--steps", "20", *CLI_TINY, "--run-dir", str(run)]) == 0
    assert _set_bytes(shipped) == before and (tmp_path / "default" / "policy.zip").is_file()
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("wrote ") and all(name in last for name in SET_FILES)
    # asked explicitly, it replaces the shipped set, but only with a better one
    _set_recorded_score(shipped, 10.0)
    before = _set_bytes(shipped)
    assert main(["train", "sac", "--steps", "20", *CLI_TINY, "--out", str(shipped), "--run-dir", str(run),
                 "--replace-shipped"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert _set_bytes(shipped) == before
    assert last.startswith("nothing written to ") and "10.000" in last


def test_resume_refuses_fewer_steps_than_the_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    dirs = ["--out", str(tmp_path / "o"), "--run-dir", str(tmp_path / "r")]
    assert main(["train", "sac", "--steps", "30", *CLI_TINY, *dirs]) == 0
    capsys.readouterr()
    code = main(["train", "sac", "--resume", "--steps", "20", "--no-progress", *dirs])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--steps 20" in err and "30" in err
    assert json.loads((tmp_path / "r" / "last_state.json").read_text())["timesteps"] == 30


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_cli_exit_code_names_the_signal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int,
                                        code: int) -> None:
    """Ctrl-C exits 130 and SIGTERM 143 (128 + the signal), each through training's own handling."""
    import baselines.sac.training as training

    real = training.train

    def signalled(*args, **kwargs):
        def stop(step: int) -> None:
            if step == 15:
                os.kill(os.getpid(), signum)

        return real(*args, on_step=stop, **kwargs)

    monkeypatch.setattr(training, "train", signalled)
    dirs = ["--out", str(tmp_path / "o"), "--run-dir", str(tmp_path / "r")]
    assert main(["train", "sac", "--steps", "400", *CLI_TINY, *dirs]) == code
    assert json.loads((tmp_path / "r" / "last_state.json").read_text())["timesteps"] == 15


def test_install_set_is_all_or_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from baselines.sac import policy_set

    out = tmp_path / "set"
    old = {name: f"old {name}".encode() for name in SET_FILES}
    policy_set.install_set(out, old)
    (out / "README").write_text("kept")  # not part of the set: carried over
    new = {name: f"new {name}".encode() for name in SET_FILES}

    def fail(a: Path, b: Path) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(policy_set, "_exchange", fail)
    with pytest.raises(OSError):
        policy_set.install_set(out, new)
    assert _set_bytes(out) == old
    monkeypatch.undo()
    monkeypatch.setattr(policy_set, "_renameat2", lambda: None)  # the two-rename fallback
    policy_set.install_set(out, new)
    assert _set_bytes(out) == new and (out / "README").read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no staging or previous folder left
    # a crash between the fallback's two renames: the next run puts the previous set back
    (out).rename(tmp_path / ".set.previous")
    assert policy_set.recover(out) and _set_bytes(out) == new


def test_interrupt_during_the_swap_waits_for_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while the set is being installed arrives after the swap: the set is whole and reported written."""
    import baselines.sac.training as training

    real = training.install_set

    def interrupted_install(out_dir, files):
        os.kill(os.getpid(), signal.SIGINT)
        return real(out_dir, files)

    monkeypatch.setattr(training, "install_set", interrupted_install)
    out = tmp_path / "out"
    res = train(SACConfig(total_timesteps=400, **TINY), out, tmp_path / "r", progress=False, log=_quiet)
    assert res.interrupted and res.timesteps == TINY["eval_every"]
    assert res.written is not None and res.written["step"] == TINY["eval_every"]
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["policy"]["sha256"] == hashlib.sha256((out / "policy.zip").read_bytes()).hexdigest()
    assert SACReference(out / "policy.zip").rate_hz == RATE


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


def _train_args(*extra: str):
    from workbench.cli.main import build_parser

    return build_parser().parse_args(["train", "sac", *extra])


def test_cli_defaults_are_the_shipped_sac_configuration() -> None:
    from baselines.sac.cli import config_from_args
    from baselines.sac.config import PRESETS

    assert config_from_args(_train_args()) == SACConfig().to_dict() == SACConfig.preset("sac").to_dict()
    paper = config_from_args(_train_args("--preset", "sac-paper"))
    assert paper == SACConfig.preset("sac-paper").to_dict() and paper["reward"] == "paper"
    assert paper["net_arch"] == [256, 256, 256, 256]  # the paper's four hidden layers of 256
    # an option beside a preset overrides that one value only
    seeded = config_from_args(_train_args("--preset", "sac-paper", "--seed", "7"))
    assert seeded == {**paper, "seed": 7}
    assert set(PRESETS) == {"sac", "sac-paper", "sac-dr"}


def test_cli_config_from_a_metadata_reproduces_it(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from baselines.sac.cli import config_from_args

    meta = tmp_path / "metadata.json"
    cfg = SACConfig.preset("sac-dr")
    meta.write_text(json.dumps({"config": cfg.to_dict()}))
    assert config_from_args(_train_args("--config", str(meta))) == cfg.to_dict()
    code = main(["train", "sac", "--config", str(meta), "--preset", "sac"])
    err = capsys.readouterr().err
    assert code == 2 and "--preset" in err and len(err.strip().splitlines()) == 1
    meta.write_text(json.dumps({"config": {**cfg.to_dict(), "warp_factor": 9}}))
    code = main(["train", "sac", "--config", str(meta)])
    err = capsys.readouterr().err
    assert code == 2 and "warp_factor" in err and len(err.strip().splitlines()) == 1


SHIPPED = ("sac", "sac-paper", "sac-dr")


def _shipped_dir(name: str) -> Path:
    from baselines.sac.training import SHIPPED_SETS

    return SHIPPED_SETS[name]


@pytest.mark.parametrize("name", SHIPPED)
def test_each_shipped_policy_is_what_its_preset_trains(name: str) -> None:
    """`workbench train sac --preset NAME` (for sac: the defaults) trains what models/NAME ships."""
    d = _shipped_dir(name)
    if name == "sac-dr" and not (d / "metadata.json").is_file():
        pytest.skip("the randomised policy is shipped only where it kept 95 % of the nominal peak")
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["config"] == SACConfig.preset(name).to_dict()
    assert meta["policy"]["sha256"] == hashlib.sha256((d / "policy.zip").read_bytes()).hexdigest()
    eff = meta["sample_efficiency"]["first_reached"]
    assert [e["q2_0"] for e in eff] == list(INITIAL_ANGLES)


@pytest.mark.parametrize("name", SHIPPED[1:])
@pytest.mark.parametrize("q2_0", INITIAL_ANGLES)
def test_other_shipped_policies_act_as_recorded(name: str, q2_0: float) -> None:
    """sac-paper and sac-dr through Episode.run: within 10 % of the peak their selecting evaluation recorded,
    task 1 kept."""
    from workbench.references.registry import make

    d = _shipped_dir(name)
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
    _, erows = _rows(tmp_path / "r" / "eval.csv")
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


def _train_process(tmp_path: Path, *extra: str, n_envs: int = 2) -> subprocess.Popen[str]:
    """``workbench train sac`` (a long tiny run) in a process group of its own, as a terminal starts it."""
    argv = [sys.executable, "-m", "workbench", "train", "sac", "--steps", "200000", *CLI_TINY, "--n-envs", str(n_envs),
            "--checkpoint-every", "100000", "--buffer-size", "100000", *extra]
    return subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for(proc: subprocess.Popen[str], ready, what: str, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the training ended (exit {proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() - t0 > timeout:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"no {what} within {timeout:.0f} s")
        time.sleep(0.2)


def _episodes(run: Path) -> int:
    try:
        return len(_rows(run / "reward_curve.csv")[1])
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
    proc = _train_process(tmp_path, "--out", str(out), "--run-dir", str(run))
    _wait_for(proc, lambda: _episodes(run) >= 3, "three episodes")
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


def test_second_run_on_a_busy_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Two runs on one --out or one --run-dir: the second names the first and exits 2 before any work, also
    after the first has swapped a policy set into --out; the first finishes unharmed."""
    out, run = tmp_path / "o", tmp_path / "r"
    proc = _train_process(tmp_path, "--out", str(out), "--run-dir", str(run), n_envs=1)
    try:
        _wait_for(proc, lambda: (out / "policy.zip").is_file(), "policy set in --out")  # after a swap
        for option, argv in (("--out", ["--out", str(out), "--run-dir", str(tmp_path / "r2")]),
                             ("--run-dir", ["--out", str(tmp_path / "o2"), "--run-dir", str(run)])):
            code = main(["train", "sac", "--steps", "30", *CLI_TINY, *argv])
            err = capsys.readouterr().err.strip()
            assert code == 2 and len(err.splitlines()) == 1, err
            assert option in err and f"pid {proc.pid}" in err and "in use" in err, err
        assert not (tmp_path / "r2" / "last.zip").exists() and not (tmp_path / "o2").exists()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.communicate(timeout=120)
    assert proc.returncode == 130
    SACReference(out / "policy.zip")  # the first run's set is whole
    # the lock went with its holder: a later run on --out goes ahead, and keeps the better set there
    _set_recorded_score(out, 10.0)
    before = _set_bytes(out)
    assert main(["train", "sac", "--steps", "30", *CLI_TINY, "--out", str(out), "--run-dir", str(tmp_path / "r3")]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"nothing written to {out}")
    assert _set_bytes(out) == before


def test_install_set_keeps_the_folder_lock(tmp_path: Path) -> None:
    """The set is swapped in as a whole folder; the lock file inside it stays the one the holder locked."""
    from baselines.sac import policy_set
    from workbench.lock import LOCK_FILE, FolderLock

    out = tmp_path / "set"
    with FolderLock(out, "--out"):
        inode = (out / LOCK_FILE).stat().st_ino
        policy_set.install_set(out, {name: b"one" for name in SET_FILES})
        policy_set.install_set(out, {name: b"two" for name in SET_FILES})
        assert (out / LOCK_FILE).stat().st_ino == inode
        assert _set_bytes(out) == {name: b"two" for name in SET_FILES}
