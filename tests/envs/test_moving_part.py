"""A handle modelled as a child link of the moving part counts as the part (PartNet doors with
a lever link, a safe's door with fixed knob links): a grasp on it is a grasp, the search region
and the surface sampler cover it, ``collision: coacd_moving_link`` decomposes it."""

import re

import gymnasium as gym
import pytest

import qdtraj_maniskill  # noqa: F401
from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.assets.experimental_box import SHIPPED_DIR, URDF_NAME
from qdtraj_maniskill.envs.object_loading import moving_part_names
from qdtraj_maniskill.tasks import load_task

_HANDLE_COLLISIONS = re.compile(r'\s*<collision name="door_handle_[a-z_]+">.*?</collision>', re.S)


def _box_with_a_handle_link(tmp_path):
    """The experimental box with the door's handle bar and posts in a link of their own, fixed to the door."""
    source = SHIPPED_DIR / URDF_NAME
    text = source.read_text()
    door = text[text.index('<link name="door">') : text.index("</link>", text.index('<link name="door">'))]
    handle = "".join(_HANDLE_COLLISIONS.findall(door))
    assert handle.count("<collision") == 3
    text = text.replace(door, _HANDLE_COLLISIONS.sub("", door))
    handle_link = (
        '<link name="door_handle"><inertial><origin xyz="-0.04 -0.39 0"/><mass value="0.1"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>' + handle + "</link>"
        '<joint name="door_handle_mount" type="fixed"><parent link="door"/><child link="door_handle"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/></joint>'
    )
    text = text.replace("</robot>", handle_link + "</robot>")
    (tmp_path / "meshes").symlink_to(source.parent / "meshes")
    path = tmp_path / "box_with_handle_link.urdf"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def handle_link_urdf(tmp_path_factory):
    return _box_with_a_handle_link(tmp_path_factory.mktemp("handle_link"))


@pytest.fixture(scope="module")
def handle_link_env(handle_link_urdf):
    urdf = handle_link_urdf
    task = load_task(
        {
            "urdf": str(urdf),
            "joint": "door_hinge",
            "s_init": "0deg",
            "s_target": "90deg",
            "robot_pose": [-0.8, 0, 0, 1, 0, 0, 0],
        }
    )
    env = gym.make("ArticulationActivation-v0", task=task, robot_uids="panda").unwrapped
    yield env
    env.close()


def test_the_moving_part_is_the_link_and_the_links_it_carries(handle_link_env):
    env = handle_link_env
    assert [link.name for link in env.moving_part] == ["door", "door_handle"]
    low, high = env.search_region()
    # Shut, the panel's front face is at x = -0.22 and the handle bar's at -0.27: the region
    # (5 cm around the part) reaches past the bar.
    assert float(low[0]) < -0.27 - 0.04


def test_a_grasp_on_a_handle_link_holds_the_part(handle_link_env):
    result = handle_link_env.evaluate_genotypes(handle_genotype("hinge_open"), seed=0)
    assert bool(result.grasp_success[0]) and bool(result.success[0]), (result.fitness, result.detach_step)


def test_surface_candidates_lie_on_the_handle_link_too(handle_link_env):
    candidates = handle_link_env.grasp_candidates()
    assert candidates.shape[0] > 0
    # The bar, shut: x -0.27..-0.25, y = -0.17, z 0.28..0.42 (the panel's front face is at x = -0.22).
    on_the_bar = (
        (candidates[:, 0] < -0.235) & ((candidates[:, 1] + 0.17).abs() < 0.03) & ((candidates[:, 2] - 0.35).abs() < 0.1)
    )
    assert bool(on_the_bar.any())


def test_coacd_moving_link_decomposes_the_links_the_part_carries(handle_link_env, handle_link_urdf):
    # collision: coacd_moving_link picks its links by this, before the articulation exists.
    builder = handle_link_env.scene.create_urdf_loader().parse(str(handle_link_urdf))["articulation_builders"][0]
    assert moving_part_names(builder, "door") == {"door", "door_handle"}
    assert moving_part_names(builder, "drawer") == {"drawer"}
