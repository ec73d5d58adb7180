"""Fetch, SO-100 and Koch v1.1 in ArticulationActivation-v0: each loads from ManiSkill's own
assets (no render device, no download), places its TCP by IK, and evaluates a few start poses
the same way twice. Tiny: a few evaluations each, IK with few starts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.envs import pose_arrays
from qdtraj_maniskill.envs.placement import ArmIKSolver
from qdtraj_maniskill.envs.probes import start_contacts
from qdtraj_maniskill.envs.robot_setup import arm_links
from qdtraj_maniskill.robots import ADDED_TCP_LINK, ROBOTS

CASES = {
    "fetch": "experimental_box:hinge_close",
    "so100": "experimental_box_small:hinge_close",
    "koch-v1.1": "experimental_box_koch:hinge_close",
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
def test_the_arm_links_are_the_robot_outside_the_hand_that_carries_the_jaws(robot):
    env = make_env(robot)
    robot_links = [link for link in env.agent.robot.get_links() if link._bodies[0].get_collision_shapes()]
    fingers = [env.agent.robot.links_map[name] for name in ROBOTS[robot].contact_links]
    arm = {link.name for link in arm_links(robot_links, fingers)}
    assert arm and not arm & set(ROBOTS[robot].contact_links)
    hand = {link.name for link in robot_links} - arm
    assert set(ROBOTS[robot].contact_links) <= hand and len(hand) <= 3, "the hand: the jaws and the link carrying them"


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


ENV_IK_STARTS = 20
"""The env's default ``ik_starts``."""
FIVE_JOINT_ARMS = [name for name, description in ROBOTS.items() if description.ik.position_first]
OFF_SUBSET_DEGREES = 20.0
"""Degrees a reachable pose is turned: off the 5-D subset a 5-DOF arm reaches, within its tolerance."""


@pytest.mark.parametrize("robot", FIVE_JOINT_ARMS)
def test_position_first_ik_reaches_poses_turned_off_the_arms_subset(robot):
    """Poses of random configurations, turned about random axes: the TCP exactly on the
    position, the orientation as close as the arm allows, within the tolerance (what the
    refinement keeps is on the position: every solution reaches the target)."""
    env = make_env(robot)
    ik = ROBOTS[robot].ik
    solver = ArmIKSolver(
        env.agent.robot,
        env.tcp_link,
        list(ROBOTS[robot].drive_joints),
        env.robot_setup.rest_qpos,
        num_starts=ENV_IK_STARTS,
        position_tolerance=ik.position_tolerance,
        rotation_tolerance=ik.rotation_tolerance,
        position_first=True,
    )
    rng = np.random.default_rng(0)
    arm = solver._arm_mask.astype(bool)
    reached = 0
    for _ in range(6):
        qpos = solver._starts[0].copy()
        qpos[arm] = rng.uniform(solver._lower[arm], solver._upper[arm])
        solver._model.compute_forward_kinematics(qpos)
        pose = solver._model.get_link_pose(solver._tcp_index)
        axis = rng.normal(size=3)
        half = np.radians(OFF_SUBSET_DEGREES) / 2
        turn = sapien.Pose(q=np.concatenate([[np.cos(half)], np.sin(half) * axis / np.linalg.norm(axis)]))
        target = sapien.Pose(pose.p, (sapien.Pose(q=pose.q) * turn).q)
        solutions = [solver.solve_start(k, target) for k in range(solver.num_starts)]
        found = [q for q in solutions if q is not None]
        assert all(solver.reaches(q, target) for q in found)
        reached += bool(found)
    assert reached >= 5  # a configuration near a joint limit may leave the turned pose beyond the arm


def test_an_unknown_robot_is_refused_naming_the_known_ones():
    with pytest.raises(QDInputError, match="known robots are"):
        gym.make("ArticulationActivation-v0", robot_uids="no_such_robot", render_backend="none")


def test_a_lowered_fetch_holds_its_torso_down_with_its_base_on_the_ground():
    from qdtraj_maniskill.tasks import load_task

    task = load_task(CASES["fetch"], robot="fetch").to_dict()
    task["robot_pose"] = [*task["robot_pose"][:2], -0.2, *task["robot_pose"][3:]]  # the torso 20 cm down
    env = gym.make(
        "ArticulationActivation-v0", task=task, robot_uids="fetch", sim_backend="physx_cpu",
        render_backend="none", ik_starts=IK_STARTS,
    ).unwrapped  # fmt: skip
    try:
        robot = env.agent.robot
        torso = [joint.name for joint in robot.get_active_joints()].index(ROBOTS["fetch"].lift_joint)
        lowered = float(env.agent.keyframes["rest"].qpos[torso]) - 0.2
        assert float(robot.pose.p[0, 2]) == pytest.approx(0.0, abs=1e-6)
        assert env.robot_setup.rest_qpos[torso] == pytest.approx(lowered)
        env.evaluate_genotypes(_reachable_genotype(env))
        path = env.result().qpos[0, :, torso]
        assert torch.allclose(path, torch.full_like(path, lowered), atol=1e-2)
    finally:
        env.close()


def test_the_ground_under_fetch_s_wheels_is_no_start_contact():
    from qdtraj_maniskill.envs.probes import start_contacts

    env = make_env("fetch")
    contacts = start_contacts(env, _reachable_genotype(env)[0])
    assert not any("wheel" in pair for pair in contacts), contacts


def test_start_contacts_tell_the_robot_from_an_object_link_of_the_same_name():
    """A PartNet object's links are called link_0, link_1...; so are the Koch's. The probe tells
    them apart by their bodies: with the box's door renamed link_1, a jaw in the door reads
    "<the Koch's link> <-> link_1", never the door as the robot's side."""
    env = make_env("koch-v1.1")
    door = env.moving_link._bodies[0].entity
    collided = []
    for genotype in env.grasp_candidates()[:128]:
        if bool(env.evaluate_genotypes(genotype[None], seed=0).start_collision[0]):
            collided.append(genotype)
            if len(collided) == 3:
                break
    assert collided, "some of the door's grasp candidates start in the door"
    name = door.name
    door.name = "link_1"
    try:
        pairs = [pair.split(" <-> ") for genotype in collided for pair in start_contacts(env, genotype, seed=0)]
    finally:
        door.name = name
    robot_names = {link.name for link in env.agent.robot.get_links()}
    assert ["link_1"] in [[other] for _, other in pairs], "the renamed door is on the object's side"
    assert all(robot in robot_names and other in ("link_1", "cabinet", "drawer", "ground") for robot, other in pairs)
