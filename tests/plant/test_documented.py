"""The plant against its documented values (:mod:`workbench.plant.documented`)."""

import pytest

from tests.support.models import edited_model
from workbench.plant.model import Plant


def test_the_shipped_model_and_its_documented_values_agree(plant: Plant) -> None:
    from workbench.plant.documented import compare_documented

    rows = compare_documented(plant)
    assert len(rows) >= 12 and all(r.ok for r in rows), [r.line() for r in rows if not r.ok]


@pytest.mark.parametrize("old, new, key", [
    ('mass="0.3" diaginertia', 'mass="3.0" diaginertia', "cable_mass_kg"),
    ('<body name="platform" pos="0 0 -1.0">', '<body name="platform" pos="0 0 -1.2">', "cable_length_m"),
    ('mass="4.0" diaginertia="0.0646 0.0646 0.0682"', 'mass="4.0" diaginertia="0.0646 0.0646 0.0782"',
     "platform_inertia_kgm2"),
    ('<joint name="q7" type="hinge" axis="0 0 1" range="-2.57 2.57"/>',
     '<joint name="q7" type="hinge" axis="0 0 1" range="-2.0 2.0"/>', "joint_ranges_rad"),
    ('<inertial pos="0.000281 0.011402 -0.029798" mass="0.5"', '<inertial pos="0.000281 0.011402 -0.029798" mass="0.6"',
     "link_masses_kg"),
])
def test_a_model_off_its_documented_values_is_reported(tmp_path, monkeypatch, old, new, key) -> None:
    from workbench.plant.documented import compare_documented

    monkeypatch.chdir(tmp_path)

    bad = {r.key: r for r in compare_documented(Plant.load(edited_model(tmp_path, (old, new)))) if not r.ok}
    assert key in bad, sorted(bad)
    assert "documented" in bad[key].line() and "%" in bad[key].line()
