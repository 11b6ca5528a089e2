"""``workbench train sac`` (:mod:`baselines.sac.cli`): bad input refused before any training (exit code 2, one
line naming it), its defaults and config files, its exit codes, the shipped set and busy folders."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path
from typing import Any

import pytest

from baselines.sac.reference import SACReference
from baselines.sac.training import (
    SACConfig,
    train,
)
from tests.support.sac_runs import CLI_TINY, SET_FILES, set_bytes, set_recorded_score, train_process, wait_for
from workbench.cli import main
from workbench.sim.env import SwingUpEnv

#: a training small enough to run in a second (a 50 Hz agent over 0.2 s episodes, one environment)
TINY = {"net_arch": [8, 8], "agent_rate_hz": 50.0, "duration_s": 0.2, "learning_starts": 10, "batch_size": 8,
        "buffer_size": 200, "eval_every": 20, "checkpoint_every": 20, "eval_q2_0": [0.1], "curve_window": 3,
        "n_envs": 1, "threads": 1, "gradient_steps": 1}


CLI_TINY_TRAIN = ["--learning-starts", "10", "--net", "8,8", "--agent-rate", "50", "--duration", "0.2",
                  "--batch-size", "8", "--buffer-size", "100", "--eval-q2-0", "0.1", "--eval-every", "20",
                  "--no-progress", "--n-envs", "1", "--threads", "1", "--steps", "30"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny run: ``out/`` (a policy set) and ``run/`` (its checkpoint)."""
    root = tmp_path_factory.mktemp("trained")
    train(SACConfig(total_timesteps=40, **TINY), root / "out", root / "run", progress=False, log=lambda s: None)
    return root


@pytest.fixture
def no_training(monkeypatch: pytest.MonkeyPatch) -> None:
    """A case that must be refused up front: a SAC update, an environment step or a worker start fails it."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import SubprocVecEnv


    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the bad input was not refused before training")

    monkeypatch.setattr(SAC, "learn", refuse)
    monkeypatch.setattr(SwingUpEnv, "step", refuse)
    monkeypatch.setattr(SubprocVecEnv, "__init__", refuse)


@pytest.fixture
def copy(trained: Path, tmp_path: Path) -> Path:
    """A copy of the trained run in ``tmp_path`` (``out/``, ``run/``), to break."""
    shutil.copytree(trained / "out", tmp_path / "out")
    shutil.copytree(trained / "run", tmp_path / "run")
    return tmp_path


def _refused(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    """Run ``workbench ARGV``; assert exit code 2 and one line on stderr, no traceback; return that line."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file() and p.name != ".workbench.lock"}


# ---------------------------------------------------------------------- --init-policy
@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("keep", [0.5, 0.98, 0.0], ids=["half", "last-bytes", "empty"])
def test_truncated_init_policy_is_refused(copy: Path, capsys: pytest.CaptureFixture, keep: float) -> None:
    policy = copy / "broken.zip"
    shutil.copy(copy / "out" / "policy.zip", policy)
    _truncate(policy, keep)
    err = _refused(["train", "sac", *CLI_TINY_TRAIN, "--init-policy", str(policy), "--out", str(copy / "o2"),
                    "--run-dir", str(copy / "r2")], capsys)
    assert "init_policy" in err and str(policy) in err
    assert not (copy / "r2" / "last.zip").exists() and not (copy / "o2" / "policy.zip").exists()


@pytest.mark.usefixtures("no_training")
def test_init_policy_that_is_not_a_policy_is_refused(copy: Path, capsys: pytest.CaptureFixture) -> None:
    text = copy / "notes.zip"
    text.write_text("not an archive\n")
    err = _refused(["train", "sac", *CLI_TINY_TRAIN, "--init-policy", str(text), "--out", str(copy / "o2"),
                    "--run-dir", str(copy / "r2")], capsys)
    assert "init_policy" in err and str(text) in err


# ---------------------------------------------------------------------- --resume
@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("name", ["last.zip", "last_replay_buffer.pkl"])
@pytest.mark.parametrize("keep", [0.5, 0.999], ids=["half", "last-bytes"])
def test_resume_from_a_truncated_checkpoint_is_refused(copy: Path, capsys: pytest.CaptureFixture, name: str,
                                                       keep: float) -> None:
    run = copy / "run"
    _truncate(run / name, keep)
    before = _snapshot(run)
    err = _refused(["train", "sac", "--resume", "--steps", "80", "--no-progress", "--out", str(copy / "out"),
                    "--run-dir", str(run)], capsys)
    assert str(run / name) in err
    assert _snapshot(run) == before  # the checkpoint is left as it was, to be repaired or restarted


@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("name", ["last.zip", "last_replay_buffer.pkl"])
def test_resume_from_an_older_truncated_checkpoint_is_refused(copy: Path, capsys: pytest.CaptureFixture,
                                                              name: str) -> None:
    """A checkpoint whose state records no sizes and hashes (an earlier version's) is checked by its format."""
    run = copy / "run"
    state = json.loads((run / "last_state.json").read_text())
    del state["files"]
    (run / "last_state.json").write_text(json.dumps(state))
    _truncate(run / name, 0.9)
    err = _refused(["train", "sac", "--resume", "--steps", "80", "--no-progress", "--out", str(copy / "out"),
                    "--run-dir", str(run)], capsys)
    assert str(run / name) in err and "truncated" in err


@pytest.mark.usefixtures("no_training")
def test_resume_without_the_replay_buffer_is_refused(copy: Path, capsys: pytest.CaptureFixture) -> None:
    run = copy / "run"
    (run / "last_replay_buffer.pkl").unlink()
    err = _refused(["train", "sac", "--resume", "--steps", "80", "--no-progress", "--out", str(copy / "out"),
                    "--run-dir", str(run)], capsys)
    assert "last_replay_buffer.pkl" in err


@pytest.mark.usefixtures("no_training")
def test_resume_from_a_corrupt_state_is_refused(copy: Path, capsys: pytest.CaptureFixture) -> None:
    run = copy / "run"
    _truncate(run / "last_state.json")
    err = _refused(["train", "sac", "--resume", "--steps", "80", "--no-progress", "--out", str(copy / "out"),
                    "--run-dir", str(run)], capsys)
    assert "last_state.json" in err


@pytest.mark.usefixtures("no_training")
def test_resume_refuses_options_it_would_ignore(copy: Path, capsys: pytest.CaptureFixture) -> None:
    """--resume continues with the checkpoint's settings: an option that would change one is refused, not dropped."""
    dirs = ["--out", str(copy / "out"), "--run-dir", str(copy / "run")]
    err = _refused(["train", "sac", "--resume", "--gamma", "0.9", "--no-progress", *dirs], capsys)
    assert "--gamma" in err and "--resume" in err
    err = _refused(["train", "sac", "--resume", "--preset", "sac-paper", "--no-progress", *dirs], capsys)
    assert "--preset" in err


# ---------------------------------------------------------------------- --config
CONFIG_VALUES = [  # (key, bad value, what the message must name besides the key)
    ("gamma", "high", "'high'"), ("gamma", 1.5, "1.5"), ("gamma", None, "None"), ("learning_rate", -1e-3, "-0.001"),
    ("net_arch", "big", "'big'"), ("net_arch", [256, "x"], "'x'"), ("net_arch", [], "[]"),
    ("total_timesteps", -5, "-5"), ("total_timesteps", "many", "'many'"), ("total_timesteps", 1.5, "1.5"),
    ("batch_size", True, "True"), ("learning_starts", -1, "-1"), ("seed", -1, "-1"), ("tau", 0.0, "0.0"),
    ("ent_coef", "lots", "'lots'"), ("ent_coef", -0.1, "-0.1"), ("eval_q2_0", [5.0], "5.0"), ("eval_q2_0", [], "[]"),
    ("eval_q2_0", 0.1, "0.1"), ("q2_0_range", [0.5], "[0.5]"), ("q2_0_range", [0.2, -0.2], "[0.2, -0.2]"),
    ("q2_0", "x", "'x'"), ("agent_rate_hz", 0.0, "0.0"), ("max_wall_s", "long", "'long'"),
    ("noise_q", "some", "'some'"), ("randomise_mass", 0.7, "0.7"), ("n_envs", 0, "0"), ("threads", 5000, "5000"),
    ("reward", "fast", "'fast'"), ("mode", 3, "3"), ("init_policy", 7, "7"), ("energy_weight", float("nan"), "nan"),
]


@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize(("key", "value", "word"), CONFIG_VALUES,
                         ids=[f"{k}={v!r}" for k, v, _ in CONFIG_VALUES])
def test_config_with_a_bad_value_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture, key: str, value: Any,
                                            word: str) -> None:
    meta = tmp_path / "metadata.json"
    meta.write_text(json.dumps({"config": {**SACConfig().to_dict(), key: value}}))
    err = _refused(["train", "sac", "--config", str(meta), "--out", str(tmp_path / "o"),
                    "--run-dir", str(tmp_path / "r")], capsys)
    assert str(meta) in err and key in err and word in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "r").exists()


@pytest.mark.usefixtures("no_training")
def test_config_with_an_unknown_key_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    meta = tmp_path / "metadata.json"
    meta.write_text(json.dumps({"config": {"gama": 0.9}}))
    err = _refused(["train", "sac", "--config", str(meta)], capsys)
    assert str(meta) in err and "'gama'" in err and "gamma" in err


@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("text", ["", "{", "[]", '{"config": 3}'], ids=["empty", "broken", "list", "config-int"])
def test_config_that_is_not_a_metadata_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture, text: str) -> None:
    meta = tmp_path / "metadata.json"
    meta.write_text(text)
    err = _refused(["train", "sac", "--config", str(meta)], capsys)
    assert str(meta) in err


# ---------------------------------------------------------------------- the neighbours: options and folders
@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("argv", [["--steps", "-5"], ["--steps", "0"], ["--steps", "1e3"], ["--gamma", "high"],
                                  ["--n-envs", "0"], ["--eval-q2-0", "5"], ["--net", "0"]],
                         ids=lambda a: " ".join(a))
def test_bad_option_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture, argv: list[str]) -> None:
    err = _refused(["train", "sac", *argv, "--out", str(tmp_path / "o"), "--run-dir", str(tmp_path / "r")], capsys)
    assert argv[1] in err


@pytest.mark.usefixtures("no_training")
@pytest.mark.parametrize("option", ["--out", "--run-dir"])
def test_folder_that_is_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture, option: str) -> None:
    file = tmp_path / "a-file"
    file.write_text("x")
    other = "--run-dir" if option == "--out" else "--out"
    err = _refused(["train", "sac", *CLI_TINY_TRAIN, option, str(file), other, str(tmp_path / "d")], capsys)
    assert option in err and str(file) in err
    assert file.read_text() == "x"


@pytest.mark.usefixtures("no_training")
def test_out_that_holds_more_than_a_set_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The set is swapped in as a whole folder: not the current folder, not one that holds folders."""
    (tmp_path / "project" / "src").mkdir(parents=True)
    (tmp_path / "data" / "raw").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "project")
    for out in (".", "..", str(tmp_path), str(tmp_path / "data")):
        err = _refused(["train", "sac", *CLI_TINY_TRAIN, "--out", out, "--run-dir", str(tmp_path / "r")], capsys)
        assert f"--out {out!r}" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "project"]  # nothing made, nothing moved
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["raw"]
    assert sorted(p.name for p in (tmp_path / "project").iterdir()) == ["src"]


@pytest.mark.usefixtures("no_training")
def test_run_dir_that_holds_a_policy_set_is_refused(copy: Path, capsys: pytest.CaptureFixture) -> None:
    """The run's metadata.json, reward_curve.csv and eval.csv would replace a set's (a shipped one, say)."""
    before = _snapshot(copy / "out")
    err = _refused(["train", "sac", *CLI_TINY_TRAIN, "--out", str(copy / "o2"), "--run-dir", str(copy / "out")], capsys)
    assert "--run-dir" in err and "policy.zip" in err
    assert _snapshot(copy / "out") == before


@pytest.mark.usefixtures("no_training")
def test_cli_train_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "sac", "--reward", "bogus"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["train", "sac", "--net", "256,x"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["train", "sac", "--controller", "robustish"])
    assert exc.value.code == 2
    capsys.readouterr()
    # a perturbation the controller would know (the model rebuilt) cannot carry the mismatch-only draws
    code = main(["train", "sac", "--rand-payload", "0.2", "--out", str(tmp_path / "o"),
                 "--run-dir", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "payload_kg" in err and "mismatch" in err and len(err.strip().splitlines()) == 1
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
    set_recorded_score(shipped, -10.0)
    before = set_bytes(shipped)
    code = main(["train", "sac", "--steps", "20", *CLI_TINY, "--out", str(shipped), "--run-dir", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and "--replace-shipped" in err and len(err.strip().splitlines()) == 1
    assert set_bytes(shipped) == before
    # the default output folder is not the shipped one
    assert main(["train", "sac", "--steps", "20", *CLI_TINY, "--run-dir", str(run)]) == 0
    assert set_bytes(shipped) == before and (tmp_path / "default" / "policy.zip").is_file()
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("wrote ") and all(name in last for name in SET_FILES)
    # asked explicitly, it replaces the shipped set, but only with a better one
    set_recorded_score(shipped, 10.0)
    before = set_bytes(shipped)
    assert main(["train", "sac", "--steps", "20", *CLI_TINY, "--out", str(shipped), "--run-dir", str(run),
                 "--replace-shipped"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert set_bytes(shipped) == before
    assert last.startswith("nothing written to ") and "10.000" in last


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


def test_second_run_on_a_busy_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Two runs on one --out or one --run-dir: the second names the first and exits 2 before any work, also
    after the first has swapped a policy set into --out; the first finishes unharmed."""
    out, run = tmp_path / "o", tmp_path / "r"
    proc = train_process(tmp_path, "--out", str(out), "--run-dir", str(run), n_envs=1)
    try:
        wait_for(proc, lambda: (out / "policy.zip").is_file(), "policy set in --out")  # after a swap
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
    set_recorded_score(out, 10.0)
    before = set_bytes(out)
    assert main(["train", "sac", "--steps", "30", *CLI_TINY, "--out", str(out), "--run-dir", str(tmp_path / "r3")]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"nothing written to {out}")
    assert set_bytes(out) == before
