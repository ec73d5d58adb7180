"""Pose products on numpy float32 arrays, the same bits as ManiSkill's torch ``Pose``.

A raw pose is ``[..., 7]``: position (x, y, z) then quaternion (w, x, y, z). ManiSkill's
``Pose.__mul__`` and ``Pose.inv`` run some thirty torch calls each, ~10 us apiece on the small
batches of one evaluation (the start pose, a trajectory), more than the arithmetic; these
functions do the same float32 operations in the same order on numpy arrays (elementwise IEEE
operations, so the results are equal bit for bit: ``tests/test_pose_arrays.py``).
"""

from __future__ import annotations

import numpy as np

from .float32_scalars import to_float32s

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
    if a.size == 7 and a.dtype == b.dtype == np.float32:
        # One pose (each reset's start pose, root pose, IK target): about a hundred numpy
        # operations on [1]-shaped arrays cost ~0.26 ms, the same float32 operations on floats ~70 us.
        return np.array(_multiply_one(a.reshape(7).tolist(), b.reshape(7).tolist()), dtype=np.float32).reshape(a.shape)
    q = _quaternion_raw_multiply(a[..., 3:], b[..., 3:])
    q = np.where(q[..., 0:1] < 0, -q, q)
    return np.concatenate([a[..., :3] + rotate(a[..., 3:], b[..., :3]), q], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """The inverse raw poses of ``a``."""
    q = a[..., 3:] * _CONJUGATE
    return np.concatenate([rotate(q, -a[..., :3]), q], -1)


def _quaternion_multiply_one(a: list[float], b: list[float]) -> tuple[float, float, float, float]:
    """:func:`_quaternion_raw_multiply` of one pair, on float32 values held as Python floats
    (``float32_scalars``): every product and every sum rounded to float32, in numpy's order."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    p = to_float32s
    w0, x0, y0, z0 = p(aw * bw, aw * bx, aw * by, aw * bz)
    w1, x1, y1, z1 = p(ax * bx, ax * bw, ax * bz, ax * by)
    w2, x2, y2, z2 = p(ay * by, ay * bz, ay * bw, ay * bx)
    w3, x3, y3, z3 = p(az * bz, az * by, az * bx, az * bw)
    w, x, y, z = p(w0 - w1, x0 + x1, y0 - y1, z0 + z1)
    w, x, y, z = p(w - w2, x + x2, y + y2, z - z2)
    return p(w - w3, x - x3, y + y3, z + z3)


def _multiply_one(a: list[float], b: list[float]) -> list[float]:
    """:func:`multiply` of one pose pair (``[7]`` float32 values as Python floats)."""
    q = _quaternion_multiply_one(a[3:], b[3:])
    if q[0] < 0:
        q = (-q[0], -q[1], -q[2], -q[3])
    # rotate(a_q, b_p): a_q * (0, b_p) * conjugate(a_q)
    qw, qx, qy, qz = a[3:]
    turned = _quaternion_multiply_one(_quaternion_multiply_one(a[3:], [0.0, *b[:3]]), [qw, -qx, -qy, -qz])
    return [*to_float32s(a[0] + turned[1], a[1] + turned[2], a[2] + turned[3]), *q]
