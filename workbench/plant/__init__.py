"""The plant: the MJCF model and its dynamics quantities, the tasks, consistent initial states.

The names below are loaded on first use (PEP 562), so that ``import workbench.plant.X`` of one
light module -- the CLI's parser reads a default from :mod:`workbench.plant.documented` --
does not import scipy with :mod:`workbench.plant.equilibrium`.
"""

from __future__ import annotations

import importlib
from typing import Any

_FROM = {
    "workbench.plant.equilibrium": ("SwingEnergy", "consistent_configuration", "hanging_equilibrium"),
    "workbench.plant.model": ("ARM", "JOINT_NAMES", "KINOVA_SPEED_LIMIT", "KINOVA_TORQUE_LIMIT", "NV", "PLATFORM",
                              "Q1", "Q2", "Q3", "Q4", "Q5", "Q6", "Q7", "Q8", "Q9", "Q10", "Plant", "PlatformLimits",
                              "default_model_path"),
    "workbench.plant.tasks": ("M1", "M2", "TASK2_JOINTS", "Task1", "Task1Reference", "Task2", "euler_xyz", "rotvec"),
}
_MODULE_OF = {name: module for module, names in _FROM.items() for name in names}

__all__ = ["ARM", "JOINT_NAMES", "KINOVA_SPEED_LIMIT", "KINOVA_TORQUE_LIMIT", "NV", "PLATFORM", "Q1", "Q2", "Q3",
           "Q4", "Q5", "Q6", "Q7", "Q8", "Q9", "Q10", "Plant", "PlatformLimits", "default_model_path", "M1", "M2",
           "TASK2_JOINTS", "Task1", "Task1Reference", "Task2", "euler_xyz", "rotvec", "SwingEnergy",
           "consistent_configuration", "hanging_equilibrium"]


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
