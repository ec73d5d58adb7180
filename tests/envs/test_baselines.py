"""Robot-driven baseline interactions (Where2Act-AS, VAT-Mart-AS) on the built-in box."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch

import qdtraj_maniskill  # noqa: F401
from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.genotypes import random_genotypes
from qdtraj_maniskill.envs import baseline_motions

PULL = baseline_motions.WHERE2ACT_PRIMITIVES.index("pull")


def make(task: str, robot: str, interaction: str):
    return gym.make(
        "ArticulationActivation-v0", task=f"experimental_box:{task}", robot_uids=robot, interaction=interaction
    ).unwrapped


@pytest.mark.parametrize("robot", ["panda", "floating_panda_gripper"])
def test_where2act_pull_on_the_drawer_handle_opens_the_drawer(robot):
    env = make("slider_open", robot, "where2act")
    env.reset(options={"genotypes": handle_genotype("slider_open"), "where2act_primitives": torch.tensor([PULL])})
    result = env.run_evaluation()
    assert bool(result.grasp_success)
    assert float(result.joint_pos[0].max()) > 0.15, "pulling the handle 30 cm slides the drawer out"
    assert float(result.fitness) >= 0.65


@pytest.mark.parametrize("interaction", ["where2act", "vatmart"])
def test_task_joint_is_passive_in_baseline_modes(interaction):
    """Untouched, the passive joint stays at s_init; the adaptive mode's drive would move it."""
    far = handle_genotype("slider_open")
    far[0, 0] -= 0.25
    moved = {}
    for mode in (interaction, "adaptive"):
        env = make("slider_open", "floating_panda_gripper", mode)
        env.reset(options={"genotypes": far})
        for _ in range(env.schedule.close_steps + env.schedule.move_steps):
            env.step(None)
        moved[mode] = float(env.object.get_qpos()[0, env.task_joint_index])
    assert abs(moved[interaction] - 0.0) < 1e-3
    assert moved["adaptive"] > 0.15


def test_where2act_primitives_are_per_genotype_and_cover_all_six():
    low, high = torch.tensor([-0.3, -0.2, 0.3]), torch.tensor([-0.2, 0.2, 0.8])
    genotypes = random_genotypes(200, low, high, generator=torch.Generator().manual_seed(0))
    first = baseline_motions.where2act_primitives(genotypes, seed=0)
    assert torch.equal(first, baseline_motions.where2act_primitives(genotypes, seed=0))
    assert set(first.tolist()) == set(range(6))
    assert not torch.equal(first, baseline_motions.where2act_primitives(genotypes, seed=1))


def test_where2act_path_is_straight_along_the_approach_for_push():
    start = handle_genotype("slider_open")  # TCP z (approach) = object +x
    path = baseline_motions.where2act_paths(start, torch.tensor([0]), length=0.3, steps=40)
    assert path.shape == (1, 40, 7)
    assert torch.allclose(path[0, -1, :3], start[0, :3] + torch.tensor([0.3, 0.0, 0.0]), atol=1e-5)
    assert torch.allclose(path[0, :, 3:], start[:, 3:].expand(40, -1))


def test_vatmart_waypoints_are_bounded_residuals_and_reproducible():
    start = handle_genotype("slider_open").repeat(3, 1)
    start[1, 0] += 0.01
    gens = lambda: baseline_motions.individual_generators(start, seed=0)  # noqa: E731
    options = dict(num_waypoints=5, position_step=0.06, rotation_step_deg=15.0, steps=40)
    path = baseline_motions.vatmart_paths(start, gens(), **options)
    again = baseline_motions.vatmart_paths(start, gens(), **options)
    assert torch.equal(path, again)
    assert path.shape == (3, 40, 7)
    assert torch.allclose(path[..., 3:].norm(dim=-1), torch.ones(3, 40), atol=1e-5)
    # 5 residual steps of at most 6 cm per axis each: at most 5 * 0.06 * sqrt(3) from the start
    assert float((path[..., :3] - start[:, None, :3]).norm(dim=-1).max()) <= 5 * 0.06 * 3**0.5 + 1e-6
    assert torch.equal(path[0], path[2]), "the same genotype draws the same waypoints"
    assert not torch.equal(path[0], path[1]), "another genotype draws others"
