"""Collision checks of arm configurations against themselves, the object and obstacles.

A :class:`CollisionWorld` is a SAPIEN scene of its own (PhysX CPU, no rendering) that copies
the replay env's scene: the arm loaded from the agent's URDF by SAPIEN's loader (so the SRDF's
disabled pairs are the ones the env's robot has), the object's links at the task's held
configuration, the env's static bodies (the ground, a pedestal) and the caller's obstacle
boxes. A check sets the arm's joints, moves the links that follow the task joint to the
recorded joint position, simulates one 0.1 ms step so PhysX computes contacts, and reports
every pair that interpenetrates by more than ``penetration_tolerance``:

* ``self_collision``: two arm links (pairs the SRDF disables never collide);
* ``object_collision``: an arm link with a static object link (the links that do not move with
  the task joint);
* ``moving_part_collision`` (unless ``check_moving_part`` is off): an arm link outside the
  gripper (the hand, fingers and TCP frame, which hold the part by design) with the moving part,
  posed along the recorded joint path. The search's own recordings rarely touch the part with
  the arm (on the box door's main-job archive 16 of 290 recorded paths, 15 by at most 5 mm), but
  an IK path from another base can put the elbow or the shoulder through an open door, and
  its replay then starts with PhysX pushing the two apart (the grasp is lost);
* ``obstacle_collision``: an arm link with an obstacle box or a static body of the env's
  scene. The arm's base link is not checked against those: it stands on them.

SAPIEN 3's pinocchio model has no collision queries and mplib is not a dependency, hence the
one-step PhysX scene, which also gives exactly the env's collision shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
from sapien import physx

from qdtraj_maniskill.envs.articulation_activation import ArticulationActivationEnv
from qdtraj_maniskill.envs.link_geometry import descends_from
from qdtraj_maniskill.uses.settings import DEFAULT_PENETRATION_TOLERANCE

from .obstacles import ObstacleBox

SELF_COLLISION = "self_collision"
OBJECT_COLLISION = "object_collision"
OBSTACLE_COLLISION = "obstacle_collision"
MOVING_PART_COLLISION = "moving_part_collision"

_ROBOT, _STATIC_OBJECT, _MOVING_OBJECT, _OBSTACLE = "robot", "object", "moving", "obstacle"


@dataclass(frozen=True)
class Collision:
    """One interpenetrating pair: ``cause`` (one of the three kinds), the two bodies' names and
    the depth in metres."""

    cause: str
    first: str
    second: str
    depth: float


class CollisionWorld:
    """Arm-configuration collision checks in a copy of ``env``'s scene.

    Args:
        env: the unwrapped replay env with the arm at the deployment base (reset once, so the
            object sits at its held configuration with the task joint at ``s_init``).
        obstacles: boxes with world poses (already moved out of their YAML frame).
        penetration_tolerance: metres; shallower contacts are not collisions.
        check_moving_part: check the arm outside the gripper against the moving part (default).
    """

    def __init__(
        self,
        env: ArticulationActivationEnv,
        obstacles: list[tuple[ObstacleBox, sapien.Pose]],
        *,
        penetration_tolerance: float = DEFAULT_PENETRATION_TOLERANCE,
        check_moving_part: bool = True,
    ):
        self.penetration_tolerance = float(penetration_tolerance)
        self.check_moving_part = bool(check_moving_part)
        self._scene = sapien.Scene([physx.PhysxCpuSystem()])
        self._scene.set_timestep(1e-4)
        self._kind: dict[str, str] = {}
        self._robot = self._load_robot(env)
        self._object_root, self._object_model, self._moving = self._copy_object(env)
        self._object_qpos = env.object.get_qpos()[0].cpu().numpy().astype(np.float64)
        self._task_joint_index = env.object.get_active_joints().index(env.task_joint)
        for i, component in enumerate(env.scene.px.get_rigid_static_components()):
            self._add_static(
                f"{_OBSTACLE}:scene_{component.entity.name or i}",
                component.entity_pose,
                component.get_collision_shapes(),
                _OBSTACLE,
            )
        for box, pose in obstacles:
            shape = physx.PhysxCollisionShapeBox(
                np.asarray(box.half_size, dtype=np.float32), physx.PhysxMaterial(0.3, 0.3, 0.0)
            )
            self._add_entity(f"{_OBSTACLE}:{box.name}", pose, [shape], _OBSTACLE, static=True)

    # ------------------------------------------------------------------ building
    def _load_robot(self, env: ArticulationActivationEnv) -> physx.PhysxArticulation:
        loader = self._scene.create_urdf_loader()
        loader.fix_root_link = True
        build_link = loader._build_link

        def build_link_without_materials(link, link_builder):
            for visual in link.visuals:  # no render device here: SAPIEN would make a render material
                visual.material = None
            return build_link(link, link_builder)

        loader._build_link = build_link_without_materials
        builder = loader.parse(str(env.agent.urdf_path))[0][0]
        for link_builder in builder.link_builders:
            link_builder.visual_records = []  # collision only: no render device needed
        robot = builder.build()
        robot.set_root_pose(env.agent.robot.pose.sp)
        names = [j.name for j in robot.active_joints]
        if names != [j.name for j in env.agent.robot.get_active_joints()]:
            raise RuntimeError(f"the URDF's active joints {names} differ from the env's robot's")
        # The env's link components are named with a scene prefix (``scene-0-panda_panda_hand``),
        # the URDF loader's as in the URDF: match on the env link's entity name, the URDF's.
        description = env.robot_description
        # The hand: the link that carries the TCP (an added TCP link is not in the URDF).
        hand = (
            description.tcp_frame.link
            if description.tcp_frame is not None
            else env.tcp_link._objs[0].parent.entity.name
        )
        gripper = {link.name for link in robot.links if descends_from(link, hand)}
        if not gripper:
            raise RuntimeError(f"the gripper link {hand!r} is not a link of the URDF {env.agent.urdf_path}")
        base = robot.links[0].name
        for link in robot.links:
            self._kind[_robot_name(link.name)] = _ROBOT
            link.entity.name = _robot_name(link.name)
        self._gripper = {_robot_name(n) for n in gripper}
        self._base = _robot_name(base)
        return robot

    def _copy_object(self, env: ArticulationActivationEnv):
        moving_name = env.moving_link._objs[0].name
        links = env.object._objs[0].get_links()
        root_pose = links[0].entity_pose
        model = env.object._objs[0].create_pinocchio_model()
        moving = []
        for index, link in enumerate(links):
            shapes = link.get_collision_shapes()
            if not shapes:
                continue
            if descends_from(link, moving_name):
                if not self.check_moving_part:
                    continue
                copies = [copy for copy in (_copy_shape(shape) for shape in shapes) if copy is not None]
                entity = self._add_entity(
                    f"{_MOVING_OBJECT}:{link.name}", link.entity_pose, copies, _MOVING_OBJECT, static=False
                )
                moving.append((index, entity))
            else:
                self._add_static(f"{_STATIC_OBJECT}:{link.name}", link.entity_pose, shapes, _STATIC_OBJECT)
        return root_pose, model, moving

    def _add_static(self, name: str, pose: sapien.Pose, shapes, kind: str) -> None:
        copies = [copy for copy in (_copy_shape(shape) for shape in shapes) if copy is not None]
        if copies:
            self._add_entity(name, pose, copies, kind, static=True)

    def _add_entity(
        self, name: str, pose: sapien.Pose, shapes: list[physx.PhysxCollisionShape], kind: str, *, static: bool
    ) -> sapien.Entity:
        entity = sapien.Entity()
        entity.name = name
        component = physx.PhysxRigidStaticComponent() if static else physx.PhysxRigidDynamicComponent()
        for shape in shapes:
            component.attach(shape)
        if not static:
            component.kinematic = True
        entity.add_component(component)
        entity.pose = pose
        self._scene.add_entity(entity)
        self._kind[name] = kind
        return entity

    # ------------------------------------------------------------------ queries
    @property
    def gripper_links(self) -> frozenset[str]:
        """The names, in this copy of the scene, of the robot links that belong to the gripper
        (the TCP's parent and every link below it): their contact with the moving part is the grasp."""
        return frozenset(self._gripper)

    def collisions(self, qpos: np.ndarray, joint_position: float | None = None) -> list[Collision]:
        """The interpenetrating pairs with the arm at ``qpos`` (``[dof]``) and the task joint at
        ``joint_position`` (``None``: where the env left it, ``s_init``)."""
        if joint_position is not None and self._moving:
            object_qpos = self._object_qpos.copy()
            object_qpos[self._task_joint_index] = joint_position
            self._object_model.compute_forward_kinematics(object_qpos)
            for index, entity in self._moving:
                entity.pose = self._object_root * self._object_model.get_link_pose(index)
        self._robot.set_qpos(np.asarray(qpos, dtype=np.float32))
        self._robot.set_qvel(np.zeros(self._robot.dof, dtype=np.float32))
        self._scene.step()
        found = []
        for contact in self._scene.get_contacts():
            depth = -min((point.separation for point in contact.points), default=0.0)
            if depth <= self.penetration_tolerance:
                continue
            first, second = (body.entity.name for body in contact.bodies)
            cause = self._cause(first, second)
            if cause is not None:
                found.append(Collision(cause, first, second, float(depth)))
        return found

    def _cause(self, first: str, second: str) -> str | None:
        kinds = (self._kind.get(first), self._kind.get(second))
        if kinds == (_ROBOT, _ROBOT):
            return SELF_COLLISION
        if _ROBOT not in kinds:
            return None
        link, other = (first, second) if kinds[0] == _ROBOT else (second, first)
        other_kind = self._kind.get(other)
        if other_kind == _STATIC_OBJECT:
            return OBJECT_COLLISION
        if other_kind == _MOVING_OBJECT:
            return None if link in self._gripper else MOVING_PART_COLLISION
        if other_kind == _OBSTACLE:
            return None if link == self._base else OBSTACLE_COLLISION
        return None


def _robot_name(link_name: str) -> str:
    return f"{_ROBOT}:{link_name}"


def _copy_shape(shape: physx.PhysxCollisionShape) -> physx.PhysxCollisionShape | None:
    """A new shape with ``shape``'s geometry and local pose (a PhysX shape belongs to one body)."""
    material = physx.PhysxMaterial(0.3, 0.3, 0.0)
    if isinstance(shape, physx.PhysxCollisionShapeBox):
        copy = physx.PhysxCollisionShapeBox(np.asarray(shape.half_size, dtype=np.float32), material)
    elif isinstance(shape, physx.PhysxCollisionShapeConvexMesh):
        copy = physx.PhysxCollisionShapeConvexMesh(
            np.asarray(shape.vertices, dtype=np.float32), np.asarray(shape.scale, dtype=np.float32), material
        )
    elif isinstance(shape, physx.PhysxCollisionShapeTriangleMesh):
        copy = physx.PhysxCollisionShapeTriangleMesh(
            np.asarray(shape.vertices, dtype=np.float32),
            np.asarray(shape.triangles, dtype=np.uint32),
            np.asarray(shape.scale, dtype=np.float32),
            material,
        )
    elif isinstance(shape, physx.PhysxCollisionShapeSphere):
        copy = physx.PhysxCollisionShapeSphere(float(shape.radius), material)
    elif isinstance(shape, physx.PhysxCollisionShapeCapsule):
        copy = physx.PhysxCollisionShapeCapsule(float(shape.radius), float(shape.half_length), material)
    elif isinstance(shape, physx.PhysxCollisionShapeCylinder):
        copy = physx.PhysxCollisionShapeCylinder(float(shape.radius), float(shape.half_length), material)
    elif isinstance(shape, physx.PhysxCollisionShapePlane):
        copy = physx.PhysxCollisionShapePlane(material)
    else:
        return None
    copy.local_pose = shape.local_pose
    return copy
