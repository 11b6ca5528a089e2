"""The command line as a user meets it: outputs, one-line errors with exit code 2."""

import json
import os
import subprocess
import sys

import pytest

from workbench.cli import main
from workbench.cli.main import command_modules


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)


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


COMMANDS = ("compare", "simulate", "validate", "view", "lab", "sweep", "optimize", "train")


def test_every_command_is_listed() -> None:
    assert sorted(name for name, _ in command_modules()) == sorted(COMMANDS)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help(cmd: str) -> None:
    r = run_cli(cmd, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: workbench {cmd} ")
    assert "options:" in r.stdout and r.stderr == ""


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


def test_unknown_and_abbreviated_flags_get_a_did_you_mean(capsys) -> None:
    for argv, hint in ((["simulate", "--refrence", "sine"], "did you mean --reference?"),
                       (["simulate", "--dur", "1"], "did you mean --duration?"),  # no silent prefix matching
                       (["simulat"], "did you mean 'simulate'?"),
                       (["simulate", "--mode", "pasive"], "did you mean 'passive'?")):
        with pytest.raises(SystemExit) as info:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1 and hint in err[0], err


def test_validate_reports_a_model_off_its_documented_values(tmp_path) -> None:
    """A 10x cable mass: the model loads (its structure is right) but validate says which values disagree, exit 1."""
    from workbench.paths import default_model_path

    model = tmp_path / "heavy.xml"
    model.write_text(default_model_path().read_text().replace('mass="0.3" diaginertia', 'mass="3.0" diaginertia', 1))
    out = tmp_path / "v.json"
    env = {**os.environ, "WORKBENCH_MODEL": str(model)}
    r = subprocess.run([sys.executable, "-m", "workbench", "validate", "--json", str(out)], capture_output=True,
                       text=True, env=env, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    mismatch = [line for line in r.stdout.splitlines() if "MISMATCH" in line]
    assert any("cable mass [cable_mass_kg]: model 3 kg, documented 0.3 kg" in line for line in mismatch), r.stdout
    doc = json.loads(out.read_text())["documented"]
    assert doc["ok"] is False and doc["values"]["cable_mass_kg"]["model"] == [3.0]
    assert doc["values"]["platform_mass_kg"]["ok"] is True


def test_a_model_with_a_motor_missing_is_refused_by_every_command(tmp_path) -> None:
    from workbench.paths import default_model_path

    model = tmp_path / "x.xml"
    model.write_text(default_model_path().read_text().replace('<motor name="m10" joint="q10" forcerange="-9 9"/>', ""))
    env = {**os.environ, "WORKBENCH_MODEL": str(model)}
    for cmd in (["simulate", "--duration", "0.1"], ["validate"]):
        r = subprocess.run([sys.executable, "-m", "workbench", *cmd], capture_output=True, text=True, env=env,
                           cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "missing m10" in lines[0] and str(model) in lines[0]
