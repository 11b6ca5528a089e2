"""Shipped artefacts are checked on load: a truncated or malformed policy or trajopt solution is refused
in one line naming the file and what is wrong (a ReferenceProtocolError: exit 2 in simulate)."""

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.reference import SACReference
from baselines.sac.training import policy_bytes
from baselines.trajopt.ocp import Solution, cache_path
from baselines.trajopt.reference import TrajOpt
from workbench.cli import main
from workbench.errors import ReferenceProtocolError
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv

RATE = 50.0


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


# ---------------------------------------------------------------------- the SAC policy
@pytest.fixture(scope="module")
def policy_zip() -> bytes:
    from stable_baselines3 import SAC

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8, 8]}, learning_starts=5, batch_size=8,
                buffer_size=100, seed=0, device="cpu")
    model.learn(10)
    return policy_bytes(model)


def _policy_set(folder: Path, data: bytes, **meta) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "policy.zip").write_bytes(data)
    metadata = {"config": {"agent_rate_hz": RATE}, "policy": {"file": "policy.zip",
                                                              "sha256": hashlib.sha256(data).hexdigest()}}
    metadata.update(meta)
    (folder / "metadata.json").write_text(json.dumps(metadata))
    return folder / "policy.zip"


def test_a_good_policy_set_loads(tmp_path: Path, policy_zip: bytes) -> None:
    assert SACReference(_policy_set(tmp_path, policy_zip)).rate_hz == RATE


def test_truncated_policy_is_refused_in_one_line(tmp_path: Path, policy_zip: bytes,
                                                 capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(policy_zip[: len(policy_zip) // 2])
    with pytest.raises(ReferenceProtocolError, match=r"bad\.zip.*(truncated|not a complete)"):
        SACReference(bad)
    err = _one_line_exit_2(["simulate", "--reference", "sac", "--ref-opt", f"policy={bad}", "--duration", "0.01"],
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

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=RATE)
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
    ({"config": {"agent_rate_hz": RATE}, "policy": {"sha256": "0" * 64}}, "does not match"),
], ids=["not-json", "not-object", "negative-rate", "text-rate", "other-policy"])
def test_bad_metadata_beside_the_policy_is_refused(tmp_path: Path, policy_zip: bytes, metadata, fragment: str,
                                                   capsys: pytest.CaptureFixture) -> None:
    path = _policy_set(tmp_path, policy_zip)
    (tmp_path / "metadata.json").write_text(metadata if isinstance(metadata, str) else json.dumps(metadata))
    with pytest.raises(ReferenceProtocolError, match=fragment) as exc:
        SACReference(path)
    assert "metadata.json" in str(exc.value)
    _one_line_exit_2(["simulate", "--reference", "sac", "--ref-opt", f"policy={path}", "--duration", "0.01"], capsys)


# ---------------------------------------------------------------------- the trajopt cache
SHIPPED = cache_path(Scenario())


def _arrays() -> dict:
    with np.load(SHIPPED, allow_pickle=False) as z:
        return {k: z[k].copy() for k in z.files}


def _write(folder: Path, arrays: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SHIPPED.name
    np.savez_compressed(path, **arrays)
    return path


def test_truncated_trajopt_solution_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / SHIPPED.name
    path.write_bytes(SHIPPED.read_bytes()[:10_000])
    with pytest.raises(ReferenceProtocolError, match=re.escape(SHIPPED.name) + ".*(truncated|not a complete)"):
        TrajOpt(cache_dir=tmp_path).reset(Scenario())
    with pytest.raises(ReferenceProtocolError, match=re.escape(SHIPPED.name)):
        Solution.load(path)
    err = _one_line_exit_2(["simulate", "--reference", "trajopt", "--ref-opt", f"cache_dir={tmp_path}"], capsys)
    assert SHIPPED.name in err and "truncated" in err


def _meta(**changes) -> str:
    meta = json.loads(str(_arrays()["meta"]))
    meta.update(changes)
    return json.dumps(meta)


def _drop(arrays: dict, key: str) -> dict:
    return {k: v for k, v in arrays.items() if k != key}


def _nan_in_x(a: dict) -> dict:
    a["X"][100, 2] = np.nan
    return a


def _backwards_t(a: dict) -> dict:
    a["t"][10], a["t"][11] = a["t"][11], a["t"][10]
    return a


MALFORMED = {
    "short-X": (lambda a: {**a, "X": a["X"][:150]}, "X"),
    "short-A": (lambda a: {**a, "A": a["A"][:150]}, "A"),
    "X-columns": (lambda a: {**a, "X": a["X"][:, :4]}, "X"),
    "nan": (_nan_in_x, "non-finite"),
    "t-not-increasing": (_backwards_t, "increasing"),
    "no-A": (lambda a: _drop(a, "A"), "missing"),
    "meta-not-json": (lambda a: {**a, "meta": np.array("{oops")}, "meta"),
    "format": (lambda a: {**a, "meta": np.array(_meta(format=99))}, "format"),
    "interval": (lambda a: {**a, "meta": np.array(_meta(interval_s=0.1))}, "interval"),
    "no-interval": (lambda a: {**a, "meta": np.array(json.dumps(
        {k: v for k, v in json.loads(_meta()).items() if k != "interval_s"}))}, "interval_s"),
    "other-problem": (lambda a: {**a, "meta": np.array(_meta(key="0123456789abcdef"))}, "key"),
    "object-array": (lambda a: {**a, "t": a["t"].astype(object)}, None),
}


@pytest.mark.parametrize("case", MALFORMED, ids=list(MALFORMED))
def test_malformed_trajopt_solution_is_refused_on_load(tmp_path: Path, case: str,
                                                       capsys: pytest.CaptureFixture) -> None:
    change, fragment = MALFORMED[case]
    _write(tmp_path, change(_arrays()))
    with pytest.raises(ReferenceProtocolError) as exc:
        TrajOpt(cache_dir=tmp_path).reset(Scenario())
    msg = str(exc.value)
    assert SHIPPED.name in msg and "\n" not in msg
    if fragment:
        assert fragment in msg
    err = _one_line_exit_2(["simulate", "--reference", "trajopt", "--ref-opt", f"cache_dir={tmp_path}"], capsys)
    assert SHIPPED.name in err  # refused on load, before the episode


def test_an_intact_copy_loads(tmp_path: Path) -> None:
    _write(tmp_path, _arrays())
    ref = TrajOpt(cache_dir=tmp_path)
    ref.reset(Scenario())
    assert ref.solution is not None and ref.solution.predicted_peak > 1.0
