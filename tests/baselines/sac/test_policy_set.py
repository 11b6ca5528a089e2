"""A policy set (:mod:`baselines.sac.policy_set`): checked on load (a truncated or malformed policy or its
metadata is refused in one line), and installed all or nothing, under the folder's lock."""

import hashlib
import json
import os
import signal
from pathlib import Path

import pytest

from baselines.sac.reference import SACReference
from baselines.sac.training import (
    SACConfig,
    policy_bytes,
    train,
)
from tests.support.refusals import one_line_exit_2
from tests.support.sac_runs import RATE, SET_FILES, TINY, quiet, set_bytes
from workbench.errors import ReferenceProtocolError
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv

POLICY_RATE = 50.0


# ---------------------------------------------------------------------- the SAC policy
@pytest.fixture(scope="module")
def policy_zip() -> bytes:
    from stable_baselines3 import SAC

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=POLICY_RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8, 8]}, learning_starts=5, batch_size=8,
                buffer_size=100, seed=0, device="cpu")
    model.learn(10)
    return policy_bytes(model)


def _policy_set(folder: Path, data: bytes, **meta) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "policy.zip").write_bytes(data)
    metadata = {"config": {"agent_rate_hz": POLICY_RATE}, "policy": {"file": "policy.zip",
                                                              "sha256": hashlib.sha256(data).hexdigest()}}
    metadata.update(meta)
    (folder / "metadata.json").write_text(json.dumps(metadata))
    return folder / "policy.zip"


def test_a_good_policy_set_loads(tmp_path: Path, policy_zip: bytes) -> None:
    assert SACReference(_policy_set(tmp_path, policy_zip)).rate_hz == POLICY_RATE


def test_truncated_policy_is_refused_in_one_line(tmp_path: Path, policy_zip: bytes,
                                                 capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(policy_zip[: len(policy_zip) // 2])
    with pytest.raises(ReferenceProtocolError, match=r"bad\.zip.*(truncated|not a complete)"):
        SACReference(bad)
    err = one_line_exit_2(["simulate", "--reference", "sac", "--ref-opt", f"policy={bad}", "--duration", "0.01"],
                           capsys)
    assert "bad.zip" in err


def test_corrupt_policy_bytes_are_refused(tmp_path: Path, policy_zip: bytes) -> None:
    data = bytearray(policy_zip)
    i = data.index(b"policy.pth") + 200  # inside the stored weights: the CRC no longer matches
    data[i:i + 64] = bytes(64)
    bad = tmp_path / "flipped.zip"
    bad.write_bytes(bytes(data))
    with pytest.raises(ReferenceProtocolError, match=r"flipped\.zip"):
        SACReference(bad)


def test_policy_of_another_environment_is_refused(tmp_path: Path) -> None:
    import gymnasium as gym
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [4]}, device="cpu")
    path = tmp_path / "pendulum.zip"
    path.write_bytes(policy_bytes(model))
    with pytest.raises(ReferenceProtocolError, match=r"pendulum\.zip.*observation"):
        SACReference(path)


def test_non_finite_weights_are_refused(tmp_path: Path) -> None:
    import torch
    from stable_baselines3 import SAC

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=POLICY_RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, device="cpu")
    with torch.no_grad():
        next(model.actor.parameters())[0, 0] = float("nan")
    path = tmp_path / "nan.zip"
    path.write_bytes(policy_bytes(model))
    with pytest.raises(ReferenceProtocolError, match=r"nan\.zip.*non-finite"):
        SACReference(path)


@pytest.mark.parametrize(("metadata", "fragment"), [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    ({"config": {"agent_rate_hz": -10}}, "agent_rate_hz"),
    ({"config": {"agent_rate_hz": "fast"}}, "agent_rate_hz"),
    ({"config": {"agent_rate_hz": POLICY_RATE}, "policy": {"sha256": "0" * 64}}, "does not match"),
], ids=["not-json", "not-object", "negative-rate", "text-rate", "other-policy"])
def test_bad_metadata_beside_the_policy_is_refused(tmp_path: Path, policy_zip: bytes, metadata, fragment: str,
                                                   capsys: pytest.CaptureFixture) -> None:
    path = _policy_set(tmp_path, policy_zip)
    (tmp_path / "metadata.json").write_text(metadata if isinstance(metadata, str) else json.dumps(metadata))
    with pytest.raises(ReferenceProtocolError, match=fragment) as exc:
        SACReference(path)
    assert "metadata.json" in str(exc.value)
    one_line_exit_2(["simulate", "--reference", "sac", "--ref-opt", f"policy={path}", "--duration", "0.01"], capsys)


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
    assert set_bytes(out) == old
    monkeypatch.undo()
    monkeypatch.setattr(policy_set, "_renameat2", lambda: None)  # the two-rename fallback
    policy_set.install_set(out, new)
    assert set_bytes(out) == new and (out / "README").read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]  # no staging or previous folder left
    # a crash between the fallback's two renames: the next run puts the previous set back
    (out).rename(tmp_path / ".set.previous")
    assert policy_set.recover(out) and set_bytes(out) == new


def test_interrupt_during_the_swap_waits_for_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while the set is being installed arrives after the swap: the set is whole and reported written."""
    import baselines.sac.training as training

    real = training.install_set

    def interrupted_install(out_dir, files):
        os.kill(os.getpid(), signal.SIGINT)
        return real(out_dir, files)

    monkeypatch.setattr(training, "install_set", interrupted_install)
    out = tmp_path / "out"
    res = train(SACConfig(total_timesteps=400, **TINY), out, tmp_path / "r", progress=False, log=quiet)
    assert res.interrupted and res.timesteps == TINY["eval_every"]
    assert res.written is not None and res.written["step"] == TINY["eval_every"]
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["policy"]["sha256"] == hashlib.sha256((out / "policy.zip").read_bytes()).hexdigest()
    assert SACReference(out / "policy.zip").rate_hz == RATE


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
        assert set_bytes(out) == {name: b"two" for name in SET_FILES}
