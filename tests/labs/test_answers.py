"""The answers a lab records (:mod:`workbench.labs.answers`)."""

from __future__ import annotations

import json
import math

import numpy as np

from workbench.labs.answers import plain


def test_plain_answers() -> None:
    out = plain({"a": np.float64(1.5), "b": np.arange(3), "c": math.nan, (1, 2): object, "d": (1, "x")})
    assert out["a"] == 1.5 and out["b"] == [0, 1, 2] and out["c"] is None and out["d"] == [1, "x"]
    assert "__unserialisable__" in out["(1, 2)"]
    json.dumps(out)
