"""The lab tools (:mod:`workbench.labs.tools`): the perturbed model and the nominal controller."""

from __future__ import annotations

import numpy as np
import pytest


def test_perturbed_model_and_nominal_controller(tmp_path) -> None:
    import mujoco

    from workbench.control.factory import make_controller
    from workbench.control.types import TaskReference
    from workbench.labs.tools import NominalModelController, mismatch_episode, perturbed_model
    from workbench.plant.model import Plant
    from workbench.references.builtins import Hold
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    nominal = Plant.load()
    heavy = Plant.load(perturbed_model(tmp_path / "x2.xml", platform_mass_scale=2.0))
    loaded = Plant.load(perturbed_model(tmp_path / "p.xml", payload_kg=0.5))
    assert heavy.total_mass() == pytest.approx(nominal.total_mass() + 4.0)
    assert loaded.total_mass() == pytest.approx(nominal.total_mass() + 0.5)
    # on the perturbed plant's state the wrapper computes with the nominal model, the plain controller the true one
    q = heavy.home_q.copy()
    q[1] = 0.2
    d = heavy.set_state(q, np.zeros(heavy.model.nv), mujoco.MjData(heavy.model))
    ref = TaskReference.elbows(0.0, 0.0)
    g_wrapped = NominalModelController(make_controller(nominal)).compute(d, ref).g
    assert np.allclose(g_wrapped, nominal.gravity(q), atol=1e-9)
    assert not np.allclose(g_wrapped, make_controller(heavy).compute(d, ref).g, atol=1e-3)
    # on the nominal plant it is the plain episode, bit for bit
    sc = Scenario(duration_s=1.0)
    same = mismatch_episode(nominal.path, sc).run(Hold(0.3, 0.3))
    assert np.array_equal(same.q, Episode(sc).run(Hold(0.3, 0.3)).q)
