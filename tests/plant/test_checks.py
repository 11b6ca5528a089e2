"""The model checks (:mod:`workbench.plant.checks`): a model of the wrong structure, or whose home pose is singular
for task 1, is refused in one line."""

from __future__ import annotations

import pytest

from tests.support.failing_references import one_line
from tests.support.models import edited_model
from workbench.cli import main
from workbench.paths import default_model_path
from workbench.plant.model import Plant

# ------------------------------------------------------------------------------ a singular home pose
HOME = '<key name="home" qpos="0 0 0 0 0 0 0 1.5707963267948966 1.5707963267948966 0"/>'


@pytest.mark.parametrize("home, word", [
    ("0 0 0 0 0 0 0 0 0 0", "rank 4 of 5"),  # the arm stretched straight down: task 1 loses a row
    ("0 0 0 0 0 0 0 1.5707963267948966 0 0", "q3, q8, q9, q10"),  # the wrist straight: q8 and q10 line up
])
def test_a_model_whose_home_pose_is_singular_for_task_1_is_refused_in_one_line(home, word, tmp_path, monkeypatch,
                                                                              capsys) -> None:
    text = default_model_path().read_text()
    assert HOME in text
    model = tmp_path / "stretched.xml"
    model.write_text(text.replace(HOME, f'<key name="home" qpos="{home}"/>'))
    monkeypatch.setenv("WORKBENCH_MODEL", str(model))
    j = tmp_path / "m.json"
    for argv in (["validate", "--json", str(j)], ["simulate", "--duration", "0.1", "--json", str(j)]):
        assert main(argv) == 2, argv
        err = one_line(capsys.readouterr().err)
        assert str(model) in err and "home pose" in err and "singular for task 1" in err and word in err, err
        assert not j.exists()


def test_the_shipped_home_pose_is_not_singular(plant) -> None:
    from workbench.plant.checks import home_singularity

    assert home_singularity(plant.model, plant.home_q) == ""


@pytest.mark.parametrize("old, new, message", [
    ('<motor name="m10" joint="q10" forcerange="-9 9"/>', "", "has 9 actuators (missing m10)"),
    ('<motor name="m5" joint="q5"', '<motor name="m5" joint="q6"', "actuator 'm5' drives joint 'q6', expected 'q5'"),
    ('<motor name="m4" joint="q4" forcerange="-39 39"/>\n    <motor name="m5" joint="q5" forcerange="-39 39"/>',
     '<motor name="m5" joint="q5" forcerange="-39 39"/>\n    <motor name="m4" joint="q4" forcerange="-39 39"/>',
     "in another order"),
    ('gear="0 0 0 0 0 1"', 'gear="0 0 1 0 0 0"', "actuator 'tau_z' has gear (0, 0, 1, 0, 0, 0)"),
    ('<general name="F_x" site="platform_site"', '<general name="F_x" site="end_effector"',
     "'F_x' does not act on site 'platform_site'"),
    ('<motor name="m6" joint="q6" forcerange="-39 39"/>', '<motor name="m6" joint="q6" forcerange="-30 30"/>',
     "'m6' has force range [-30, 30] N m, expected [-39, 39]"),
    ('<general name="F_y" site="platform_site" gear="0 1 0 0 0 0" forcerange="-20 20"/>',
     '<general name="F_y" site="platform_site" gear="0 1 0 0 0 0" forcerange="-20 20" ctrlrange="-5 5"/>',
     "'F_y' has ctrlrange [-5, 5]"),
    ('<general name="F_x" site="platform_site" gear="1 0 0 0 0 0" forcerange="-20 20"/>',
     '<general name="F_x" site="platform_site" gear="1 0 0 0 0 0" forcerange="-20 20" dyntype="filter" '
     'dynprm="0.1"/>', "'F_x' is not a plain force actuator"),
    ('<joint name="q3" type="hinge" axis="1 0 0"/>', '<joint name="q3" type="hinge" axis="0 0 1"/>',
     "joint 'q3' turns about (0, 0, 1), expected (1, 0, 0)"),
    ('<joint name="q7" type="hinge" axis="0 0 1"', '<joint name="q7" type="hinge" axis="0 1 0"',
     "joint 'q7' turns about (0, 1, 0)"),
    ('<joint name="q1" type="hinge" axis="0 0 1"/>', '<joint name="yaw" type="hinge" axis="0 0 1"/>',
     "joint 1 is named 'yaw', expected 'q1'"),
    ('<site name="platform_site" pos="0 0 0" size="0.02"/>', '', "'platform_site' not found"),  # MuJoCo's words
    ([('<site name="end_effector" pos="0 0 -0.061525" size="0.012" rgba="1 0.2 0.2 1"/>', ""),
      ('<site name="platform_site" pos="0 0 0" size="0.02"/>',
       '<site name="platform_site" pos="0 0 0" size="0.02"/><site name="end_effector"/>')], None,
     "site 'end_effector' is on body 'platform', expected 'bracelet_link'"),  # several edits
    ('<key name="home"', '<key name="rest"', "no keyframe 'home'"),
])
def test_a_model_with_the_wrong_structure_is_refused(tmp_path, monkeypatch, old, new, message) -> None:
    from workbench.errors import UsageError

    monkeypatch.chdir(tmp_path)  # MuJoCo logs what it warns of at compile time to MUJOCO_LOG.TXT here

    path = edited_model(tmp_path, *(old if isinstance(old, list) else [(old, new)]))
    with pytest.raises(UsageError) as info:
        Plant.load(path)
    msg = str(info.value)
    assert message in msg and str(path) in msg and "\n" not in msg
