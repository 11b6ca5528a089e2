"""The Reference protocol, the limiter and the registry."""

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
