"""``workbench simulate`` (:mod:`workbench.cli.simulate`): its metrics and JSON, one-line errors with exit code 2,
references that do not resolve, raise or return NaN, and its output paths."""

from __future__ import annotations

import json

import pytest

from tests.support.cli import run_cli
from tests.support.failing_references import one_line
from tests.support.sweeps import FIXED_TARGET
from workbench.cli import main


def test_simulate_and_sweep_refuse_a_reference_that_does_not_resolve(unresolved, tmp_path, capsys) -> None:
    spec, named, allowed = unresolved
    j = tmp_path / "m.json"
    assert main(["simulate", "--reference", spec, "--duration", "0.1", "--json", str(j)]) == 2
    err = one_line(capsys.readouterr().err)
    assert named in err and allowed in err and not j.exists(), err
    out = tmp_path / "sweep"
    assert main(["sweep", *FIXED_TARGET,
                 "--reference", spec, "--family", "payload_mass", "--duration", "0.1", "--out", str(out)]) == 2
    err = one_line(capsys.readouterr().err)
    assert named in err and allowed in err and not out.exists(), err


# ------------------------------------------------------------------------------ two outputs on one path
def test_simulate_refuses_two_outputs_on_one_path_and_an_output_on_its_input(failing_refs, tmp_path, monkeypatch,
                                                                            capsys) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "s.toml"
    cfg.write_text("[scenario]\nduration_s = 0.1\n")
    cases = [(["--trace", "x.npz", "--json", "x.npz"], ("--json", "--trace", "same file")),
             (["--trace", "x.npz", "--json", f"../{tmp_path.name}/x.npz"], ("--json", "--trace", "same file")),
             (["--json", str(cfg), "--config", str(cfg)], ("--json", "--config")),
             (["--reference", f"{failing_refs}:Raise0", "--trace", str(failing_refs)], ("--trace", "--reference"))]
    src = failing_refs.read_bytes()
    for argv, words in cases:
        assert main(["simulate", "--duration", "0.1", *argv]) == 2, argv
        err = one_line(capsys.readouterr().err)
        assert all(w in err for w in words), err
    assert not (tmp_path / "x.npz").exists() and failing_refs.read_bytes() == src
    assert cfg.read_text() == "[scenario]\nduration_s = 0.1\n"


# ---------------------------------------------------------------------- rows 17, 19: what a failing reference says
def test_simulate_a_reference_returning_nan_fails_like_one_that_raises(failing_refs, tmp_path, capsys) -> None:
    j = tmp_path / "m.json"
    assert main(["simulate", "--reference", f"{failing_refs}:NaNAtHalf", "--duration", "1", "--json", str(j)]) == 1
    m = json.loads(j.read_text())
    assert m["status"] == "failed" and "non-finite" in m["reason"] and "nan" in m["reason"], m["reason"]
    assert "t = 0.500 s" in m["reason"] and m["peak_q2_rad"] is not None  # the half second before it is kept
    for name, during, line in (("Raise0", "__call__", 12), ("RaiseInReset", "reset()", 17),
                               ("CtorFails", "its constructor", 25)):
        assert main(["simulate", "--reference", f"{failing_refs}:{name}", "--duration", "0.2", "--json", str(j)]) == 1
        reason = json.loads(j.read_text())["reason"]
        assert f"raised in {during}" in reason and f"({failing_refs.name}:{line})" in reason, reason
    capsys.readouterr()


def test_simulate_writes_metrics(tmp_path) -> None:
    out = tmp_path / "m.json"
    assert main(["simulate", "--reference", "sine", "--q2-0", "0.1", "--duration", "1", "--json", str(out)]) == 0
    m = json.loads(out.read_text())
    assert m["reference"] == "sine" and m["scenario"]["duration_s"] == 1.0 and m["status"] == "ok"


@pytest.mark.parametrize("args, word", [
    (["simulate", "--q2-0", "abc"], "abc"),
    (["simulate", "--q2-0", "7"], "7"),
    (["simulate", "--mode", "active"], "active"),
    (["simulate", "--duration", "-1"], "-1"),
    (["simulate", "--reference", "nope"], "nope"),
    (["simulate", "--limits", "lab"], "lab"),
])
def test_bad_values_one_line_exit_2(args, word) -> None:
    r = run_cli(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]


def test_bad_config_file(tmp_path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("mode = 'sideways'\n")
    out = tmp_path / "m.json"
    r = run_cli("simulate", "--config", str(cfg), "--json", str(out))
    assert r.returncode == 2 and "sideways" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_reference_returning_the_wrong_shape_is_refused(tmp_path) -> None:
    f = tmp_path / "three.py"
    f.write_text("class Three:\n    def reset(self, scenario):\n        pass\n"
                 "    def __call__(self, t, q, qdot):\n        return (0.1, 0.2, 0.3)\n")
    out = tmp_path / "m.json"
    r = run_cli("simulate", "--reference", f"{f}:Three", "--duration", "0.5", "--json", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "shape" in lines[0] and "Three" in lines[0]
    assert not out.exists()


def test_user_reference_from_a_file_runs(tmp_path) -> None:
    f = tmp_path / "lab.py"
    f.write_text("import math\n\nclass Lab:\n    rate_hz = 20\n\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        a = 0.3 * math.sin(2.535 * t)\n        return a, a\n")
    out = tmp_path / "m.json"
    assert main(["simulate", "--reference", f"{f}:Lab", "--duration", "2", "--json", str(out)]) == 0
    m = json.loads(out.read_text())
    assert m["status"] == "ok" and m["task1"]["y_e_max_mm"] <= 0.5


def test_outputs_are_checked_before_the_run(tmp_path, capsys, monkeypatch) -> None:
    """A folder, an empty path, a missing parent or an unwritable place for --json/--trace: refused up front."""
    from workbench.sim.runner import Episode

    def no_run(*args, **kwargs):
        raise AssertionError("the episode ran before its outputs were checked")

    monkeypatch.setattr(Episode, "run", no_run)
    for args in (["--json", str(tmp_path)], ["--trace", str(tmp_path)], ["--json", ""],
                 ["--json", str(tmp_path / "none" / "m.json")], ["--trace", "/proc/t.npz"]):
        try:
            code = main(["simulate", "--duration", "0.01", *args])
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and args[0] in err[0], (args, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_reference_that_raises_gives_its_status_line_and_exit_1(tmp_path) -> None:
    f = tmp_path / "boom.py"
    f.write_text("class Boom:\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        if t > 0.02:\n            raise RuntimeError('boom')\n"
                 "        return 0.0, 0.0\n\n\n"
                 "class BoomInReset:\n    def reset(self, scenario):\n        raise OSError('no data')\n\n"
                 "    def __call__(self, t, q, qdot):\n        return 0.0, 0.0\n")
    out = tmp_path / "m.json"
    r = run_cli("simulate", "--reference", f"{f}:Boom", "--duration", "0.1", "--json", str(out))
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    first = r.stdout.splitlines()[0]
    assert first == ("Boom: status failed (reference Boom raised in __call__: RuntimeError: boom (boom.py:7) "
                     "at t = 0.021 s)")
    m = json.loads(out.read_text())
    assert m["status"] == "failed" and "boom.py:7" in m["reason"]
    r = run_cli("simulate", "--reference", f"{f}:BoomInReset", "--duration", "0.1")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stdout.splitlines()[0] == ("BoomInReset: status failed (reference BoomInReset raised in reset(): "
                                        "OSError: no data (boom.py:13))")


def test_simulate_json_records_the_scenario_and_the_saturation(tmp_path) -> None:
    out = tmp_path / "m.json"
    assert main(["simulate", "--reference", "hold", "--duration", "0.2", "--seed", "5", "--rate-limit", "0.8",
                 "--json", str(out)]) == 0
    m = json.loads(out.read_text())
    assert m["scenario"] == {"q2_0": 0.1, "duration_s": 0.2, "mode": "passive", "limits": "paper", "ref_min": -1.0,
                             "ref_max": 1.0, "rate_limit": 0.8, "accel_limit": 10.0, "seed": 5,
                             "platform_force_N": 20.0, "platform_torque_Nm": 2.0}
    assert m["limits"]["wrench_saturated_fraction"] == 0.0 == m["limits"]["any_saturated_fraction"]
