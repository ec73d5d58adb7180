"""--robot NAME on a task whose base the loader places (robot_pose: auto): the base is placed for
that arm's reach, not kept from the task's own robot; a given base stays."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.experiments.run import RunConfig, config_fingerprint
from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.robots import ROBOTS
from qdtraj_maniskill.tasks import TaskError, load_suite, load_task
from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, PlacementError, place_robot

SMALL_ARM = "koch-v1.1"

_AUTO_BOX = """suite: auto_box
object:
  urdf: builtin:experimental_box
  scale: 0.35
  pose: [0, 0, 0, 1, 0, 0, 0]
defaults:
  robot: panda
tasks:
  hinge_close:
    joint: door_hinge
    s_init: 90deg
    s_target: 0deg
"""


def _auto_box(tmp_path) -> str:
    path = tmp_path / "auto_box.yaml"
    path.write_text(_AUTO_BOX)
    return f"{path}:hinge_close"


def _placed_for(task, robot: str) -> tuple[float, ...]:
    motion = ObjectMotion(
        describe_object(task.urdf_path), task.scale, task.object_pose, task.joint, task.s_init, task.s_target,
        dict(task.hold),
    )  # fmt: skip
    return place_robot(motion, reach=ROBOTS[robot].reach).pose


def test_robot_override_places_an_auto_base_for_that_arm(tmp_path):
    ref = _auto_box(tmp_path)
    own = load_task(ref)
    small = load_task(ref, robot=SMALL_ARM)
    assert own.robot == "panda" and small.robot == SMALL_ARM
    assert own.robot_pose == _placed_for(own, "panda")
    assert small.robot_pose == _placed_for(small, SMALL_ARM)
    assert small.robot_pose != own.robot_pose
    assert "robot_pose: auto" in dict(small.remedies)["robot_pose"]
    assert load_suite(ref.rpartition(":")[0], robot=SMALL_ARM)["hinge_close"].robot_pose == small.robot_pose


def test_a_built_task_of_another_robot_is_placed_again(tmp_path):
    own = load_task(_auto_box(tmp_path))
    small = load_task(_auto_box(tmp_path), robot=SMALL_ARM)
    assert load_task(own, robot=SMALL_ARM).robot_pose == small.robot_pose
    assert load_task(own.to_dict(), robot=SMALL_ARM).robot_pose == small.robot_pose
    assert load_task(own, robot="panda") is own


def test_a_run_with_robot_fingerprints_the_base_placed_for_its_arm(tmp_path):
    ref = _auto_box(tmp_path)
    fields = config_fingerprint(RunConfig(task=ref, robot=SMALL_ARM))["fields"]
    assert tuple(fields["task.robot_pose"]) == load_task(ref, robot=SMALL_ARM).robot_pose
    assert fields["task.robot"] == SMALL_ARM


def test_a_given_base_stays_with_another_robot():
    own = load_task("experimental_box_small:hinge_close")
    other = load_task("experimental_box_small:hinge_close", robot=SMALL_ARM)
    assert other.robot_pose == own.robot_pose and other.robot == own.robot  # its runs' fingerprints stay
    assert load_task(own, robot=SMALL_ARM) is own


_LOW_DRAWER = """suite: low_drawer
object:
  urdf: {urdf}
tasks:
  open:
    joint: j
    s_init: 0%
    s_target: 100%
"""


def _low_drawer(tmp_path) -> str:
    """A 0.6 m wide, 0.4 m deep body 0.3 m high, a drawer front near the floor (its centre 12 cm up)."""
    box = '<collision><origin xyz="{} {} {}"/><geometry><box size="{} {} {}"/></geometry></collision>'
    body = box.format(0, 0, 0.15, 0.4, 0.6, 0.3)
    drawer = box.format(-0.01, 0, 0.0, 0.02, 0.4, 0.12) + box.format(-0.05, 0, 0.0, 0.02, 0.15, 0.02)
    urdf = tmp_path / "low.urdf"
    urdf.write_text(
        f'<robot name="low"><link name="body">{body}</link><link name="drawer">{drawer}</link>'
        '<joint name="j" type="prismatic"><parent link="body"/><child link="drawer"/><origin xyz="-0.2 0 0.12"/>'
        '<axis xyz="-1 0 0"/><limit lower="0" upper="0.2" effort="1" velocity="1"/></joint></robot>'
    )
    suite = tmp_path / "low_drawer.yaml"
    suite.write_text(_LOW_DRAWER.format(urdf=urdf))
    return f"{suite}:open"


def test_fetch_lowers_its_torso_for_a_drawer_near_the_floor(tmp_path):
    fetch = ROBOTS["fetch"]
    task = load_task(_low_drawer(tmp_path), robot="fetch")
    assert fetch.lowest_base_height <= task.robot_pose[2] < 0, task.robot_pose
    # Without its lift (the torso held raised) the same drawer is out of Fetch's reach, or reached less.
    motion = ObjectMotion(
        describe_object(task.urdf_path), task.scale, task.object_pose, task.joint, task.s_init, task.s_target, {}
    )
    lowered = place_robot(motion, reach=fetch.reach, lowest=fetch.lowest_base_height)
    assert lowered.pose == task.robot_pose
    try:
        raised = place_robot(motion, reach=fetch.reach).held_reach
    except PlacementError:
        raised = 0.0
    assert lowered.held_reach > raised
    # The panda has no lift: its base stays on the ground or a pedestal.
    assert load_task(_low_drawer(tmp_path), robot="panda").robot_pose[2] >= 0


def test_a_given_base_below_the_ground_needs_a_lift(tmp_path):
    ref = _low_drawer(tmp_path)
    suite = ref.rpartition(":")[0]
    text = (
        open(suite)
        .read()
        .replace("    s_target: 100%\n", "    s_target: 100%\n    robot_pose: [-0.8, 0, -0.2, 1, 0, 0, 0]\n")
    )
    open(suite, "w").write(text)
    assert load_task(ref, robot="fetch").robot_pose[2] == -0.2
    with pytest.raises(TaskError, match=r"robot_pose.*below the ground.*no lift"):
        load_task(ref, robot="panda")
    open(suite, "w").write(text.replace("-0.2, 1", "-0.5, 1"))
    with pytest.raises(TaskError, match=r"lowers the arm by 0.386 m at most"):
        load_task(ref, robot="fetch")
