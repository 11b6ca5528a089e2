"""The closed-form reduced swing (C1) is the RNEA-based one: the same functions, the same interval map, and
its oscillation energy (C2) is conserved where the elbows are frozen and zero at the posture's equilibrium."""

import casadi as ca
import numpy as np
import pytest

from baselines.trajopt.compact import ANGLES, CompactSwing, basis
from baselines.trajopt.lqr import planar_swing
from baselines.trajopt.ocp import OCPSettings


@pytest.fixture(scope="module")
def models() -> tuple:
    swing = planar_swing()
    return swing, CompactSwing(swing)


def test_the_basis_holds_one_angle_of_each_pair() -> None:
    assert len(ANGLES) == 13 and len(set(ANGLES)) == 13
    assert not any(tuple(-n for n in a) in ANGLES for a in ANGLES)
    r = np.array([0.3, -0.2, 0.5])
    assert np.allclose(np.array(basis(ca.DM(r))).ravel(), basis(r).ravel(), atol=1e-15)


def test_the_closed_form_equals_the_rnea_model_off_the_fitting_grid(models: tuple) -> None:
    swing, cs = models
    rng = np.random.default_rng(7)
    for r in rng.uniform(-1.5, 1.5, (40, 3)):
        assert np.allclose(np.array(cs.row(r)).ravel(), np.array(swing.row(r)).ravel(), rtol=0, atol=1e-10)
        assert float(cs.g2(r)) == pytest.approx(-float(swing.p2dot(r, np.zeros(3))), abs=1e-9)
        assert float(cs.V(r)) - float(cs.V(np.zeros(3))) == pytest.approx(
            float(swing.V(r)) - float(swing.V(np.zeros(3))), abs=1e-9)


def test_its_interval_map_is_the_ocps_to_rounding(models: tuple) -> None:
    swing, cs = models
    st = OCPSettings()
    F = swing.interval_function(st, st.accel_limit)
    Fc = cs.interval_function(st.interval_s, st.substeps, st.accel_limit)
    rng = np.random.default_rng(3)
    for _ in range(30):
        x, u = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 2)
        assert np.allclose(np.array(Fc(x, u)).ravel(), np.array(F(x, u)[0]).ravel(), rtol=0, atol=1e-12)


def test_at_rest_the_oscillation_energy_is_the_work_of_the_rnea_gravity_torque(models: tuple) -> None:
    """(C2) at ``p2 = 0`` is ``int_{q2_eq}^{q2} g2``: checked by quadrature of the RNEA model's ``g2``."""
    swing, cs = models
    for q5, q7, q2 in ((0.0, 0.0, 0.5), (0.7, -0.4, -0.6), (-0.9, 0.8, 0.9)):
        q2_eq = _equilibrium(cs, q5, q7)
        s = np.linspace(q2_eq, q2, 2001)
        g2 = np.array([-float(swing.p2dot(np.array([x, q5, q7]), np.zeros(3))) for x in s])
        work = float(np.sum((g2[1:] + g2[:-1]) / 2 * np.diff(s)))
        assert float(cs.oscillation_energy(ca.DM([q2, q5, q7]), 0.0)) == pytest.approx(work, rel=1e-6)
        # and the kinetic part is p2^2 / (2 M[q2,:] B[:,0])
        p2 = 3.0
        row0 = float(np.array(swing.row(np.array([q2, q5, q7]))).ravel()[0])
        assert float(cs.oscillation_energy(ca.DM([q2, q5, q7]), p2)) == pytest.approx(work + p2 * p2 / (2 * row0),
                                                                                     rel=1e-6)


def _equilibrium(cs: CompactSwing, q5: float, q7: float) -> float:
    q2 = ca.SX.sym("q2")
    root = ca.rootfinder("root", "newton", ca.Function("g", [q2], [cs.g2(ca.vertcat(q2, q5, q7))]))
    return float(root(0.0))


def test_the_oscillation_energy_is_zero_at_the_postures_equilibrium(models: tuple) -> None:
    _, cs = models
    for q5, q7 in ((0.0, 0.0), (0.7, -0.4), (-0.9, 0.8)):
        q2_eq = _equilibrium(cs, q5, q7)
        E = float(cs.oscillation_energy(ca.DM([q2_eq, q5, q7]), 0.0))
        assert E == pytest.approx(0.0, abs=1e-9)
        assert float(cs.oscillation_energy(ca.DM([q2_eq + 0.2, q5, q7]), 0.0)) > 0.1
