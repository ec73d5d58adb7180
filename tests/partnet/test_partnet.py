"""PartNet-Mobility objects: metric loading, the sample suite, hand-placed grasps, holds, errors.

Tests marked ``needs_sample`` read the 10 sample objects from ``QDTRAJ_PARTNET_DIR`` or
``../shared/partnet-mobility`` beside the repository and are skipped when neither has them;
the others build small PartNet-like folders of their own.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
import types
from pathlib import Path

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers Empty-v1)
import numpy as np
import pytest
import torch
import yaml

import qdtraj_maniskill  # noqa: F401  (registers ArticulationActivation-v0)
from qdtraj_maniskill.envs import object_loading
from qdtraj_maniskill.envs.link_geometry import link_bounds
from qdtraj_maniskill.envs.object_loading import load_task_object, object_hold_qpos
from qdtraj_maniskill.partnet import (
    CATEGORY_DEFAULTS,
    FRONT_X,
    PARTNET_DIR_ENV,
    PARTNET_MASS_CAP,
    PARTNET_MASS_FLOOR,
    describe_object,
)
from qdtraj_maniskill.tasks import ActivationTask, TaskError, URDFError, load_suite, load_task
from support.paths import SAMPLE_DIR, needs_sample

# id -> (category, a task joint, the range its child link's mass must fall in, kg). Measured at
# the default scale and density 1000 before clamping: 45213's door and drawers 3.1 kg, 44781's
# doors 1.9 and drawer 4.7, 7128's door 1.8, 100032's lid 0.9, 8867's door 6.7, 100189's lid 1.6,
# 10101's screen 1.3; buttons, levers and switches 0.00001-0.05 kg.
OBJECTS = {
    "45213": ("StorageFurniture", "joint_0", (1.0, PARTNET_MASS_CAP)),
    "44781": ("StorageFurniture", "joint_2", (1.0, PARTNET_MASS_CAP)),
    "7128": ("Microwave", "joint_0", (1.0, PARTNET_MASS_CAP)),
    "148": ("Faucet", "joint_0", (PARTNET_MASS_FLOOR, 0.1)),
    "100032": ("KitchenPot", "joint_0", (0.5, PARTNET_MASS_CAP)),
    "8867": ("Door", "joint_1", (1.0, PARTNET_MASS_CAP)),
    "100189": ("Box", "joint_0", (1.0, PARTNET_MASS_CAP)),
    "103127": ("CoffeeMachine", "joint_1", (PARTNET_MASS_FLOOR, 0.1)),
    "103498": ("Toaster", "joint_0", (PARTNET_MASS_FLOOR, 0.1)),
    "10101": ("Laptop", "joint_1", (1.0, PARTNET_MASS_CAP)),
}
PLACEMENT_TOLERANCE = 2e-3
"""Metres: PhysX cooks hulls slightly off the raw mesh vertices (0.4 mm seen)."""

X_APPROACH = (0.7071068, 0.0, 0.7071068, 0.0)  # TCP z = +x (towards the front), fingers close along y
X_APPROACH_FINGERS_Z = (0.5, 0.5, 0.5, 0.5)  # TCP z = +x, fingers close along z


def _empty_scene():
    env = gym.make("Empty-v1", obs_mode="state", num_envs=1, sim_backend="physx_cpu", render_backend="none")
    return env, env.unwrapped.scene


def _union_bounds(links, object_pose) -> tuple[np.ndarray, np.ndarray]:
    bounds = [link_bounds(link, object_pose) for link in links if link._bodies[0].get_collision_shapes()]
    return np.min([b[0].numpy() for b in bounds], axis=0), np.max([b[1].numpy() for b in bounds], axis=0)


@needs_sample
@pytest.mark.parametrize("object_id", list(OBJECTS))
def test_sample_objects_load_at_metric_scale_with_plausible_masses(object_id):
    category, joint, (mass_low, mass_high) = OBJECTS[object_id]
    # Hulls: the placement is computed from the mesh vertices, which a hull keeps and CoACD's
    # parts (collision: auto on some objects) approximate to a few millimetres.
    spec = {
        "partnet": object_id,
        "partnet_dir": str(SAMPLE_DIR),
        "joint": joint,
        "s_init": "0%",
        "s_target": "100%",
        "collision": "hull",
    }
    task = load_task(spec)
    assert task.category == category and task.object_name == object_id
    target = CATEGORY_DEFAULTS[category]
    env, scene = _empty_scene()
    try:
        art = load_task_object(scene, task)
        # Link poses are stale right after build: set the configuration before measuring.
        art.set_qpos(object_hold_qpos(task, art)[None])
        static = set(describe_object(task.urdf_path).static_links)
        object_pose = art.pose
        low, high = _union_bounds([art.links_map[name] for name in static], object_pose)
        # The body's largest side is the category's target size: between 0.25 m (faucet) and 1 m (door).
        largest = float((high - low).max())
        assert 0.25 - PLACEMENT_TOLERANCE <= largest <= 1.0 + PLACEMENT_TOLERANCE
        assert largest == pytest.approx(target.largest_dimension, abs=PLACEMENT_TOLERANCE)
        # Standing on the ground or the pedestal, front face towards the robot.
        world_low = low + np.asarray(task.object_pose[:3])
        assert world_low[2] == pytest.approx(target.pedestal_height, abs=PLACEMENT_TOLERANCE)
        assert world_low[0] == pytest.approx(FRONT_X, abs=PLACEMENT_TOLERANCE)
        masses = {link.name: float(link._objs[0].mass) for link in art.links if link._bodies[0].get_collision_shapes()}
        assert all(PARTNET_MASS_FLOOR - 1e-6 <= m <= PARTNET_MASS_CAP + 1e-6 for m in masses.values()), masses
        assert mass_low - 1e-6 <= masses[task.moving_link] <= mass_high + 1e-6, masses
    finally:
        env.close()


@needs_sample
def test_sample_suite_validates_and_covers_every_object():
    tasks = load_suite("partnet_sample", partnet_dir=SAMPLE_DIR)
    assert 28 <= len(tasks) <= 36
    assert load_task("partnet_sample:door_8867_door_open", partnet_dir=SAMPLE_DIR) == tasks["door_8867_door_open"]
    assert {t.object_name for t in tasks.values()} == set(OBJECTS)
    for task in tasks.values():
        assert task.category == OBJECTS[task.object_name][0]
        assert task.description and task.moving_link_label
        assert ActivationTask.from_dict(json.loads(json.dumps(task.to_dict()))) == task
    # Both directions of a joint wherever the suite has it, except the button presses (a
    # pressed button is flush: nothing to pinch on the way back).
    directions: dict[tuple[str, str], set[bool]] = {}
    for task in tasks.values():
        directions.setdefault((task.object_name, task.joint), set()).add(task.travel > 0)
    one_way = {key for key, dirs in directions.items() if len(dirs) == 1}
    assert {t.moving_link_label for t in tasks.values() if (t.object_name, t.joint) in one_way} == {"button"}
    # The drawers of 45213 sit behind its door: their tasks hold it wide open (its upper limit).
    for name in ("cabinet_45213_top_drawer_open", "cabinet_45213_bottom_drawer_close"):
        assert dict(tasks[name].hold)["joint_0"] == pytest.approx(2.261946710584651)


@needs_sample
def test_hold_qpos_puts_the_task_joint_at_s_init_and_the_others_where_held():
    tasks = load_suite("partnet_sample", partnet_dir=SAMPLE_DIR)
    env, scene = _empty_scene()
    try:
        drawer = tasks["cabinet_45213_top_drawer_open"]
        art = load_task_object(scene, drawer)
        qpos = object_hold_qpos(drawer, art)
        by_name = dict(zip([j.name for j in art.get_active_joints()], qpos.tolist()))
        assert by_name == pytest.approx({"joint_0": 2.261946710584651, "joint_1": drawer.s_init, "joint_2": 0.0})
    finally:
        env.close()
    # Hulls: collision auto would decompose a body piece here (minutes of CoACD on a cold cache).
    microwave = dataclasses.replace(tasks["microwave_7128_door_open"], collision="hull")
    env, scene = _empty_scene()
    try:
        art = load_task_object(scene, microwave)
        by_name = dict(zip([j.name for j in art.get_active_joints()], object_hold_qpos(microwave, art).tolist()))
        # The button's range starts above 0: held at its lower limit; the knobs at 0.
        assert by_name["joint_1"] == pytest.approx(0.004 * microwave.scale, rel=1e-5)
        assert (by_name["joint_2"], by_name["joint_3"], by_name["joint_4"]) == (0.0, 0.0, 0.0)
        assert by_name["joint_0"] == pytest.approx(microwave.s_init, rel=1e-6)
    finally:
        env.close()


@needs_sample
@pytest.mark.parametrize(
    "task, robot, genotype",
    [
        # Hinge: 45213's door, pinching its vertical bar handle (inline dict, as gym.make users write it).
        (
            {"partnet": 45213, "joint": "joint_0", "s_init": "0%", "s_target": "50%"},
            "panda",
            (-0.323, -0.172, 0.144, *X_APPROACH),
        ),
        # Slider: 44781's drawer, pinching its horizontal bar handle.
        ("sinkbase_44781_drawer_open", "floating_panda_gripper", (-0.219, 0.0, 0.317, *X_APPROACH_FINGERS_Z)),
        # Slider behind a door: 45213's top drawer, front plate pinched, the door held open.
        ("cabinet_45213_top_drawer_open", "panda", (-0.268, 0.0, 0.099, *X_APPROACH_FINGERS_Z)),
    ],
    ids=["45213-door-panda", "44781-drawer-floating", "45213-drawer-behind-door-panda"],
)
def test_hand_placed_genotype_succeeds(task, robot, genotype):
    if isinstance(task, dict):
        spec = {**task, "partnet_dir": str(SAMPLE_DIR)}
    else:
        spec = load_task(f"partnet_sample:{task}", partnet_dir=SAMPLE_DIR)
    env = gym.make("ArticulationActivation-v0", task=spec, robot_uids=robot, num_envs=1, sim_backend="physx_cpu")
    try:
        result = env.unwrapped.evaluate_genotypes(torch.tensor([genotype], dtype=torch.float32))
        assert bool(result.ik_success) and not bool(result.start_collision) and bool(result.grasp_success)
        assert float(result.fitness) >= 0.65
    finally:
        env.close()


# ----------------------------------------------------------------------- synthetic objects
def _box_obj(path: Path, low, high) -> None:
    (x0, y0, z0), (x1, y1, z1) = low, high
    corners = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    faces = [
        (1, 2, 4),
        (1, 4, 3),
        (5, 7, 8),
        (5, 8, 6),
        (1, 5, 6),
        (1, 6, 2),
        (3, 4, 8),
        (3, 8, 7),
        (1, 3, 7),
        (1, 7, 5),
        (2, 6, 8),
        (2, 8, 4),
    ]
    lines = [f"v {x} {y} {z}" for x, y, z in corners] + [f"f {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


_URDF = """<?xml version="1.0"?>
<robot name="synthetic">
  <link name="base"/>
  <link name="link_0">
    <collision><geometry><mesh filename="textured_objs/{lid}"/></geometry></collision>
  </link>
  <link name="link_1">
    <collision><geometry><mesh filename="textured_objs/body.obj"/></geometry></collision>
  </link>
  <joint name="joint_0" type="revolute">
    <origin xyz="0.5 0.5 0"/><axis xyz="0 0 1"/>
    <child link="link_0"/><parent link="link_1"/>
    <limit lower="-0.5" upper="1.5"/>
  </joint>
  <joint name="joint_2" type="continuous">
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <child link="knob"/><parent link="link_1"/>
  </joint>
  <link name="knob"/>
  <joint name="joint_1" type="fixed">
    <origin rpy="1.570796326794897 0 -1.570796326794897" xyz="0 0 0"/>
    <child link="link_1"/><parent link="base"/>
  </joint>
</robot>
"""


def _partnet_object(
    root: Path, object_id: str = "900", *, category: str = "Box", lid: str = "lid.obj", semantics: bool = True
) -> Path:
    """A PartNet-like folder: a 1-unit cube body (Y-up mesh, turned Z-up by the root joint) and a
    lid slab on a hinge; also a continuous knob without geometry."""
    folder = root / object_id
    (folder / "textured_objs").mkdir(parents=True)
    _box_obj(folder / "textured_objs" / "body.obj", (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    _box_obj(folder / "textured_objs" / "lid.obj", (-0.5, 0.5, -0.5), (0.5, 0.6, 0.5))
    (folder / "mobility.urdf").write_text(_URDF.format(lid=lid))
    if semantics:
        (folder / "semantics.txt").write_text("link_0 hinge rotation_lid\nlink_1 free box_body\n")
        (folder / "meta.json").write_text(json.dumps({"model_cat": category, "anno_id": object_id}))
    return folder


def _suite(tmp_path: Path, obj: dict, tasks: dict, **defaults) -> Path:
    document = {"tasks": {name: {"object": obj, **spec} for name, spec in tasks.items()}}
    if defaults:
        document["defaults"] = defaults
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


_LID = {"joint": "joint_0", "s_init": "0%", "s_target": "100%"}


def test_synthetic_partnet_object_description_scale_and_placement(tmp_path):
    _partnet_object(tmp_path)
    d = describe_object(tmp_path / "900")
    assert (d.object_id, d.category, d.root_link) == ("900", "Box", "base")
    assert list(d.movable_joints) == ["joint_0", "joint_2"]
    assert d.joint_label("joint_0") == "rotation_lid" and d.joint_label("joint_2") == ""
    assert d.static_links == ["base", "link_1"]
    np.testing.assert_allclose(d.unit_size(), [1.0, 1.0, 1.0], atol=1e-9)
    assert d.default_scale() == pytest.approx(CATEGORY_DEFAULTS["Box"].largest_dimension)
    task = load_task({"partnet": 900, "partnet_dir": str(tmp_path), **_LID})
    scale = CATEGORY_DEFAULTS["Box"].largest_dimension
    assert task.scale == pytest.approx(scale) and task.moving_link_label == "rotation_lid"
    # Body 1 unit cube centred on the origin: front at FRONT_X, bottom on the pedestal.
    assert task.object_pose == pytest.approx(
        (FRONT_X + scale / 2, 0.0, CATEGORY_DEFAULTS["Box"].pedestal_height + scale / 2, 1, 0, 0, 0)
    )
    assert dict(task.hold) == {"joint_2": 0.0}
    assert (task.mass_cap, task.mass_floor) == (PARTNET_MASS_CAP, PARTNET_MASS_FLOOR)


def test_any_urdf_without_semantics_and_placement_on_request(tmp_path):
    folder = _partnet_object(tmp_path, semantics=False)
    d = describe_object(folder / "mobility.urdf")
    assert (d.category, dict(d.labels), d.default_scale()) == ("", {}, None)
    task = load_task({"urdf": str(folder / "mobility.urdf"), **_LID})
    assert (task.scale, task.object_pose, task.mass_cap) == (1.0, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0), None)
    placed = load_task({"urdf": str(folder / "mobility.urdf"), "scale": 0.5, "pedestal_height": 0.1, **_LID})
    assert placed.object_pose == pytest.approx((FRONT_X + 0.25, 0.0, 0.35, 1, 0, 0, 0))
    with pytest.raises(TaskError, match="has no default size"):
        load_task({"partnet": 900, "partnet_dir": str(tmp_path), **_LID})


def test_partnet_dir_precedence_and_its_absence(tmp_path, monkeypatch):
    first, second, third = (tmp_path / name for name in ("first", "second", "third"))
    for root, category in ((first, "Box"), (second, "Toaster"), (third, "Laptop")):
        _partnet_object(root, category=category)
    path = _suite(tmp_path, {"partnet": 900}, {"lid": _LID}, partnet_dir="second")
    monkeypatch.setenv(PARTNET_DIR_ENV, str(third))
    assert load_suite(path, partnet_dir=first)["lid"].category == "Box"
    assert load_suite(path)["lid"].category == "Toaster"
    path = _suite(tmp_path, {"partnet": 900}, {"lid": _LID})
    assert load_suite(path)["lid"].category == "Laptop"
    monkeypatch.delenv(PARTNET_DIR_ENV)
    with pytest.raises(TaskError, match=rf"suite\.yaml: task 'lid': field 'object\.partnet': .*{PARTNET_DIR_ENV}"):
        load_suite(path)
    with pytest.raises(URDFError, match=r"no PartNet-Mobility object '901'.*objects there: \['900'\]"):
        load_task({"partnet": 901, "partnet_dir": str(first), **_LID})


def test_malformed_urdf_missing_mesh_and_unknown_joint_are_named(tmp_path):
    folder = _partnet_object(tmp_path)
    urdf = folder / "mobility.urdf"
    good = urdf.read_text()
    urdf.write_text(good.replace("</robot>", ""))
    with pytest.raises(
        URDFError, match=r"suite\.yaml: task 'lid': field 'object\.partnet': .*mobility\.urdf: not valid XML"
    ):
        load_suite(_suite(tmp_path, {"partnet": 900}, {"lid": _LID}, partnet_dir=str(tmp_path)))
    urdf.write_text(good.replace("textured_objs/lid.obj", "textured_objs/gone.obj"))
    with pytest.raises(
        URDFError,
        match=r"field 'object\.partnet': .*link 'link_0' <collision> mesh file 'textured_objs/gone\.obj' not found",
    ):
        load_suite(_suite(tmp_path, {"partnet": 900}, {"lid": _LID}, partnet_dir=str(tmp_path)))
    urdf.write_text(good)
    with pytest.raises(
        TaskError,
        match=r"task 'lid': field 'joint': 'joint_9' is not a joint of mobility\.urdf; "
        r".*\['joint_0 \(revolute\)', 'joint_2 \(continuous\)'\]",
    ):
        load_suite(_suite(tmp_path, {"partnet": 900}, {"lid": {**_LID, "joint": "joint_9"}}, partnet_dir=str(tmp_path)))
    # A mesh deleted after validation is still named when the env loads the object.
    task = load_task({"partnet": 900, "partnet_dir": str(tmp_path), **_LID})
    (folder / "textured_objs" / "lid.obj").unlink()
    env, scene = _empty_scene()
    try:
        with pytest.raises(URDFError, match=r"mesh file 'textured_objs/lid\.obj' not found"):
            load_task_object(scene, task)
    finally:
        env.close()


@pytest.mark.parametrize(
    "change, field, fragment",
    [
        ({"hold": {"joint_7": 0}}, "hold.joint_7", "is not a movable joint"),
        ({"hold": {"joint_0": "10%"}}, "hold.joint_0", "is the task's own joint"),
        ({"hold": {"joint_2": "50%"}}, "hold.joint_2", "a continuous joint has none"),
        ({"hold": [1, 2]}, "hold", "must map joint names to values"),
    ],
)
def test_hold_errors(tmp_path, change, field, fragment):
    _partnet_object(tmp_path)
    with pytest.raises(TaskError, match=rf"task 'lid': field '{re.escape(field)}': .*{re.escape(fragment)}"):
        load_suite(_suite(tmp_path, {"partnet": 900}, {"lid": {**_LID, **change}}, partnet_dir=str(tmp_path)))


@pytest.mark.parametrize(
    "obj, field, fragment",
    [
        ({"partnet": 900, "urdf": "x.urdf"}, "object.partnet", "give either"),
        ({"partnet": "../900"}, "object.partnet", "must be a PartNet-Mobility id"),
        ({"partnet": 900, "mass_cap": 0.1, "mass_floor": 0.5}, "object.mass_floor", "exceeds mass_cap"),
        ({"partnet": 900, "density": -1}, "object.density", "positive number or null"),
        ({"partnet": 900, "collision": "vhacd"}, "object.collision", "is not one of"),
        ({"partnet": 900, "pose": [0, 0, 0, 1, 0, 0, 0], "pedestal_height": 0.2}, "object.pedestal_height", "not both"),
    ],
)
def test_object_field_errors(tmp_path, obj, field, fragment):
    _partnet_object(tmp_path)
    with pytest.raises(TaskError, match=rf"field '{re.escape(field)}': .*{re.escape(fragment)}"):
        load_suite(_suite(tmp_path, obj, {"lid": _LID}, partnet_dir=str(tmp_path)))


def test_masses_damping_and_holds_are_applied(tmp_path):
    _partnet_object(tmp_path)
    base = {"partnet": 900, "partnet_dir": str(tmp_path), **_LID, "hold": {"joint_2": "30deg"}}
    env, scene = _empty_scene()
    try:
        # Scale 1: the 1 m^3 body weighs 1000 kg and the lid 100 kg, so both are capped.
        # (A given base: unscaled, the 1 m lid swings out of any base's reach, which robot_pose: auto refuses.)
        task = load_task(
            {**base, "scale": 1.0, "mass_cap": 5.0, "passive_damping": 2.5, "robot_pose": [-0.8, 0, 0, 1, 0, 0, 0]}
        )
        art = load_task_object(scene, task)
        lid = art.links_map["link_0"]._objs[0]
        assert lid.mass == pytest.approx(5.0) and art.links_map["link_1"]._objs[0].mass == pytest.approx(5.0)
        # The inertia of a 1 x 0.1 x 1 slab, scaled with the mass.
        np.testing.assert_allclose(
            sorted(lid.inertia), sorted([5.0 * (1 + 0.01) / 12, 5.0 * 2 / 12, 5.0 * (1 + 0.01) / 12]), rtol=1e-4
        )
        assert [float(j._objs[0].damping) for j in art.get_active_joints()] == [2.5, 2.5]
        by_name = dict(zip([j.name for j in art.get_active_joints()], object_hold_qpos(task, art).tolist()))
        assert by_name == pytest.approx({"joint_0": task.s_init, "joint_2": math.radians(30)})
    finally:
        env.close()


def test_collision_auto_decomposes_only_where_a_hull_hides_the_moving_part(tmp_path):
    # The lid lies on the body's face: no hull hides it, SAPIEN's hulls stay.
    _partnet_object(tmp_path)
    assert load_task({"partnet": 900, "partnet_dir": str(tmp_path), **_LID}).collision == "hull"
    # A part sunk into the body (a button in a panel): the body's hull swallows it. Its mesh is
    # in the hinge's frame, (0.5, 0.5, 0) from the body's centre: the box below spans 0.3-0.45
    # in the body's y at the hinge angle 0.
    folder = _partnet_object(tmp_path / "sunk", lid="sunk.obj")
    _box_obj(folder / "textured_objs" / "sunk.obj", (-0.7, -0.2, -0.2), (-0.3, -0.05, 0.2))
    sunk = {
        "partnet": 900,
        "partnet_dir": str(tmp_path / "sunk"),
        "joint": "joint_0",
        "s_init": "0rad",
        "s_target": "100%",
    }
    assert load_task(sunk).collision == "coacd_overlap"
    assert load_task({**sunk, "collision": "hull"}).collision == "hull"  # an explicit mode is kept
    with pytest.raises(TaskError, match="'vhacd' is not one of \\['auto', 'hull'"):
        load_task({**sunk, "collision": "vhacd"})


def test_coacd_parts_replace_the_hull_and_are_cached(tmp_path, monkeypatch):
    _partnet_object(tmp_path)
    task = load_task({"partnet": 900, "partnet_dir": str(tmp_path), **_LID, "collision": "coacd_moving_link"})
    calls = []

    def run_coacd(mesh, **params):
        calls.append(params)
        # Two halves of the lid slab (x < 0 and x > 0), plus a flat part that must be dropped.
        halves = [
            (np.array([[x0, y, z] for x0 in (lo, hi) for y in (0.5, 0.6) for z in (-0.5, 0.5)]), _BOX_FACES)
            for lo, hi in ((-0.5, 0.0), (0.0, 0.5))
        ]
        flat = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float), np.array([[0, 1, 2], [1, 3, 2]]))
        return [*halves, flat]

    fake = types.SimpleNamespace(
        Mesh=lambda vertices, faces: (vertices, faces), run_coacd=run_coacd, set_log_level=lambda level: None
    )
    monkeypatch.setitem(sys.modules, "coacd", fake)
    # CoACD runs in a child Python (its time cap): the child's call stands for the fake here.
    monkeypatch.setattr(
        object_loading, "_coacd_parts", lambda mesh_path, cap: run_coacd(None, **object_loading.COACD_PARAMS)
    )
    monkeypatch.setenv("QDTRAJ_CACHE_DIR", str(tmp_path / "cache"))
    for _ in range(2):
        env, scene = _empty_scene()
        try:
            art = load_task_object(scene, task)
            assert len(art.links_map["link_0"]._bodies[0].get_collision_shapes()) == 2
            assert len(art.links_map["link_1"]._bodies[0].get_collision_shapes()) == 1
        finally:
            env.close()
    assert len(calls) == 1, "the second load reads the cache"
    monkeypatch.setitem(sys.modules, "coacd", None)
    env, scene = _empty_scene()
    try:
        with pytest.raises(ImportError, match="pip install coacd"):
            load_task_object(scene, ActivationTask.from_dict({**task.to_dict(), "collision": "coacd"}))
    finally:
        env.close()


_BOX_FACES = np.array(
    [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ]
)
"""Triangles of the 8 corners ``[(x, y, z) for x in (lo, hi) for y in ... for z in ...]``."""
