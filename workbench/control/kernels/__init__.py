"""The compiled controller's numba kernels, split by job.

* :mod:`~workbench.control.kernels.spatial`: spatial-vector algebra and the rotation vector;
* :mod:`~workbench.control.kernels.newton_euler`: the kinematic tree's passes (velocities,
  CRBA ``M``, Newton-Euler ``g``, ``C x``, ``M_dot x``, the task-1 Jacobians; eqs. 2, 4);
* :mod:`~workbench.control.kernels.linalg`: Cholesky, solves, Gram inverses, LU, ``sigma_max``;
* :mod:`~workbench.control.kernels.hierarchy`: the control kernel, eqs. 5-9 at one state.

The buffer, parameter and workspace layouts are in :mod:`workbench.control.layout`; the Python
class in :mod:`workbench.control.compiled`.  numba caches each kernel on disk per file and does
not notice a change in another file: after editing a kernel that others call, clear
``workbench/control/kernels/__pycache__`` (``docs/compiled_controller.md``).
"""
