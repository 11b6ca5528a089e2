"""The validation studies (:mod:`workbench.analysis.validation`): the decoupling sweep."""

from workbench.analysis.validation import decoupling


def test_decoupling_sweep() -> None:
    """controller.md: task-1 error at numerical level with the projection, far larger without."""
    r = decoupling()
    assert r["with_projection_y_e_max_mm"] <= 0.5
    assert r["with_projection_orientation_max_mrad"] <= 2.0
    assert r["ratio"] >= 50
