"""The command line as a user meets it: outputs, one-line errors with exit code 2."""

import json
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


COMMANDS = ("compare", "simulate", "validate", "view", "optimize", "train")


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
