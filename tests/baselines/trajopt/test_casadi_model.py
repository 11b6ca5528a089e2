"""The CasADi model (RNEA from the MjModel arrays) against MuJoCo at random states."""

import mujoco
import numpy as np
import pytest

from baselines.trajopt.casadi_model import CasadiModel, quat_to_mat
from workbench.plant.model import NV, Plant

REL = 1e-8


@pytest.fixture(scope="module")
def fns(plant: Plant) -> dict:
    return CasadiModel(plant.model).functions()


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


def _random_state(plant: Plant, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions inside the joint ranges (so no limit constraint is active), any velocity/acceleration."""
    m = plant.model
    lo = np.where(m.jnt_limited, m.jnt_range[:, 0], -np.pi)
    hi = np.where(m.jnt_limited, m.jnt_range[:, 1], np.pi)
    return rng.uniform(lo, hi), rng.uniform(-3, 3, NV), rng.uniform(-20, 20, NV)


def test_quaternion_matches_mujoco(rng) -> None:
    for _ in range(5):
        qt = rng.normal(size=4)
        qt /= np.linalg.norm(qt)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, qt)
        assert np.allclose(quat_to_mat(qt), R.reshape(3, 3), atol=1e-15)


def test_mass_matrix_bias_gravity_against_mujoco(plant: Plant, fns: dict, rng) -> None:
    for _ in range(20):
        q, qd, _ = _random_state(plant, rng)
        assert _rel(np.array(fns["M"](q)), plant.mass_matrix_at(q)) < REL
        assert _rel(np.array(fns["bias"](q, qd)).ravel(), plant.bias(q, qd)) < REL
        assert _rel(np.array(fns["gravity"](q)).ravel(), plant.gravity(q)) < REL
        M = plant.mass_matrix_at(q)
        assert _rel(np.array(fns["momentum"](q, qd)).ravel(), M @ qd) < REL


def test_inverse_dynamics_against_mujoco(plant: Plant, fns: dict, rng) -> None:
    m = plant.model
    for _ in range(20):
        q, qd, qdd = _random_state(plant, rng)
        d = plant.set_state(q, qd)
        d.qacc[:] = qdd
        mujoco.mj_inverse(m, d)
        assert _rel(np.array(fns["id"](q, qd, qdd)).ravel(), d.qfrc_inverse) < REL
        # and the forward direction: the torque the model asks for gives back qdd in MuJoCo
        tau = np.array(fns["id"](q, qd, qdd)).ravel()
        d = plant.set_state(q, qd)
        d.qfrc_applied[:] = tau
        mujoco.mj_forward(m, d)
        assert _rel(d.qacc.copy(), qdd) < 1e-7


def test_actuator_moment_and_energy_against_mujoco(plant: Plant, fns: dict, rng) -> None:
    for _ in range(10):
        q, _, _ = _random_state(plant, rng)
        d = plant.set_state(q, np.zeros(NV))
        assert _rel(np.array(fns["moment"](q)), plant.actuator_moment(d)) < REL
        assert abs(float(fns["V"](q)) - plant.potential_energy(q)) < REL * abs(plant.potential_energy(q))


def test_unsupported_joints_are_refused() -> None:
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body>"
                                       "</worldbody></mujoco>")
    with pytest.raises(ValueError, match="hinge"):
        CasadiModel(m)
