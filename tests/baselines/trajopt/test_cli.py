"""``workbench optimize`` (:mod:`baselines.trajopt.cli`): a short solve then a simulation, the cache-miss hint that
names the command computing it, and an unreadable cached file re-solved."""

import re
import shlex
from pathlib import Path

import pytest

from baselines.trajopt.ocp import (
    OCPSettings,
    Solution,
    TrajOptCacheMissing,
    cache_path,
    problem_key,
)
from baselines.trajopt.reference import TrajOpt
from workbench.analysis.metrics import episode_metrics
from workbench.cli import main
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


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


def _run_hint(cmd: str, monkeypatch, settings_seen: list[OCPSettings] | None = None) -> Scenario:
    """Run the hinted `workbench optimize` up to the solve and return the scenario it would solve (its settings
    appended to ``settings_seen``)."""
    import baselines.trajopt.ocp as ocp_module

    seen: list[Scenario] = []

    class Capture:
        def __init__(self, scenario: Scenario, settings: OCPSettings) -> None:
            seen.append(scenario)
            if settings_seen is not None:
                settings_seen.append(settings)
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


def test_a_plan_with_room_is_its_own_problem_and_its_hint_names_the_margin(tmp_path: Path, monkeypatch) -> None:
    """``rate_margin`` enters the cache key; the hint's command solves exactly that problem."""
    sc = Scenario(q2_0=0.3)
    with pytest.raises(TrajOptCacheMissing) as exc:
        make("trajopt-lqr-margin", cache_dir=str(tmp_path)).reset(sc)
    cmd = re.search(r"`(workbench optimize[^`]*)`", str(exc.value)).group(1)
    assert "--rate-margin 0.9" in cmd
    settings: list[OCPSettings] = []
    solved = _run_hint(cmd, monkeypatch, settings)
    assert settings[0].rate_margin == 0.9
    assert problem_key(solved, settings[0]) == problem_key(sc, OCPSettings.for_scenario(sc, 0.9))
    assert problem_key(sc, settings[0]) != problem_key(sc, OCPSettings.for_scenario(sc))
    assert main(["optimize", "--rate-margin", "1.5", "--cache-dir", str(tmp_path)]) == 2
