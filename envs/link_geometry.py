"""A link's collision geometry as points, in the frame of a given pose (the object's), and the
links that move with a task's moving link."""

from __future__ import annotations

from collections.abc import Callable, Sequence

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
    links: Link | Sequence[Link],
    frame: Pose,
    points_of: Callable[[physx.PhysxCollisionShape], np.ndarray] = shape_points,
) -> list[np.ndarray]:
    """One ``[K, 3]`` float64 array per collision shape of ``links`` (one link or several, in
    order) at their current poses: the ``points_of(shape)`` (:func:`shape_points` by default)
    expressed in ``frame`` (a batch-1 world pose).

    Read from the first sub-scene.
    """
    points = []
    for link in [links] if isinstance(links, Link) else links:
        link_pose = frame.sp.inv() * link.pose.sp
        for shape in link._bodies[0].get_collision_shapes():
            to_frame = (link_pose * shape.local_pose).to_transformation_matrix()
            points.append(points_of(shape) @ to_frame[:3, :3].T + to_frame[:3, 3])
    return points


def descends_from(link, ancestor_name: str) -> bool:
    """``link`` is the link named ``ancestor_name`` or below it: anything with ``name`` and
    ``parent`` (a PhysX articulation link component, a SAPIEN ``LinkBuilder``)."""
    while link is not None:
        if link.name == ancestor_name:
            return True
        link = link.parent
    return False


def carried_links(articulation, link: Link) -> list[Link]:
    """``link`` and, in the articulation's link order, every link with collision geometry below it
    in the kinematic tree: a handle, knob or lever modelled as a child link (fixed, or on a joint
    the task holds) moves with ``link``, and holding it holds the moving part.

    Args:
        articulation: the object (a ManiSkill ``Articulation``).
        link: one of its links, the task joint's child.
    """
    # PhysX link components carry the tree (ManiSkill names them with a scene prefix).
    name = link._objs[0].name
    below = [
        other
        for other in articulation.get_links()
        if other._objs[0].name != name
        and descends_from(other._objs[0], name)
        and other._bodies[0].get_collision_shapes()
    ]
    return [link, *below]


def link_bounds(links: Link | Sequence[Link], frame: Pose) -> tuple[torch.Tensor, torch.Tensor]:
    """Axis-aligned bounds, in ``frame``, of the collision geometry of one link or several links
    together at their current poses.

    Read from the first sub-scene (all sub-scenes hold the same object in the same state when
    called after setting the start qpos).

    Returns:
        ``(low, high)``, ``[3]`` float32 tensors on the frame pose's device.

    Raises:
        ValueError: the links have no collision geometry.
    """
    links = [links] if isinstance(links, Link) else list(links)
    shapes = link_shape_points(links, frame)
    if not shapes:
        names = ", ".join(repr(link.name) for link in links)
        raise ValueError(f"link {names} has no collision geometry: cannot place a search region around it")
    points = np.concatenate(shapes, axis=0)
    return (
        torch.tensor(points.min(axis=0), dtype=torch.float32, device=frame.device),
        torch.tensor(points.max(axis=0), dtype=torch.float32, device=frame.device),
    )
