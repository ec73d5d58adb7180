"""Loading a task's articulated object into every sub-scene, and measuring its moving part."""

from __future__ import annotations

import numpy as np
import sapien
import sapien.physx as physx
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs import Articulation, Link
from mani_skill.utils.structs.pose import Pose

from qdtraj_maniskill.tasks import ActivationTask

OBJECT_NAME = "object"


def load_task_object(scene: ManiSkillScene, task: ActivationTask) -> Articulation:
    """Builds the task's URDF, fixed at ``task.object_pose``, in every sub-scene.

    Self-collisions inside the object are disabled: parts of real objects overlap their
    neighbours' convex hulls (a door inside the body's hull) and would lock the joints.
    """
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    loader.scale = task.scale
    loader.disable_self_collisions = True
    parsed = loader.parse(task.urdf_path)
    builders = parsed["articulation_builders"]
    if len(builders) != 1 or parsed["actor_builders"]:
        raise ValueError(f"{task.urdf_path}: expected exactly one articulation, found {len(builders)} and {len(parsed['actor_builders'])} loose actors")
    builder = builders[0]
    builder.initial_pose = sapien.Pose(p=task.object_pose[:3], q=task.object_pose[3:])
    builder.set_name(OBJECT_NAME)
    builder.disable_self_collisions = True
    return builder.build()


def moving_link_bounds(link: Link, object_pose: Pose) -> tuple[torch.Tensor, torch.Tensor]:
    """Axis-aligned bounds, in the object frame, of ``link``'s collision geometry at its current pose.

    Read from the first sub-scene (all sub-scenes hold the same object in the same state when
    called after setting the start qpos).

    Returns:
        ``(low, high)``, ``[3]`` float32 tensors on the object pose's device.
    """
    body = link._bodies[0]
    link_pose = object_pose.sp.inv() * link.pose.sp
    corners = []
    for shape in body.get_collision_shapes():
        local = _shape_points(shape)
        to_object = (link_pose * shape.local_pose).to_transformation_matrix()
        corners.append(local @ to_object[:3, :3].T + to_object[:3, 3])
    if not corners:
        raise ValueError(f"link {link.name!r} has no collision geometry: cannot place a search region around it")
    points = np.concatenate(corners, axis=0)
    device = object_pose.device
    return (
        torch.tensor(points.min(axis=0), dtype=torch.float32, device=device),
        torch.tensor(points.max(axis=0), dtype=torch.float32, device=device),
    )


def _shape_points(shape: physx.PhysxCollisionShape) -> np.ndarray:
    """Points whose convex hull bounds the shape, in the shape's frame."""
    if isinstance(shape, physx.PhysxCollisionShapeBox):
        h = np.asarray(shape.half_size)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return signs * h
    if isinstance(shape, physx.PhysxCollisionShapeConvexMesh):
        return np.asarray(shape.vertices) * np.asarray(shape.scale)
    if isinstance(shape, physx.PhysxCollisionShapeTriangleMesh):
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
