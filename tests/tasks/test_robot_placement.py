"""robot_pose: auto (the default of a task without a pose): the base out of the part's sweep,
the reach held over the whole motion, the remedies it records, and its bad inputs."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from qdtraj_maniskill.partnet import URDFError, describe_object
from qdtraj_maniskill.runs.fingerprint import task_fingerprint
from qdtraj_maniskill.tasks import TaskError, load_task
from qdtraj_maniskill.tasks.model import DEFAULT_ROBOT_POSE
from qdtraj_maniskill.tasks.robot_placement import (
    BASE_CLEARANCE,
    FIXED_ROBOT_POSE,
    ObjectMotion,
    _PlacementModel,
    assess_base,
    place_robot,
)

_BOX = '<collision><origin xyz="{x} {y} {z}"/><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>'


def _box(x, y, z, sx, sy, sz) -> str:
    return _BOX.format(x=x, y=y, z=z, sx=sx, sy=sy, sz=sz)


def _cabinet(
    tmp_path, *, door_width: float, joint: str = "revolute", travel: float = 1.6, hinge_y: float | None = None
) -> str:
    """A 0.5 m deep, 0.9 m high body (front face at x = -0.25) with a door (or a drawer front)
    of ``door_width`` on its front: hinged at its left edge (at ``hinge_y``, default the body's
    left side) on a vertical axis, opening towards -x; or a drawer front pulled along -x."""
    body = _box(0, 0, 0.45, 0.5, max(0.6, door_width), 0.9)
    if joint == "revolute":
        # The door's frame at its hinge (front left corner), the slab extending along +y.
        door = _box(-0.01, door_width / 2, 0.0, 0.02, door_width, 0.6) + _box(
            -0.05, door_width - 0.05, 0.0, 0.02, 0.02, 0.15
        )
        origin, axis, limit = (
            f"-0.25 {-door_width / 2 if hinge_y is None else hinge_y} 0.45",
            "0 0 1",
            f'lower="0" upper="{travel}"',
        )
    else:
        door = _box(-0.01, 0, 0.0, 0.02, door_width, 0.2) + _box(-0.05, 0, 0.0, 0.02, 0.2, 0.02)
        origin, axis, limit = "-0.25 0 0.45", "-1 0 0", f'lower="0" upper="{travel}"'
    urdf = (
        f'<robot name="cabinet"><link name="body">{body}</link><link name="door">{door}</link>'
        f'<joint name="j" type="{joint}"><parent link="body"/><child link="door"/><origin xyz="{origin}"/>'
        f'<axis xyz="{axis}"/><limit {limit} effort="1" velocity="1"/></joint></robot>'
    )
    path = tmp_path / "cabinet.urdf"
    path.write_text(urdf)
    return str(path)


def _task(urdf: str, **overrides) -> dict:
    return {"urdf": urdf, "name": "t", "joint": "j", "s_init": "0%", "s_target": "100%", **overrides}


def _motion(task) -> ObjectMotion:
    return ObjectMotion(
        describe_object(task.urdf_path),
        task.scale,
        task.object_pose,
        task.joint,
        task.s_init,
        task.s_target,
        dict(task.hold),
    )


def test_a_task_without_a_pose_is_placed_clear_of_the_sweep_and_says_how(tmp_path):
    task = load_task(_task(_cabinet(tmp_path, door_width=0.8), s_target="90deg"))
    remedies = dict(task.remedies)
    assert "robot_pose: auto: base at" in remedies["robot_pose"] and "the fixed base" in remedies["robot_pose"]
    assert task.robot_pose[3:] == (1.0, 0.0, 0.0, 0.0)  # facing the object's front
    model = _PlacementModel(_motion(task))
    distance = np.hypot(*(model.swept[:, :2] - np.asarray(task.robot_pose[:2])).T)
    column = (model.swept[:, 2] >= task.robot_pose[2] - 0.05) & (model.swept[:, 2] <= task.robot_pose[2] + 0.9)
    assert distance[column].min() >= BASE_CLEARANCE - 1e-9
    assert not assess_base(_motion(task), task.robot_pose).base_in_sweep
    # The same range in both directions places the robot alike.
    closing = load_task(_task(_cabinet(tmp_path, door_width=0.8), s_init="90deg", s_target="0deg"))
    assert closing.robot_pose == pytest.approx(task.robot_pose)


def test_the_fixed_base_stands_in_a_wide_door_s_sweep_and_the_placement_does_better(tmp_path):
    task = load_task(_task(_cabinet(tmp_path, door_width=0.8, hinge_y=-0.1), s_target="90deg"))
    motion = _motion(task)
    # The object's front at x = -0.25 here: the fixed base 0.55 m before a 0.8 m door opening at it.
    fixed = assess_base(motion, FIXED_ROBOT_POSE)
    placed = place_robot(motion)
    assert fixed.base_in_sweep and not placed.base_in_sweep
    assert placed.held_reach > fixed.held_reach
    assert placed.held_reach <= min(placed.start_reach, placed.target_reach) + 1e-9  # the worst over the motion counts


def test_the_reach_held_over_the_motion_is_the_worst_of_it(tmp_path):
    # A drawer pulled 0.5 m: from any base, part of its travel leaves the arm's best reach.
    task = load_task(_task(_cabinet(tmp_path, door_width=0.4, joint="prismatic", travel=0.5)))
    placed = place_robot(_motion(task))
    assert placed.held_reach < max(placed.start_reach, placed.target_reach)


def test_a_motion_no_base_keeps_in_reach_is_an_error_naming_the_best(tmp_path):
    # A drawer pulled 3 m out: nothing holds it over the whole travel.
    urdf = _cabinet(tmp_path, door_width=0.4, joint="prismatic", travel=3.0)
    with pytest.raises(
        URDFError,
        match=r"field 'robot_pose'.*finds no base that keeps the moving part within the arm's reach"
        r".*the best, at .* keeps \d+%",
    ):
        load_task(_task(urdf))
    assert (
        load_task(_task(urdf, robot_pose=list(FIXED_ROBOT_POSE))).robot_pose == FIXED_ROBOT_POSE
    )  # a given pose is taken


def test_remedies_off_keeps_the_fixed_base_and_hulls(tmp_path):
    urdf = _cabinet(tmp_path, door_width=0.8)
    task = load_task(_task(urdf, s_target="90deg"), remedies=False)
    assert task.robot_pose == DEFAULT_ROBOT_POSE and task.remedies == ()
    explicit = load_task(_task(urdf, s_target="90deg", robot_pose="auto"), remedies=False)
    assert "robot_pose" in dict(explicit.remedies)  # a task's own setting is never overridden
    with pytest.raises(TaskError, match=r"field 'robot_base_height': needs robot_pose: auto \(--remedies off"):
        load_task(_task(urdf, s_target="90deg", robot_base_height=0.2), remedies=False)


def test_robot_pose_mixing_auto_and_numbers_is_an_error(tmp_path):
    with pytest.raises(TaskError, match=r"field 'robot_pose': give either 'auto' or seven numbers"):
        load_task(_task(_cabinet(tmp_path, door_width=0.4), s_target="90deg", robot_pose=["auto", 0, 0, 1, 0, 0, 0]))


def test_the_fingerprint_names_a_remedy_and_keeps_given_tasks_unchanged(tmp_path):
    urdf = _cabinet(tmp_path, door_width=0.8)
    placed = load_task(_task(urdf, s_target="90deg"))
    given = load_task(_task(urdf, s_target="90deg", robot_pose=list(placed.robot_pose)))
    settings = dict(robot="panda", interaction="adaptive", sim_backend="physx_cpu")
    with_remedy, without = task_fingerprint(placed, **settings)["fields"], task_fingerprint(given, **settings)["fields"]
    assert with_remedy.pop("remedy.robot_pose") is True
    assert "task.remedies" not in without and not any(name.startswith("remedy.") for name in without)
    assert with_remedy == without  # the same evaluations: only the remedy's name differs
    assert load_task(placed.to_dict()).remedies == placed.remedies  # through a worker's task dict


def test_a_part_without_collision_geometry_keeps_the_fixed_base_when_placement_is_left_to_the_loader(tmp_path):
    path = tmp_path / "bare.urdf"
    path.write_text(
        '<robot name="x"><link name="base"/><link name="lid"/><joint name="j" type="prismatic"><parent link="base"/>'
        '<child link="lid"/><limit lower="0" upper="0.4"/></joint></robot>'
    )
    assert load_task(_task(str(path))).robot_pose == DEFAULT_ROBOT_POSE
    with pytest.raises(URDFError, match="field 'robot_pose'.*no collision geometry"):
        load_task(_task(str(path), robot_pose="auto"))


def test_a_large_category_rescale_is_said_in_one_line(caplog):
    from support.paths import SAMPLE_DIR

    if not (SAMPLE_DIR / "45213" / "mobility.urdf").is_file():
        pytest.skip(f"PartNet-Mobility object 45213 not found in {SAMPLE_DIR}")
    from qdtraj_maniskill.tasks import loading

    loading._RESCALES_NOTED.clear()
    spec = {
        "partnet": 45213,
        "name": "t",
        "joint": "joint_0",
        "s_init": "0%",
        "s_target": "50%",
        "robot_pose": list(FIXED_ROBOT_POSE),
    }
    with caplog.at_level(logging.WARNING, logger="qdtraj_maniskill"):
        load_task(spec, partnet_dir=SAMPLE_DIR)
        load_task(spec, partnet_dir=SAMPLE_DIR)  # once per object and scale
    lines = [r.getMessage() for r in caplog.records if "rescaled" in r.getMessage()]
    assert len(lines) == 1 and "from 1.44 m to 0.80 m largest dimension" in lines[0] and "'scale:'" in lines[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="qdtraj_maniskill"):
        load_task({**spec, "scale": 0.5}, partnet_dir=SAMPLE_DIR)
    assert not [r for r in caplog.records if "rescaled" in r.getMessage()]  # a given scale is the user's
