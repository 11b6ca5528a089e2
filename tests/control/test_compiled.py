"""The compiled controller (:mod:`workbench.control.compiled`) against the clear one."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from workbench.analysis.validation import M_dot, random_state
from workbench.control import Controller, HierarchicalController, SingularJacobian, TaskReference
from workbench.control.compiled import FastControlOutput, FastHierarchicalController
from workbench.control.layout import O_CTRL, O_E1, O_TAU, O_UP
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import M1
from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

PARTS = ("tau", "g", "tau_u", "JbarT_F", "u_p", "e1", "v", "F")


def _data(plant: Plant, q: np.ndarray, qdot: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(plant.model)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(plant.model, d)
    return d


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Normwise relative difference (0 when both vanish)."""
    scale = float(np.max(np.abs(b)))
    diff = float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
    return diff / scale if scale > 0 else diff


@pytest.fixture(scope="module")
def fast(plant: Plant) -> FastHierarchicalController:
    return FastHierarchicalController(plant)


# --------------------------------------------------------------------------- Newton-Euler passes
def test_dynamics_passes_equal_mujoco(plant: Plant, controller: HierarchicalController,
                                      fast: FastHierarchicalController, rng) -> None:
    """g, C x (bilinear pass vs MuJoCo's polarised RNE), M (CRB), M_dot = C + C^T, J1, J1_dot."""
    for seed in range(3):
        q, qdot = random_state(plant, controller, seed=40 + seed)
        x = rng.normal(size=NV)
        g, cx = fast.gravity_and_coriolis(q, qdot, x)
        assert _rel(g, plant.gravity(q)) < 1e-13
        assert _rel(cx, plant.coriolis_product(q, qdot, x)) < 1e-12
        k = fast.dynamics_at(q, qdot)
        assert _rel(k["M"], plant.mass_matrix_at(q)) < 1e-13
        C = plant.coriolis_matrix(q, qdot)
        assert _rel(k["M_dot"], C + C.T) < 1e-12
        assert _rel(k["M_dot"], M_dot(plant, q, qdot)) < 1e-7  # central difference of M
        d = _data(plant, q, qdot)
        assert _rel(k["J1"], controller.task1.jacobian(d)) < 1e-14
        assert _rel(k["J1_dot"], controller.task1.jacobian_dot(d)) < 1e-13  # mj_jacDot


def test_analytic_J_bar_dot_against_central_difference(plant: Plant, fast: FastHierarchicalController) -> None:
    """The clear version's central difference converges to the analytic J_bar_dot at second order."""
    clear = HierarchicalController(plant)
    for seed in range(3):
        q, qdot = random_state(plant, clear, seed=50 + seed)
        Ja = fast.J_bar_dot(q, qdot)
        err = {}
        for h in (1e-3, 1e-4):
            clear.fd_step = h
            err[h] = np.abs(clear.J_bar_dot(q, qdot) - Ja).max() / np.abs(Ja).max()
        assert 50 < err[1e-3] / err[1e-4] < 200  # O(h^2)
        for h, tol in ((1e-5, 1e-8), (1e-6, 1e-7)):  # the oracle's default 1e-6 is rounding-limited
            clear.fd_step = h
            assert np.abs(clear.J_bar_dot(q, qdot) - Ja).max() / np.abs(Ja).max() < tol, h
        assert np.allclose(Ja[:M1], fast.dynamics_at(q, qdot)["J1_dot"], rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- single states
@pytest.mark.parametrize("mode", ["passive", "paper"])
@pytest.mark.parametrize("projection", [True, False])
@pytest.mark.parametrize("compensation", ["tau_u", "none"])
def test_outputs_equal_clear_on_random_states(plant: Plant, mode: str, projection: bool, compensation: str) -> None:
    clear = HierarchicalController(plant, mode=mode, projection=projection, compensation=compensation)
    fast = FastHierarchicalController(plant, mode=mode, projection=projection, compensation=compensation)
    rng = np.random.default_rng(7)
    for seed in range(4):
        q, qdot = random_state(plant, clear, seed=60 + seed)
        ref = TaskReference.elbows(*rng.uniform(-0.5, 0.5, 2), *rng.uniform(-1, 1, 2), *rng.uniform(-3, 3, 2))
        d = _data(plant, q, qdot)
        a, b = clear.compute(d, ref), fast.compute(d, ref)
        assert isinstance(b, FastControlOutput)
        for part in PARTS:
            if part == "tau_u" and projection and compensation == "tau_u":
                continue  # below: limited by the oracle's finite-difference J_bar_dot
            assert _rel(getattr(b, part), getattr(a, part)) < 1e-9, part
        assert abs(b.cond - a.cond) / a.cond < 1e-12
        assert _rel(fast.actuator_controls(b), clear.actuator_controls(a)) < 1e-9
        if mode == "passive":
            assert b.tau[Q2] == 0.0
        if compensation == "tau_u":
            # the clear eq. 9 fed the analytic J_bar_dot: equal to 1e-9; against the oracle's own
            # difference quotient, within its resolution (~1e-9 of tau)
            dec = clear.decompose(d)
            tu = clear.tau_u(dec, q, qdot, fast.J_bar_dot(q, qdot), dec.J_bar @ qdot)
            assert _rel(b.tau_u, tu) < 1e-9
            assert np.abs(b.tau_u - a.tau_u).max() < 1e-9 * np.abs(a.tau).max()
            if projection:  # controller.md: the compensation does no work (Lambda block-diagonal)
                assert abs(qdot @ b.tau_u) < 1e-9 * np.linalg.norm(qdot) * np.linalg.norm(b.tau_u)


def test_attribute_changes_take_effect(plant: Plant) -> None:
    """Settings changed after construction (as analysis.decoupling does) reach the kernel."""
    fast = FastHierarchicalController(plant)
    q, qdot = random_state(plant, fast, seed=70)
    d = _data(plant, q, qdot)
    ref = TaskReference.elbows(0.2, -0.1)
    for attr, value in (("projection", False), ("mode", "paper"), ("compensation", "none"), ("projection", True)):
        setattr(fast, attr, value)
        clear = HierarchicalController(plant, mode=fast.mode, projection=fast.projection,
                                       compensation=fast.compensation)
        assert _rel(fast.compute(d, ref).tau, clear.compute(d, ref).tau) < 1e-9, (attr, value)


def test_refusal_equals_clear(plant: Plant) -> None:
    """A state is refused iff the clear version refuses it, on both sides of the limit."""
    q = plant.home_q.copy()
    q[7] = q[8] = 0.0  # q8 = q9 = 0: the singular wrist
    for ctrl in (HierarchicalController(plant), FastHierarchicalController(plant)):
        with pytest.raises(SingularJacobian):
            ctrl.compute(_data(plant, q, np.zeros(NV)), TaskReference.elbows(0, 0))
    clear = HierarchicalController(plant)
    q, qdot = random_state(plant, clear, seed=71)
    d = _data(plant, q, qdot)
    ref = TaskReference.elbows(0.1, 0.1)
    cond = clear.compute(d, ref).cond
    for limit in (cond * (1 - 1e-9), cond * (1 + 1e-9), cond / 3):  # the last: Frobenius bound above the limit
        refused = []
        for cls in (HierarchicalController, FastHierarchicalController):
            ctrl = cls(plant, cond_limit=limit)
            try:
                ctrl.compute(d, ref)
                refused.append(False)
            except SingularJacobian:
                refused.append(True)
        assert refused[0] == refused[1] == (cond > limit), limit
    dec = clear.decompose(d)
    kappa_f = np.linalg.norm(dec.J_bar) * np.linalg.norm(dec.J_bar_inv)
    assert kappa_f > cond * (1 + 1e-6)
    between = FastHierarchicalController(plant, cond_limit=0.5 * (cond + kappa_f))  # the SVD decides: accept
    assert between.compute(d, ref).cond == pytest.approx(cond, rel=1e-12)


def test_compute_ctrl_writes_controls_only_when_accepted(plant: Plant) -> None:
    """The closed loop's one-call path: ctrl = actuator_controls(out), untouched on refusal."""
    fast = FastHierarchicalController(plant)
    q, qdot = random_state(plant, fast, seed=72)
    d = _data(plant, q, qdot)
    ref = TaskReference.elbows(-0.2, 0.3)
    ctrl = np.full(NV, 7.0)
    out = fast.compute_ctrl(d, ref, ctrl)
    assert np.array_equal(ctrl, fast.actuator_controls(out))
    assert np.array_equal(ctrl, np.concatenate([out.u_p, out.tau[3:]]))
    assert np.array_equal(out.tau, fast.compute(d, ref).tau)
    dec = fast.decompose(d)
    kappa_f = np.linalg.norm(dec.J_bar) * np.linalg.norm(dec.J_bar_inv)
    for limit, accepted in ((out.cond / 2, False), (0.5 * (out.cond + kappa_f), True)):  # both SVD-decided
        ctrl = np.full(NV, 7.0)
        strict = FastHierarchicalController(plant, cond_limit=limit)
        if accepted:
            assert np.array_equal(fast.actuator_controls(strict.compute_ctrl(d, ref, ctrl)), ctrl)
        else:
            with pytest.raises(SingularJacobian):
                strict.compute_ctrl(d, ref, ctrl)
            assert np.all(ctrl == 7.0)


def test_prepared_kernel_call_equals_the_dispatched_call_bit_for_bit(plant: Plant) -> None:
    """compute_ctrl calls the kernel's compiled entry point (no numba dispatch) on arguments it keeps
    while the same arrays come back: along a moving closed loop -- the same command, a new one each
    step, another MjData, a setting changed -- every output and the controls equal the dispatched
    call's, bit for bit."""
    from workbench.control.kernels.hierarchy import control

    a, b = FastHierarchicalController(plant), FastHierarchicalController(plant)
    m = plant.model
    d, other = mujoco.MjData(m), mujoco.MjData(m)
    ep = Episode(Scenario(q2_0=0.3, duration_s=1.0), plant, a)
    for data in (d, other):
        data.qpos[:] = ep.initial_state()
        mujoco.mj_forward(m, data)
    a.reset(), b.reset()
    held = TaskReference.elbows(0.2, -0.2)
    ctrl_a, ctrl_b = np.zeros(NV), np.zeros(NV)
    for k in range(400):
        data = other if 150 <= k < 200 else d
        ref = held if k % 100 < 50 else TaskReference.elbows(0.2 + 1e-3 * k, -0.2, 0.1, 0.0, 0.5, 0.0)
        if k == 300:
            a.mode = b.mode = "paper"
        mujoco.mj_step1(m, data)
        out_a = a.compute_ctrl(data, ref, ctrl_a)
        out_b = np.empty(len(out_a.buf))
        _, args, _ = b.kernel_call(data, ref, out_b, ctrl_b)
        status, cond, bound = control(*args)  # through numba's dispatcher
        assert status == 0 and bound <= b.cond_limit, k
        assert np.array_equal(out_a.buf, out_b) and out_a.cond == cond and np.array_equal(ctrl_a, ctrl_b), k
        data.ctrl[:] = ctrl_a
        mujoco.mj_step2(m, data)
    assert a._call[5] is not control  # the entry point, not the dispatcher


def test_a_stepped_controller_pickles_and_goes_on_alike(plant: Plant) -> None:
    """The prepared calls (numba's entry points do not pickle) are left out and found again."""
    import pickle

    fast = FastHierarchicalController(plant)
    q, qdot = random_state(plant, fast, seed=75)
    d = _data(plant, q, qdot)
    ref = TaskReference.elbows(0.1, -0.3)
    fast.compute(d, ref)
    twin = pickle.loads(pickle.dumps(fast))
    a, b = fast.compute(d, ref), twin.compute(d, ref)
    assert np.array_equal(a.buf, b.buf) and a.cond == b.cond


def test_a_model_of_another_width_is_refused(plant: Plant, monkeypatch) -> None:
    """The kernels are compiled for nv = NV (the buffer layout's width)."""
    import workbench.control.compiled as compiled

    monkeypatch.setattr(compiled, "NV", NV + 1)
    with pytest.raises(ValueError, match="nv"):
        FastHierarchicalController(plant)


def test_both_controllers_satisfy_the_protocol(plant: Plant) -> None:
    """The closed loop's one-call path and reset exist on both; compute_ctrl writes actuator_controls."""
    clear, fast = HierarchicalController(plant), FastHierarchicalController(plant)
    assert isinstance(clear, Controller) and isinstance(fast, Controller)
    assert not isinstance(fast, HierarchicalController)  # composed, not a subclass
    q, qdot = random_state(plant, clear, seed=73)
    d = _data(plant, q, qdot)
    ref = TaskReference.elbows(0.1, -0.3)
    ctrl = np.full(NV, 7.0)
    out = clear.compute_ctrl(d, ref, ctrl)
    assert np.array_equal(ctrl, clear.actuator_controls(out))
    buf = out.as_buffer()  # the layout the closed loop records, as the fast output's own buffer
    assert np.array_equal(buf[O_TAU:O_TAU + NV], out.tau) and np.array_equal(buf[O_CTRL:O_CTRL + NV], ctrl)
    assert np.array_equal(buf[O_E1:O_E1 + M1], out.e1) and np.array_equal(buf[O_UP:O_UP + 3], out.u_p)
    clear.reset()
    strict = HierarchicalController(plant, cond_limit=out.cond / 2)
    ctrl = np.full(NV, 7.0)
    with pytest.raises(SingularJacobian):
        strict.compute_ctrl(d, ref, ctrl)
    assert np.all(ctrl == 7.0)


def test_analysis_delegates_with_the_fast_settings(plant: Plant) -> None:
    """decompose / tau_u follow the fast controller's settings; mu_matrix uses the analytic J_bar_dot."""
    fast = FastHierarchicalController(plant)
    q, qdot = random_state(plant, fast, seed=74)
    d = _data(plant, q, qdot)
    fast.projection = False
    assert np.array_equal(fast.decompose(d).N, np.eye(NV))
    fast.projection = True
    clear = HierarchicalController(plant)
    assert np.array_equal(fast.decompose(d).J_bar, clear.decompose(d).J_bar)
    assert np.array_equal(fast.mu_matrix(d), clear.mu_matrix(d, J_bar_dot=fast.J_bar_dot))
    fast.compensation = "none"
    dec = fast.decompose(d)
    assert not fast.tau_u(dec, q, qdot, fast.J_bar_dot(q, qdot), dec.J_bar @ qdot).any()


# --------------------------------------------------------------------------- whole episodes
class _Recorder:
    """Delegates to a controller and keeps every output part of every step."""

    def __init__(self, inner) -> None:
        self.inner, self.rows = inner, []
        self.task1 = inner.task1

    def reset(self) -> None:
        self.inner.reset()

    def compute(self, d, ref):
        out = self.inner.compute(d, ref)
        self.rows.append(np.concatenate([np.atleast_1d(getattr(out, p)) for p in PARTS] + [[out.cond]]))
        return out

    def actuator_controls(self, out):
        return self.inner.actuator_controls(out)

    def compute_ctrl(self, d, ref, ctrl):
        out = self.compute(d, ref)
        ctrl[:] = self.actuator_controls(out)
        return out


def test_15s_episode_equals_clear(plant: Plant) -> None:
    """A 15 s swinging episode with a moving reference: every part of every step to 1e-9 relative."""
    sc = Scenario(q2_0=0.3, duration_s=15.0)
    clear, fast = _Recorder(HierarchicalController(plant)), _Recorder(FastHierarchicalController(plant))
    a = Episode(sc, plant, clear).run(Sine(0.5, 0.4), "sine")
    b = Episode(sc, plant, fast).run(Sine(0.5, 0.4), "sine")
    assert a.status == b.status == "ok" and len(a.t) == len(b.t) == 15000
    for field in ("q", "qdot", "tau", "tau_applied", "cond", "ref", "ref_raw"):
        assert _rel(getattr(b, field), getattr(a, field)) < 1e-9, field
    # the platform wrench holds no static push (the home pose hangs level): a small residual of
    # the torques, compared against them (m ~ 1 between N and N m, J_u's lever)
    for field in ("u_p", "u_p_applied"):
        assert np.abs(getattr(b, field) - getattr(a, field)).max() < 1e-9 * np.abs(a.tau).max(), field
    # e1 is a ~1e-6 residual of O(1) positions and angles: compared against those (m, rad)
    assert np.abs(b.e1 - a.e1).max() < 1e-11
    assert abs(b.energy - a.energy).max() < 1e-9 * abs(a.energy).max()
    # Euler angles of the deviation R R_ref^T (well defined: the deviation is near the identity)
    assert np.abs(b.euler - a.euler).max() < 1e-11
    ra, rb = np.array(clear.rows), np.array(fast.rows)
    parts, col = {}, 0
    for part in PARTS:
        w = {"u_p": 3, "e1": M1}.get(part, NV)
        parts[part] = (ra[:, col:col + w], rb[:, col:col + w])
        col += w
    parts["cond"] = (ra[:, -1], rb[:, -1])
    worst = {p: _rel(b_, a_) for p, (a_, b_) in parts.items() if p not in ("e1", "tau_u", "u_p")}
    assert max(worst.values()) < 1e-9, worst
    a_, b_ = parts["u_p"]
    assert np.abs(b_ - a_).max() < 1e-9 * np.abs(parts["tau"][0]).max()
    # tau_u inherits the oracle's difference-quotient J_bar_dot (~1e-9 relative, see
    # test_analytic_J_bar_dot_against_central_difference): to 1e-9 of the torque it is part of
    a_, b_ = parts["tau_u"]
    assert np.abs(b_ - a_).max() < 1e-9 * np.abs(parts["tau"][0]).max()
    assert _rel(b_, a_) < 1e-8


def test_episodes_are_deterministic(plant: Plant) -> None:
    sc = Scenario(q2_0=0.2, duration_s=1.0)
    ep = Episode(sc, plant, FastHierarchicalController(plant))
    a, b = ep.run(Sine(), "sine"), ep.run(Sine(), "sine")
    c = Episode(sc, plant, FastHierarchicalController(plant)).run(Sine(), "sine")
    for k, v in a.__dict__.items():
        if isinstance(v, np.ndarray):
            assert np.array_equal(v, getattr(b, k)) and np.array_equal(v, getattr(c, k)), k
