"""The compiled controller's buffer and parameter layout, and its jit options (one home).

The kernels of :mod:`workbench.control.kernels` exchange flat float arrays with the Python
class of :mod:`workbench.control.compiled` and with the closed loop's record kernel
(:mod:`workbench.sim.closed_loop`); the offsets into those arrays are defined here only.
Background: ``docs/compiled_controller.md``.
"""

from __future__ import annotations

from workbench.numba_compat import no_refcount_options
from workbench.plant.model import NV

# The kernels allocate nothing: they work on views of their arguments.  Without numba's reference
# counting (a private option: :func:`workbench.numba_compat.no_refcount_options`) those views cost nothing;
# with it every view is an atomic increment and decrement, a large share of a step.
NO_NRT = no_refcount_options()
#: keyword options of every kernel's ``@njit`` (compiled once, cached on disk)
JIT = {"cache": True, "nogil": True, "error_model": "numpy", **NO_NRT}

# ---- the parameter vector (floats), rebuilt when a controller setting changes
P_K1, P_C1, P_K2, P_C2, P_YREF = 0, 1, 2, 3, 4  # PD gains (w1^2, 2 zeta w1, w2^2, 2 zeta w2); y_e reference
P_RREF = 5  # 9 entries, R_ref row-major
P_Q1REF, P_PASSIVE, P_PROJ, P_COMP = 14, 15, 16, 17  # q1 reference; mode, projection, compensation flags
P_GRAV = 18  # 3 entries
P_LIMIT = 21  # cond_limit
P_ARM = 22  # nv entries (dof_armature)
P_LEN = P_ARM + NV

# ---- the output buffer (floats): the parts of ControlOutput (eq. 9) and the actuator controls
O_TAU, O_G, O_TAUU, O_JF, O_UP, O_E1, O_V, O_F, O_CTRL = 0, 10, 20, 30, 40, 43, 48, 58, 68
O_LEN = 78

# ---- workspace slots: W2 (n x n matrices), W6 (spatial arrays, one row per body/dof), WV (vectors)
(S_M, S_L, S_JB, S_JBIT, S_LAM, S_GJ, S_JBI, S_J1D, S_AJ, S_WL, S_S, S_LS, S_LAM1, S_LAM2,
 S_G, S_LG) = range(16)
N_W2 = 16
N_W6 = 15
N_WV = 24

# ---- the model topology (int64): [nbody, nv, ee_site, ee_body, ee_root, parent(nb), dofadr(nb),
#      dofnum(nb), dof_bodyid(nv), dof_parentid(nv), ee_chain(nv)]
TOPO_HEAD = 5

__all__ = ["NO_NRT", "JIT", "P_K1", "P_C1", "P_K2", "P_C2", "P_YREF", "P_RREF", "P_Q1REF", "P_PASSIVE", "P_PROJ",
           "P_COMP", "P_GRAV", "P_LIMIT", "P_ARM", "P_LEN", "O_TAU", "O_G", "O_TAUU", "O_JF", "O_UP", "O_E1", "O_V",
           "O_F", "O_CTRL", "O_LEN", "S_M", "S_L", "S_JB", "S_JBIT", "S_LAM", "S_GJ", "S_JBI", "S_J1D", "S_AJ",
           "S_WL", "S_S", "S_LS", "S_LAM1", "S_LAM2", "S_G", "S_LG", "N_W2", "N_W6", "N_WV", "TOPO_HEAD"]
