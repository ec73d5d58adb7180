"""Fetch, SO-100 and Koch v1.1 in ArticulationActivation-v0: each loads from ManiSkill's own
assets (no render device, no download), places its TCP by IK, and evaluates a few start poses
the same way twice. Tiny: a few evaluations each, IK with few starts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.envs import pose_arrays
from qdtraj_maniskill.robots import ADDED_TCP_LINK, ROBOTS

CASES = {
    "fetch": "experimental_box:hinge_close",
    "so100": "experimental_box_small:hinge_close",
    "koch-v1.1": "experimental_box_small:hinge_close",
}
IK_STARTS = 4
CANDIDATES = 3

_envs: dict = {}


def make_env(robot: str):
    if robot not in _envs:
        _envs[robot] = gym.make(
            "ArticulationActivation-v0",
            task=CASES[robot],
            robot_uids=robot,
            sim_backend="physx_cpu",
            render_backend="none",
            ik_starts=IK_STARTS,
        ).unwrapped
    return _envs[robot]


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    for env in _envs.values():
        env.close()
    _envs.clear()


def _reachable_genotype(env) -> torch.Tensor:
    """The TCP's pose (object frame) at the robot's rest configuration: a start IK must reach."""
    setup = env.robot_setup
    model = setup.ik_solver._model
    model.compute_forward_kinematics(setup.rest_qpos)
    tcp = model.get_link_pose(setup.ik_solver._tcp_index)
    in_base = np.concatenate([tcp.p, tcp.q]).astype(np.float32)[None]
    world = pose_arrays.multiply(setup.base_pose.raw_pose.numpy(), in_base)
    return torch.from_numpy(pose_arrays.multiply(env._object_from_world, world))


@pytest.mark.parametrize("robot", list(CASES))
def test_the_robot_loads_with_its_description(robot):
    env = make_env(robot)
    description = ROBOTS[robot]
    links = env.agent.robot.links_map
    assert env.tcp_link.name == description.tcp_link
    if description.tcp_frame is not None:
        assert ADDED_TCP_LINK in links
    assert all(name in links for name in description.contact_links)
    joints = {joint.name for joint in env.agent.robot.get_active_joints()}
    assert set(description.drive_joints) | set(description.gripper_joints) | set(description.held_joints) <= joints


@pytest.mark.parametrize("robot", list(CASES))
def test_ik_reaches_a_reachable_start_and_the_evaluation_repeats(robot):
    env = make_env(robot)
    genotype = _reachable_genotype(env)
    first = env.evaluate_genotypes(genotype)
    assert bool(first.ik_success[0])
    reached = first.trajectory[0, 0].numpy()
    tolerance = ROBOTS[robot].ik
    assert np.linalg.norm(reached[:3] - genotype[0, :3].numpy()) <= tolerance.position_tolerance
    again = env.evaluate_genotypes(genotype)
    for field in ("fitness", "grasp_success", "start_collision", "trajectory", "qpos"):
        assert torch.equal(getattr(first, field), getattr(again, field)), field


@pytest.mark.parametrize("robot", list(CASES))
def test_grasp_candidates_evaluate_to_valid_results(robot):
    env = make_env(robot)
    candidates = env.grasp_candidates()[:: max(1, len(env.grasp_candidates()) // CANDIDATES)][:CANDIDATES]
    for genotype in candidates:
        result = env.evaluate_genotypes(genotype[None])
        fitness = float(result.fitness[0])
        assert 0.0 <= fitness <= 1.0
        assert not bool(result.success[0]) or bool(result.grasp_success[0])


def test_the_fetch_base_holds_still():
    env = make_env("fetch")
    genotype = _reachable_genotype(env)
    env.evaluate_genotypes(genotype)
    names = [joint.name for joint in env.agent.robot.get_active_joints()]
    held = [names.index(name) for name in ROBOTS["fetch"].held_joints]
    start, end = env.result().qpos[0, 0, held], env.result().qpos[0, -1, held]
    assert torch.allclose(start, end, atol=1e-2)  # metres / radians: stiff holds, a few mm of give


def test_an_unknown_robot_is_refused_naming_the_known_ones():
    with pytest.raises(QDInputError, match="known robots are"):
        gym.make("ArticulationActivation-v0", robot_uids="no_such_robot", render_backend="none")
