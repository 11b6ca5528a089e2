"""The trajopt baseline: reduced model vs MuJoCo, shipped solutions meet their constraints,
the replay reaches the predicted swing, a missing cache is a clear error."""

import re
import shlex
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
    TrajOptCacheMissing,
    cache_path,
    problem_key,
)
from baselines.trajopt.reference import TrajOpt
from workbench.analysis.metrics import episode_metrics
from workbench.cli import main
from workbench.plant.equilibrium import consistent_configuration
from workbench.plant.model import KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT, NV, Q2, Plant
from workbench.plant.tasks import Task1
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

DEFAULT_SCENARIOS = [Scenario(q2_0=q2, limits=lim) for q2 in (0.1, 0.0, -0.05) for lim in ("paper", "hardware")]
IDS = [f"q2_{s.q2_0:+.2f}-{s.limits}" for s in DEFAULT_SCENARIOS]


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


def test_shipped_solutions_swing_up() -> None:
    """The planned peaks: the paper profile reaches the 1 rad target from 0.1 rad; hardware is capped lower."""
    peaks = {(s.q2_0, s.limits): Solution.load(cache_path(s)).predicted_peak for s in DEFAULT_SCENARIOS}
    assert peaks[(0.1, "paper")] >= 1.0
    for q2 in (0.1, 0.0, -0.05):
        assert peaks[(q2, "hardware")] <= peaks[(q2, "paper")] + 1e-6


def test_replay_feedforward_is_consistent() -> None:
    sol = Solution.load(cache_path(Scenario()))
    h = 1e-6
    for t in (0.013, 0.52, 3.333, 7.21, 14.93):  # not at nodes (the NLP's continuity holds to ~1e-11)
        a, b, c = sol.sample(t - h), sol.sample(t), sol.sample(t + h)
        assert np.allclose((c[0] - a[0]) / (2 * h), b[1], atol=1e-6)
        if int((t - h) / sol.meta["interval_s"]) == int((t + h) / sol.meta["interval_s"]):
            assert np.allclose((c[1] - a[1]) / (2 * h), b[2], atol=1e-5)
    # continuous positions and velocities across interval boundaries
    for k in (1, 100, 299):
        tk = sol.t[k]
        lo, hi = sol.sample(tk - 1e-9), sol.sample(tk)
        assert np.allclose(lo[0], hi[0], atol=1e-8) and np.allclose(lo[1], hi[1], atol=1e-7)


@pytest.mark.parametrize("sc", DEFAULT_SCENARIOS, ids=IDS)
def test_closed_loop_replay_reaches_the_predicted_peak(sc: Scenario) -> None:
    """Full 15 s closed loop of every shipped solution: within 5 % of the optimiser's peak, torque
    within Kinova's limits, task 1 undisturbed; under ``hardware`` also every joint speed."""
    ref = make("trajopt")
    trace = Episode(sc).run(ref, "trajopt")
    m = episode_metrics(trace, sc, "trajopt")
    predicted = ref.solution.predicted_peak
    assert m.status == "ok"
    assert abs(m.peak_q2_rad - predicted) <= 0.05 * predicted
    assert m.limits.torque_peak_ratio <= 1.0
    assert m.task1.y_e_max_mm <= 0.5 and m.task1.orientation_max_mrad <= 2.0
    if sc.limits == "hardware":
        assert m.limits.speed_peak_ratio <= 1.0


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


def test_missing_cache_is_a_clear_error(tmp_path: Path, monkeypatch, capsys) -> None:
    ref = TrajOpt(cache_dir=tmp_path)
    with pytest.raises(TrajOptCacheMissing, match="workbench optimize --q2-0 0.3"):
        ref.reset(Scenario(q2_0=0.3))
    with pytest.raises(TrajOptCacheMissing, match="passive"):
        ref.reset(Scenario(mode="paper"))
    monkeypatch.setenv("WORKBENCH_TRAJOPT_DIR", str(tmp_path))
    assert main(["simulate", "--reference", "trajopt", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "workbench optimize" in err and "Traceback" not in err


def test_optimize_short_horizon_then_simulate(tmp_path: Path, monkeypatch, capsys) -> None:
    """`workbench optimize` on a 1.5 s horizon writes a cache file; `simulate --reference trajopt` replays it."""
    args = ["--q2-0", "0.2", "--duration", "1.5", "--limits", "hardware"]
    assert main(["optimize", *args, "--cache-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Solve_Succeeded" in out and "predicted peak" in out
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    sol = Solution.load(files[0])
    assert sol.meta["iterations"] > 0 and sol.meta["solve_s"] > 0
    assert main(["optimize", *args, "--cache-dir", str(tmp_path)]) == 0
    assert "cached" in capsys.readouterr().out
    monkeypatch.setenv("WORKBENCH_TRAJOPT_DIR", str(tmp_path))
    sc = Scenario(q2_0=0.2, duration_s=1.5, limits="hardware")
    ref = make("trajopt")
    trace = Episode(sc).run(ref, "trajopt")
    m = episode_metrics(trace, sc, "trajopt")
    assert m.status == "ok" and m.limits.speed_peak_ratio <= 1.0
    assert abs(m.peak_q2_rad - sol.predicted_peak) <= 0.05 * sol.predicted_peak


# ---------------------------------------------------------------------- the cache-miss hint
class _Captured(Exception):
    pass


def _run_hint(cmd: str, monkeypatch) -> Scenario:
    """Run the hinted `workbench optimize` up to the solve and return the scenario it would solve."""
    import baselines.trajopt.ocp as ocp_module

    seen: list[Scenario] = []

    class Capture:
        def __init__(self, scenario: Scenario, settings: OCPSettings) -> None:
            seen.append(scenario)
            raise _Captured

    monkeypatch.setattr(ocp_module, "SwingUpOCP", Capture)
    argv = shlex.split(cmd)
    assert argv[:2] == ["workbench", "optimize"]
    with pytest.raises(_Captured):
        main(argv[1:])
    assert len(seen) == 1  # exactly the missing problem, not the default set
    return seen[0]


HINT_CASES = {
    "q2_0": Scenario(q2_0=0.3),
    "flags": Scenario(q2_0=0.25, duration_s=10.0, rate_limit=1.0, limits="hardware"),
    "precise": Scenario(q2_0=-0.123456789, rate_limit=0.987654321),
    "no-rate-limit": Scenario(rate_limit=float("inf"), duration_s=2.5),
}


@pytest.mark.parametrize("case", HINT_CASES, ids=list(HINT_CASES))
def test_cache_miss_hint_is_the_command_that_computes_it(case: str, tmp_path: Path, monkeypatch) -> None:
    """The hint names the flags the user can type (no --config where every value has a flag), and running it
    solves exactly the missing problem."""
    sc = HINT_CASES[case]
    with pytest.raises(TrajOptCacheMissing) as exc:
        TrajOpt(cache_dir=tmp_path).reset(sc)
    cmd = re.search(r"`(workbench optimize[^`]*)`", str(exc.value)).group(1)
    assert "--config" not in cmd and f"--cache-dir {tmp_path}" in cmd  # where the reference looks
    if sc.duration_s == 15.0:
        assert "--duration" not in cmd  # defaults are left out
    solved = _run_hint(cmd, monkeypatch)
    assert problem_key(solved, OCPSettings()) == problem_key(sc, OCPSettings())


def test_cache_miss_hint_names_config_only_for_values_without_a_flag(tmp_path: Path, monkeypatch) -> None:
    sc = Scenario(q2_0=0.3, rate_limit=1.0, ref_max=0.9, platform_force_N=15.0)
    with pytest.raises(TrajOptCacheMissing) as exc:
        TrajOpt(cache_dir=tmp_path).reset(sc)
    msg = str(exc.value)
    cmd = re.search(r"`(workbench optimize[^`]*)`", msg).group(1)
    assert "--rate-limit 1" in cmd and "--config FILE.toml" in cmd
    toml = re.search(r"FILE\.toml: ([^;)]*)", msg).group(1)
    assert "ref_max = 0.9" in toml and "platform_force_N = 15" in toml and "rate_limit" not in toml
    cfg = tmp_path / "FILE.toml"
    cfg.write_text("\n".join(part.strip() for part in toml.split(",")) + "\n")
    solved = _run_hint(cmd.replace("FILE.toml", str(cfg)), monkeypatch)
    assert problem_key(solved, OCPSettings()) == problem_key(sc, OCPSettings())


def test_optimize_re_solves_an_unreadable_cached_file(tmp_path: Path, monkeypatch, capsys) -> None:
    sc = Scenario(q2_0=0.3)
    path = cache_path(sc, cache_dir=tmp_path)
    path.write_bytes(b"PK\x03\x04 truncated")
    _run_hint(f"workbench optimize --q2-0 0.3 --limits paper --cache-dir {tmp_path}", monkeypatch)
    out = capsys.readouterr().out
    assert path.name in out and "unreadable" in out
