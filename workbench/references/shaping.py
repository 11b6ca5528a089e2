"""Reference shaping: what the workbench does to every reference's elbow commands, the same way.

:func:`make_shaper` gives the closed loop's shaper for a scenario:

* :class:`ReferenceShaper` (a finite ``accel_limit``, the default 10 rad/s^2): position bounds,
  rate limit and acceleration bound, the shaped command's velocity and acceleration going to the
  controller as feedforward.  A reference whose samples already respect the limits (positions
  in the bounds, consistent feedforward within the rate and acceleration) passes through
  unchanged; any other (a jump, a bang-bang law, a position-only sample) is tracked time-optimally
  within the limits.  The design and why it was preferred to Ruckig: ``docs/shaping.md``.
* :class:`FastReferenceLimiter` (``accel_limit = inf``): bounds and rate only, no acceleration
  bound; :class:`ReferenceLimiter` is its clear numpy version
  (``tests/references/test_shaping.py`` holds the two equal).

Speed: the closed loop runs :class:`ReferenceShaper`'s arithmetic compiled
(:func:`compiled_shaper_step`, one numba call a step writing the command into preallocated
arrays; its state moves in and out with :meth:`ReferenceShaper.export_state` /
:meth:`ReferenceShaper.import_state`); :meth:`ReferenceShaper.step` stays the plain-Python
version, which ``tests/references/test_shaping.py`` holds the compiled one equal to, bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from workbench.control.types import TaskReference
from workbench.references.protocol import ElbowSample
from workbench.scenario import Scenario


class ReferenceLimiter:
    """Clamp to ``[ref_min, ref_max]`` and limit the rate (the workbench's job, not the reference's).

    The commanded position moves towards the request by at most ``rate_limit * dt`` a step.
    Feedforward is passed on only where it is consistent with the limited command: at a
    bound, or while the rate limit is active, the velocity is the limited one and the
    acceleration zero.
    """

    def __init__(self, scenario: Scenario, dt: float, q0: np.ndarray) -> None:
        self.lo, self.hi = scenario.ref_min, scenario.ref_max
        self.rate = scenario.rate_limit
        self.dt = dt
        self.q = np.clip(np.asarray(q0, dtype=float), self.lo, self.hi)
        self.clamped_steps = 0

    def step(self, sample: ElbowSample) -> TaskReference:
        target = np.clip(sample.q, self.lo, self.hi)
        max_step = self.rate * self.dt
        delta = target - self.q
        limited = np.abs(delta) > max_step + 1e-15  # never true for rate_limit = inf
        new_q = self.q + np.clip(delta, -max_step, max_step) if np.any(limited) else target
        if sample.qd is not None:
            qd = np.clip(sample.qd, -self.rate, self.rate)
        else:
            qd = np.zeros(2)
        qdd = sample.qdd.copy() if sample.qdd is not None else np.zeros(2)
        at_bound = (target != sample.q)
        if np.any(limited):
            qd = np.where(limited, np.sign(delta) * self.rate, qd)
        qd = np.where(at_bound & ~limited, 0.0, qd)
        qdd = np.where(limited | at_bound, 0.0, qdd)
        if np.any(limited | at_bound):
            self.clamped_steps += 1
        self.q = new_q
        return TaskReference.elbows(new_q[0], new_q[1], qd[0], qd[1], qdd[0], qdd[1])




class FastReferenceLimiter(ReferenceLimiter):
    """:class:`~workbench.references.shaping.ReferenceLimiter` with the same arithmetic on Python floats.

    ``step`` returns what the parent's returns (``tests/references/test_shaping.py`` holds the two equal on
    random sequences) at a fraction of the cost; while nothing changes it returns the previous
    :class:`TaskReference` itself.  ``q`` reads and writes like the parent's array.
    """

    def __init__(self, scenario: Scenario, dt: float, q0: np.ndarray) -> None:
        self._last: tuple | None = None
        super().__init__(scenario, dt, q0)

    @property
    def q(self) -> np.ndarray:
        return np.array([self._q0, self._q1])

    @q.setter
    def q(self, value: np.ndarray) -> None:
        self._q0, self._q1 = float(value[0]), float(value[1])

    def step(self, sample: ElbowSample) -> TaskReference:
        lo, hi, rate = self.lo, self.hi, self.rate
        max_step = rate * self.dt
        s0, s1 = float(sample.q[0]), float(sample.q[1])
        t0, t1 = min(max(s0, lo), hi), min(max(s1, lo), hi)  # np.clip for finite samples
        d0, d1 = t0 - self._q0, t1 - self._q1
        lim0, lim1 = abs(d0) > max_step + 1e-15, abs(d1) > max_step + 1e-15
        if lim0 or lim1:
            n0 = self._q0 + min(max(d0, -max_step), max_step)
            n1 = self._q1 + min(max(d1, -max_step), max_step)
        else:
            n0, n1 = t0, t1
        if sample.qd is not None:
            qd0 = min(max(float(sample.qd[0]), -rate), rate)
            qd1 = min(max(float(sample.qd[1]), -rate), rate)
        else:
            qd0 = qd1 = 0.0
        if sample.qdd is not None:
            qdd0, qdd1 = float(sample.qdd[0]), float(sample.qdd[1])
        else:
            qdd0 = qdd1 = 0.0
        b0, b1 = t0 != s0, t1 != s1
        if lim0:
            qd0 = math.copysign(rate, d0)
        if lim1:
            qd1 = math.copysign(rate, d1)
        if b0 and not lim0:
            qd0 = 0.0
        if b1 and not lim1:
            qd1 = 0.0
        if lim0 or b0:
            qdd0 = 0.0
        if lim1 or b1:
            qdd1 = 0.0
        if lim0 or lim1 or b0 or b1:
            self.clamped_steps += 1
        self._q0, self._q1 = n0, n1
        key = (n0, n1, qd0, qd1, qdd0, qdd1)
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        cmd = TaskReference.elbows(n0, n1, qd0, qd1, qdd0, qdd1)
        self._last = (key, cmd)
        return cmd



def braking_speed(distance: float, accel: float, dt: float) -> float:
    """The largest speed that still stops within ``distance`` decelerating by ``accel dt`` a step.

    For the integration ``r += v dt + a dt^2 / 2``, ``v += a dt`` of :class:`ReferenceShaper`
    (exact for piecewise-constant acceleration): ``sqrt(2 a d + (a dt / 2)^2) - a dt / 2``.
    """
    if distance <= 0.0:
        return 0.0
    half = 0.5 * accel * dt
    return max(math.sqrt(2.0 * accel * distance + half * half) - half, 0.0)


class ReferenceShaper:
    """Bounds, rate and acceleration for every reference, with feedforward (``docs/shaping.md``).

    Per elbow the shaper holds a state ``(r, v, a)`` integrated exactly for piecewise-constant
    acceleration.  At each step it predicts ``(r, v)`` at this instant and compares it with the
    sample ``(q*, qd*, qdd*)`` (``q*`` clamped to the bounds, ``qd*`` to the rate; zero where the
    reference gives none):

    * on the sample (within 1e-9 rad and 1e-6 rad/s) and ``|qdd*| <= a_max``: the sample passes
      through exactly, ``a = qdd*``;
    * otherwise it moves towards ``q*`` at ``v_des = qd* + sign(e) min(k_p |e|, v_brake(|e|))``
      (``v_brake`` the braking speed at 0.8 ``a_max``: a time-optimal approach with a linear zone
      near the target), ``a = qdd* + k_v (v_des - v)``;

    then ``a`` is bounded so that the next velocity stays within the rate limit and the braking
    speeds towards both position bounds, and by ``a_max``.  The command is ``(r, v, a)``:
    position, velocity and acceleration of one smooth motion.
    """

    KP = 20.0  # [1/s] approach gain of the linear zone near the target
    KV = 100.0  # [1/s] velocity tracking gain (10 steps)
    BRAKE = 0.8  # fraction of a_max the approach plans with (the rest for the velocity loop)

    def __init__(self, scenario: Scenario, dt: float, q0: np.ndarray) -> None:
        self.lo, self.hi = float(scenario.ref_min), float(scenario.ref_max)
        self.rate = float(scenario.rate_limit)
        self.accel = float(scenario.accel_limit)
        self.dt = float(dt)
        self._r = [min(max(float(x), self.lo), self.hi) for x in np.asarray(q0, dtype=float).reshape(2)]
        self._v = [0.0, 0.0]
        self._a = [0.0, 0.0]
        self._started = False
        self._last: tuple | None = None
        # beyond these distances the braking curves cannot bind (they exceed the rate there)
        self._reach = (self.rate * self.rate / (2.0 * self.accel) + self.rate * self.dt) if math.isfinite(self.rate) \
            else math.inf
        self._linear_speed = self.KP * 2.0 * self.BRAKE * self.accel / (self.KP * self.KP)
        self.clamped_steps = 0  # steps at which the command differed from the sample

    @property
    def q(self) -> np.ndarray:
        return np.array(self._r)

    def _axis(self, i: int, q: float, qd: float | None, qdd: float | None) -> tuple[float, float, float, bool]:
        dt, A, R, lo, hi = self.dt, self.accel, self.rate, self.lo, self.hi
        r, v, a = self._r[i], self._v[i], self._a[i]
        if self._started:
            r, v = r + v * dt + 0.5 * a * dt * dt, v + a * dt
            if r > hi:  # a rounding past a bound (the braking curve's discretisation): the bound holds
                r, v = hi, min(v, 0.0)
            elif r < lo:
                r, v = lo, max(v, 0.0)
        qs = lo if q < lo else hi if q > hi else q
        vs = 0.0 if qd is None else (-R if qd < -R else R if qd > R else qd)
        acc_ff = 0.0 if qdd is None else qdd
        if qs != q:  # clamped to a bound: hold it there
            vs, acc_ff = 0.0, 0.0
        e = qs - r
        if -1e-9 <= e <= 1e-9 and -1e-6 <= vs - v <= 1e-6 and -A <= acc_ff <= A:
            r, v, acc = qs, vs, acc_ff  # on a feasible sample: pass it through
            shaped = qs != q
        else:
            ae = e if e > 0.0 else -e
            approach = self.KP * ae
            if approach > self._linear_speed:  # outside the linear zone: the braking curve bounds it
                approach = min(approach, braking_speed(ae, self.BRAKE * A, dt))
            v_des = vs + approach if e > 0.0 else vs - approach
            v_des = -R if v_des < -R else R if v_des > R else v_des
            acc = acc_ff + self.KV * (v_des - v)
            shaped = True
        # the rate and the braking curves towards both bounds (evaluated only within braking reach)
        d_hi, d_lo = hi - r, r - lo
        v_hi = R if d_hi > self._reach else min(R, braking_speed(d_hi, A, dt))
        v_lo = -R if d_lo > self._reach else -min(R, braking_speed(d_lo, A, dt))
        a_hi, a_lo = (v_hi - v) / dt, (v_lo - v) / dt
        acc = a_lo if acc < a_lo else a_hi if acc > a_hi else acc
        acc = -A if acc < -A else A if acc > A else acc
        self._r[i], self._v[i], self._a[i] = r, v, acc
        return r, v, acc, shaped

    def step(self, sample: ElbowSample) -> TaskReference:
        qd, qdd = sample.qd, sample.qdd
        r0, v0, a0, s0 = self._axis(0, float(sample.q[0]), None if qd is None else float(qd[0]),
                                    None if qdd is None else float(qdd[0]))
        r1, v1, a1, s1 = self._axis(1, float(sample.q[1]), None if qd is None else float(qd[1]),
                                    None if qdd is None else float(qdd[1]))
        self._started = True
        if s0 or s1:
            self.clamped_steps += 1
        key = (r0, r1, v0, v1, a0, a1)
        last = self._last
        if last is not None and last[0] == key:  # at rest on a held sample: the same command
            return last[1]
        cmd = TaskReference.elbows(r0, r1, v0, v1, a0, a1)
        self._last = (key, cmd)
        return cmd


    # ---- the compiled path's state (see compiled_shaper_step)
    def export_state(self, buf: np.ndarray) -> None:
        """The parameters and the state into ``buf`` (:data:`SHAPER_LEN` floats) for :func:`compiled_shaper_step`."""
        buf[_S_LO], buf[_S_HI], buf[_S_RATE], buf[_S_ACC], buf[_S_DT] = self.lo, self.hi, self.rate, self.accel, self.dt
        buf[_S_REACH], buf[_S_LIN] = self._reach, self._linear_speed
        buf[_S_KP], buf[_S_KV], buf[_S_BRAKE] = self.KP, self.KV, self.BRAKE
        buf[_S_R], buf[_S_R + 1] = self._r
        buf[_S_V], buf[_S_V + 1] = self._v
        buf[_S_A], buf[_S_A + 1] = self._a
        buf[_S_STARTED] = 1.0 if self._started else 0.0
        buf[_S_CLAMPED] = self.clamped_steps

    def import_state(self, buf: np.ndarray) -> None:
        """Take back the state :func:`compiled_shaper_step` left in ``buf``."""
        self._r = [float(buf[_S_R]), float(buf[_S_R + 1])]
        self._v = [float(buf[_S_V]), float(buf[_S_V + 1])]
        self._a = [float(buf[_S_A]), float(buf[_S_A + 1])]
        self._started = bool(buf[_S_STARTED] != 0.0)
        self.clamped_steps = int(buf[_S_CLAMPED])
        self._last = None  # the identity cache of step(): its command may be out of date


# ---- the compiled shaper: ReferenceShaper's arithmetic, operation for operation
# ``buf``: the parameters, then the state (r, v, a per elbow, started, clamped steps);
# ``smp``: a sample (pack_sample); ``cmd``: rows q, qd, qdd of a TaskReference (q5 at 1, q7 at 3).
# Python's min(a, b) is ``b if b < a else a`` and max(a, b) ``b if b > a else a``: written out so
# that a signed zero or a tie gives what the plain version gives.
(_S_LO, _S_HI, _S_RATE, _S_ACC, _S_DT, _S_REACH, _S_LIN, _S_KP, _S_KV, _S_BRAKE) = range(10)
_S_R, _S_V, _S_A = 10, 12, 14  # two entries each (q5, q7)
_S_STARTED, _S_CLAMPED = 16, 17
#: floats of a compiled shaper's ``buf``
SHAPER_LEN = 18
#: floats of a packed sample: q (2), qd (2), qdd (2), has qd, has qdd
SAMPLE_LEN = 8


def pack_sample(sample: ElbowSample, smp: np.ndarray) -> None:
    """``sample`` into ``smp`` (:data:`SAMPLE_LEN` floats) for :func:`compiled_shaper_step`."""
    q, qd, qdd = sample.q, sample.qd, sample.qdd
    smp[0], smp[1] = float(q[0]), float(q[1])
    if qd is None:
        smp[6] = 0.0
    else:
        smp[2], smp[3], smp[6] = float(qd[0]), float(qd[1]), 1.0
    if qdd is None:
        smp[7] = 0.0
    else:
        smp[4], smp[5], smp[7] = float(qdd[0]), float(qdd[1]), 1.0


def _braking_speed(distance: float, accel: float, dt: float) -> float:
    if distance <= 0.0:
        return 0.0
    half = 0.5 * accel * dt
    x = math.sqrt(2.0 * accel * distance + half * half) - half
    return 0.0 if 0.0 > x else x


def _shape_axis(buf: np.ndarray, i: int, q: float, has_qd: bool, qd: float, has_qdd: bool, qdd: float,
                cmd: np.ndarray, col: int) -> bool:
    dt, A, R, lo, hi = buf[_S_DT], buf[_S_ACC], buf[_S_RATE], buf[_S_LO], buf[_S_HI]
    r, v, a = buf[_S_R + i], buf[_S_V + i], buf[_S_A + i]
    if buf[_S_STARTED] != 0.0:
        r, v = r + v * dt + 0.5 * a * dt * dt, v + a * dt
        if r > hi:
            r, v = hi, (0.0 if 0.0 < v else v)
        elif r < lo:
            r, v = lo, (0.0 if 0.0 > v else v)
    qs = lo if q < lo else hi if q > hi else q
    vs = (-R if qd < -R else R if qd > R else qd) if has_qd else 0.0
    acc_ff = qdd if has_qdd else 0.0
    if qs != q:
        vs, acc_ff = 0.0, 0.0
    e = qs - r
    if -1e-9 <= e <= 1e-9 and -1e-6 <= vs - v <= 1e-6 and -A <= acc_ff <= A:
        r, v, acc = qs, vs, acc_ff
        shaped = qs != q
    else:
        ae = e if e > 0.0 else -e
        approach = buf[_S_KP] * ae
        if approach > buf[_S_LIN]:
            b = _k_braking(ae, buf[_S_BRAKE] * A, dt)
            approach = b if b < approach else approach
        v_des = vs + approach if e > 0.0 else vs - approach
        v_des = -R if v_des < -R else R if v_des > R else v_des
        acc = acc_ff + buf[_S_KV] * (v_des - v)
        shaped = True
    d_hi, d_lo = hi - r, r - lo
    reach = buf[_S_REACH]
    if d_hi > reach:
        v_hi = R
    else:
        b = _k_braking(d_hi, A, dt)
        v_hi = b if b < R else R
    if d_lo > reach:
        v_lo = -R
    else:
        b = _k_braking(d_lo, A, dt)
        v_lo = -(b if b < R else R)
    a_hi, a_lo = (v_hi - v) / dt, (v_lo - v) / dt
    acc = a_lo if acc < a_lo else a_hi if acc > a_hi else acc
    acc = -A if acc < -A else A if acc > A else acc
    buf[_S_R + i], buf[_S_V + i], buf[_S_A + i] = r, v, acc
    cmd[0, col], cmd[1, col], cmd[2, col] = r, v, acc
    return shaped


def _shape_step(buf: np.ndarray, smp: np.ndarray, cmd: np.ndarray) -> None:
    """One :meth:`ReferenceShaper.step` on ``buf``'s state; the command into ``cmd`` (in place)."""
    has_qd, has_qdd = smp[6] != 0.0, smp[7] != 0.0
    s0 = _k_axis(buf, 0, smp[0], has_qd, smp[2], has_qdd, smp[4], cmd, 1)
    s1 = _k_axis(buf, 1, smp[1], has_qd, smp[3], has_qdd, smp[5], cmd, 3)
    buf[_S_STARTED] = 1.0
    if s0 or s1:
        buf[_S_CLAMPED] += 1.0


# the callees the kernels call: these plain functions until compiled_shaper_step compiles them
# (so that importing the references does not import numba)
_k_braking: Any = _braking_speed
_k_axis: Any = _shape_axis
_compiled: dict[str, Any] = {}


def compiled_shaper_step() -> Any:
    """The compiled ``step(buf, smp, cmd)`` of :class:`ReferenceShaper` (compiled on first use, cached on disk)."""
    fn = _compiled.get("step")
    if fn is None:
        from numba import njit

        from workbench.control.layout import JIT

        global _k_braking, _k_axis
        _k_braking = njit(**JIT)(_braking_speed)
        _k_axis = njit(**JIT)(_shape_axis)
        fn = _compiled["step"] = njit(**JIT)(_shape_step)
    return fn


def make_shaper(scenario: Scenario, dt: float, q0: np.ndarray) -> ReferenceShaper | FastReferenceLimiter:
    """The shaping of ``scenario``: :class:`ReferenceShaper`, or the rate limiter where ``accel_limit`` is inf."""
    if math.isinf(scenario.accel_limit):
        return FastReferenceLimiter(scenario, dt, q0)
    return ReferenceShaper(scenario, dt, q0)
