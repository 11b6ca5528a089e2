"""The numpy actor of a SAC policy (:mod:`baselines.sac.actor`): the state-dict reader against torch, without
running the file's code, the deterministic action, and the SB3 fallback."""

import io
import os
from pathlib import Path

import numpy as np
import pytest

from baselines.sac.actor import read_state_dict
from baselines.sac.reference import SACReference
from baselines.sac.training import (
    policy_bytes,
)
from tests.support.sac_runs import RATE, shipped_dir
from workbench.plant.model import NV
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv, observation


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

    path = shipped_dir(name) / "policy.zip"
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
