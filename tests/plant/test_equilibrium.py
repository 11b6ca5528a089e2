"""The equilibria (:mod:`workbench.plant.equilibrium`): the bracketed root and the hanging equilibrium."""

import numpy as np
import pytest

from workbench.plant.model import Q2
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


# ---------------------------------------------------------------------- the hanging equilibrium's root finder
@pytest.mark.parametrize(("f", "lo", "hi", "root"), [
    (lambda x: x ** 3 - 2 * x - 5, 2.0, 3.0, None),  # Wallis's cubic
    (np.cos, 0.0, 3.0, np.pi / 2),
    (lambda x: np.exp(x) - 10.0, 0.0, 5.0, np.log(10.0)),
    (lambda x: np.arctan(x - 0.3), -10.0, 10.0, 0.3),
    (lambda x: np.sign(x - 0.1234) * 1.0, -1.0, 1.0, 0.1234),  # a jump: bisection's guarantee
], ids=["cubic", "cos", "exp", "atan", "step"])
def test_bracketed_root_is_brents(f, lo: float, hi: float, root: float | None) -> None:
    """Brent's method to 1e-14: the root scipy's brentq finds, and f changes sign there."""
    from scipy.optimize import brentq

    from workbench.plant.equilibrium import bracketed_root

    x = bracketed_root(lambda v: float(f(v)), lo, hi, xtol=1e-14)
    assert x == pytest.approx(brentq(lambda v: float(f(v)), lo, hi, xtol=1e-14), abs=2e-14)
    if root is not None:
        assert x == pytest.approx(root, abs=2e-14)
    assert float(f(x - 1e-13)) * float(f(x + 1e-13)) <= 0.0


def test_bracketed_root_refuses_an_unbracketed_interval() -> None:
    from workbench.plant.equilibrium import bracketed_root

    with pytest.raises(ValueError, match="same sign"):
        bracketed_root(lambda x: x * x + 1.0, -1.0, 1.0)
    assert bracketed_root(lambda x: x, 0.0, 1.0) == 0.0  # a root at an end


def test_hanging_equilibrium_is_where_gravity_leaves_q2_alone() -> None:
    ep = Episode(Scenario())
    g = ep.plant.gravity(ep.q_eq)
    assert abs(g[Q2]) < 1e-12 * max(1.0, float(np.abs(g).max()))
    assert abs(ep.q_eq[Q2]) < 0.2
