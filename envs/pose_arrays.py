"""Pose products on numpy float32 arrays, the same bits as ManiSkill's torch ``Pose``.

A raw pose is ``[..., 7]``: position (x, y, z) then quaternion (w, x, y, z). ManiSkill's
``Pose.__mul__`` and ``Pose.inv`` run some thirty torch calls each, whose per-call cost on the
small batches of one evaluation (the start pose, a trajectory) exceeds the arithmetic; these
functions do the same float32 operations in the same order on numpy arrays (elementwise IEEE
operations, so the results are equal bit for bit: ``tests/test_pose_arrays.py``).
"""

from __future__ import annotations

import numpy as np

_CONJUGATE = np.array([1, -1, -1, -1], dtype=np.float32)


def _quaternion_raw_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    ow = aw * bw - ax * bx - ay * by - az * bz
    ox = aw * bx + ax * bw + ay * bz - az * by
    oy = aw * by - ax * bz + ay * bw + az * bx
    oz = aw * bz + ax * by - ay * bx + az * bw
    return np.stack((ow, ox, oy, oz), -1)


def rotate(q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``[..., 3]`` ``points`` rotated by unit quaternions ``q`` (``[..., 4]``, w first), broadcast."""
    as_quaternion = np.concatenate([np.zeros(points.shape[:-1] + (1,), dtype=points.dtype), points], -1)
    return _quaternion_raw_multiply(_quaternion_raw_multiply(q, as_quaternion), q * _CONJUGATE)[..., 1:]


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a * b``: ``b`` expressed in ``a``'s frame, raw poses broadcast against each other
    (a batch of one against a batch of ``B``); the quaternion's real part is made >= 0."""
    a, b = np.broadcast_arrays(a, b)
    q = _quaternion_raw_multiply(a[..., 3:], b[..., 3:])
    q = np.where(q[..., 0:1] < 0, -q, q)
    return np.concatenate([a[..., :3] + rotate(a[..., 3:], b[..., :3]), q], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """The inverse raw poses of ``a``."""
    q = a[..., 3:] * _CONJUGATE
    return np.concatenate([rotate(q, -a[..., :3]), q], -1)
