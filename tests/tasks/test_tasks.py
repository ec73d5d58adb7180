"""Activation tasks: the packaged suite, value parsing, serialisation and every error path."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
import yaml

from qdtraj_maniskill.assets.experimental_box import experimental_box_urdf
from qdtraj_maniskill.tasks import (
    DEFAULT_TASK,
    ActivationTask,
    TaskError,
    URDFError,
    available_suites,
    load_suite,
    load_task,
    read_urdf_joints,
)

DOOR_UPPER = 1.570796327  # as written in the URDF


def _write_suite(tmp_path: Path, tasks: dict, *, name: str = "bad", obj: dict | None = None, **top) -> Path:
    document = {"object": obj if obj is not None else {"urdf": "builtin:experimental_box"}, "tasks": tasks, **top}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _door_task(**overrides) -> dict:
    return {"joint": "door_hinge", "s_init": "0deg", "s_target": "90deg", **overrides}


def _inline(**overrides) -> dict:
    return {"urdf": "builtin:experimental_box", "name": "t", **_door_task(), **overrides}


def test_packaged_suite_tasks():
    tasks = load_suite("experimental_box")
    assert list(tasks) == ["hinge_close", "hinge_open", "slider_open", "slider_close"]
    expected = {
        "hinge_close": ("door_hinge", "revolute", "door", math.pi / 2, 0.0),
        "hinge_open": ("door_hinge", "revolute", "door", 0.0, math.pi / 2),
        "slider_open": ("drawer_slider", "prismatic", "drawer", 0.0, 0.20),
        "slider_close": ("drawer_slider", "prismatic", "drawer", 0.20, 0.0),
    }
    for name, task in tasks.items():
        joint, joint_type, link, s_init, s_target = expected[name]
        assert (task.name, task.suite, task.ref) == (name, "experimental_box", f"experimental_box:{name}")
        assert (task.joint, task.joint_type, task.moving_link) == (joint, joint_type, link)
        assert task.s_init == pytest.approx(s_init, abs=1e-12)
        assert task.s_target == pytest.approx(s_target, abs=1e-12)
        assert task.travel == pytest.approx(s_target - s_init, abs=1e-12)
        assert task.robot == "panda"
        assert task.robot_pose == (-0.80, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        assert task.object_pose == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        assert task.scale == 1.0
        assert Path(task.urdf_path) == experimental_box_urdf()
        assert Path(task.source).name == "experimental_box.yaml" and Path(task.source).is_absolute()
        assert task.description
    assert tasks["hinge_close"].joint_limits == (0.0, DOOR_UPPER)
    assert tasks["slider_open"].joint_limits == (0.0, 0.30)
    assert "experimental_box" in available_suites()


def test_default_task_and_references(tmp_path):
    task = load_task(DEFAULT_TASK)
    assert task.ref == DEFAULT_TASK == "experimental_box:hinge_close"
    assert load_task(task) is task
    assert load_task(task.ref) == task
    # A suite given by path: same task, its own source.
    path = _write_suite(tmp_path, {"close": _door_task(s_init="90deg", s_target="0deg")}, name="mine")
    by_path = load_task(f"{path}:close")
    assert (by_path.suite, by_path.source, by_path.s_init, by_path.s_target) == ("mine", str(path), task.s_init, 0.0)


def test_dict_round_trip_through_json():
    for task in load_suite("experimental_box").values():
        d = json.loads(json.dumps(task.to_dict()))
        assert isinstance(d["robot_pose"], list)
        assert ActivationTask.from_dict(d) == task
        assert load_task(d) == task


@pytest.mark.parametrize(
    "joint, value, scale, expected",
    [
        ("door_hinge", "90deg", 1.0, math.pi / 2),
        ("door_hinge", "45 deg", 1.0, math.pi / 4),
        ("door_hinge", "1.2rad", 1.0, 1.2),
        ("door_hinge", 0.5, 1.0, 0.5),
        ("door_hinge", "50%", 1.0, DOOR_UPPER / 2),
        ("door_hinge", 0.5, 0.5, 0.5),  # scale never touches angles
        ("drawer_slider", "20cm", 1.0, 0.20),
        ("drawer_slider", "200mm", 1.0, 0.20),
        ("drawer_slider", "0.2m", 1.0, 0.20),
        ("drawer_slider", 0.2, 1.0, 0.20),
        ("drawer_slider", "1e-1", 1.0, 0.10),  # PyYAML reads 1e-1 as a string
        ("drawer_slider", "100%", 1.0, 0.30),
        # Plain numbers are URDF units, scaled with the limits; units are world lengths.
        ("drawer_slider", 0.2, 0.5, 0.10),
        ("drawer_slider", "10cm", 0.5, 0.10),
        ("drawer_slider", "100%", 0.5, 0.15),
    ],
)
def test_joint_values(joint, value, scale, expected):
    task = load_task(_inline(joint=joint, s_init=value, s_target=0.0, scale=scale))
    assert task.s_init == pytest.approx(expected, abs=1e-12)
    assert task.s_target == 0.0
    factor = scale if joint == "drawer_slider" else 1.0
    assert task.joint_limits == pytest.approx((0.0, (DOOR_UPPER if joint == "door_hinge" else 0.30) * factor))


def test_values_at_the_limit_within_tolerance_are_clamped():
    task = load_task(_inline(joint="drawer_slider", s_init=0.3 + 5e-7, s_target=-5e-7))
    assert (task.s_init, task.s_target) == (0.30, 0.0)


def test_inline_task_fields():
    task = load_task(
        _inline(
            robot="floating_panda_gripper", robot_pose=[-1, 0.1, 0, 0, 0, 0, 1], object_pose=[0.5, 0, 0.2, 1, 0, 0, 0]
        )
    )
    assert (task.name, task.suite, task.source) == ("t", "inline", "<inline>")
    assert task.robot == "floating_panda_gripper"
    assert task.robot_pose == (-1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert task.object_pose == (0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0)


def test_quaternions_near_unit_are_normalised(tmp_path):
    path = _write_suite(tmp_path, {"t": _door_task(robot_pose=[0, 0, 0, 0.7071, 0, 0, 0.7071])})
    task = load_suite(path)["t"]
    assert math.isclose(sum(v * v for v in task.robot_pose[3:]), 1.0, rel_tol=1e-12)
    assert task.robot_pose[3] == pytest.approx(math.sqrt(0.5), abs=1e-12)
    assert ActivationTask.from_dict(json.loads(json.dumps(task.to_dict()))) == task


def _assert_message(error: pytest.ExceptionInfo, *parts: str) -> None:
    message = str(error.value)
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


@pytest.mark.parametrize(
    "task, field, fragment",
    [
        (_door_task(joint="hinge"), "joint", "door_hinge (revolute)"),
        (_door_task(s_init=2.0), "s_init", "2 rad is outside the joint's limits [0, 1.5708]"),
        (_door_task(s_target="120deg"), "s_target", "outside the joint's limits"),
        (_door_task(s_init="-10%"), "s_init", "outside the joint's limits"),
        (_door_task(s_target="0deg"), "s_target", "equals s_init"),
        (_door_task(s_target="0%"), "s_target", "equals s_init"),
        (_door_task(s_init="20cm"), "s_init", "is a length, but the joint is revolute"),
        (
            {"joint": "drawer_slider", "s_init": "0cm", "s_target": "10deg"},
            "s_target",
            "is an angle, but the joint is prismatic",
        ),
        (_door_task(s_init="ninety"), "s_init", "is not a joint value"),
        (_door_task(s_init=True), "s_init", "is not a joint value"),
        (_door_task(s_int="0deg"), "s_int", "unknown key"),
        ({"joint": "door_hinge", "s_init": "0deg"}, "s_target", "is required but missing"),
        (_door_task(robot_pose=[0, 0, 0]), "robot_pose", "must be 7 numbers"),
        (_door_task(robot_pose=[0, 0, 0, 1, 1, 0, 0]), "robot_pose", "has norm 1.41421"),
        (_door_task(robot_pose=[0, 0, 0, 1, 0, 0, "x"]), "robot_pose", "finite numbers"),
        (_door_task(robot=""), "robot", "non-empty string"),
        (_door_task(description=3), "description", "must be a string"),
    ],
)
def test_task_errors_name_file_task_and_field(tmp_path, task, field, fragment):
    path = _write_suite(tmp_path, {"my_task": task})
    with pytest.raises(TaskError) as error:
        load_suite(path)
    _assert_message(error, "bad.yaml: ", "task 'my_task': ", f"field '{field}': ", fragment)


def test_unknown_joint_lists_the_movable_joints(tmp_path):
    path = _write_suite(tmp_path, {"my_task": _door_task(joint="lid")})
    with pytest.raises(TaskError, match=re.escape("['door_hinge (revolute)', 'drawer_slider (prismatic)']")):
        load_suite(path)


@pytest.mark.parametrize(
    "change, field, fragment",
    [
        ({"obj": {"urdf": "builtin:experimental_box", "sclae": 1.0}}, "object.sclae", "unknown key"),
        ({"obj": {"scale": 1.0}}, "object.urdf", "is required but missing"),
        ({"obj": {"urdf": "builtin:nothing"}}, "object.urdf", "unknown built-in object 'nothing'"),
        ({"obj": {"urdf": "builtin:experimental_box", "scale": 0}}, "object.scale", "positive number"),
        ({"obj": {"urdf": "builtin:experimental_box", "pose": [0, 0, 0, 1]}}, "object.pose", "got 4"),
        ({"defaults": {"robot": "panda", "gripper": "x"}}, "defaults.gripper", "unknown key"),
        ({"defaults": {"robot_pose": [0, 0, 0, 0, 0, 0, 0]}}, "defaults.robot_pose", "has norm 0"),
        ({"extra": 1}, "extra", "unknown key; allowed keys here: ['defaults', 'object', 'suite', 'tasks']"),
        ({"suite": 3}, "suite", "must be a non-empty string"),
    ],
)
def test_suite_level_errors_name_file_and_field(tmp_path, change, field, fragment):
    obj = change.pop("obj", None)
    path = _write_suite(tmp_path, {"my_task": _door_task()}, obj=obj, **change)
    with pytest.raises(TaskError) as error:
        load_suite(path)
    _assert_message(error, "bad.yaml: ", f"field '{field}': ", fragment)


def test_empty_tasks_bad_names_duplicates_and_invalid_yaml(tmp_path):
    with pytest.raises(TaskError, match=r"bad\.yaml: field 'tasks': must be a non-empty mapping"):
        load_suite(_write_suite(tmp_path, {}))
    with pytest.raises(TaskError, match=r"bad\.yaml: task name 'a:b' must be"):
        load_suite(_write_suite(tmp_path, {"a:b": _door_task()}))
    path = tmp_path / "dup.yaml"
    path.write_text(
        "object: {urdf: 'builtin:experimental_box'}\ntasks:\n  t: {joint: door_hinge, s_init: 0, s_target: 1}\n"
        "  t: {joint: door_hinge, s_init: 1, s_target: 0}\n"
    )
    with pytest.raises(TaskError, match=r"dup\.yaml: invalid YAML at line 4, column 3: duplicate key 't'"):
        load_suite(path)
    path.write_text("object: [unclosed\n")
    with pytest.raises(TaskError, match=r"dup\.yaml: invalid YAML"):
        load_suite(path)


def _write_urdf(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "thing.urdf"
    path.write_text(body)
    return path


_TWO_LINKS = '<link name="base"/><link name="lid"/>'


@pytest.mark.parametrize(
    "urdf, fragment",
    [
        ('<robot name="x"><link name="base"></robot>', "not valid XML: mismatched tag: line 1"),
        ('<model name="x"/>', "the root element is <model>"),
        (f'<robot name="x">{_TWO_LINKS}</robot>', "has no <joint>"),
        (
            f'<robot name="x">{_TWO_LINKS}<joint name="j" type="revolute"><parent link="base"/><child '
            'link="arm"/></joint></robot>',
            "joint 'j' has child link 'arm', which the file does not define",
        ),
        (
            f'<robot name="x">{_TWO_LINKS}<joint name="j" type="hinge"><parent link="base"/><child '
            'link="lid"/></joint></robot>',
            "joint 'j' has type 'hinge'",
        ),
        (
            f'<robot name="x">{_TWO_LINKS}<joint name="j" type="revolute"><parent link="base"/>'
            '<child link="lid"/><limit lower="zero" upper="1"/></joint></robot>',
            "joint 'j' has a non-numeric <limit>",
        ),
    ],
)
def test_malformed_urdf_errors_name_yaml_field_and_urdf(tmp_path, urdf, fragment):
    _write_urdf(tmp_path, urdf)
    path = _write_suite(tmp_path, {"my_task": {"joint": "j", "s_init": 0, "s_target": 1}}, obj={"urdf": "thing.urdf"})
    with pytest.raises(URDFError) as error:
        load_suite(path)
    _assert_message(error, "bad.yaml: ", "field 'object.urdf': ", f"{tmp_path / 'thing.urdf'}: ", fragment)


def test_missing_urdf(tmp_path):
    with pytest.raises(URDFError, match=r"bad\.yaml: field 'object\.urdf': .*nowhere\.urdf: URDF file not found"):
        load_suite(_write_suite(tmp_path, {"t": _door_task()}, obj={"urdf": "nowhere.urdf"}))
    with pytest.raises(URDFError, match=r"nowhere\.urdf: URDF file not found"):
        read_urdf_joints(tmp_path / "nowhere.urdf")


@pytest.mark.parametrize(
    "joint_xml, fragment",
    [
        ('type="continuous"><limit effort="1" velocity="1"/>', "'j' is a continuous joint (no range)"),
        ('type="fixed">', "'j' is a fixed joint, not movable by a task"),
        ('type="prismatic">', "'j' (prismatic) has no <limit lower upper>"),
        ('type="prismatic"><limit lower="0.5" upper="0.5"/>', "'j' has no usable range: limits [0.5, 0.5]"),
    ],
)
def test_unusable_joints(tmp_path, joint_xml, fragment):
    _write_urdf(
        tmp_path,
        f'<robot name="x">{_TWO_LINKS}<joint name="j" {joint_xml}<parent link="base"/><child '
        'link="lid"/></joint></robot>',
    )
    path = _write_suite(tmp_path, {"my_task": {"joint": "j", "s_init": 0, "s_target": 1}}, obj={"urdf": "thing.urdf"})
    with pytest.raises(TaskError) as error:
        load_suite(path)
    _assert_message(error, "bad.yaml: ", "task 'my_task': ", "field 'joint': ", fragment)


def test_urdf_relative_to_the_yaml_and_scale(tmp_path):
    _write_urdf(
        tmp_path,
        f'<robot name="x">{_TWO_LINKS}<joint name="j" type="prismatic"><parent link="base"/><child link="lid"/>'
        '<limit lower="-0.1" upper="0.4"/></joint></robot>',
    )
    path = _write_suite(
        tmp_path, {"t": {"joint": "j", "s_init": 0.4, "s_target": "25%"}}, obj={"urdf": "thing.urdf", "scale": 2.0}
    )
    task = load_suite(path)["t"]
    assert task.urdf_path == str(tmp_path / "thing.urdf")
    assert task.joint_limits == (-0.2, 0.8)
    assert task.moving_link == "lid"
    assert (task.s_init, task.s_target) == pytest.approx((0.8, 0.05))


def test_reference_errors_list_what_exists(tmp_path):
    with pytest.raises(TaskError, match=r"unknown task suite 'nope'; packaged suites: \[.*'experimental_box'"):
        load_task("nope:hinge_close")
    with pytest.raises(
        TaskError,
        match=r"experimental_box\.yaml: unknown task 'hinge_slam'; tasks in this suite: \['hinge_close', 'hinge_open'",
    ):
        load_task("experimental_box:hinge_slam")
    with pytest.raises(TaskError, match=r"must be 'suite:task'"):
        load_task("hinge_close")
    with pytest.raises(TaskError, match=r"missing\.yaml: task suite file not found"):
        load_suite(tmp_path / "missing.yaml")
    with pytest.raises(TaskError, match=r"got int"):
        load_task(3)


def test_inline_and_dict_errors():
    with pytest.raises(TaskError, match=r"<inline>: task 't': field 'pose': unknown key"):
        load_task(_inline(pose=[0, 0, 0, 1, 0, 0, 0]))
    with pytest.raises(TaskError, match=r"<inline>: task 't': field 'urdf': is required but missing"):
        load_task({"name": "t", **_door_task()})
    with pytest.raises(TaskError, match=r"<inline>: task 't': field 's_init': '90cm' is a length"):
        load_task(_inline(s_init="90cm"))
    d = load_task(DEFAULT_TASK).to_dict()
    with pytest.raises(TaskError, match=r"task 'hinge_close': field 'colour': unknown key"):
        ActivationTask.from_dict({**d, "colour": "red"})
    with pytest.raises(TaskError, match=r"experimental_box\.yaml: task 'hinge_close': field 's_init': 3\.0 is outside"):
        ActivationTask.from_dict({**d, "s_init": 3.0})
    with pytest.raises(TaskError, match=r"field 'joint_type': 'spherical'"):
        ActivationTask.from_dict({**d, "joint_type": "spherical"})
    with pytest.raises(TaskError, match=r"field 's_target': equals s_init"):
        ActivationTask.from_dict({**d, "s_target": d["s_init"]})
