"""The built-in references (:mod:`workbench.references.builtins`)."""

import numpy as np

from workbench.references import (
    Sine,
)


def test_sine_feedforward_is_the_derivative() -> None:
    s = Sine(0.7, 0.4, 1.0, ramp_s=1.0)
    h = 1e-6
    for t in (0.3, 0.99, 2.0):
        a, b, c = s(t - h, None, None), s(t, None, None), s(t + h, None, None)
        assert np.allclose((c["q"] - a["q"]) / (2 * h), b["qd"], atol=1e-6)
        assert np.allclose((c["qd"] - a["qd"]) / (2 * h), b["qdd"], atol=1e-5)
    assert np.allclose(s(0.0, None, None)["q"], 0) and np.allclose(s(0.0, None, None)["qd"], 0)
