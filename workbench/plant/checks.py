"""What a model must be for the workbench to drive it: checked when the plant loads it.

The controller, the trace and the metrics index joints and actuators by position (``q1..q10``;
the platform wrench ``F_x, F_y, tau_z`` then the arm motors ``m4..m10``), so a model whose
structure differs (a motor deleted, a motor on the wrong joint, a swapped axis) would run and
give wrong numbers without a word.  :func:`check_model` refuses such a model with one line
naming what is wrong (:class:`~workbench.errors.UsageError`, exit code 2).  The *values* of
the physics (masses, lengths, inertias, limits) are compared with the documented ones by
``workbench validate`` (:mod:`workbench.plant.documented`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from workbench.errors import UsageError

#: the joints, in order, and the axis each turns about (its body's frame)
JOINT_AXES: dict[str, tuple[float, float, float]] = {
    "q1": (0.0, 0.0, 1.0), "q2": (0.0, 1.0, 0.0), "q3": (1.0, 0.0, 0.0),
    **{f"q{i}": (0.0, 0.0, 1.0) for i in range(4, 11)}}
#: the platform wrench's site actuators and their gears (plant.md)
PLATFORM_ACTUATORS: dict[str, tuple[float, ...]] = {
    "F_x": (1, 0, 0, 0, 0, 0), "F_y": (0, 1, 0, 0, 0, 0), "tau_z": (0, 0, 0, 0, 0, 1)}
#: the arm's motors and the joint each drives (gear 1)
ARM_MOTORS: dict[str, str] = {f"m{i}": f"q{i}" for i in range(4, 11)}
ACTUATORS = (*PLATFORM_ACTUATORS, *ARM_MOTORS)
PLATFORM_SITE = "platform_site"
EE_SITE = "end_effector"
HOME_KEY = "home"
#: the joints that hold task 1's y and orientation while an initial state is built (0-based: q3, q8,
#: q9, q10; :func:`~workbench.plant.equilibrium.consistent_configuration`); here, below the plant, so
#: that the model's check can use them
FREE_JOINTS = (2, 7, 8, 9)


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, int(i)) or f"#{int(i)}"


def _vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def check_model(m: mujoco.MjModel, source: str, torque_limit: np.ndarray,
                platform_limits: tuple[float, float, float], scratch: mujoco.MjData | None = None) -> None:
    """Refuse (one-line :class:`UsageError`) a model the workbench cannot drive as the SAM plant.

    Joints ``q1..q10`` (hinges, in order, about z, y, x at the suspension point and their
    link's z along the arm); the bodies ``cable`` > ``platform`` > ``base_link``; the sites
    ``platform_site`` (on the platform) and ``end_effector`` (on q10's link); the actuators
    ``F_x, F_y, tau_z`` (site transmission on ``platform_site``, their gears) and ``m4..m10``
    (each on its joint, gear 1), all plain force actuators with a force limit (the arm's at
    ``torque_limit``; the platform's, ``platform_limits`` = |F_x|, |F_y|, |tau_z|, are the
    scenario's and replace the model's) and no control range narrower than it; the ``home`` keyframe,
    finite and not singular for task 1 (:func:`home_singularity`; ``scratch``: an ``MjData`` of ``m``
    it may use, else one is made).
    """

    def bad(what: str) -> None:
        raise UsageError(f"model {source}: {what}")

    joints = list(JOINT_AXES)
    names = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
    if m.njnt != len(joints) or m.nq != len(joints) or m.nv != len(joints):
        missing = [j for j in joints if j not in names]
        bad(f"has {m.njnt} joints ({', '.join(names) or 'none'}; nq = {m.nq}, nv = {m.nv})"
            + (f", missing {', '.join(missing)}" if missing else "")
            + ": the SAM plant needs the 10 hinges q1..q10")
    for i, (want, axis) in enumerate(JOINT_AXES.items()):
        if names[i] != want:
            bad(f"joint {i + 1} is named {names[i]!r}, expected {want!r} (the hinges q1..q10, in this order)")
        if m.jnt_type[i] != mujoco.mjtJoint.mjJNT_HINGE:
            kind = mujoco.mjtJoint(int(m.jnt_type[i])).name.removeprefix("mjJNT_").lower()
            bad(f"joint {want!r} is a {kind} joint, expected a hinge")
        if not np.allclose(m.jnt_axis[i], axis, atol=1e-9):
            bad(f"joint {want!r} turns about {_vec(m.jnt_axis[i])}, expected {_vec(axis)} "
                "(q1, q2, q3 about z, y, x at the suspension point; q4..q10 about their link's z)")

    def body(name: str, parent: str) -> int:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if b < 0:
            bad(f"has no body {name!r}")
        if _name(m, mujoco.mjtObj.mjOBJ_BODY, m.body_parentid[b]) != parent:
            bad(f"body {name!r} hangs from {_name(m, mujoco.mjtObj.mjOBJ_BODY, m.body_parentid[b])!r}, "
                f"expected {parent!r}")
        return b

    cable = body("cable", "world")
    platform = body("platform", "cable")
    body("base_link", "platform")
    for i in range(3):
        if m.jnt_bodyid[i] != cable:
            bad(f"joint {joints[i]!r} is on body {_name(m, mujoco.mjtObj.mjOBJ_BODY, m.jnt_bodyid[i])!r}, "
                "expected 'cable' (the suspension hinges q1..q3)")

    def site(name: str, on: int, where: str) -> int:
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        if s < 0:
            bad(f"has no site {name!r} ({where})")
        if m.site_bodyid[s] != on:
            bad(f"site {name!r} is on body {_name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[s])!r}, expected "
                f"{_name(m, mujoco.mjtObj.mjOBJ_BODY, on)!r} ({where})")
        return s

    psite = site(PLATFORM_SITE, platform, "where the platform wrench acts")
    site(EE_SITE, int(m.jnt_bodyid[len(joints) - 1]), "the end-effector, on q10's link")

    acts = [_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)]
    if acts != list(ACTUATORS):
        missing = [a for a in ACTUATORS if a not in acts]
        extra = [a for a in acts if a not in ACTUATORS]
        detail = "; ".join(x for x in (f"missing {', '.join(missing)}" if missing else "",
                                       f"unexpected {', '.join(extra)}" if extra else "",
                                       "in another order" if not (missing or extra) else "") if x)
        bad(f"has {m.nu} actuators ({detail}): expected the 3 platform site actuators F_x, F_y, tau_z "
            "then the 7 arm motors m4..m10, in this order")
    for i, name in enumerate(acts):
        if (m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE or m.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED
                or m.actuator_gainprm[i, 0] != 1.0 or m.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE):
            bad(f"actuator {name!r} is not a plain force actuator (dynamics none, fixed gain 1, no bias): "
                "the controller writes forces and torques as its controls")
        if not m.actuator_forcelimited[i]:
            bad(f"actuator {name!r} has no force limit (forcerange): the plant saturates every actuator")
        gear = m.actuator_gear[i]
        if name in PLATFORM_ACTUATORS:
            if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_SITE or m.actuator_trnid[i, 0] != psite:
                bad(f"actuator {name!r} does not act on site {PLATFORM_SITE!r} "
                    "(the platform wrench's site transmission)")
            if not np.array_equal(gear, PLATFORM_ACTUATORS[name]):
                bad(f"actuator {name!r} has gear {_vec(gear)}, expected {_vec(PLATFORM_ACTUATORS[name])} "
                    "(u_p = (F_x, F_y, tau_z) in the platform frame)")
        else:
            k = acts.index(name) - len(PLATFORM_ACTUATORS)
            joint = ARM_MOTORS[name]
            if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
                bad(f"actuator {name!r} does not drive a joint, expected joint {joint!r}")
            driven = _name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[i, 0])
            if driven != joint:
                bad(f"actuator {name!r} drives joint {driven!r}, expected {joint!r}")
            if not np.array_equal(gear, (1, 0, 0, 0, 0, 0)):
                bad(f"actuator {name!r} has gear {gear[0]:g}, expected 1 (its control is the joint torque)")
            lo, hi = m.actuator_forcerange[i]
            lim = float(torque_limit[k])
            if not (np.isclose(lo, -lim, rtol=1e-9) and np.isclose(hi, lim, rtol=1e-9)):
                bad(f"actuator {name!r} has force range [{lo:g}, {hi:g}] N m, expected [{-lim:g}, {lim:g}] "
                    f"(Kinova's torque limit for {joint}, which the metrics report against)")
        if m.actuator_ctrllimited[i]:
            lo, hi = m.actuator_ctrlrange[i]
            if name in PLATFORM_ACTUATORS:
                flo, fhi = -platform_limits[i], platform_limits[i]
            else:
                flo, fhi = m.actuator_forcerange[i]
            if lo > flo or hi < fhi:
                bad(f"actuator {name!r} has ctrlrange [{lo:g}, {hi:g}], which would clip its control inside "
                    "its force range: remove ctrlrange (the force range saturates)")

    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY) < 0:
        bad(f"has no keyframe {HOME_KEY!r} (the home configuration q1..q10 the tasks hold)")
    home = m.key(HOME_KEY).qpos
    if not np.all(np.isfinite(home)):
        bad(f"keyframe {HOME_KEY!r} has non-finite qpos {_vec(home)}")
    why = home_singularity(m, home, scratch)
    if why:
        bad(f"its home pose (keyframe {HOME_KEY!r}, qpos {_vec(home)}) is singular for task 1: {why}; "
            "choose a home pose away from the singularity (e.g. the wrist bent, q8 = q9 = pi/2, as models/sam.xml)")


#: a Jacobian whose smallest singular value is below this fraction of its largest counts as singular
SINGULAR_RTOL = 1e-9


def _rank(J: np.ndarray) -> int:
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > SINGULAR_RTOL * s[0])) if s.size and s[0] > 0 else 0


def home_singularity(m: mujoco.MjModel, home: np.ndarray, d: mujoco.MjData | None = None) -> str:
    """Why task 1 cannot be held at the ``home`` configuration, in words ('' where it can).

    The task-1 Jacobian (rows ``y_e``, the end-effector's angular velocity, ``q1``; as
    :meth:`~workbench.plant.tasks.Task1.jacobian`) must have full row rank there (the
    controller's first priority), and its ``y_e`` and orientation rows must be full rank in the
    joints that hold task 1 while an episode's initial state is built
    (:data:`FREE_JOINTS`: ``q3, q8, q9, q10``).  An arm stretched
    straight, or a wrist whose axes line up, loses a direction: the initial state and the
    controller would divide by zero.  ``d``: scratch data of ``m`` to compute in (its positions are overwritten).
    """
    d = mujoco.MjData(m) if d is None else d
    d.qpos[:] = home
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, EE_SITE))
    J = np.zeros((5, m.nv))
    J[0], J[1:4], J[4, 0] = jp[1], jr, 1.0
    rank = _rank(J)
    if rank < 5:
        return f"the task-1 Jacobian (y_e, orientation, q1) has rank {rank} of 5 there"
    free = J[:4][:, list(FREE_JOINTS)]
    rank = _rank(free)
    if rank < 4:
        joints = ", ".join(f"q{j + 1}" for j in FREE_JOINTS)
        return (f"the joints {joints}, which hold the end-effector's y and orientation as the swing starts, "
                f"reach rank {rank} of 4 there")
    return ""


__all__ = ["check_model", "home_singularity", "FREE_JOINTS", "SINGULAR_RTOL",
           "JOINT_AXES", "PLATFORM_ACTUATORS", "ARM_MOTORS", "ACTUATORS", "PLATFORM_SITE",
           "EE_SITE", "HOME_KEY"]
