"""The Reference protocol (:mod:`workbench.references.protocol`): the forms a sample may take."""

import numpy as np
import pytest

from workbench.references import (
    ReferenceProtocolError,
    normalise,
)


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
