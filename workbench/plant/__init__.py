"""The plant: the MJCF model and its dynamics quantities, the tasks, consistent initial states,
perturbations of the simulated plant.

The names below are loaded on first use (PEP 562), so that ``import workbench.plant.X`` of one
light module -- the CLI's parser reads a default from :mod:`workbench.plant.documented` --
does not import scipy with :mod:`workbench.plant.equilibrium`.
"""

from __future__ import annotations

from workbench.lazy import lazy_exports

_FROM = {
    "workbench.plant.equilibrium": ("SwingEnergy", "consistent_configuration", "hanging_equilibrium"),
    "workbench.plant.model": ("ARM", "JOINT_NAMES", "KINOVA_SPEED_LIMIT", "KINOVA_TORQUE_LIMIT", "NV", "PLATFORM",
                              "Q1", "Q2", "Q3", "Q4", "Q5", "Q6", "Q7", "Q8", "Q9", "Q10", "Plant", "PlatformLimits",
                              "default_model_path"),
    "workbench.plant.perturbation": ("NominalModelController", "PERTURBATION_KEYS", "PlantEffects",
                                     "simulated_plant"),
    "workbench.plant.tasks": ("M1", "M2", "TASK2_JOINTS", "Task1", "Task1Reference", "Task2", "euler_xyz", "rotvec"),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, _FROM)
