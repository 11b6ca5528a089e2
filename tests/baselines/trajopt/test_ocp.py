"""The swing-up OCP (:mod:`baselines.trajopt.ocp`): the reduced model against MuJoCo, the shipped solutions meet
their constraints and are checked on load, the cache key, warm starts and parallel solves."""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from baselines.trajopt.ocp import (
    NU,
    OCPSettings,
    PlanarSwing,
    Solution,
    SwingUpOCP,
    cache_path,
    problem_key,
)
from baselines.trajopt.reference import TrajOpt
from tests.support.refusals import one_line_exit_2
from tests.support.trajopt_scenarios import DEFAULT_SCENARIOS, IDS
from workbench.errors import ReferenceProtocolError
from workbench.plant.equilibrium import consistent_configuration
from workbench.plant.model import KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT, NV, Q2, Plant
from workbench.plant.tasks import Task1
from workbench.scenario import Scenario

# ---------------------------------------------------------------------- the trajopt cache
SHIPPED = cache_path(Scenario())


def _arrays() -> dict:
    with np.load(SHIPPED, allow_pickle=False) as z:
        return {k: z[k].copy() for k in z.files}


def _write(folder: Path, arrays: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SHIPPED.name
    np.savez_compressed(path, **arrays)
    return path


def test_truncated_trajopt_solution_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / SHIPPED.name
    path.write_bytes(SHIPPED.read_bytes()[:10_000])
    with pytest.raises(ReferenceProtocolError, match=re.escape(SHIPPED.name) + ".*(truncated|not a complete)"):
        TrajOpt(cache_dir=tmp_path).reset(Scenario())
    with pytest.raises(ReferenceProtocolError, match=re.escape(SHIPPED.name)):
        Solution.load(path)
    err = one_line_exit_2(["simulate", "--reference", "trajopt", "--ref-opt", f"cache_dir={tmp_path}"], capsys)
    assert SHIPPED.name in err and "truncated" in err


def _meta(**changes) -> str:
    meta = json.loads(str(_arrays()["meta"]))
    meta.update(changes)
    return json.dumps(meta)


def _drop(arrays: dict, key: str) -> dict:
    return {k: v for k, v in arrays.items() if k != key}


def _nan_in_x(a: dict) -> dict:
    a["X"][100, 2] = np.nan
    return a


def _backwards_t(a: dict) -> dict:
    a["t"][10], a["t"][11] = a["t"][11], a["t"][10]
    return a


MALFORMED = {
    "short-X": (lambda a: {**a, "X": a["X"][:150]}, "X"),
    "short-A": (lambda a: {**a, "A": a["A"][:150]}, "A"),
    "X-columns": (lambda a: {**a, "X": a["X"][:, :4]}, "X"),
    "nan": (_nan_in_x, "non-finite"),
    "t-not-increasing": (_backwards_t, "increasing"),
    "no-A": (lambda a: _drop(a, "A"), "missing"),
    "meta-not-json": (lambda a: {**a, "meta": np.array("{oops")}, "meta"),
    "format": (lambda a: {**a, "meta": np.array(_meta(format=99))}, "format"),
    "interval": (lambda a: {**a, "meta": np.array(_meta(interval_s=0.1))}, "interval"),
    "no-interval": (lambda a: {**a, "meta": np.array(json.dumps(
        {k: v for k, v in json.loads(_meta()).items() if k != "interval_s"}))}, "interval_s"),
    "other-problem": (lambda a: {**a, "meta": np.array(_meta(key="0123456789abcdef"))}, "key"),
    "object-array": (lambda a: {**a, "t": a["t"].astype(object)}, None),
}


@pytest.mark.parametrize("case", MALFORMED, ids=list(MALFORMED))
def test_malformed_trajopt_solution_is_refused_on_load(tmp_path: Path, case: str,
                                                       capsys: pytest.CaptureFixture) -> None:
    change, fragment = MALFORMED[case]
    _write(tmp_path, change(_arrays()))
    with pytest.raises(ReferenceProtocolError) as exc:
        TrajOpt(cache_dir=tmp_path).reset(Scenario())
    msg = str(exc.value)
    assert SHIPPED.name in msg and "\n" not in msg
    if fragment:
        assert fragment in msg
    err = one_line_exit_2(["simulate", "--reference", "trajopt", "--ref-opt", f"cache_dir={tmp_path}"], capsys)
    assert SHIPPED.name in err  # refused on load, before the episode


def test_an_intact_copy_loads(tmp_path: Path) -> None:
    _write(tmp_path, _arrays())
    ref = TrajOpt(cache_dir=tmp_path)
    ref.reset(Scenario())
    assert ref.solution is not None and ref.solution.predicted_peak > 1.0


# ------------------------------------------------------------------------------ workbench optimize
def _fake_solution(path, q2_0: float, sign: float, limits: str = "paper", n: int = 300, interval: float = 0.05,
                   **scenario) -> None:
    from dataclasses import asdict

    from baselines.trajopt.ocp import FORMAT_VERSION, OCPSettings, Solution

    X = np.zeros((n + 1, 6))
    X[:, 0] = np.linspace(q2_0, sign * 0.5, n + 1)
    sc = Scenario(q2_0=q2_0, limits=limits, duration_s=n * interval, **scenario)
    meta = {"format": FORMAT_VERSION, "key": "x", "interval_s": interval, "sign": sign, "scenario": sc.to_dict(),
            "settings": asdict(OCPSettings(interval_s=interval)), "predicted_q2_T": sign * 0.5,
            "predicted_peak_rad": 0.5, "model": "sam.xml"}
    Solution(t=np.arange(n + 1) * interval, X=X, A=np.zeros((n, 2)), meta=meta).save(path)


def test_warm_start_is_the_nearest_cached_solution_of_the_same_sign_and_nodes(tmp_path) -> None:
    from baselines.trajopt.ocp import OCPSettings, nearest_cached

    _fake_solution(tmp_path / "a.npz", 0.0, 1.0)
    _fake_solution(tmp_path / "b.npz", 0.1, -1.0)
    _fake_solution(tmp_path / "c.npz", 0.12, 1.0, limits="hardware")  # closer, but another profile
    _fake_solution(tmp_path / "d.npz", 0.1, 1.0, n=30)  # the same angle, another horizon: not a guess
    _fake_solution(tmp_path / "e.npz", -0.05, -1.0)
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 truncated")  # unreadable: skipped
    settings = OCPSettings()
    sc = Scenario(q2_0=0.1)
    assert nearest_cached(sc, settings, 1.0, tmp_path)[0].name == "a.npz"
    assert nearest_cached(sc, settings, -1.0, tmp_path)[0].name == "b.npz"  # the problem itself: distance 0
    assert nearest_cached(sc.replace(limits="hardware"), settings, 1.0, tmp_path)[0].name == "c.npz"
    assert nearest_cached(sc.replace(q2_0=-0.1), settings, -1.0, tmp_path)[0].name == "e.npz"
    assert nearest_cached(sc.replace(duration_s=1.5), settings, 1.0, tmp_path)[0].name == "d.npz"
    assert nearest_cached(sc.replace(duration_s=2.0), settings, 1.0, tmp_path) is None
    assert nearest_cached(sc, settings, 1.0, tmp_path / "nowhere") is None


def test_one_pass_of_guesses_gives_each_signs_guess() -> None:
    from baselines.trajopt.ocp import SwingUpOCP

    ocp = SwingUpOCP(Scenario(q2_0=0.2, duration_s=1.0))
    both = ocp.initial_guesses()
    for sign in (1.0, -1.0):
        X, U, info = ocp.initial_guess(sign)
        assert np.array_equal(both[sign][0], X) and np.array_equal(both[sign][1], U) and both[sign][2] == info


def test_signs_solved_in_parallel_are_the_serial_solves() -> None:
    from baselines.trajopt.ocp import SwingUpOCP

    ocp = SwingUpOCP(Scenario(q2_0=0.2, duration_s=1.0, limits="hardware"))
    a, b = ocp.solve_best(parallel=True), ocp.solve_best(parallel=False)
    assert a.meta["success"] and a.meta["sign"] == b.meta["sign"]
    assert np.array_equal(a.X, b.X) and np.array_equal(a.A, b.A)


@pytest.mark.slow
def test_optimize_a_default_scenario_within_60_s_and_exactly_the_shipped_solution(tmp_path) -> None:
    """A real 15 s solve, cold (the pumping-law guesses), both signs in parallel: the shipped file, bit for bit."""
    import time

    from baselines.trajopt.ocp import OCPSettings, Solution, cache_path
    from workbench.cli.main import main

    sc = Scenario(q2_0=0.1)
    t0 = time.perf_counter()
    assert main(["optimize", "--q2-0", "0.1", "--limits", "paper", "--cold", "--cache-dir", str(tmp_path)]) == 0
    assert time.perf_counter() - t0 <= 60.0
    new = Solution.load(cache_path(sc, OCPSettings.for_scenario(sc), tmp_path))
    shipped = Solution.load(cache_path(sc, OCPSettings.for_scenario(sc)))
    assert np.array_equal(new.X, shipped.X) and np.array_equal(new.A, shipped.A)


@pytest.fixture(scope="module")
def swing(plant: Plant) -> PlanarSwing:
    return PlanarSwing(plant.model)


@pytest.fixture(scope="module")
def ocps() -> dict:
    return {}


def _ocp(ocps: dict, sc: Scenario) -> SwingUpOCP:
    if sc not in ocps:
        ocps[sc] = SwingUpOCP(sc)
    return ocps[sc]


def _random_x(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.concatenate([rng.uniform(-1.2, 1.2, 1), rng.uniform(-2.5, 2.5, 1), rng.uniform(-1, 1, 2),
                        rng.uniform(-1.2, 1.2, 2)])
    return x, rng.uniform(-10, 10, NU)


# ---------------------------------------------------------------------- the reduced model
def test_reduction_keeps_task1_exactly(plant: Plant, swing: PlanarSwing, rng) -> None:
    """q = q_home + B r is the task-consistent configuration the episode itself would solve for."""
    task1 = Task1(plant, Task1.home_reference(plant))
    for _ in range(10):
        r = rng.uniform([-1.2, -1, -1], [1.2, 1, 1])
        q = np.array(swing.full_q(r)).ravel()
        assert np.max(np.abs(task1.error(plant.set_state(q, np.zeros(NV))))) < 1e-12
        q_ref = consistent_configuration(plant, task1, r[0], np.array([0.0, r[1], 0.0, r[2]]))
        assert np.allclose(q, q_ref, atol=1e-10)


def test_reduced_dynamics_against_mujoco(plant: Plant, swing: PlanarSwing, rng) -> None:
    """tau[q2] = 0, p2 = (M qdot)[q2], dp2/dt by finite differences, torques and platform wrench."""
    num = swing.numeric()
    m = plant.model
    for _ in range(8):
        x, a = _random_x(rng)
        q, qd, qdd = (np.array(v).ravel() for v in num["state"](x, a))
        d = plant.set_state(q, qd)  # plant.scratch: read what is needed before other queries reuse it
        J_u = plant.J_u(d)
        d.qacc[:] = qdd
        mujoco.mj_inverse(m, d)
        tau = np.array(num["tau"](x, a)).ravel()
        scale = np.max(np.abs(d.qfrc_inverse))
        assert abs(d.qfrc_inverse[Q2]) < 1e-9 * scale  # the swing axis is passive
        assert np.max(np.abs(tau - d.qfrc_inverse)) < 1e-9 * scale
        M = plant.mass_matrix_at(q)
        assert abs((M @ qd)[Q2] - swing.m22_home * x[1]) < 1e-9 * abs(M[Q2, Q2])

        def p2(s: float, q=q, qd=qd, qdd=qdd) -> float:
            return float((plant.mass_matrix_at(q + qd * s + 0.5 * qdd * s * s) @ (qd + qdd * s))[Q2])

        h = 1e-5
        fd = (p2(h) - p2(-h)) / (2 * h)
        r, rd = q[[1, 4, 6]], qd[[1, 4, 6]]
        assert abs(float(swing.p2dot(r, rd)) - fd) < 1e-6 * max(1.0, abs(fd))
        u_p = np.linalg.solve(J_u.T, tau[0:3])
        assert np.allclose(np.array(num["u_p"](x, a)).ravel(), u_p, atol=1e-9)


# ---------------------------------------------------------------------- the shipped cache
@pytest.mark.parametrize("sc", DEFAULT_SCENARIOS, ids=IDS)
def test_shipped_solution_meets_its_constraints(sc: Scenario, ocps: dict) -> None:
    path = cache_path(sc)
    assert path.is_file(), f"shipped cache lacks {path.name}: run `workbench optimize`"
    assert path.stat().st_size < 1_000_000
    sol = Solution.load(path)
    st = OCPSettings()
    assert sol.meta["success"] and sol.meta["key"] == problem_key(sc, st)
    ocp = _ocp(ocps, sc)
    X, A = sol.X, sol.A
    tol = 1e-6
    assert np.allclose(X[0], [sc.q2_0, 0, 0, 0, 0, 0])
    # the trajectory is a solution of the model: the intervals roll out to the next node
    U = A / st.accel_limit
    X1 = np.array(ocp.F.map(ocp.N)(X[:-1].T, U.T)[0]).T
    assert np.max(np.abs(X1 - X[1:])) < 1e-6
    # reference bounds, also inside the intervals (piecewise-quadratic elbows), rate, acceleration
    ts = np.linspace(0.0, sc.duration_s, 20 * ocp.N + 1)
    samples = np.array([np.concatenate(sol.sample(t)) for t in ts])
    assert np.all(samples[:, 0:2] >= sc.ref_min - tol) and np.all(samples[:, 0:2] <= sc.ref_max + tol)
    assert np.max(np.abs(samples[:, 2:4])) <= sc.rate_limit + tol
    assert np.max(np.abs(A)) <= st.accel_limit + tol
    # joint torques (both ends of every interval) and, in hardware, every arm joint's speed
    P = ocp.path_values(sol)
    half = P.shape[1] // 2
    for part in (P[:, :half], P[:, half:]):
        assert np.max(np.abs(part[:, 0:7]) / KINOVA_TORQUE_LIMIT) <= st.torque_margin + tol
        up_lim = np.array([sc.platform_force_N, sc.platform_force_N, sc.platform_torque_Nm])
        assert np.max(np.abs(part[:, 7:10]) / up_lim) <= st.platform_margin + tol
        if sc.limits == "hardware":
            assert np.max(np.abs(part[:, 10:17]) / KINOVA_SPEED_LIMIT) <= st.speed_margin + tol
    assert abs(sol.predicted_peak - np.max(np.abs(X[:, 0]))) < 1e-12


# ---------------------------------------------------------------------- cache keys and errors
def test_key_depends_on_plant_scenario_and_limits(tmp_path: Path) -> None:
    st = OCPSettings()
    base = problem_key(Scenario(), st)
    assert problem_key(Scenario(), st) == base
    assert problem_key(Scenario(seed=3), st) == base  # the seed does not change the problem
    for changed in (Scenario(q2_0=0.2), Scenario(limits="hardware"), Scenario(rate_limit=1.0),
                    Scenario(duration_s=10.0), Scenario(ref_max=0.9)):
        assert problem_key(changed, st) != base
    assert problem_key(Scenario(), OCPSettings(accel_limit=5.0)) != base
    from workbench.plant.model import default_model_path
    other = tmp_path / "sam.xml"
    other.write_bytes(default_model_path().read_bytes() + b"\n<!-- edited -->\n")
    assert problem_key(Scenario(), st, other) != base
