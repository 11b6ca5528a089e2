"""Small tools the labs' notebooks use, and their checks with them (one home for both).

* :class:`PosedEpisode`: an episode about another home pose of the elbows (lab 1): the hanging
  equilibrium with ``q5, q7`` held at other angles, started a small swing away from it.
* :func:`perturbed_model`: a copy of the MJCF with the platform's mass (and inertia) scaled,
  or a payload added to the end-effector's link (lab 4).
* :class:`NominalModelController` (at home in :mod:`workbench.plant.perturbation`, imported
  here for the labs): the controller computing on its own, nominal model while the simulation
  runs a perturbed one (lab 4's model mismatch).

A scenario's perturbation keys (``payload_mass_kg``, ``mass_scale``, ...) do the same in
memory for any episode (:mod:`workbench.plant.perturbation`).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from workbench.paths import default_model_path
from workbench.plant.perturbation import NominalModelController
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

#: the small-oscillation amplitude of the period runs [rad] (that of ``simulated_period``)
SMALL_AMPLITUDE = 0.01


# --------------------------------------------------------------------------- lab 1: the pose
def posed_equilibrium(plant: Any, task1: Any, q5: float, q7: float) -> np.ndarray:
    """The hanging equilibrium with the elbows held at ``q5, q7`` (``q4 = q6 = 0``), task 1 satisfied.

    As :func:`~workbench.plant.equilibrium.hanging_equilibrium`: the ``q2`` at which gravity
    exerts no torque on the passive swing axis, over the task-consistent configurations.
    """
    from scipy.optimize import brentq

    from workbench.plant.equilibrium import consistent_configuration
    from workbench.plant.model import Q2

    q_arm = np.array([0.0, q5, 0.0, q7])

    def g2(q2: float) -> float:
        return float(plant.gravity(consistent_configuration(plant, task1, q2, q_arm))[Q2])

    q2_eq = brentq(g2, -1.0, 1.0, xtol=1e-14)
    return consistent_configuration(plant, task1, q2_eq, q_arm)


class PosedEpisode(Episode):
    """An :class:`~workbench.sim.runner.Episode` about the pose ``q5, q7`` instead of the home pose.

    ``q_eq`` is that pose's hanging equilibrium (so :func:`~workbench.analysis.linearise.linearise`
    linearises about it); an episode starts at rest ``amplitude`` away from it in ``q2``, the
    elbows at ``q5, q7``, task 1 satisfied.  Run it with ``Hold(q5, q7)``.
    """

    def __init__(self, scenario: Scenario, q5: float, q7: float, amplitude: float = SMALL_AMPLITUDE,
                 plant: Any = None, controller: Any = None) -> None:
        super().__init__(scenario, plant=plant, controller=controller)
        self.q5, self.q7, self.amplitude = float(q5), float(q7), float(amplitude)
        self.q_eq = posed_equilibrium(self.plant, self.controller.task1, self.q5, self.q7)

    def initial_state(self, q2_0: float | None = None) -> np.ndarray:
        from workbench.plant.equilibrium import consistent_configuration
        from workbench.plant.model import Q2

        q2 = float(self.q_eq[Q2]) + self.amplitude if q2_0 is None else q2_0
        return consistent_configuration(self.plant, self.controller.task1, q2,
                                        np.array([0.0, self.q5, 0.0, self.q7]))


# --------------------------------------------------------------------------- lab 4: mismatch
def perturbed_model(path: str | os.PathLike, platform_mass_scale: float = 1.0, payload_kg: float = 0.0,
                    source: str | os.PathLike | None = None) -> Path:
    """Write a copy of the MJCF (default ``models/sam.xml``) to ``path`` with the platform's mass and
    inertia scaled by ``platform_mass_scale`` and ``payload_kg`` added to the last link (a point mass
    at its frame's origin, the end-effector's flange); returns ``path``.

    The copy is the same model otherwise (joints, actuators, keyframe): load it with
    ``Plant.load(path)`` (or point ``WORKBENCH_MODEL`` at it).
    """
    if not platform_mass_scale > 0.0:
        raise ValueError(f"platform_mass_scale = {platform_mass_scale!r}: must be > 0")
    if not payload_kg >= 0.0:
        raise ValueError(f"payload_kg = {payload_kg!r}: must be >= 0")
    src = Path(source or default_model_path())
    tree = ET.parse(src, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    root = tree.getroot()
    platform = root.find(".//body[@name='platform']/inertial")
    if platform is None:
        raise ValueError(f"{src}: no body 'platform' with an <inertial>")
    platform.set("mass", repr(float(platform.get("mass", "0")) * platform_mass_scale))
    for key in ("diaginertia", "fullinertia"):
        if platform.get(key):
            platform.set(key, " ".join(repr(float(x) * platform_mass_scale) for x in platform.get(key, "").split()))
    if payload_kg > 0.0:
        last = root.find(".//body[@name='bracelet_link']")
        if last is None:
            raise ValueError(f"{src}: no body 'bracelet_link' for the payload")
        ET.SubElement(last, "body", name="payload").append(
            ET.Element("inertial", pos="0 0 0", mass=repr(float(payload_kg)), diaginertia="1e-6 1e-6 1e-6"))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tree.write(out, encoding="unicode")
    return out


def mismatch_episode(model_path: str | os.PathLike, scenario: Scenario | None = None) -> Any:
    """An episode simulating the MJCF at ``model_path`` under a controller that keeps the nominal model.

    The references see only ``(t, q, qdot)``: those that plan (``trajopt``'s cache, keyed by
    the shipped MJCF) or model (``energy``'s lever) keep the nominal model too.
    """
    from workbench.control.factory import make_controller
    from workbench.plant.model import Plant, PlatformLimits

    scenario = scenario or Scenario()
    limits = PlatformLimits(scenario.platform_force_N, scenario.platform_torque_Nm)
    simulated = Plant.load(model_path, platform_limits=limits)
    nominal = Plant.load(platform_limits=limits)
    controller = NominalModelController(make_controller(nominal, mode=scenario.mode))
    return Episode(scenario, plant=simulated, controller=controller)
