"""The hierarchical whole-body controller (paper eqs. 5-10): types, the clear oracle, the factory.

The compiled implementation lives in :mod:`workbench.control.compiled` (numba; imported on use),
its kernels in :mod:`workbench.control.kernels`, their buffer layout in :mod:`workbench.control.layout`.
"""

from workbench.control.clear import HierarchicalController
from workbench.control.factory import make_controller
from workbench.control.types import (
    MODES,
    Controller,
    ControlOutput,
    Decomposition,
    Gains,
    Mode,
    SingularJacobian,
    TaskReference,
)

__all__ = ["HierarchicalController", "make_controller", "MODES", "ControlOutput", "Controller", "Decomposition",
           "Gains", "Mode", "SingularJacobian", "TaskReference"]
