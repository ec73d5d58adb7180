"""The press interaction on a procedural push button: start candidates that face the button's
outer face, and a closed gripper that pushes it in along its axis."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qdtraj_maniskill.envs.link_surface import PRESS_GAP, ConvexSet, press_candidates
from support.procedural_button import PANEL_ROBOT_POSE, button_task, panel_with_button

CANDIDATE_TOLERANCE = 1e-5
"""Metres: float32 candidate poses against float64 geometry."""


def _box(centre, size):
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    return np.asarray(centre) + corners * np.asarray(size)


def test_press_candidates_face_the_outer_face_a_few_millimetres_in_front_along_the_push():
    button = _box((-0.105, 0.0, 0.5), (0.01, 0.02, 0.02))  # its outer face at x = -0.11, pushed along +x
    panel = _box((-0.09, 0.0, 0.5), (0.02, 0.3, 0.3))
    wall = _box((-0.125, 0.03, 0.5), (0.05, 0.01, 0.3))  # 2 cm off the button, 5 cm out of the panel
    tip = 0.01
    fingers = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.02, 0.02) for z in (-0.04, tip)])
    hand = np.array([[x, y, -0.06] for x in (-0.03, 0.03) for y in (-0.1, 0.0, 0.1)])
    gripper = np.concatenate([fingers, hand])
    push = np.array([1.0, 0.0, 0.0])
    poses = press_candidates([button], [button, panel, wall], push, gripper, count=64).astype(np.float64)
    assert poses.shape == (64, 7)
    rotations = Rotation.from_quat(poses[:, [4, 5, 6, 3]]).as_matrix()
    assert np.allclose(rotations[:, :, 2], push, atol=CANDIDATE_TOLERANCE), "the approach runs along the push"
    tips = poses[:, 0] + tip
    assert np.all((tips >= -0.11 - PRESS_GAP[1] - 1e-4) & (tips <= -0.11 - PRESS_GAP[0] + 1e-4)), "fingertips in front"
    assert np.all(np.abs(poses[:, 1]) <= 0.01 + CANDIDATE_TOLERANCE) and np.all(
        np.abs(poses[:, 2] - 0.5) <= 0.01 + 1e-5
    )
    world = poses[:, None, :3] + np.einsum("nij,pj->npi", rotations, gripper)
    assert not ConvexSet([panel, wall]).inside(world.reshape(-1, 3), 0.0).any(), "the hand clears the wall"
    assert len(press_candidates([button], [button], -push, gripper, count=8)) == 8, "any face against the push"
    assert len(press_candidates([button], [button, _box((-0.2, 0, 0.5), (0.1, 0.3, 0.3))], push, gripper)) == 0


def test_under_an_overhang_press_candidates_lean_their_approach():
    button = _box((-0.105, 0.0, 0.5), (0.01, 0.02, 0.02))
    panel = _box((-0.09, 0.0, 0.5), (0.02, 0.3, 0.3))
    overhang = _box((-0.16, 0.0, 0.56), (0.09, 0.3, 0.09))  # its underside 1.5 cm above the button's centre
    fingers = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.02, 0.02) for z in (-0.04, 0.01)])
    gripper = np.concatenate([fingers, [[x, y, -0.06] for x in (-0.03, 0.03) for y in (-0.1, 0.0, 0.1)]])
    push = np.array([1.0, 0.0, 0.0])
    solids = [button, panel, overhang]
    assert len(press_candidates([button], solids, push, gripper, count=32)) == 0, "no room along the axis"
    poses = press_candidates([button], solids, push, gripper, tilt_deg=30.0, count=32).astype(np.float64)
    assert len(poses) == 32
    rotations = Rotation.from_quat(poses[:, [4, 5, 6, 3]]).as_matrix()
    assert np.all(rotations[:, :, 2] @ push >= np.cos(np.radians(30.0)) - CANDIDATE_TOLERANCE)
    world = poses[:, None, :3] + np.einsum("nij,pj->npi", rotations, gripper)
    assert not ConvexSet([panel, overhang]).inside(world.reshape(-1, 3), 0.0).any()
    assert np.all(world[:, :, 0].max(axis=1) <= -0.11 - PRESS_GAP[0] + 1e-4), "the leading fingertip in front"


@pytest.fixture(scope="module")
def button_env(tmp_path_factory):
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env)

    urdf = panel_with_button(tmp_path_factory.mktemp("button"), proud=0.002, wall=False)
    env = gym.make(
        "ArticulationActivation-v0",
        task=button_task(urdf, robot_pose=PANEL_ROBOT_POSE),
        sim_backend="physx_cpu",
        render_backend="none",
        obs_mode="none",
    ).unwrapped
    yield env
    env.close()


def test_the_remedied_task_is_pressed_by_the_closed_gripper_to_success(button_env):
    env = button_env
    assert env.interaction.name == "press" and env.judges_press, "the task's interaction: the remedy"
    assert np.allclose(env.push_direction(), [1.0, 0.0, 0.0])
    candidates = env.grasp_candidates()
    assert len(candidates) > 0
    result = None
    for i in range(16):  # the first reachable candidates press the button in
        result = env.evaluate_genotypes(candidates[i : i + 1])
        if bool(result.success[0]):
            break
    assert bool(result.success[0]) and bool(result.grasp_success[0]) and float(result.fitness[0]) >= 0.65
    fingers = result.qpos[0][:, env._gripper_qpos_index]
    assert float(fingers.abs().max()) < 1e-3, "the fingers stay closed, from the start"
    again = env.evaluate_genotypes(candidates[i : i + 1])
    assert float(again.fitness[0]) == float(result.fitness[0]), "a press depends only on its genotype"


def test_a_press_that_starts_too_far_touches_nothing(button_env):
    env = button_env
    candidates = env.grasp_candidates()
    reached = [i for i in range(16) if bool(env.evaluate_genotypes(candidates[i : i + 1]).grasp_success[0])]
    genotype = candidates[reached[0] : reached[0] + 1].clone()
    genotype[0, 0] -= 0.03  # 3 cm further back: more than the path's first half covers
    result = env.evaluate_genotypes(genotype)
    assert bool(result.ik_success[0]) and not bool(result.start_collision[0])
    assert not bool(result.grasp_success[0]) and float(result.fitness[0]) == 0.0
    assert int(env.evaluation.steps[0]) == env.schedule.close_steps + env.evaluation.press_window, "ends at its window"
