"""A link's collision geometry as points, in the frame of a given pose (the object's)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from mani_skill.utils.structs import Link
from mani_skill.utils.structs.pose import Pose
from sapien import physx


def shape_points(shape: physx.PhysxCollisionShape) -> np.ndarray:
    """``[K, 3]`` float64 points whose convex hull bounds ``shape``, in the shape's frame."""
    if isinstance(shape, physx.PhysxCollisionShapeBox):
        h = np.asarray(shape.half_size)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return signs * h
    if isinstance(shape, (physx.PhysxCollisionShapeConvexMesh, physx.PhysxCollisionShapeTriangleMesh)):
        return np.asarray(shape.vertices) * np.asarray(shape.scale)
    if isinstance(shape, physx.PhysxCollisionShapeSphere):
        r = shape.radius
        return np.array([[-r, -r, -r], [r, r, r]])
    if isinstance(shape, physx.PhysxCollisionShapeCapsule):
        r, h = shape.radius, shape.half_length
        return np.array([[-h - r, -r, -r], [h + r, r, r]])
    if isinstance(shape, physx.PhysxCollisionShapeCylinder):
        r, h = shape.radius, shape.half_length
        return np.array([[-h, -r, -r], [h, r, r]])
    raise TypeError(f"unsupported collision shape {type(shape).__name__}")


def link_shape_points(
    link: Link, frame: Pose, points_of: Callable[[physx.PhysxCollisionShape], np.ndarray] = shape_points
) -> list[np.ndarray]:
    """One ``[K, 3]`` float64 array per collision shape of ``link`` at its current pose: the
    ``points_of(shape)`` (:func:`shape_points` by default) expressed in ``frame`` (a batch-1
    world pose).

    Read from the first sub-scene.
    """
    link_pose = frame.sp.inv() * link.pose.sp
    points = []
    for shape in link._bodies[0].get_collision_shapes():
        to_frame = (link_pose * shape.local_pose).to_transformation_matrix()
        points.append(points_of(shape) @ to_frame[:3, :3].T + to_frame[:3, 3])
    return points


def link_bounds(link: Link, frame: Pose) -> tuple[torch.Tensor, torch.Tensor]:
    """Axis-aligned bounds, in ``frame``, of ``link``'s collision geometry at its current pose.

    Read from the first sub-scene (all sub-scenes hold the same object in the same state when
    called after setting the start qpos).

    Returns:
        ``(low, high)``, ``[3]`` float32 tensors on the frame pose's device.

    Raises:
        ValueError: the link has no collision geometry.
    """
    shapes = link_shape_points(link, frame)
    if not shapes:
        raise ValueError(f"link {link.name!r} has no collision geometry: cannot place a search region around it")
    points = np.concatenate(shapes, axis=0)
    return (
        torch.tensor(points.min(axis=0), dtype=torch.float32, device=frame.device),
        torch.tensor(points.max(axis=0), dtype=torch.float32, device=frame.device),
    )
