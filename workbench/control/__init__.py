"""The hierarchical whole-body controller (paper eqs. 5-10): types, the clear oracle, the factory.

The compiled implementation lives in :mod:`workbench.control.compiled` (numba; imported on use).
"""

from workbench.control.clear import HierarchicalController
from workbench.control.factory import make_controller
from workbench.control.types import (
    MODES,
    ControlOutput,
    Decomposition,
    Gains,
    Mode,
    SingularJacobian,
    TaskReference,
)

__all__ = ["HierarchicalController", "make_controller", "MODES", "ControlOutput", "Decomposition", "Gains", "Mode",
           "SingularJacobian", "TaskReference"]
