"""The numpy pose products equal ManiSkill's torch ``Pose`` bit for bit."""

import numpy as np
import pytest
import torch
from mani_skill.utils.structs.pose import Pose

from qdtraj_maniskill.envs import pose_arrays


def _random_poses(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([rng.uniform(-2, 2, size=(n, 3)), q], 1).astype(np.float32)


@pytest.mark.parametrize("sizes", [(1, 1), (1, 49), (49, 1), (64, 64)])
def test_multiply_equals_maniskill_pose_product(sizes):
    rng = np.random.default_rng(sum(sizes))
    a, b = _random_poses(rng, sizes[0]), _random_poses(rng, sizes[1])
    expected = (Pose.create(torch.from_numpy(a)) * Pose.create(torch.from_numpy(b))).raw_pose.numpy()
    got = pose_arrays.multiply(a, b)
    assert got.dtype == np.float32 and got.shape == expected.shape
    assert got.tobytes() == expected.tobytes()


def test_inverse_equals_maniskill_pose_inverse():
    a = _random_poses(np.random.default_rng(3), 64)
    expected = Pose.create(torch.from_numpy(a)).inv().raw_pose.numpy()
    assert pose_arrays.inverse(a).tobytes() == expected.tobytes()
    # and composed, as the env maps world trajectories into the object frame
    b = _random_poses(np.random.default_rng(4), 49)
    expected = (Pose.create(torch.from_numpy(a[:1])).inv() * Pose.create(torch.from_numpy(b))).raw_pose.numpy()
    assert pose_arrays.multiply(pose_arrays.inverse(a[:1]), b).tobytes() == expected.tobytes()


def test_rotate_keeps_leading_shapes():
    q = _random_poses(np.random.default_rng(5), 1)[:, 3:]
    points = np.zeros((2, 5, 3), dtype=np.float32)
    points[..., 0] = 1
    rotated = pose_arrays.rotate(q, points)
    assert rotated.shape == (2, 5, 3)
    np.testing.assert_allclose(np.linalg.norm(rotated, axis=-1), 1.0, rtol=1e-6)


def test_one_pose_pair_keeps_its_shape():
    rng = np.random.default_rng(6)
    a, b = _random_poses(rng, 1), _random_poses(rng, 1)
    assert pose_arrays.multiply(a, b).shape == (1, 7)
    assert pose_arrays.multiply(a[0], b[0]).shape == (7,)
    assert pose_arrays.multiply(a[0], b[0]).tobytes() == pose_arrays.multiply(a, b).tobytes()
