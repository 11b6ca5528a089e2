"""The Reference protocol, the limiter and the registry."""

import math

import numpy as np
import pytest

from workbench.errors import ScenarioError
from workbench.references import (
    ElbowSample,
    Hold,
    ReferenceLimiter,
    ReferenceProtocolError,
    Sine,
    make,
    normalise,
    resolve,
)
from workbench.references.shaping import FastReferenceLimiter
from workbench.scenario import Scenario


def test_normalise_forms() -> None:
    assert np.allclose(normalise((0.1, 0.2)).q, [0.1, 0.2])
    s = normalise({"q": [0.1, 0.2], "qd": [1, 2]})
    assert np.allclose(s.qd, [1, 2]) and s.qdd is None
    s = normalise(((0.1, 0.2), (1, 2), (3, 4)))
    assert np.allclose(s.qdd, [3, 4])
    with pytest.raises(ReferenceProtocolError, match="shape"):
        normalise((1.0, 2.0, 3.0))
    with pytest.raises(ReferenceProtocolError, match="non-finite"):
        normalise((np.inf, 0))


@pytest.mark.parametrize("limiter", [ReferenceLimiter, FastReferenceLimiter])
def test_limiter_respects_bounds_and_rate(rng, limiter) -> None:
    sc = Scenario(rate_limit=1.2)
    lim = limiter(sc, 1e-3, np.zeros(2))
    prev = np.zeros(2)
    for _ in range(3000):
        cmd = lim.step(ElbowSample(rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-50, 50, 2)))
        q = cmd.q[[1, 3]]
        assert np.all(np.abs(q) <= 1.0)
        assert np.all(np.abs(q - prev) <= 1.2e-3 + 1e-15)
        assert np.all(np.abs(cmd.qd) <= 1.2)
        prev = q


def test_limiter_passes_consistent_feedforward() -> None:
    lim = ReferenceLimiter(Scenario(), 1e-3, np.zeros(2))
    cmd = lim.step(ElbowSample(np.array([0.0005, -0.0005]), np.array([0.5, -0.5]), np.array([2.0, -2.0])))
    assert np.allclose(cmd.qd[[1, 3]], [0.5, -0.5]) and np.allclose(cmd.qdd[[1, 3]], [2.0, -2.0])


def test_sine_feedforward_is_the_derivative() -> None:
    s = Sine(0.7, 0.4, 1.0, ramp_s=1.0)
    h = 1e-6
    for t in (0.3, 0.99, 2.0):
        a, b, c = s(t - h, None, None), s(t, None, None), s(t + h, None, None)
        assert np.allclose((c["q"] - a["q"]) / (2 * h), b["qd"], atol=1e-6)
        assert np.allclose((c["qd"] - a["qd"]) / (2 * h), b["qdd"], atol=1e-5)
    assert np.allclose(s(0.0, None, None)["q"], 0) and np.allclose(s(0.0, None, None)["qd"], 0)


def test_registry_resolves_builtins_and_module_paths(tmp_path) -> None:
    assert resolve("hold") is Hold
    assert resolve("workbench.references.builtins:Sine") is Sine
    f = tmp_path / "mine.py"
    f.write_text("class Mine:\n    def reset(self, scenario):\n        pass\n"
                 "    def __call__(self, t, q, qdot):\n        return (0.1, -0.1)\n")
    obj = make(f"{f}:Mine")
    assert obj(0.0, np.zeros(10), np.zeros(10)) == (0.1, -0.1)


def test_registry_refuses_bad_references(tmp_path) -> None:
    f = tmp_path / "bad.py"
    f.write_text("class NoCall:\n    def reset(self, scenario):\n        pass\n")
    with pytest.raises(ReferenceProtocolError, match="__call__"):
        make(f"{f}:NoCall")
    with pytest.raises(ReferenceProtocolError, match="unknown reference"):
        make("nope")
    with pytest.raises(ReferenceProtocolError, match="no class"):
        make(f"{f}:Missing")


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


@pytest.mark.parametrize("options, words", [
    ({"frequency_hz": -1}, ["'sine'", "frequency_hz = -1"]),
    ({"frequency_hz": float("nan")}, ["frequency_hz = nan"]),
    ({"frequency_hz": "abc"}, ["frequency_hz = 'abc'", "not a number"]),
    ({"phase_rad": float("nan")}, ["phase_rad = nan"]),
    ({"phase_rad": float("inf")}, ["phase_rad = inf"]),
    ({"amplitude_rad": 3}, ["amplitude_rad = 3"]),
    ({"freq": 1.0}, ["no option 'freq'", "did you mean 'frequency_hz'"]),
])
def test_reference_options_are_refused_by_name(options, words) -> None:
    with pytest.raises(ReferenceProtocolError) as info:
        make("sine", **options)
    assert all(w in str(info.value) for w in words), str(info.value)


def test_a_constructor_error_of_any_reference_names_it(tmp_path) -> None:
    f = tmp_path / "picky.py"
    f.write_text("class Picky:\n    def __init__(self, gain=1.0):\n"
                 "        if not gain > 0:\n            raise ValueError(f'gain = {gain!r}: must be > 0')\n"
                 "    def reset(self, scenario):\n        pass\n"
                 "    def __call__(self, t, q, qdot):\n        return 0.0, 0.0\n")
    with pytest.raises(ReferenceProtocolError, match=r"Picky.*gain = -2: must be > 0"):
        make(f"{f}:Picky", gain=-2)
    with pytest.raises(ReferenceProtocolError, match="did you mean 'hold'"):
        make("hodl")
    assert Sine(0.5, 0.3).w == pytest.approx(math.pi)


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
