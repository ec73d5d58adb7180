"""--robot NAME on a task whose base the loader places (robot_pose: auto): the base is placed for
that arm's reach, not kept from the task's own robot; a given base stays."""

from __future__ import annotations

from qdtraj_maniskill.experiments.run import RunConfig, config_fingerprint
from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.robots import ROBOTS
from qdtraj_maniskill.tasks import load_suite, load_task
from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, place_robot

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
