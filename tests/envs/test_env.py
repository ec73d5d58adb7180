"""ArticulationActivation-v0 on the built-in box, CPU backend, both robots."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import pytest
import torch

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.genotypes import GenotypeError
from qdtraj_maniskill.tasks import TaskError

ROBOTS = ["panda", "floating_panda_gripper"]
TASKS = ["hinge_close", "hinge_open", "slider_open", "slider_close"]
FIRST_POSE_POSITION_TOLERANCE = 2e-3  # metres: the IK's position tolerance
FIRST_POSE_ANGLE_TOLERANCE = 2e-2  # radians: the IK's rotation tolerance

_envs: dict = {}


def make_env(task: str, robot: str):
    key = (task, robot)
    if key not in _envs:
        _envs[key] = gym.make(
            "ArticulationActivation-v0",
            task=f"experimental_box:{task}",
            robot_uids=robot,
            num_envs=1,
            sim_backend="physx_cpu",
        ).unwrapped
    return _envs[key]


def test_default_make_is_gamma1_panda_headless():
    env = gym.make("ArticulationActivation-v0")
    u = env.unwrapped
    assert u.task.ref == "experimental_box:hinge_close"
    assert u.robot_uids == "panda"
    assert u.task.s_init == pytest.approx(math.pi / 2) and u.task.s_target == 0.0
    obs, info = env.reset(seed=0)
    assert u.genotypes.shape == (1, 7)
    env.close()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(robot_uids="ur5"), "robot_uids"),
        (dict(interaction="telekinesis"), "interaction"),
        (dict(region_margin=-0.1), "region_margin"),
        (dict(ik_starts=0), "ik_starts"),
    ],
)
def test_env_checks_kwargs(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("ArticulationActivation-v0", **kwargs)


def test_unknown_task_and_joint_are_named():
    with pytest.raises(TaskError, match="no_such_task"):
        gym.make("ArticulationActivation-v0", task="experimental_box:no_such_task")
    with pytest.raises(TaskError, match="lid_hinge"):
        gym.make(
            "ArticulationActivation-v0",
            task=dict(urdf="builtin:experimental_box", joint="lid_hinge", s_init=0.0, s_target=0.5),
        )


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", TASKS)
def test_handle_genotype_succeeds(task, robot):
    env = make_env(task, robot)
    result = env.evaluate_genotypes(handle_genotype(task))
    assert bool(result.ik_success) and not bool(result.start_collision)
    assert bool(result.grasp_success)
    assert float(result.fitness) >= 0.65
    assert bool(result.success)
    joint_travel = (result.joint_pos[0, -1] - env.task.s_init) / env.task.travel
    assert float(joint_travel) > 0.95, "the object drive moved the joint to its target"


@pytest.mark.parametrize("robot", ROBOTS)
def test_free_space_genotype_does_not_grasp(robot):
    env = make_env("slider_open", robot)
    g = handle_genotype("slider_open")
    g[0, 0] -= 0.20  # 20 cm in front of the handle, same orientation
    result = env.evaluate_genotypes(g)
    assert bool(result.ik_success)
    assert not bool(result.grasp_success)
    assert float(result.fitness) == 0.0 and not bool(result.success)
    assert int(result.detach_step) == 0


@pytest.mark.parametrize("robot", ROBOTS)
def test_genotype_inside_the_door_is_a_start_collision(robot):
    env = make_env("hinge_open", robot)
    g = handle_genotype("hinge_open")
    g[0, :3] = torch.tensor([-0.21, -0.12, 0.45])  # TCP inside the shut door panel
    result = env.evaluate_genotypes(g)
    assert bool(result.start_collision)
    assert not bool(result.grasp_success) and float(result.fitness) == 0.0


@pytest.mark.parametrize("robot", ROBOTS)
def test_first_recorded_pose_is_the_genotype(robot):
    env = make_env("slider_open", robot)
    g = handle_genotype("slider_open")
    result = env.evaluate_genotypes(g)
    first = result.trajectory[0, 0]
    assert torch.linalg.norm(first[:3] - g[0, :3]) < FIRST_POSE_POSITION_TOLERANCE
    angle = 2 * torch.arccos(torch.clamp(torch.abs(torch.dot(first[3:], g[0, 3:])), max=1.0))
    assert angle < FIRST_POSE_ANGLE_TOLERANCE
    assert result.trajectory.shape == (1, env.schedule.total_steps + 1, 7)
    assert result.qpos.shape[:2] == (1, env.schedule.total_steps + 1)


def test_trajectory_is_frozen_after_detachment():
    env = make_env("slider_open", "floating_panda_gripper")
    g = handle_genotype("slider_open")
    g[0, 0] -= 0.20
    result = env.evaluate_genotypes(g)
    assert torch.equal(result.trajectory[0], result.trajectory[0, :1].expand_as(result.trajectory[0]))


@pytest.mark.parametrize("robot", ROBOTS)
def test_history_independence(robot):
    """The same genotype after different predecessors gives bit-identical results."""
    env = make_env("hinge_open", robot)
    g = handle_genotype("hinge_open")
    near = g.clone()
    near[0, 2] += 0.03
    far = g.clone()
    far[0, 0] -= 0.2
    reference = env.evaluate_genotypes(g)
    for predecessor in (g, near, far, near):
        env.evaluate_genotypes(predecessor)
        again = env.evaluate_genotypes(g)
        assert torch.equal(again.fitness, reference.fitness)
        assert torch.equal(again.trajectory, reference.trajectory)
        assert torch.equal(again.detach_step, reference.detach_step)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("interaction", ["adaptive", "where2act", "vatmart"])
def test_fresh_physx_system_equals_rebuilt_scene(robot, interaction):
    """A CPU reset moves the bodies into a new PhysX system instead of rebuilding the scene
    (envs/fresh_physx.py); after other evaluations, it gives what a scene rebuilt by ManiSkill
    at every reset gives, bit for bit."""
    kwargs = dict(task="experimental_box:slider_open", robot_uids=robot, interaction=interaction)
    fast = gym.make("ArticulationActivation-v0", **kwargs).unwrapped
    rebuilt = gym.make("ArticulationActivation-v0", reconfiguration_freq=1, **kwargs).unwrapped
    assert fast.reconfiguration_freq == 0 and rebuilt.reconfiguration_freq == 1
    handle = handle_genotype("slider_open")
    nearby = handle.clone()
    nearby[0, :3] += torch.tensor([0.01, 0.02, -0.01])
    try:
        for g in (handle, nearby):
            for predecessor in (nearby, handle):
                fast.evaluate_genotypes(predecessor, seed=1)
            # Seeded: the baselines draw their primitive / waypoints from the episode seed.
            a, b = fast.evaluate_genotypes(g, seed=0), rebuilt.evaluate_genotypes(g, seed=0)
            assert torch.equal(a.fitness, b.fitness) and torch.equal(a.detach_step, b.detach_step)
            assert torch.equal(a.trajectory, b.trajectory) and torch.equal(a.qpos, b.qpos)
    finally:
        fast.close()
        rebuilt.close()


def test_step_api_matches_run_evaluation():
    env = make_env("slider_open", "floating_panda_gripper")
    g = handle_genotype("slider_open")
    lean = env.evaluate_genotypes(g)
    env.reset(options={"genotypes": g})
    steps = 0
    terminated = torch.tensor([False])
    while not bool(terminated) and steps < env.schedule.total_steps:
        _, reward, terminated, _, info = env.step(env.action_space.sample())
        steps += 1
    assert bool(info["success"]) and bool(terminated)
    assert float(reward) == pytest.approx(float(lean.fitness))
    assert torch.equal(env.result().trajectory, lean.trajectory)


def test_reset_without_genotypes_samples_in_region_reproducibly():
    env = make_env("hinge_close", "panda")
    low, high = env.search_region()
    env.reset(seed=3)
    first = env.genotypes.clone()
    assert torch.all(first[0, :3] >= low) and torch.all(first[0, :3] <= high)
    assert torch.linalg.norm(first[0, 3:]) == pytest.approx(1.0, abs=1e-5)
    env.reset(seed=3)
    assert torch.equal(env.genotypes, first)
    env.reset()
    assert not torch.equal(env.genotypes, first)


@pytest.mark.parametrize(
    "genotypes, message",
    [
        (torch.zeros(1, 6), "shape"),
        (torch.zeros(2, 7), "rows"),
        (torch.zeros(1, 7, dtype=torch.int64), "floating point"),
        (torch.tensor([[0.0, 0.0, 0.5, float("nan"), 0.0, 0.0, 1.0]]), "NaN"),
        (torch.tensor([[0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]]), "zero-norm"),
        (torch.tensor([[0.0, 0.0, 0.5, 2.0, 0.0, 0.0, 0.0]]), "non-unit"),
        ([[0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]], "torch.Tensor"),
    ],
)
def test_bad_genotypes_are_rejected(genotypes, message):
    env = make_env("hinge_close", "panda")
    with pytest.raises(GenotypeError, match=message):
        env.reset(options={"genotypes": genotypes})


def test_nearly_unit_quaternion_is_normalised():
    env = make_env("slider_open", "panda")
    g = handle_genotype("slider_open")
    g[0, 3:] *= 1.005
    env.reset(options={"genotypes": g})
    assert torch.linalg.norm(env.genotypes[0, 3:]) == pytest.approx(1.0, abs=1e-6)


def test_maniskill_demo_random_action_runs():
    command = [
        sys.executable,
        "-m",
        "mani_skill.examples.demo_random_action",
        "-e",
        "qdtraj_maniskill:ArticulationActivation-v0",
        "-b",
        "cpu",
        "-rb",
        "none",
        "--render-mode",
        "none",
        "--quiet",
    ]
    completed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr[-3000:]


def test_grasp_candidates_straddle_the_door_and_change_no_evaluation():
    from qdtraj_maniskill.envs.link_surface import GRASP_CANDIDATES

    env = make_env("hinge_close", "panda")
    before = env.evaluate_genotypes(handle_genotype("hinge_close"))
    candidates = env.grasp_candidates()
    assert candidates.shape == (GRASP_CANDIDATES, 7) and candidates.dtype == torch.float32
    low, high = env.search_region()
    assert ((candidates[:, :3] >= low) & (candidates[:, :3] <= high)).all()
    assert torch.equal(candidates, env.grasp_candidates())
    after = env.evaluate_genotypes(handle_genotype("hinge_close"))
    assert torch.equal(before.trajectory, after.trajectory) and torch.equal(before.fitness, after.fitness)
    grasps = sum(bool(env.evaluate_genotypes(candidates[i : i + 1]).grasp_success) for i in range(12))
    assert grasps >= 1, "a third of the candidates grasp the door (README)"


def test_evaluate_genotypes_seeds_only_what_draws_from_the_seed():
    """An adaptive evaluation of given genotypes resets unseeded (the seed changes nothing in
    it); a robot-driven baseline's path and random genotypes (``genotypes=None``) still follow it."""
    from qdtraj_maniskill.envs.baseline_motions import where2act_primitives

    g = handle_genotype("hinge_close")
    adaptive = make_env("hinge_close", "floating_panda_gripper")
    a, b = adaptive.evaluate_genotypes(g, seed=0), adaptive.evaluate_genotypes(g, seed=5)
    assert torch.equal(a.trajectory, b.trajectory) and torch.equal(a.fitness, b.fitness)
    first, again = adaptive.evaluate_genotypes(None, seed=3), adaptive.evaluate_genotypes(None, seed=3)
    assert torch.equal(first.genotypes, again.genotypes)
    assert not torch.equal(first.genotypes, adaptive.evaluate_genotypes(None, seed=4).genotypes)

    other = next(s for s in range(1, 50) if not torch.equal(where2act_primitives(g, s), where2act_primitives(g, 0)))
    env = gym.make(
        "ArticulationActivation-v0",
        task="experimental_box:hinge_close",
        robot_uids="floating_panda_gripper",
        interaction="where2act",
    ).unwrapped
    try:
        same, repeat, moved = (env.evaluate_genotypes(g, seed=s) for s in (0, 0, other))
    finally:
        env.close()
    assert torch.equal(same.trajectory, repeat.trajectory)
    assert not torch.equal(same.trajectory, moved.trajectory), "the seed picks the Where2Act primitive"
