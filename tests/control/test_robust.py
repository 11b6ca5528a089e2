"""The robust hierarchy (docs/observer.md): the momentum observer's residual, its compensation, the state estimate."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.analysis.validation import observer_check
from workbench.control.factory import make_controller
from workbench.control.robust import ObserverController, StateEstimate, kalman_gain
from workbench.errors import ScenarioError
from workbench.plant.model import Q2, Plant
from workbench.references import make
from workbench.scenario import CONTROLLERS, Scenario
from workbench.sim.runner import Episode


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant.load()


def _swing(plant: Plant, controller: str, seconds: float = 4.0, **perturbation: float):
    sc = Scenario(q2_0=0.3, duration_s=seconds, controller=controller, **perturbation)
    ep = Episode(sc, plant=None if perturbation else plant)
    return ep, ep.run(make("energy"), "energy")


def test_the_residual_is_zero_on_the_nominal_plant(plant: Plant) -> None:
    # the exact discrete model of MuJoCo's semi-implicit Euler step: nothing is missing, so r stays at rounding
    ep, trace = _swing(plant, "observer")
    assert trace.status == "ok"
    assert np.max(np.abs(ep.controller.disturbance)) < 1e-6


def test_a_constant_generalized_force_and_a_payload_are_estimated_within_five_percent() -> None:
    for name in ("observer", "robust"):
        result = observer_check(name)
        assert result["constant_force"]["relative_error"] < 1e-4  # exact up to rounding and the filter's start
        assert result["payload"]["relative_error"] < 0.05
        assert result["ok"]


def test_the_compensation_never_drives_the_swing_axis(plant: Plant) -> None:
    ep, trace = _swing(plant, "observer", seconds=3.0, payload_mass_kg=0.2)
    assert trace.status == "ok"
    assert np.max(np.abs(ep.controller.inner.disturbance)) > 0.1  # a 0.2 kg payload: something is compensated
    assert np.all(trace.tau[:, Q2] == 0.0)  # the commanded torque on q2: exactly none
    assert np.max(np.abs(trace.tau_applied[:, Q2])) < 1e-12  # delivered through J_u^T: rounding only


@pytest.mark.parametrize("name", [c for c in CONTROLLERS if c != "nominal"])
def test_each_variant_swings_as_the_nominal_one_on_the_nominal_plant(plant: Plant, name: str) -> None:
    _, nominal = _swing(plant, "nominal")
    _, variant = _swing(plant, name)
    assert variant.status == nominal.status == "ok"
    assert abs(np.max(np.abs(variant.q[:, Q2])) - np.max(np.abs(nominal.q[:, Q2]))) < 1e-3
    assert np.max(np.abs(variant.e1 - nominal.e1)) < 1e-6


def test_the_observer_holds_task1_under_a_payload_the_model_does_not_know(plant: Plant) -> None:
    def orientation(name: str) -> float:
        _, trace = _swing(plant, name, payload_mass_kg=0.05)
        assert trace.status == "ok"
        return float(np.max(np.linalg.norm(trace.e1[:, 1:4], axis=1)))

    assert orientation("observer") < orientation("nominal") / 3


def test_the_estimate_rejects_sensor_noise_in_the_platform_yaw(plant: Plant) -> None:
    def yaw(name: str) -> float:
        _, trace = _swing(plant, name, sensor_noise_q_rad=5e-4, sensor_noise_qdot_rad_s=5e-3)
        assert trace.status == "ok"
        return float(np.max(np.abs(trace.e1[:, 4])))  # the true error (the simulated state's)

    assert yaw("robust") < yaw("nominal") / 5


def test_the_kalman_gain_is_the_riccati_fixed_point() -> None:
    dt, sq, sv, sa = 1e-3, 5e-4, 5e-3, 2.0
    K = kalman_gain(dt, sq, sv, sa)
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[dt * dt], [dt]])
    Q, R = B @ B.T * sa ** 2, np.diag([sq ** 2, sv ** 2])
    P = np.eye(2) * 1e-6  # iterate the filter's covariance to its steady state
    for _ in range(200000):
        P_post = (np.eye(2) - P @ np.linalg.inv(P + R)) @ P
        P_new = A @ P_post @ A.T + Q
        if np.allclose(P_new, P, rtol=1e-13, atol=0.0):
            break
        P = P_new
    assert np.allclose(K, P @ np.linalg.inv(P + R), rtol=1e-6)
    # the estimate trusts the measurement less than fully and more than not at all
    assert 0.0 < K[0, 0] < 1.0 and 0.0 < K[1, 1] < 1.0


def test_a_controller_is_chosen_by_name_and_a_bad_one_refused(plant: Plant) -> None:
    assert type(make_controller(plant, name="observer")) is ObserverController
    assert isinstance(make_controller(plant, name="robust"), StateEstimate)
    with pytest.raises(ValueError, match="runs no observer"):  # it would compensate, silently, as robust does
        make_controller(plant, name="estimator", arm_observer_gain=1000.0)
    with pytest.raises(ScenarioError, match="allowed values are nominal, observer, estimator, robust"):
        Scenario(controller="obsrver")
    assert "controller" not in Scenario().to_dict()  # a nominal run is recorded as before
    assert Scenario.from_dict(Scenario(controller="robust").to_dict()).controller == "robust"
