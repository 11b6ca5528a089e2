"""The scenario (:mod:`workbench.scenario`): its validation and strict reading of scenario files."""

import pytest

from workbench.errors import ScenarioError
from workbench.scenario import Scenario


def test_scenario_validation(tmp_path) -> None:
    with pytest.raises(ScenarioError, match="mode"):
        Scenario(mode="active")
    with pytest.raises(ScenarioError, match="q2_0"):
        Scenario(q2_0=3.0)
    f = tmp_path / "s.toml"
    f.write_text("[scenario]\nq2_0 = 0.05\nduration_s = 3.0\nlimits = 'hardware'\n")
    sc = Scenario.from_toml(f)
    assert sc.q2_0 == 0.05 and sc.limits == "hardware"
    f.write_text("q2_0 = 0.05\nbogus = 1\n")
    with pytest.raises(ScenarioError, match="bogus"):
        Scenario.from_toml(f)


@pytest.mark.parametrize("content, word", [
    (b"[scenario]\nq2_0 = 0.05\n[other]\nq2_0 = 0.2\n", "unknown top-level key 'other'"),
    (b"duration_s = 2.0\n[scenario]\nq2_0 = 0.05\n", "'duration_s' (a scenario key: move it into [scenario])"),
    (b"[senario]\nq2_0 = 0.05\n", "unknown table [senario] (did you mean 'scenario'?)"),
    (b"[scenario]\nduraton_s = 2.0\n", "unknown scenario key 'duraton_s' (did you mean 'duration_s'?)"),
    (b"scenario = 'x'\n", "scenario = 'x': expected a [scenario] table"),
    (b"mode = 'pasive'\n", "mode = 'pasive' (did you mean 'passive'?)"),
    (b"q2_0 = 0.1\n\xff\xfe\n", "is not UTF-8 text"),
])
def test_scenario_files_are_read_strictly(tmp_path, content, word) -> None:
    f = tmp_path / "s.toml"
    f.write_bytes(content)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(f)
    assert word in str(info.value) and str(f) in str(info.value)
    with pytest.raises(ScenarioError, match="is a folder"):
        Scenario.from_toml(tmp_path)
