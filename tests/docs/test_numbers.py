"""The README's front door: its size, its commands, and every number it and the docs quote.

Numbers sit in ``<!-- numbers:NAME -->`` blocks filled by ``docs/gen_numbers.py`` from
``docs/numbers.json``; that file is checked against the shipped artefacts it was generated from.
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

from workbench.compare import DEFAULT_REFERENCES
from workbench.paper import INITIAL_ANGLES
from workbench.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _gen():
    spec = importlib.util.spec_from_file_location("gen_numbers", ROOT / "docs" / "gen_numbers.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_blocks_match_numbers_and_artefacts() -> None:
    gen = _gen()
    numbers = json.loads((ROOT / "docs" / "numbers.json").read_text())
    assert gen.problems(numbers) == []


def test_compare_numbers_are_of_the_default_comparison() -> None:
    rows = json.loads((ROOT / "docs" / "numbers.json").read_text())["compare"]["rows"]
    assert {r["reference"] for r in rows} == set(DEFAULT_REFERENCES)
    assert {r["q2_0"] for r in rows} == set(INITIAL_ANGLES)
    assert all(r["status"] == "ok" for r in rows)


def test_readme_is_a_front_door() -> None:
    assert len(README.encode()) <= 10_000
    assert "<!-- numbers:compare-table -->" in README
    # the test command is the one CI runs (CI spells pip as `python -m pip`, the same program)
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci.replace("python -m pip ", "pip ") in README
    assert "pip install torch==2.13.0 -e . && workbench compare" in README
    for ref in ("energy", "trajopt"):
        assert f"--reference {ref}" in README


def test_readme_scenario_matches_the_defaults() -> None:
    s = Scenario()
    stated = re.search(r"for (\S+) s\. The swing axis is passive, and every\nreference is shaped to "
                       r"\[(\S+), (\S+)\] rad, (\S+) rad/s and (\S+) rad/s\^2", README)
    assert stated, "the README's statement of the default scenario moved: update this test"
    assert tuple(float(v) for v in stated.groups()) == (s.duration_s, s.ref_min, s.ref_max, s.rate_limit,
                                                          s.accel_limit)
    assert s.mode == "passive"
