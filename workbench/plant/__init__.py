"""The plant: the MJCF model and its dynamics quantities, the tasks, consistent initial states."""

from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import (
    ARM,
    JOINT_NAMES,
    KINOVA_SPEED_LIMIT,
    KINOVA_TORQUE_LIMIT,
    NV,
    PLATFORM,
    Q1,
    Q2,
    Q3,
    Q4,
    Q5,
    Q6,
    Q7,
    Q8,
    Q9,
    Q10,
    Plant,
    PlatformLimits,
    default_model_path,
)
from workbench.plant.tasks import M1, M2, TASK2_JOINTS, Task1, Task1Reference, Task2, euler_xyz, rotvec

__all__ = ["ARM", "JOINT_NAMES", "KINOVA_SPEED_LIMIT", "KINOVA_TORQUE_LIMIT", "NV", "PLATFORM", "Q1", "Q2", "Q3",
           "Q4", "Q5", "Q6", "Q7", "Q8", "Q9", "Q10", "Plant", "PlatformLimits", "default_model_path", "M1", "M2",
           "TASK2_JOINTS", "Task1", "Task1Reference", "Task2", "euler_xyz", "rotvec", "SwingEnergy",
           "consistent_configuration", "hanging_equilibrium"]
