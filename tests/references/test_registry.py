"""The reference registry (:mod:`workbench.references.registry`): builtins, module paths and files, options and
constructor errors."""

import math

import numpy as np
import pytest

from workbench.references import (
    Hold,
    ReferenceProtocolError,
    Sine,
    make,
    resolve,
)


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
