"""The panda's multi-start IK: solutions solved on demand, in start order."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.assets.box_handles import handle_genotype


@pytest.fixture(scope="module")
def env():
    env = gym.make("ArticulationActivation-v0", obs_mode="none", render_backend="none").unwrapped
    yield env
    env.close()


def _targets_in_base(env, genotypes: torch.Tensor) -> np.ndarray:
    world = env.object_pose * Pose.create_from_pq(p=genotypes[:, :3], q=genotypes[:, 3:])
    return (env.robot_setup.base_pose.inv() * world).raw_pose.numpy()


def _counting(solver, monkeypatch) -> list[int]:
    calls = [0]
    original = type(solver).solve_start

    def counted(self, index, target):
        calls[0] += 1
        return original(self, index, target)

    monkeypatch.setattr(type(solver), "solve_start", counted)
    return calls


def test_first_solution_does_not_solve_every_start(env, monkeypatch):
    solver = env.robot_setup.ik_solver
    calls = _counting(solver, monkeypatch)
    solutions = solver.candidates(_targets_in_base(env, handle_genotype("hinge_close")), 4)[0]
    assert solutions[0] is not None
    first_cost = calls[0]
    assert first_cost < solver.num_starts
    solutions[0]
    assert calls[0] == first_cost  # cached, not solved again


def test_solutions_do_not_depend_on_the_order_they_are_asked_for(env):
    target = _targets_in_base(env, handle_genotype("slider_open"))
    ascending = env.robot_setup.ik_solver.candidates(target, 4)[0]
    forward = [ascending[r] for r in range(4)]
    backward = env.robot_setup.ik_solver.candidates(target, 4)[0]
    backward = [backward[r] for r in reversed(range(4))][::-1]
    assert sum(x is not None for x in forward) >= 2
    for a, b in zip(forward, backward):
        assert (a is None and b is None) or np.array_equal(a, b)
    found = [x for x in forward if x is not None]
    target_pose = sapien.Pose(target[0, :3].astype(np.float64), target[0, 3:].astype(np.float64))
    for i, qpos in enumerate(found):
        assert np.array_equal(env.robot_setup.ik_solver.clip(qpos), qpos)  # inside the joint limits
        assert env.robot_setup.ik_solver.reaches(qpos, target_pose)
        for other in found[:i]:
            assert np.abs(qpos - other).max() >= 1e-2


def test_unreachable_target_has_no_solution(env):
    far = handle_genotype("hinge_close")
    far[0, 0] += 3.0
    solutions = env.robot_setup.ik_solver.candidates(_targets_in_base(env, far), 4)[0]
    assert not solutions
    assert all(solutions[r] is None for r in range(4))
