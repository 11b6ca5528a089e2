"""The closed loop: the one stepper of everything that steps (the episode runner, the Gymnasium env).

Each control step (:meth:`ClosedLoop.advance`): stop if the state diverged; the reference
sample (held, or resampled every ``hold`` steps; a resampler may end the episode by raising
:class:`EpisodeStop`); the shaping
(:func:`~workbench.references.shaping.make_shaper`: bounds, rate, acceleration); ``mj_step1`` ->
controller -> ``mj_step2`` (stop if the hierarchy is singular); then one compiled call does
the step's bookkeeping: the record row (:data:`workbench.sim.trace.RECORD`), the peak
``|q2|``, the task-1 maxima, the divergence check of the new state and MuJoCo's warning
counters (``MjData.warning``: a bad ``qacc``, say, on which MuJoCo resets the state and goes
on; that reset state is finite and slow, so only the counter tells).

Speed (``benchmarks/step.py``): with the default shaper (:class:`ReferenceShaper`) its
arithmetic runs compiled, writing the command into arrays the loop owns (the shaper's state
moves in at the start of :meth:`ClosedLoop.advance` and back at its end); with the compiled
controller (:class:`FastHierarchicalController`) the loop calls its kernel directly
(:meth:`~FastHierarchicalController.kernel_call`: the same call :meth:`compute_ctrl` makes,
into a buffer the loop owns, without an output object a step).  Both give what the plain
Python path gives, bit for bit (``tests/sim/test_closed_loop.py``); any other shaper or controller takes
that plain path.

A perturbed plant (``effects``: :class:`~workbench.plant.perturbation.PlantEffects`, built by
the episode runner from the scenario) takes the plain path too, one step of it being
:meth:`ClosedLoop._perturbed_step`: the controller's command goes into a buffer of the effects,
which write what is applied (delayed, noisy) into ``ctrl`` and the push into ``xfrc_applied``,
and measure the next state (the sensor noise the controller and the reference see).  The
nominal path is untouched (no effects: no per-step cost).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numba import njit

from workbench.control.kernels.spatial import rotvec
from workbench.control.layout import JIT, O_E1, O_LEN, O_TAU, O_UP
from workbench.control.types import SingularJacobian, TaskReference
from workbench.errors import WorkbenchError
from workbench.plant.model import NV, Q1, Q2, Q5, Q7, Plant
from workbench.plant.perturbation import PlantEffects
from workbench.references.protocol import ElbowSample
from workbench.references.shaping import (
    SAMPLE_LEN,
    SHAPER_LEN,
    FastReferenceLimiter,
    ReferenceShaper,
    compiled_shaper_step,
    make_shaper,
    pack_sample,
)
from workbench.scenario import Scenario
from workbench.sim.trace import RECORD, RECORD_WIDTH

#: |qdot| beyond which the episode is declared diverged [rad/s]
DIVERGENCE_SPEED = 100.0
#: what the bookkeeping kernel returns: the new state is fine, diverged, or MuJoCo warned during the step
_FINE, _DIVERGED, _WARNED = 0, 1, 2
#: MuJoCo's warnings, as ``MjData.warning`` indexes them, in words
_WARNINGS = {
    "mjWARN_INERTIA": "an inertia matrix too close to singular",
    "mjWARN_CONTACTFULL": "too many contacts",
    "mjWARN_CNSTRFULL": "too many constraints",
    "mjWARN_BADQPOS": "nan, inf or a huge value in qpos",
    "mjWARN_BADQVEL": "nan, inf or a huge value in qvel",
    "mjWARN_BADQACC": "nan, inf or a huge value in qacc",
    "mjWARN_BADCTRL": "nan, inf or a huge value in ctrl",
}


class EpisodeStop(WorkbenchError):
    """Raised by :meth:`ClosedLoop.advance`'s ``resample`` to end the episode with ``status`` and ``reason``.

    The step it was raised at is not taken: the episode ends at the state it started from.
    """

    def __init__(self, status: str, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


@njit(**JIT)
def _diverged(qpos: np.ndarray, qvel: np.ndarray, limit: float) -> bool:
    """Non-finite state or ``max |qdot| > limit`` (:meth:`ClosedLoop.diverged`)."""
    for x in qpos:
        if not math.isfinite(x):
            return True
    fast = False
    for x in qvel:
        if not math.isfinite(x):
            return True
        if abs(x) > limit:
            fast = True
    return fast


# Every index the bookkeeping kernel uses comes in its int argument ``lay`` (built by _layout from
# the trace's RECORD and the controller's buffer layout), so its disk cache never holds a stale layout.
(_L_Q, _L_QDOT, _L_TAU, _L_TAUA, _L_E1, _L_R, _L_RAW, _L_REF, _L_UP, _L_UPA, _L_ENERGY, _L_COND,
 _L_O_TAU, _L_O_E1, _L_O_UP, _L_Q2, _L_EE, _L_LEN) = range(18)
# The float argument ``bk``: the bookkeeping's state, then its constants.
_B_PEAK = 0  # max |q2| over the states a step was started from
_B_NEXT = 1  # |q2| of the current state (enters the peak when the next step starts from it)
_B_E1 = 2  # 3 entries: max |y_e|, |rotvec|, |q1 error| since the last advance began
_B_VEQ = 5  # potential energy of the hanging equilibrium (the record's energy is relative to it)
_B_LIMIT = 6  # DIVERGENCE_SPEED
_B_TWO = 7  # 2.0, the exponent of the task-1 orientation norm's squares (see _record)
_B_LEN = 8


def _layout(ee_site: int) -> np.ndarray:
    lay = np.zeros(_L_LEN, dtype=np.int64)
    for i, name in ((_L_Q, "q"), (_L_QDOT, "qdot"), (_L_TAU, "tau"), (_L_TAUA, "tau_applied"), (_L_E1, "e1"),
                    (_L_R, "R"), (_L_RAW, "ref_raw"), (_L_REF, "ref"), (_L_UP, "u_p"), (_L_UPA, "u_p_applied"),
                    (_L_ENERGY, "energy"), (_L_COND, "cond")):
        col = RECORD[name]
        lay[i] = col.start if isinstance(col, slice) else col
    lay[_L_O_TAU], lay[_L_O_E1], lay[_L_O_UP] = O_TAU, O_E1, O_UP
    lay[_L_Q2], lay[_L_EE] = Q2, ee_site
    return lay


@njit(**JIT)
def _record(rec: np.ndarray, k: int, lay: np.ndarray, bk: np.ndarray, buf: np.ndarray, cond: float,
            ref_raw: np.ndarray, ref_cmd: np.ndarray, site_xmat: np.ndarray, energy: np.ndarray,
            qfrc_actuator: np.ndarray, actuator_force: np.ndarray, qpos: np.ndarray, qvel: np.ndarray,
            warnings: np.ndarray, warnings0: np.ndarray) -> int:
    """The bookkeeping of step ``k`` after ``mj_step2``; returns ``_FINE``, ``_DIVERGED`` or ``_WARNED``.

    ``_WARNED``: one of MuJoCo's warning counters ``warnings`` went past its count ``warnings0``
    at the episode's start during this step (MuJoCo may then have reset the state).

    Writes row ``k`` of ``rec`` and the new state into row ``k + 1`` (where ``rec`` has them; an
    empty ``rec`` records nothing), and updates the peak ``|q2|`` and the task-1 maxima in ``bk``.
    ``buf`` holds the control output in the compiled controller's buffer layout.  ``site_xmat``,
    ``energy``, ``qfrc_actuator`` and ``actuator_force`` still belong to the pre-step state
    (``mj_step2`` does not recompute them).
    """
    if bk[_B_NEXT] > bk[_B_PEAK]:
        bk[_B_PEAK] = bk[_B_NEXT]
    e = lay[_L_O_E1]
    a = abs(buf[e])
    # buf[e + i] ** two with two = 2.0 known only at run time: libm's pow, the arithmetic the
    # environment's NumPy scalars used (a literal 2 compiles to x * x, which differs in the last bit now and then)
    two = bk[_B_TWO]
    b = math.sqrt(buf[e + 1] ** two + buf[e + 2] ** two + buf[e + 3] ** two)
    c = abs(buf[e + 4])
    if a > bk[_B_E1]:
        bk[_B_E1] = a
    if b > bk[_B_E1 + 1]:
        bk[_B_E1 + 1] = b
    if c > bk[_B_E1 + 2]:
        bk[_B_E1 + 2] = c
    bk[_B_NEXT] = abs(qpos[lay[_L_Q2]])
    if k < rec.shape[0]:
        r = rec[k]
        o, t, ta = lay[_L_O_TAU], lay[_L_TAU], lay[_L_TAUA]
        for i in range(NV):
            r[t + i] = buf[o + i]
            r[ta + i] = qfrc_actuator[i]
        o = lay[_L_E1]
        for i in range(5):
            r[o + i] = buf[e + i]
        o, ee = lay[_L_R], lay[_L_EE]
        for i in range(9):
            r[o + i] = site_xmat[ee, i]
        o = lay[_L_RAW]
        r[o], r[o + 1] = ref_raw[0], ref_raw[1]
        o = lay[_L_REF]
        r[o], r[o + 1] = ref_cmd[1], ref_cmd[3]
        o, u, ua = lay[_L_O_UP], lay[_L_UP], lay[_L_UPA]
        for i in range(3):
            r[u + i] = buf[o + i]
            r[ua + i] = actuator_force[i]
        r[lay[_L_ENERGY]] = energy[0] + energy[1] - bk[_B_VEQ]
        r[lay[_L_COND]] = cond
        if k + 1 < rec.shape[0]:
            nxt = rec[k + 1]
            o, od = lay[_L_Q], lay[_L_QDOT]
            for i in range(NV):
                nxt[o + i] = qpos[i]
                nxt[od + i] = qvel[i]
    for i in range(warnings.shape[0]):
        if warnings[i] != warnings0[i]:
            return _WARNED
    return _DIVERGED if _diverged(qpos, qvel, bk[_B_LIMIT]) else _FINE


_NO_RECORD = np.zeros((0, RECORD_WIDTH))


@njit(**JIT)
def _task1_error(site_xpos: np.ndarray, site_xmat: np.ndarray, qpos: np.ndarray, ee: int, ref: np.ndarray,
                 E: np.ndarray, w: np.ndarray, out: np.ndarray, o: int) -> None:
    """The task-1 error of the state in ``site_xpos``/``site_xmat``/``qpos`` into ``out[o:o + 5]``.

    ``ref``: ``y_ref``, ``R_ref`` (9, row-major), ``q1_ref``; ``E`` (3 x 3) and ``w`` (3) workspace.
    As :meth:`~workbench.plant.tasks.Task1.error`: ``[y_e - y_ref, rotvec(R R_ref^T), q1 - q1_ref]``.
    """
    for i in range(3):
        for j in range(3):
            s = 0.0
            for c in range(3):
                s += site_xmat[ee, 3 * i + c] * ref[1 + 3 * j + c]
            E[i, j] = s
    out[o] = site_xpos[ee, 1] - ref[0]
    rotvec(E, w)
    out[o + 1], out[o + 2], out[o + 3] = w[0], w[1], w[2]
    out[o + 4] = qpos[Q1] - ref[10]


class _Stepped:
    """A perturbed step's output as :meth:`ClosedLoop.advance` reads it: the buffer it records, ``cond``."""

    __slots__ = ("buf", "cond", "out")

    def __init__(self, buf: np.ndarray, cond: float, out: Any) -> None:
        self.buf, self.cond, self.out = buf, cond, out

    def as_buffer(self) -> np.ndarray:
        return self.buf


class ClosedLoop:
    """One plant and controller stepped at 1 kHz: ``mj_step1`` -> controller -> ``mj_step2``.

    :meth:`reset` starts an episode (state, controller, limiter, bookkeeping); :meth:`advance`
    runs control steps with the divergence and singularity checks, the reference shaping and
    the per-step bookkeeping; :meth:`step` is the bare step (one command, no checks).  After a
    step, ``data``'s kinematics (``site_xmat``, ``energy``) still belong to the state at which
    the control was computed (``mj_step2`` integrates without recomputing them).

    ``scenario`` gives the limiter's bounds and rate (default :class:`Scenario`); ``v_eq`` the
    potential energy the record's ``energy`` is measured from.  ``effects``: a perturbed plant's
    measurement, actuation and push (:class:`~workbench.plant.perturbation.PlantEffects`; the
    scenario's perturbation of the *model* is in ``plant``, the simulated one, and the controller
    computes on its own model); ``true_e1``: record the task-1 error of the simulated state (from
    ``plant``'s kinematics) instead of the controller's, which differs where the controller sees
    another model or a noisy state.
    """

    def __init__(self, plant: Plant, controller: Any, scenario: Scenario | None = None, v_eq: float = 0.0,
                 effects: PlantEffects | None = None, true_e1: bool = False) -> None:
        self.plant = plant
        self.controller = controller
        self.scenario = scenario or Scenario()
        self.effects = effects
        self.true_e1 = bool(true_e1)
        self._computed = np.zeros(int(plant.model.nu))  # a perturbed step's command before the effects
        self._e1_ref = np.zeros(11)  # y_ref, R_ref, q1_ref of the recorded true task-1 error
        self._pbuf = np.empty(O_LEN)  # a perturbed step's recorded buffer
        self._e1_work = (np.empty((3, 3)), np.empty(3))
        self.model, self.data = plant.model, plant.data
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl  # fixed buffers
        self._warnings = self.data.warning.number  # a view of MuJoCo's warning counters
        self._warnings0 = self._warnings.copy()  # their counts at the episode's start
        self._lay = _layout(plant.ee_site)
        self._bk = np.zeros(_B_LEN)
        self._bk[_B_VEQ], self._bk[_B_LIMIT], self._bk[_B_TWO] = v_eq, DIVERGENCE_SPEED, 2.0
        self.limiter: ReferenceShaper | FastReferenceLimiter | None = None  # made by reset
        self.k = 0
        self.status, self.reason = "ok", ""
        # the compiled paths' buffers: the shaper's state, the packed sample, the command (rows q, qd,
        # qdd of a TaskReference whose arrays are views of them) and the controller's output
        self._shaper_buf = np.zeros(SHAPER_LEN)
        self._sample_buf = np.zeros(SAMPLE_LEN)
        self._cmd_rows = np.zeros((3, 4))
        self._cmd = TaskReference(self._cmd_rows[0], self._cmd_rows[1], self._cmd_rows[2])
        self._out = np.empty(O_LEN)

    @property
    def perturbed(self) -> bool:
        """Whether a step is :meth:`_perturbed_step` (effects, or the true task-1 error recorded)."""
        return self.effects is not None or self.true_e1

    @property
    def controller(self) -> Any:
        return self._controller

    @controller.setter
    def controller(self, controller: Any) -> None:
        self._controller = controller
        self._compute_ctrl = controller.compute_ctrl  # the one-call path of the Controller protocol

    def reset(self, q: np.ndarray, qdot: np.ndarray | None = None) -> None:
        """Start an episode at ``(q, qdot)`` (default at rest): step 0, status ``ok``, a fresh limiter."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qdot is None else qdot
        mujoco.mj_forward(m, d)
        self._warnings0[:] = self._warnings  # a warning from here on ends the episode
        self.controller.reset()  # e.g. a warm-started iteration in the fast implementation
        if self.effects is not None:
            self.effects.reset(d.qpos, d.qvel)
        self.limiter = make_shaper(self.scenario, self.plant.dt, d.qpos[[Q5, Q7]])
        self.k = 0
        self.status, self.reason = "ok", ""
        bk = self._bk
        bk[_B_PEAK] = bk[_B_NEXT] = abs(float(d.qpos[Q2]))
        bk[_B_E1:_B_E1 + 3] = 0.0

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def peak_q2(self) -> float:
        """Max ``|q2|`` over the states a step was started from since :meth:`reset` (the initial one included)."""
        return float(self._bk[_B_PEAK])

    @property
    def e1_max(self) -> np.ndarray:
        """Task-1 error maxima over the steps of the last :meth:`advance`.

        ``|y_e|`` [m], ``|rotvec(R R_ref^T)|`` [rad], ``|q1 - q1_ref|`` [rad].
        """
        return self._bk[_B_E1:_B_E1 + 3].copy()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current ``(q, qdot)``."""
        return self._qpos.copy(), self._qvel.copy()

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current ``(q, qdot)`` as measured: with sensor noise (``effects``), what the
        controller and the reference see at the next step; else :meth:`state`."""
        sensor = self.effects.sensor if self.effects is not None else None
        return self.state() if sensor is None else (sensor.q.copy(), sensor.qdot.copy())

    def diverged(self) -> bool:
        """Non-finite state or ``|qdot|`` beyond :data:`DIVERGENCE_SPEED`."""
        return bool(_diverged(self._qpos, self._qvel, DIVERGENCE_SPEED))

    def step(self, cmd: TaskReference) -> Any:
        """Advance one control period; raises :class:`SingularJacobian` near singularity.

        The bare nominal step: a perturbed loop's ``effects`` act in :meth:`advance` only.
        """
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        out = self._compute_ctrl(d, cmd, self._ctrl)
        mujoco.mj_step2(m, d)
        return out

    def _perturbed_step(self, cmd: TaskReference) -> _Stepped:
        """:meth:`step` on a perturbed plant: the effects between the controller and the actuators.

        The controller's command goes into ``_computed``; the effects write the applied controls
        and the push; after ``mj_step2`` they measure the state reached.  The buffer recorded is
        the controller's, with the true task-1 error where ``true_e1``.
        """
        m, d, fx = self.model, self.data, self.effects
        mujoco.mj_step1(m, d)
        computed = self._computed if fx is not None else self._ctrl
        out = self._compute_ctrl(d, cmd, computed)
        buf = out.as_buffer()
        if self.true_e1:
            pbuf = self._pbuf
            pbuf[:] = buf
            _task1_error(d.site_xpos, d.site_xmat, d.qpos, self.plant.ee_site, self._e1_ref, *self._e1_work,
                         pbuf, O_E1)
            buf = pbuf
        if fx is not None:
            fx.actuate(computed, self._ctrl, d.xfrc_applied)
        mujoco.mj_step2(m, d)
        if fx is not None:
            fx.finish(self._qpos, self._qvel)
        return _Stepped(buf, float(out.cond), out)

    def _compiled_shaper(self) -> Any:
        """The compiled shaper's step with the limiter's state moved into its buffer, or ``None``."""
        if type(self.limiter) is not ReferenceShaper:
            return None
        self.limiter.export_state(self._shaper_buf)
        return compiled_shaper_step()

    def advance(self, steps: int, sample: ElbowSample | None = None, *,
                resample: Callable[[int], ElbowSample] | None = None, hold: int = 1,
                record: np.ndarray | None = None, progress: Callable[[int], None] | None = None) -> int:
        """Run up to ``steps`` control steps; returns how many were taken (fewer once the episode stops).

        The reference: ``sample`` held throughout, or ``resample(k)`` at every step ``k`` (counted
        from :meth:`reset`) that is a multiple of ``hold`` (zero-order hold).  ``record``: the
        episode's record (rows indexed by ``k``, :data:`~workbench.sim.trace.RECORD`'s columns,
        row ``k`` holding the state at step ``k`` before it is taken).  ``progress(k)`` is called every
        1000 steps.  A diverged state (checked before every step and of the state reached), a
        warning of MuJoCo's during a step (``diverged``, the warning named: the state it left is
        not kept), a singular hierarchy, or an :class:`EpisodeStop` raised by ``resample``
        (its status) ends the episode: ``status`` and ``reason`` say which and when.
        """
        if self.limiter is None:
            raise RuntimeError("call reset() before advance()")
        if self.status != "ok":
            return 0
        m, d = self.model, self.data
        rec = _NO_RECORD if record is None else record
        lay, bk = self._lay, self._bk
        bk[_B_E1:_B_E1 + 3] = 0.0
        limit_step, step, record_step = self.limiter.step, self.step, _record
        qpos, qvel = self._qpos, self._qvel
        qfrc_actuator, actuator_force, site_xmat, energy = d.qfrc_actuator, d.actuator_force, d.site_xmat, d.energy
        warnings, warnings0 = self._warnings, self._warnings0
        shape = self._compiled_shaper()  # None: the limiter's own step
        shaper_buf, smp, cmd_rows = self._shaper_buf, self._sample_buf, self._cmd_rows
        packed: Any = None  # the sample now in smp
        cmd = self._cmd
        ctrl = self._controller
        # the kernel directly where the controller offers one (the compiled ones: Controller protocol's
        # optional kernel_call), and step() not replaced (a subclass's or a test's)
        fast = callable(getattr(ctrl, "kernel_call", None)) and getattr(step, "__func__", None) is ClosedLoop.step
        if self.perturbed:  # the plain path, one step of it the perturbed one
            fast, step = False, self._perturbed_step
            if self.effects is not None:
                self.effects.begin(self.k, qpos, qvel)
            if self.true_e1:
                ref = self.controller.task1.ref
                self._e1_ref[0], self._e1_ref[10] = ref.y_e, ref.q1
                self._e1_ref[1:10] = np.asarray(ref.R, dtype=float).reshape(9)
        if fast:
            kernel, args, cond_limit = ctrl.kernel_call(d, cmd, self._out, self._ctrl)
            settle, out_buf, ctl = ctrl.settle, self._out, self._ctrl
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        # the state may have been set from outside since the last step
        code = _DIVERGED if _diverged(qpos, qvel, DIVERGENCE_SPEED) else _FINE
        bk[_B_NEXT] = abs(float(qpos[Q2]))
        k0 = k = self.k
        try:
            for k in range(k0, k0 + steps):
                if code:
                    break
                try:
                    if resample is not None and k % hold == 0:
                        sample = resample(k)
                    if shape is not None:
                        if sample is not packed:
                            pack_sample(sample, smp)
                            packed = sample
                        shape(shaper_buf, smp, cmd_rows)
                    else:
                        cmd = limit_step(sample)
                    if fast:
                        if shape is None:  # the limiter's own command object
                            kernel, args, cond_limit = ctrl.kernel_call(d, cmd, out_buf, ctl)
                        step1(m, d)
                        status, cond, bound = kernel(*args)
                        if status != 0 or not bound <= cond_limit:
                            cond = settle(status, out_buf, ctl)
                        step2(m, d)
                        buf = out_buf
                    else:
                        out = step(cmd)
                        buf = out.as_buffer()  # the output in the compiled controller's buffer layout
                        cond = float(out.cond)
                except SingularJacobian as exc:
                    bk[_B_PEAK] = max(bk[_B_PEAK], bk[_B_NEXT])  # the step started from the current state
                    self._stop("singular", f"{exc}", k)
                    break
                except EpisodeStop as stop:  # the step was not taken
                    self._stop(stop.status, stop.reason, k)
                    break
                code = record_step(rec, k, lay, bk, buf, cond, sample.q, cmd.q, site_xmat, energy,
                                   qfrc_actuator, actuator_force, qpos, qvel, warnings, warnings0)
                if progress is not None and k % 1000 == 999:
                    progress(k + 1)
            else:
                k = k0 + steps  # all taken
        finally:
            if shape is not None:
                self.limiter.import_state(shaper_buf)
        self.k = k
        if code and self.status == "ok":
            self._stop("diverged", self._warning() if code == _WARNED else
                       f"|qdot| exceeded {DIVERGENCE_SPEED} rad/s", k)
        return k - k0

    def _warning(self) -> str:
        """The MuJoCo warnings raised since the episode's start, in words."""
        parts = []
        for i, name in enumerate(mujoco.mjtWarning.__members__):
            if i < len(self._warnings) and self._warnings[i] != self._warnings0[i]:
                info = int(self.data.warning[i].lastinfo)
                where = f" (dof {info}: q{info + 1})" if name.startswith("mjWARN_BADQ") and 0 <= info < NV else ""
                parts.append(f"{name}: {_WARNINGS.get(name, 'a warning')}{where}")
        return f"MuJoCo warned ({'; '.join(parts)}): the simulation is unstable; the state it left is not kept"

    def _stop(self, status: str, why: str, k: int) -> None:
        self.status, self.reason = status, f"{why} at t = {k * self.plant.dt:.3f} s"
