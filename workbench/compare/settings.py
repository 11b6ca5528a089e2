"""The plant, controller and limits a comparison ran with, captured into :class:`RunSettings`.

The episodes build their plant and controller from the same base scenario and the same
model file, so one capture in the parent describes them all; the report prints it.
"""

from __future__ import annotations

import numpy as np

from workbench.compare.references import shown_path
from workbench.errors import one_line
from workbench.results.compare import GainSettings, RunSettings
from workbench.scenario import Scenario


def capture_settings(base: Scenario) -> RunSettings:
    """Load the plant and build the controller as an episode of ``base`` does; record their settings.

    Never raises: what could not be captured is named in ``error``.
    """
    from workbench.control import make_controller
    from workbench.paths import default_model_path
    from workbench.plant.model import Plant, PlatformLimits

    path = default_model_path()  # what Plant.load() reads when an episode gives no path
    try:
        plant = Plant.load(path, platform_limits=PlatformLimits(base.platform_force_N, base.platform_torque_Nm))
    except Exception as exc:  # every episode failed on the same cause and says so in the table
        return RunSettings(model_path=shown_path(path), error=f"plant: {one_line(exc)}")
    g = plant.gravity(plant.home_q)
    d = plant.set_state(plant.home_q, np.zeros(len(plant.home_q)))
    # tau_p = J_u^T u_p (paper eq. 1) holding g on q1 and q3; q2 is passive (it settles at its equilibrium)
    rest = np.linalg.solve(plant.J_u(d).T, np.array([g[0], 0.0, g[2]]))
    kw = dict(model_path=shown_path(plant.path or path), rest_wrench=tuple(float(v) for v in rest),
              timestep_s=plant.dt, total_mass_kg=plant.total_mass(),
              arm_mass_kg=plant.arm_mass(), platform_force_N=plant.platform_limits.force_N,
              platform_torque_Nm=plant.platform_limits.torque_Nm,
              torque_limit=tuple(float(v) for v in plant.torque_limit),
              speed_limit=tuple(float(v) for v in plant.speed_limit))
    try:
        ctrl = make_controller(plant, mode=base.mode, name=base.controller)
    except Exception as exc:  # the episodes report their own failure; the settings say what was loaded
        return RunSettings(**kw, error=f"controller: {one_line(exc)}")
    g = ctrl.gains
    gain = getattr(getattr(ctrl, "inner", ctrl), "observer_gain", 0.0)
    what = f"{base.controller} ({type(ctrl).__name__}{f', observer K_O {gain:g} rad/s' if gain else ''})"
    return RunSettings(**kw, controller=what, mode=ctrl.mode,
                       gains=GainSettings(float(g.omega1), float(g.omega2), float(g.zeta)),
                       cond_limit=float(ctrl.cond_limit))
