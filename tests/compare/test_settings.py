"""The settings a comparison captures (:mod:`workbench.compare.settings`): the model file loaded and the rest
wrench."""

from __future__ import annotations

import numpy as np

from workbench.scenario import Scenario


def test_settings_name_the_model_file_actually_loaded(tmp_path, monkeypatch) -> None:
    import shutil

    from workbench.compare.settings import capture_settings
    from workbench.paths import MODELS_DIR

    assert capture_settings(Scenario()).model_path == "models/sam.xml"
    copy = tmp_path / "my_plant.xml"
    shutil.copy(MODELS_DIR / "sam.xml", copy)
    monkeypatch.setenv("WORKBENCH_MODEL", str(copy))
    s = capture_settings(Scenario(platform_force_N=15.0))
    assert s.model_path == str(copy) and s.error is None
    assert s.platform_force_N == 15.0 and s.gains is not None and s.cond_limit and len(s.torque_limit) == 7


def test_the_captured_rest_wrench_is_the_static_balance_of_the_home_pose() -> None:
    """J_u^T u_rest = (g1, 0, g3) at home (paper eq. 1); the shipped plant hangs level, a heavier
    arm moved off the swing plane would not."""

    from workbench.compare.settings import capture_settings
    from workbench.plant.model import Plant
    from workbench.scenario import Scenario

    rest = capture_settings(Scenario()).rest_wrench
    plant = Plant.load()
    d = plant.set_state(plant.home_q, np.zeros(10))
    g = plant.gravity(plant.home_q)
    tau = plant.J_u(d).T @ np.array(rest)
    assert np.allclose(tau, [g[0], 0.0, g[2]], atol=1e-12)
    assert np.hypot(rest[0], rest[1]) < 1e-3
