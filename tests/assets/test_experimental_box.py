"""The built-in experimental box: deterministic generation, geometry, and loading in ManiSkill."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from qdtraj_maniskill.assets.experimental_box import experimental_box_urdf, write_experimental_box

DOOR_UPPER = math.pi / 2
DRAWER_UPPER = 0.30


def _urdf_root():
    return ET.parse(experimental_box_urdf()).getroot()


def _collision_boxes(link_name: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Collision boxes of a link as ``name -> (lo, hi)`` in the link frame, read from the shipped URDF."""
    link = _urdf_root().find(f"link[@name='{link_name}']")
    boxes = {}
    for collision in link.findall("collision"):
        centre = np.array([float(v) for v in collision.find("origin").get("xyz").split()])
        size = np.array([float(v) for v in collision.find("geometry/box").get("size").split()])
        assert collision.find("origin").get("rpy") == "0 0 0"
        boxes[collision.get("name")] = (centre - size / 2, centre + size / 2)
    return boxes


def _joint_origin(joint_name: str) -> np.ndarray:
    joint = _urdf_root().find(f"joint[@name='{joint_name}']")
    return np.array([float(v) for v in joint.find("origin").get("xyz").split()])


def test_regeneration_is_byte_identical(tmp_path):
    shipped = experimental_box_urdf().parent
    written = write_experimental_box(tmp_path)
    assert written == tmp_path / "experimental_box.urdf"
    shipped_files = sorted(p.relative_to(shipped) for p in shipped.rglob("*") if p.is_file())
    generated_files = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert generated_files == shipped_files
    assert {str(p) for p in shipped_files} == {
        "experimental_box.urdf",
        "meshes/cabinet.obj",
        "meshes/door.obj",
        "meshes/drawer.obj",
    }
    for relative in shipped_files:
        assert (tmp_path / relative).read_bytes() == (shipped / relative).read_bytes(), relative


def test_no_materials_anywhere():
    # Materials and primitive visuals need a render device; the headless loader must not meet any.
    root = _urdf_root()
    assert root.findall(".//material") == []
    for visual in root.iter("visual"):
        assert visual.find("geometry/mesh") is not None
    for obj in (experimental_box_urdf().parent / "meshes").glob("*.obj"):
        for line in obj.read_text().splitlines():
            assert not line.startswith(("mtllib", "usemtl")), (obj.name, line)


@pytest.mark.parametrize("link_name", ["cabinet", "door", "drawer"])
def test_visual_mesh_is_made_of_the_collision_boxes(link_name):
    boxes = _collision_boxes(link_name)
    mesh = trimesh.load(experimental_box_urdf().parent / "meshes" / f"{link_name}.obj", force="mesh", process=False)
    lo = np.min([b[0] for b in boxes.values()], axis=0)
    hi = np.max([b[1] for b in boxes.values()], axis=0)
    np.testing.assert_allclose(mesh.bounds, [lo, hi], atol=1e-9)
    assert len(mesh.faces) == 12 * len(boxes)
    # A positive signed volume equal to the boxes' total means every triangle faces outwards.
    assert mesh.volume == pytest.approx(sum(np.prod(hi - lo) for lo, hi in boxes.values()), rel=1e-9)


def test_carcass_outer_box_and_shelf():
    boxes = _collision_boxes("cabinet")
    lo = np.min([b[0] for b in boxes.values()], axis=0)
    hi = np.max([b[1] for b in boxes.values()], axis=0)
    np.testing.assert_allclose(lo, [-0.20, -0.22, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [0.20, 0.22, 0.80], atol=1e-9)
    np.testing.assert_allclose(boxes["shelf"][0][2], 0.59, atol=1e-9)
    np.testing.assert_allclose(boxes["shelf"][1][2], 0.61, atol=1e-9)
    np.testing.assert_allclose(boxes["plinth"][0], [-0.18, -0.20, 0.0], atol=1e-9)
    np.testing.assert_allclose(boxes["plinth"][1], [0.18, 0.20, 0.10], atol=1e-9)
    # Open front: nothing of the carcass reaches in front of x = -0.20 between the side panels.
    for name, (box_lo, box_hi) in boxes.items():
        assert box_lo[0] >= -0.20 - 1e-9, name


@pytest.mark.parametrize(
    "link_name, joint_name, bar, gap",
    [
        # gap: (lo, hi) of the space between the bar and the panel, in the cabinet frame at q = 0.
        ("door", "door_hinge", "door_handle_bar", ([-0.25, -0.18, 0.30], [-0.22, -0.16, 0.40])),
        ("drawer", "drawer_slider", "drawer_handle_bar", ([-0.25, -0.05, 0.69], [-0.22, 0.05, 0.71])),
    ],
)
def test_handles_leave_a_gap_for_the_fingers(link_name, joint_name, bar, gap):
    origin = _joint_origin(joint_name)
    boxes = {name: (lo + origin, hi + origin) for name, (lo, hi) in _collision_boxes(link_name).items()}
    bar_lo, bar_hi = boxes[bar]
    np.testing.assert_allclose(
        bar_hi - bar_lo, [0.02, 0.02, 0.14] if link_name == "door" else [0.02, 0.14, 0.02], atol=1e-9
    )
    np.testing.assert_allclose([bar_lo[0], bar_hi[0]], [-0.27, -0.25], atol=1e-9)
    gap_lo, gap_hi = np.array(gap[0]), np.array(gap[1])
    for name, (lo, hi) in boxes.items():
        overlap = np.minimum(hi, gap_hi) - np.maximum(lo, gap_lo)
        assert (overlap <= 1e-9).any(), f"{name} blocks the gap behind the handle"


def test_inertials_are_explicit_and_plausible():
    masses = {}
    for link in _urdf_root().findall("link"):
        inertial = link.find("inertial")
        masses[link.get("name")] = float(inertial.find("mass").get("value"))
        i = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        tensor = np.array(
            [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
        )
        eig = np.linalg.eigvalsh(tensor)
        assert (eig > 0).all(), link.get("name")
        # Principal moments of any real body satisfy the triangle inequality.
        assert eig[0] + eig[1] >= eig[2] - 1e-12, link.get("name")
    assert masses == {"cabinet": 20.0, "door": 2.0, "drawer": 1.5}


@pytest.fixture(scope="module")
def box():
    """The shipped box loaded headless in ManiSkill (root fixed), with its env."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mani_skill.envs")
    env = gym.make("Empty-v1", obs_mode="state", num_envs=1, sim_backend="physx_cpu", render_backend="none")
    env.reset(seed=0)
    loader = env.unwrapped.scene.create_urdf_loader()
    loader.fix_root_link = True
    art = loader.load(str(experimental_box_urdf()), name="experimental_box")
    yield art
    env.close()


def test_loads_with_expected_links_joints_and_limits(box):
    assert [link.name for link in box.links] == ["cabinet", "door", "drawer"]
    assert [joint.name for joint in box.active_joints] == ["door_hinge", "drawer_slider"]
    # SAPIEN 3 reports a URDF "revolute" joint as "revolute_unwrapped".
    assert [joint.type for joint in box.active_joints] == [["revolute_unwrapped"], ["prismatic"]]
    np.testing.assert_allclose(box.qlimits[0].numpy(), [[0.0, DOOR_UPPER], [0.0, DRAWER_UPPER]], atol=1e-6)
    masses = [float(link.mass[0]) for link in box.links]
    np.testing.assert_allclose(masses, [20.0, 2.0, 1.5], rtol=1e-6)


def _handle_centre(box, link_name: str) -> np.ndarray:
    """World centre of the link's handle bar collision box (the one 14 cm long, 2 x 2 cm across)."""
    component = box.links_map[link_name]._objs[0]
    bars = [s for s in component.collision_shapes if sorted(np.round(2 * s.half_size, 4)) == [0.02, 0.02, 0.14]]
    assert len(bars) == 1
    return (component.entity_pose * bars[0].local_pose).p


@pytest.mark.parametrize(
    "qpos, door_handle, drawer_handle",
    [
        ([0.0, 0.0], [-0.26, -0.17, 0.35], [-0.26, 0.0, 0.70]),
        # Positive q swings the door's free edge outwards (-x) and pulls the drawer out (-x).
        ([DOOR_UPPER, DRAWER_UPPER], [-0.60, 0.27, 0.35], [-0.56, 0.0, 0.70]),
    ],
)
def test_handle_positions(box, qpos, door_handle, drawer_handle):
    import torch

    box.set_qpos(torch.tensor([qpos], dtype=torch.float32))
    np.testing.assert_allclose(_handle_centre(box, "door"), door_handle, atol=1e-5)
    np.testing.assert_allclose(_handle_centre(box, "drawer"), drawer_handle, atol=1e-5)
