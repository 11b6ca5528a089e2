"""The command line (:mod:`workbench.cli.main`): every command listed, help, did-you-mean, bad options and scenario
keys refused in one line before any simulation, and the parser imports nothing heavy."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass

import pytest

from tests.support.cli import run_cli
from workbench.cli import main
from workbench.cli.main import command_modules
from workbench.paths import default_model_path


@dataclass(frozen=True)
class Bad:
    argv: str
    word: str  # must appear in the one line of stderr
    toml: str | None = None
    model: tuple[str, str] | None = None
    raw: bytes | None = None  # the scenario file's bytes, when not text


SCENARIO_KEYS = [  # (TOML line, the word the message must name)
    ("q2_0 = 'abc'", "abc"), ("q2_0 = 3.0", "3.0"), ("q2_0 = nan", "nan"), ("q2_0 = inf", "inf"),
    ("q2_0 = true", "True"), ("duration_s = 0", "0"), ("duration_s = -1", "-1"), ("duration_s = 601", "601"),
    ("duration_s = nan", "nan"), ("duration_s = [1]", "[1]"), ("mode = 'active'", "active"), ("mode = 1", "1"),
    ("limits = 'lab'", "lab"), ("ref_min = -3.0", "-3.0"), ("ref_max = 3.0", "3.0"),
    ("ref_min = 0.5\nref_max = 0.2", "0.5"), ("ref_min = nan", "nan"), ("rate_limit = 0", "0"),
    ("rate_limit = -1.0", "-1.0"), ("rate_limit = nan", "nan"), ("rate_limit = -inf", "-inf"),
    ("rate_limit = 'fast'", "fast"), ("accel_limit = 0", "0"), ("accel_limit = -inf", "-inf"),
    ("accel_limit = nan", "nan"), ("accel_limit = 'hard'", "hard"),
    ("seed = -1", "-1"), ("seed = 1.5", "1.5"), ("seed = 'a'", "a"),
    ("seed = true", "True"), ("platform_force_N = 0", "0"), ("platform_force_N = inf", "inf"),
    ("platform_force_N = 1e4", "10000"), ("platform_torque_Nm = -1", "-1"), ("platform_torque_Nm = nan", "nan"),
    ("bogus = 1", "bogus"), ("duraton_s = 2", "did you mean 'duration_s'"),
    ("Q2_0 = 0.1", "did you mean 'q2_0'"),
]


CASES: list[Bad] = [
    # ---------------------------------------------------------------- simulate: scenario options
    Bad("simulate --q2-0 abc", "abc"), Bad("simulate --q2-0 7", "7"), Bad("simulate --q2-0 nan", "nan"),
    Bad("simulate --q2-0 inf", "inf"), Bad("simulate --q2-0 -inf", "-inf"), Bad("simulate --q2-0 ''", "''"),
    Bad("simulate --duration -1", "-1"), Bad("simulate --duration 0", "0"), Bad("simulate --duration 601", "601"),
    Bad("simulate --duration nan", "nan"), Bad("simulate --duration inf", "inf"),
    Bad("simulate --duration abc", "abc"),
    Bad("simulate --mode active", "active"), Bad("simulate --mode ''", "''"),
    Bad("simulate --mode pasive", "did you mean 'passive'"), Bad("simulate --limits lab", "lab"),
    Bad("simulate --rate-limit 0", "0"), Bad("simulate --rate-limit -1", "-1"),
    Bad("simulate --rate-limit nan", "nan"), Bad("simulate --rate-limit -inf", "-inf"),
    Bad("simulate --rate-limit abc", "abc"),
    Bad("simulate --accel-limit 0", "0"), Bad("simulate --accel-limit -5", "-5"),
    Bad("simulate --accel-limit nan", "nan"),
    Bad("simulate --accel-limit abc", "abc"),
    Bad("simulate --seed -1", "-1"), Bad("simulate --seed 1.5", "1.5"), Bad("simulate --seed abc", "abc"),
    # ---------------------------------------------------------------- simulate: the scenario file
    Bad("simulate --config {tmp}/missing.toml", "missing.toml"), Bad("simulate --config {dir}", "folder"),
    Bad("simulate --config ''", "''"), Bad("simulate --config {cfg}", "not valid TOML", toml="q2_0 = = 1"),
    Bad("simulate --config {cfg}", "UTF-8", raw=b"q2_0 = 0.1\n# \xff\xfe\n"),
    Bad("simulate --config {cfg}", "other", toml="[scenario]\nq2_0 = 0.1\n[other]\nq2_0 = 0.2\n"),
    Bad("simulate --config {cfg}", "duration_s", toml="duration_s = 2.0\n[scenario]\nq2_0 = 0.1\n"),
    Bad("simulate --config {cfg}", "did you mean 'scenario'", toml="[senario]\nq2_0 = 0.1\n"),
    Bad("simulate --config {cfg}", "scenario", toml="scenario = 1\n"),
    Bad("simulate --config {cfg}", "did you mean 'duration_s'", toml="[scenario]\nduraton_s = 2.0\n"),
    *[Bad("simulate --config {cfg}", word, toml=f"[scenario]\n{line}\n") for line, word in SCENARIO_KEYS],
    *[Bad("simulate --config {cfg}", word, toml=f"{line}\n") for line, word in SCENARIO_KEYS[:3]],
    # ---------------------------------------------------------------- simulate: the reference
    Bad("simulate --reference nope", "nope"), Bad("simulate --reference ''", "''"),
    Bad("simulate --reference hodl", "did you mean 'hold'"),
    Bad("simulate --reference {tmp}/none.py:Lab", "none.py"),
    Bad("simulate --reference no_such_module_xyz:Lab", "no_such_module_xyz"),
    Bad("simulate --reference workbench.references.builtins:Nope", "Nope"),
    Bad("simulate --reference sine --ref-opt frequency_hz", "frequency_hz"),
    Bad("simulate --reference sine --ref-opt =1", "=1"),
    Bad("simulate --reference sine --ref-opt frequency_hz=-1", "frequency_hz = -1"),
    Bad("simulate --reference sine --ref-opt frequency_hz=0", "frequency_hz = 0"),
    Bad("simulate --reference sine --ref-opt frequency_hz=nan", "frequency_hz = nan"),
    Bad("simulate --reference sine --ref-opt frequency_hz=inf", "frequency_hz = inf"),
    Bad("simulate --reference sine --ref-opt frequency_hz=abc", "frequency_hz = 'abc'"),
    Bad("simulate --reference sine --ref-opt amplitude_rad=5", "amplitude_rad = 5"),
    Bad("simulate --reference sine --ref-opt phase_rad=nan", "phase_rad = nan"),
    Bad("simulate --reference sine --ref-opt ramp_s=-1", "ramp_s = -1"),
    Bad("simulate --reference sine --ref-opt freq=1", "did you mean 'frequency_hz'"),
    Bad("simulate --reference hold --ref-opt q5=abc", "q5 = 'abc'"),
    Bad("simulate --reference energy --ref-opt target_amplitude_rad=-1", "target_amplitude_rad = -1"),
    Bad("simulate --reference energy --ref-opt target_amplitude_rad=nan", "target_amplitude_rad = nan"),
    Bad("simulate --reference energy --ref-opt target_amplitude_rad=abc", "target_amplitude_rad = 'abc'"),
    Bad("simulate --reference energy --ref-opt phase_deg=999", "phase_deg = 999"),
    Bad("simulate --reference energy --ref-opt final_lead=-1", "final_lead = -1"),
    # ---------------------------------------------------------------- simulate: outputs (checked before the run)
    Bad("simulate --json {dir}", "folder"), Bad("simulate --json ''", "''"),
    Bad("simulate --json {tmp}/no/such/m.json", "does not exist"), Bad("simulate --json /proc/m.json", "/proc"),
    Bad("simulate --trace {dir}", "folder"), Bad("simulate --trace ''", "''"),
    Bad("simulate --trace {tmp}/no/such/t.npz", "does not exist"), Bad("simulate --trace /proc/t.npz", "/proc"),
    # ---------------------------------------------------------------- simulate: flags
    Bad("simulate --refrence sine", "did you mean --reference"), Bad("simulate --dur 1", "did you mean --duration"),
    Bad("simulate --q2_0 0.1", "did you mean --q2-0"), Bad("simulate extra", "extra"),
    Bad("simulat", "did you mean 'simulate'"), Bad("--verison", "--verison"),
    # ---------------------------------------------------------------- the model (WORKBENCH_MODEL), checked on load
    Bad("simulate", "m10", model=('<motor name="m10" joint="q10" forcerange="-9 9"/>', "")),
    Bad("simulate", "q6", model=('<motor name="m5" joint="q5"', '<motor name="m5" joint="q6"')),
    Bad("simulate", "qx", model=('<joint name="q3" type="hinge" axis="1 0 0"/>',
                                 '<joint name="qx" type="hinge" axis="1 0 0"/>')),
    Bad("simulate", "q2", model=('<joint name="q2" type="hinge" axis="0 1 0"/>',
                                 '<joint name="q2" type="hinge" axis="1 0 0"/>')),
    Bad("simulate", "slide", model=('<joint name="q4" type="hinge"', '<joint name="q4" type="slide"')),
    Bad("simulate", "F_y", model=('gear="0 1 0 0 0 0"', 'gear="1 0 0 0 0 0"')),
    Bad("simulate", "m7", model=('<motor name="m7" joint="q7" forcerange="-39 39"/>',
                                 '<motor name="m7" joint="q7" forcerange="-39 39" gear="2"/>')),
    Bad("simulate", "m8", model=('<motor name="m8" joint="q8" forcerange="-9 9"/>',
                                 '<motor name="m8" joint="q8"/>')),
    Bad("simulate", "m9", model=('<motor name="m9" joint="q9" forcerange="-9 9"/>',
                                 '<motor name="m9" joint="q9" forcerange="-39 39"/>')),
    Bad("simulate", "ctrlrange", model=('<motor name="m4" joint="q4" forcerange="-39 39"/>',
                                        '<motor name="m4" joint="q4" forcerange="-39 39" ctrlrange="-1 1"/>')),
    Bad("simulate", "end_effector", model=('<site name="end_effector"', '<site name="tool"')),
    Bad("simulate", "platform_site", model=('<site name="platform_site" pos="0 0 0" size="0.02"/>', "")),
    Bad("simulate", "home", model=('<key name="home"', '<key name="rest"')),
    Bad("simulate", "sam.xml", model=("<mujoco ", "<mujoko ")),
    # ---------------------------------------------------------------- validate
    Bad("validate --json {dir}", "folder"), Bad("validate --json ''", "''"),
    Bad("validate --json {tmp}/no/such/v.json", "does not exist"), Bad("validate --json /proc/v.json", "/proc"),
    Bad("validate --seed -1", "-1"), Bad("validate --seed abc", "abc"), Bad("validate --seed 0.5", "0.5"),
    Bad("validate --tolerance 0", "0"), Bad("validate --tolerance -1", "-1"),
    Bad("validate --tolerance nan", "nan"), Bad("validate --tolerance 2", "2"),
    Bad("validate --jsn x.json", "did you mean --json"),
    Bad("validate", "m10", model=('<motor name="m10" joint="q10" forcerange="-9 9"/>', "")),
    # ---------------------------------------------------------------- view (refused before the display is looked for)
    Bad("view --speed 0", "0"), Bad("view --speed nan", "nan"), Bad("view --speed abc", "abc"),
    Bad("view --q2-0 7", "7"), Bad("view --reference nope", "nope"),
    Bad("view --reference sine --ref-opt frequency_hz=-1", "frequency_hz = -1"),
    Bad("view --config {dir}", "folder"), Bad("view --sped 2", "did you mean --speed"),
    # ---------------------------------------------------------------- compare
    Bad("compare --q2-0 7", "7"), Bad("compare --q2-0 nan", "nan"), Bad("compare --duration 0", "0"),
    Bad("compare --mode active", "active"), Bad("compare --limits lab", "lab"), Bad("compare --jobs 0", "0"),
    Bad("compare --jobs abc", "abc"), Bad("compare --jobs 65", "65"), Bad("compare --seed -1", "-1"),
    Bad("compare --config {dir}", "folder"), Bad("compare --config {cfg}", "lab", toml="limits = 'lab'\n"),
    Bad("compare --config {cfg}", "did you mean 'duration_s'", toml="[scenario]\nduraton_s = 2.0\n"),
    Bad("compare --out {file}", "file"), Bad("compare --out {tmp}/o --json {dir}", "folder"),
    Bad("compare --refernce sine", "did you mean --reference"), Bad("compare --no-rend", "did you mean --no-render"),
    # ---------------------------------------------------------------- optimize
    Bad("optimize --q2-0 7", "7"), Bad("optimize --duration nan", "nan"), Bad("optimize --mode paper", "paper"),
    Bad("optimize --limits lab", "lab"), Bad("optimize --config {dir}", "folder"),
    Bad("optimize --config {cfg}", "bogus", toml="bogus = 1\n"), Bad("optimize --forse", "did you mean --force"),
    # ---------------------------------------------------------------- train
    Bad("train ppo", "ppo"), Bad("train sac --steps 0", "0"), Bad("train sac --steps abc", "abc"),
    Bad("train sac --gamma 2", "2"), Bad("train sac --gamma nan", "nan"), Bad("train sac --net abc", "abc"),
    Bad("train sac --net 0,256", "0,256"), Bad("train sac --q2-0-range 1,0", "1,0"),
    Bad("train sac --eval-q2-0 x", "x"), Bad("train sac --seed -1", "-1"), Bad("train sac --rand-mass 0.6", "0.6"),
    Bad("train sac --noise-q nan", "nan"), Bad("train sac --reward fast", "fast"),
    Bad("train sac --learning-rate inf", "inf"), Bad("train sac --stepz 10", "did you mean --steps"),
]


def _id(case: Bad) -> str:
    extra = case.toml or (case.raw and "raw") or (case.model and f"model:{case.model[0][:30]}") or ""
    return f"{case.argv} {extra}".strip().replace("\n", " ")


@pytest.fixture(autouse=True)
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any closed-loop step fails the row: bad input must be refused before a simulation starts."""
    from workbench.sim.closed_loop import ClosedLoop

    def refuse(*args, **kwargs):
        raise AssertionError("a simulation ran before the bad input was refused")

    monkeypatch.setattr(ClosedLoop, "advance", refuse)
    monkeypatch.setattr(ClosedLoop, "step", refuse)


def _argv(case: Bad, tmp_path, monkeypatch) -> list[str]:
    folder = tmp_path / "a_folder"
    folder.mkdir()
    plain = tmp_path / "a_file"
    plain.write_text("x")
    cfg = tmp_path / "c.toml"
    if case.raw is not None:
        cfg.write_bytes(case.raw)
    elif case.toml is not None:
        cfg.write_text(case.toml)
    if case.model is not None:
        old, new = case.model
        text = default_model_path().read_text()
        assert old in text, old
        model = tmp_path / "sam.xml"
        model.write_text(text.replace(old, new, 1))
        monkeypatch.setenv("WORKBENCH_MODEL", str(model))
    text = case.argv.format(tmp=tmp_path, cfg=cfg, dir=folder, file=plain)
    return shlex.split(text)


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_bad_input_is_refused_in_one_line(case: Bad, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # nothing lands in the repository
    argv = _argv(case, tmp_path, monkeypatch)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert case.word in lines[0], lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "reports").exists()  # nothing written for a refused command


COMMANDS = ("compare", "simulate", "validate", "view", "lab", "sweep", "optimize", "train")


def test_every_command_is_listed() -> None:
    assert sorted(name for name, _ in command_modules()) == sorted(COMMANDS)


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help(cmd: str) -> None:
    r = run_cli(cmd, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: workbench {cmd} ")
    assert "options:" in r.stdout and r.stderr == ""


def test_unknown_and_abbreviated_flags_get_a_did_you_mean(capsys) -> None:
    for argv, hint in ((["simulate", "--refrence", "sine"], "did you mean --reference?"),
                       (["simulate", "--dur", "1"], "did you mean --duration?"),  # no silent prefix matching
                       (["simulat"], "did you mean 'simulate'?"),
                       (["simulate", "--mode", "pasive"], "did you mean 'passive'?")):
        with pytest.raises(SystemExit) as info:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1 and hint in err[0], err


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


#: what starting the command line must not import (seconds of start-up each)
HEAVY = ("torch", "gymnasium", "casadi", "numba")


def _imported_by(code: str) -> dict[str, bool]:
    probe = code + f"\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))\n"
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_importing_the_cli_and_building_its_parser_imports_nothing_heavy() -> None:
    loaded = _imported_by("import importlib\nimportlib.import_module('workbench.cli.main').build_parser()")
    assert not any(loaded.values()), loaded


def test_every_commands_help_imports_nothing_heavy() -> None:
    code = """
import contextlib, importlib, io
main = importlib.import_module('workbench.cli.main')
names = [name for name, _ in main.command_modules()]
assert {'compare', 'simulate', 'validate', 'view', 'optimize', 'train'} <= set(names), names
for argv in [['--help']] + [[name, '--help'] for name in names]:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main.main(argv)
        except SystemExit as exc:
            assert exc.code == 0, (argv, exc.code)
"""
    loaded = _imported_by(code)
    assert not any(loaded.values()), loaded
