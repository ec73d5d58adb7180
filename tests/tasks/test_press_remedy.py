"""interaction: auto: a part too shallow to pinch is evaluated with the press interaction, a remedy
the loader says, records and leaves to the task's own interaction or to --remedies off."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.runs.fingerprint import evaluated_interaction, task_fingerprint
from qdtraj_maniskill.tasks import ActivationTask, TaskError, load_task
from support.procedural_button import PANEL_ROBOT_POSE, button_task, panel_with_button


def _button(tmp_path, **overrides):
    urdf = panel_with_button(tmp_path, proud=0.002, wall=False)
    return button_task(urdf, robot_pose=PANEL_ROBOT_POSE, **overrides)


def test_a_button_too_shallow_to_pinch_is_pressed_and_says_why(tmp_path):
    task = load_task(_button(tmp_path))
    assert task.interaction == "press"
    line = dict(task.remedies)["interaction"]
    assert line.startswith("interaction: press (the moving link stands 2.0 mm proud") and "2.0 mm along" in line
    assert task.evaluated_with("adaptive") == "press", "in place of QDTraj's grasp"
    assert task.evaluated_with("where2act") == "where2act", "a baseline a run asks for is kept"
    assert ActivationTask.from_dict(task.to_dict()) == task


def test_remedies_off_or_a_given_interaction_keep_it_and_auto_applies_it(tmp_path):
    off = load_task(_button(tmp_path), remedies=False)
    assert off.interaction is None and "interaction" not in dict(off.remedies)
    given = load_task(_button(tmp_path, interaction="adaptive"))
    assert given.interaction == "adaptive" and "interaction" not in dict(given.remedies)
    assert given.evaluated_with("adaptive") == "adaptive"
    asked = load_task(_button(tmp_path, interaction="auto"), remedies=False)
    assert asked.interaction == "press", "an interaction: auto the task gives is resolved, as collision: auto is"


def test_a_button_that_stands_proud_enough_is_grasped(tmp_path):
    urdf = panel_with_button(tmp_path, proud=0.012, wall=False)
    task = load_task(button_task(urdf, robot_pose=PANEL_ROBOT_POSE))
    assert task.interaction is None and task.remedies == ()


def test_bad_interactions_are_named(tmp_path):
    with pytest.raises(TaskError, match="interaction.*'squeeze' is not one of"):
        load_task(_button(tmp_path, interaction="squeeze"))
    hinge = button_task(panel_with_button(tmp_path, proud=0.002, joint="revolute"), s_target="50%")
    with pytest.raises(TaskError, match="interaction.*press pushes a sliding part"):
        load_task({**hinge, "robot_pose": PANEL_ROBOT_POSE, "interaction": "press"})


def test_the_fingerprint_names_the_press_and_its_remedy(tmp_path):
    task = load_task(_button(tmp_path))
    fields = task_fingerprint(
        task, robot="panda", interaction=evaluated_interaction(task, "adaptive"), sim_backend="physx_cpu"
    )["fields"]
    assert fields["interaction"] == "press" and fields["remedy.interaction"] is True
    assert "task.interaction" not in fields
    plain = load_task("experimental_box:hinge_close")
    plain_fields = task_fingerprint(plain, robot="panda", interaction="adaptive", sim_backend="physx_cpu")["fields"]
    assert "task.interaction" not in plain_fields and not any(name.startswith("remedy.") for name in plain_fields)
