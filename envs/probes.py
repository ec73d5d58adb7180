"""Probes of a task's object in a built ``ArticulationActivation-v0`` (CPU backend): what the
diagnosis (:mod:`qdtraj_maniskill.uses.diagnosis`) measures without a search.

* :func:`object_shapes`: every object link's collision shapes at a task-joint position, as
  world-frame point sets whose convex hulls are the shapes PhysX collides.
* :func:`hull_overlap`: how much of the moving link lies inside the other links' shapes (the
  "hull swallows the part" case: a button or a recessed handle inside a body piece's hull is
  out of every finger's reach).
* :func:`free_motion`: the object drive alone, the robot moved far away, follows the task's
  schedule from ``s_init`` towards ``s_target``; how far the joint gets and what touches.
* :func:`grasp_release`: one evaluation run as the env runs it, with the contacts between the
  robot and the object's other links (and between the robot's own links) read at every control
  step, and the arm joints at their limits when the grasp let go: what ended the contact.
* :func:`start_contacts`: what touches what at a start the reset's probe rejected: robot link
  against object link or the ground.
* :func:`reach_along_motion`: whether a start pose, carried by the moving link, stays within the
  arm's IK reach from ``s_init`` to ``s_target``.

They read the env's own state (its held configuration, schedule tables and joint writer), so
they live next to the env; each leaves the scene for the next ``reset`` to restore.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np
import sapien
import torch
from scipy.spatial import ConvexHull, QhullError

from .evaluation_state import ARM_CONTACT_FORCE
from .link_geometry import shape_points

ROBOT_AWAY_OFFSET = (0.0, 100.0, 0.0)
"""Metres: where :func:`free_motion` parks the robot, relative to its base, so nothing of it touches the object."""
INSIDE_TOLERANCE = 1e-3
"""Metres: a point counts as inside a convex shape when it is at least this deep."""
JOINT_LIMIT_MARGIN = 0.03
"""Radians (metres for a prismatic joint): an arm joint this close to a limit is at it."""
GROUND = "ground"
"""The ground's name in :func:`start_contacts`' pairs (the env's ground actor)."""


def _first_env(env):
    env = getattr(env, "unwrapped", env)
    if env.gpu_sim_enabled:
        raise ValueError("the probes run on the CPU backend (sim_backend='physx_cpu')")
    return env


def _set_task_joint(env, joint_position: float) -> None:
    qpos = env._object_start_qpos.clone()
    qpos[env.task_joint_index] = joint_position
    env.object.set_root_pose(env._object_pose)
    env.object.set_qpos(qpos[None])


def object_shapes(env, joint_position: float) -> dict[str, list[np.ndarray]]:
    """Every object link's collision shapes with the task joint at ``joint_position``.

    The other joints are at their held values (``task.hold``, else rest).

    Args:
        env: an ``ArticulationActivation-v0`` (CPU backend).
        joint_position: the task joint's value (rad or metres).

    Returns:
        Link name -> one ``[K, 3]`` float64 array per collision shape: world-frame points whose
        convex hull is the shape; links without shapes are left out.
    """
    env = _first_env(env)
    _set_task_joint(env, joint_position)
    shapes: dict[str, list[np.ndarray]] = {}
    for link in env.object.get_links():
        body = link._bodies[0]
        pose = body.entity_pose
        for shape in body.get_collision_shapes():
            matrix = (pose * shape.local_pose).to_transformation_matrix()
            shapes.setdefault(link.name, []).append(shape_points(shape) @ matrix[:3, :3].T + matrix[:3, 3])
    return shapes


def _hull_equations(points: np.ndarray) -> np.ndarray | None:
    """``[F, 4]`` outward facet planes ``n . x + d <= 0`` inside; None for a flat or tiny set."""
    if len(points) < 4:
        return None
    try:
        return ConvexHull(points).equations
    except QhullError:
        return None


@dataclass(frozen=True)
class HullOverlap:
    """How much of the moving link lies inside other links' collision shapes.

    Attributes:
        inside_fraction: share of the moving link's shape vertices at least
            :data:`INSIDE_TOLERANCE` deep inside some other link's shape.
        by_link: other link -> the share of the moving link's vertices inside that link's shapes,
            largest first, links with none left out.
    """

    inside_fraction: float
    by_link: dict[str, float]


def hull_overlap(shapes: dict[str, list[np.ndarray]], moving_part: str | Collection[str]) -> HullOverlap:
    """The moving part's overlap with the other links in ``shapes`` (:func:`object_shapes`).

    Args:
        moving_part: the moving link's name, or the names of the moving link and the links it
            carries (``env.moving_part``): their vertices are tested, their shapes are not obstacles.
    """
    names = [moving_part] if isinstance(moving_part, str) else list(moving_part)
    part = set(names)
    points = np.concatenate([points for link in names for points in shapes.get(link, [])] or [np.zeros((0, 3))])
    if len(points) == 0:
        return HullOverlap(0.0, {})
    inside_any = np.zeros(len(points), dtype=bool)
    by_link = {}
    for link, link_shapes in shapes.items():
        if link in part:
            continue
        inside = np.zeros(len(points), dtype=bool)
        for shape in link_shapes:
            equations = _hull_equations(shape)
            if equations is None:
                continue
            depth = points @ equations[:, :3].T + equations[:, 3]
            inside |= (depth <= -INSIDE_TOLERANCE).all(axis=1)
        if inside.any():
            by_link[link] = float(inside.mean())
        inside_any |= inside
    return HullOverlap(float(inside_any.mean()), dict(sorted(by_link.items(), key=lambda kv: -kv[1])))


@dataclass(frozen=True)
class FreeMotion:
    """The object drive alone moving the task joint along the task's schedule.

    Attributes:
        fraction: the joint travel reached at the end of the schedule, as a fraction of
            ``s_target - s_init`` (clipped to [0, 1]).
        best_fraction: the largest fraction reached at any step.
        final_position: the joint's value at the end (rad or metres).
        contacts: ``(body a, body b)`` -> the largest contact impulse between them over the
            motion (N s), for every pair in touch that involves an object link; the object's own
            links do not collide with each other (``load_task_object``), so these are the ground,
            a pedestal or other actors.
    """

    fraction: float
    best_fraction: float
    final_position: float
    contacts: dict[tuple[str, str], float]


def free_motion(env) -> FreeMotion:
    """Runs the task's joint schedule with the robot parked :data:`ROBOT_AWAY_OFFSET` away.

    Call it after a ``reset``; the next ``reset`` puts the robot and the object back.

    Args:
        env: an ``ArticulationActivation-v0`` (CPU backend, adaptive interaction).

    Returns:
        A :class:`FreeMotion`.
    """
    env = _first_env(env)
    task = env.task
    robot = env.agent.robot
    standing = env.robot_description.standing_pose(env.task.robot_pose)
    away = sapien.Pose(p=np.asarray(standing[:3]) + np.asarray(ROBOT_AWAY_OFFSET), q=standing[3:])
    robot.set_root_pose(away)
    robot.set_qpos(env._rest_qpos[None])
    robot.set_qvel(torch.zeros_like(env._rest_qpos)[None])
    env._set_object_state(torch.arange(1))
    object_bodies = {link._bodies[0].entity.name for link in env.object.get_links()}
    contacts: dict[tuple[str, str], float] = {}
    best = 0.0
    targets, velocities = env.schedule.joint_targets(
        task.s_init, task.s_target, env._sim_steps_per_control, env.sim_timestep
    )
    task_joint = env.task_joint._objs[0]
    passive = not env.interaction.follows_schedule  # a robot-driven env leaves the task joint passive
    if passive:
        from .interactions import OBJECT_DRIVE

        env.task_joint.set_drive_properties(*OBJECT_DRIVE)
    try:
        for target, velocity in zip(targets.tolist(), velocities.tolist()):
            task_joint.set_drive_target(target)
            task_joint.set_drive_velocity_target(velocity)
            env.scene.px.step()
            for contact in env.scene.px.get_contacts():
                names = tuple(sorted(b.entity.name for b in contact.bodies))
                if not object_bodies.intersection(names):
                    continue
                impulse = float(sum(np.linalg.norm(point.impulse) for point in contact.points))
                if impulse > 0:
                    contacts[names] = max(contacts.get(names, 0.0), impulse)
            position = float(env.object.get_qpos()[0, env.task_joint_index])
            best = max(best, _progress(position, task.s_init, task.travel))
    finally:
        if passive:
            env.interaction.configure_drives(env)
    return FreeMotion(_progress(position, task.s_init, task.travel), best, position, contacts)


def _progress(position: float, s_init: float, travel: float) -> float:
    if not np.isfinite(position):
        return 0.0
    return float(min(max((position - s_init) / travel, 0.0), 1.0))


@dataclass(frozen=True)
class GraspRelease:
    """Where one evaluation's grasp let go, and what the robot pressed on before it did.

    Attributes:
        fitness: the evaluation's fitness (travel fraction at the last finger contact).
        detach_step: control step of the last finger contact (``EvaluationResult.detach_step``).
        contacts: ``"robot link <-> object link"`` -> largest contact force (N) between a robot
            link and an object link outside the moving part, over the control steps from the
            end of the grasp to ``detach_step``; strongest first.
        self_contacts: ``"robot link <-> robot link"`` -> largest force (N) between two of the
            robot's own links over the same steps (the arm folding onto itself).
        joint_limits: the arm joints within :data:`JOINT_LIMIT_MARGIN` of a limit at ``detach_step``
            (from the recorded joint path), ``"name (lower)"`` or ``"name (upper)"``.
        arm_pushes: ``"arm link <-> moving link"`` -> largest force (N), from
            ``evaluation_state.ARM_CONTACT_FORCE``, between a link of the arm outside the hand
            (the env's ``arm_links``) and the moving part over the control steps from the end
            of the grasp to the end of the evaluation: the part pushing the arm's body, which
            ends the carry (``evaluation_state.apply_rules``); strongest first.
    """

    fitness: float
    detach_step: int
    contacts: dict[str, float]
    self_contacts: dict[str, float] = field(default_factory=dict)
    joint_limits: tuple[str, ...] = ()
    arm_pushes: dict[str, float] = field(default_factory=dict)


def grasp_release(env, genotype: torch.Tensor, seed: int | None = None) -> GraspRelease:
    """Evaluates ``genotype`` (``[7]``) with ``evaluate_genotypes``, reading the contacts of
    :class:`GraspRelease` after every control step (reading changes no physics: the same result).

    Args:
        env: an ``ArticulationActivation-v0`` (CPU backend, adaptive interaction).
        genotype: ``[7]`` start pose in the object frame.
        seed: the reset's seed, as ``evaluate_genotypes``'.
    """
    env = _first_env(env)
    # Bodies, not names, tell the robot's links from the object's: a Koch's link_1 and a
    # PartNet object's link_1 share a name. Names are for the report.
    robot_bodies = {link._bodies[0] for link in env.agent.robot.get_links()}
    arm = {link._bodies[0] for link in env.arm_links}
    moving = {link._bodies[0] for link in env.moving_part}
    others = {link._bodies[0] for link in env.object.get_links()} - moving
    dt = env.scene.px.timestep
    per_step: list[tuple[dict[str, float], dict[str, float], dict[str, float]]] = []

    def read_contacts() -> None:
        forces: dict[str, float] = {}
        own: dict[str, float] = {}
        pushes: dict[str, float] = {}
        for contact in env.scene.px.get_contacts():
            a, b = contact.bodies
            force = (
                float(np.linalg.norm(sum(point.impulse for point in contact.points))) / dt if contact.points else 0.0
            )
            if a in robot_bodies and b in robot_bodies:
                pair = " <-> ".join(sorted((a.entity.name, b.entity.name)))
                own[pair] = max(own.get(pair, 0.0), force)
                continue
            robot_link, object_link = (a, b) if a in robot_bodies else (b, a)
            if robot_link not in robot_bodies:
                continue
            if object_link in others:
                into = forces
            elif object_link in moving and robot_link in arm:
                into = pushes
            else:
                continue
            pair = f"{robot_link.entity.name} <-> {object_link.entity.name}"
            into[pair] = max(into.get(pair, 0.0), force)
        per_step.append((forces, own, pushes))

    result = env.evaluate_genotypes(genotype.reshape(1, 7), seed=seed, on_control_step=read_contacts)
    detach = int(result.detach_step[0])
    contacts: dict[str, float] = {}
    self_contacts: dict[str, float] = {}
    arm_pushes: dict[str, float] = {}
    for forces, own, _ in per_step[env.schedule.close_steps : detach]:  # control steps close_steps + 1 .. detach
        for found, into in ((forces, contacts), (own, self_contacts)):
            for pair, force in found.items():
                if force > 0:
                    into[pair] = max(into.get(pair, 0.0), force)
    for _, _, pushes in per_step[env.schedule.close_steps :]:  # a push ends the carry: read past detach_step too
        for pair, force in pushes.items():
            if force >= ARM_CONTACT_FORCE:
                arm_pushes[pair] = max(arm_pushes.get(pair, 0.0), force)
    return GraspRelease(
        float(result.fitness[0]),
        detach,
        dict(sorted(contacts.items(), key=lambda kv: -kv[1])),
        dict(sorted(self_contacts.items(), key=lambda kv: -kv[1])),
        joints_at_limits(env, result.qpos[0, min(detach, result.qpos.shape[1] - 1)].cpu().numpy()),
        dict(sorted(arm_pushes.items(), key=lambda kv: -kv[1])),
    )


def joints_at_limits(env, qpos: np.ndarray) -> tuple[str, ...]:
    """The arm (drive) joints of ``qpos`` (``[dof]``) within :data:`JOINT_LIMIT_MARGIN` of a limit."""
    env = _first_env(env)
    joints = env.agent.robot.get_active_joints()
    limits = env.agent.robot.get_qlimits()[0].cpu().numpy()
    out = []
    for index in env.drive_qpos_index:
        lower, upper = (float(v) for v in limits[index])
        if np.isfinite(lower) and qpos[index] <= lower + JOINT_LIMIT_MARGIN:
            out.append(f"{joints[index].name} (lower)")
        elif np.isfinite(upper) and qpos[index] >= upper - JOINT_LIMIT_MARGIN:
            out.append(f"{joints[index].name} (upper)")
    return tuple(out)


def start_contacts(env, genotype: torch.Tensor, seed: int | None = None) -> dict[str, float]:
    """What the robot touches at the start ``genotype`` (``[7]``) puts it in: the reset's own
    placement (IK, the collision probe's choice: the first candidate when every one touched),
    then one simulation step as the probe takes, reading every contact of a robot link.

    Returns:
        ``"robot link <-> object link"`` (or ``<-> ground``, or between two robot links) ->
        the contact force (N), strongest first; pairs under the env's start-collision force left out,
        and the ground under the links no drive joint moves (a mobile base's wheels standing on it).
    """
    from .articulation_activation import START_COLLISION_FORCE

    env = _first_env(env)
    env.reset(seed=seed, options={"genotypes": genotype.reshape(1, 7)})
    # Bodies, not names, tell the robot's links from the object's (their names may be the same).
    robot_bodies = {link._bodies[0] for link in env.agent.robot.get_links()}
    standing = _links_no_drive_joint_moves(env)
    ground = {entity.name for entity in env._ground._objs}
    dt = env.scene.px.timestep
    env.scene.px.step()
    forces: dict[str, float] = {}
    for contact in env.scene.px.get_contacts():
        a, b = contact.bodies
        if a not in robot_bodies and b not in robot_bodies:
            continue
        robot_link, other = (a, b) if a in robot_bodies else (b, a)
        if other.entity.name in ground and robot_link in standing:
            continue
        force = float(np.linalg.norm(sum(point.impulse for point in contact.points))) / dt if contact.points else 0.0
        if force >= START_COLLISION_FORCE:
            pair = f"{robot_link.entity.name} <-> {other.entity.name}"
            forces[pair] = max(forces.get(pair, 0.0), force)
    return dict(sorted(forces.items(), key=lambda kv: -kv[1]))


def _links_no_drive_joint_moves(env) -> set:
    """The robot's bodies that no drive joint carries: its base (and a held mobile base's wheels)."""
    drive = {joint.name for joint in env.robot_setup.drive_joints(env.agent)}
    still = set()
    for link in env.agent.robot.get_links():
        joint, moved = link.joint, False
        while joint is not None and joint.parent_link is not None:
            if joint.name in drive:
                moved = True
                break
            joint = joint.parent_link.joint
        if not moved:
            still.add(link._bodies[0])
    return still


@dataclass(frozen=True)
class ReachAlongMotion:
    """Whether the arm's IK keeps start poses reachable as the part carries them along the motion.

    Attributes:
        positions: ``[P]`` task-joint values from ``s_init`` to ``s_target``.
        reached: ``[G, P]`` bool: start pose ``g``, carried rigidly by the moving link to
            position ``p``, has an IK solution there (the env's multi-start solver).
    """

    positions: np.ndarray
    reached: np.ndarray

    @property
    def held(self) -> np.ndarray:
        """``[G]``: reachable at every position."""
        return self.reached.all(axis=1)

    def lost_at(self) -> np.ndarray:
        """``[G]``: the travel fraction at the first position a start reachable at ``s_init``
        leaves the reach (NaN where it never does, or starts out of reach)."""
        out = np.full(len(self.reached), np.nan)
        span = self.positions[-1] - self.positions[0]
        for g, row in enumerate(self.reached):
            if row[0] and not row.all():
                out[g] = (self.positions[int(np.argmin(row))] - self.positions[0]) / span
        return out


def reach_along_motion(env, genotypes: torch.Tensor, count: int = 5) -> ReachAlongMotion:
    """Carries each start pose (``[G, 7]``, object frame at ``s_init``) with the moving link to
    ``count`` task-joint positions from ``s_init`` to ``s_target`` and asks the arm's IK there.

    Kinematics only (no physics step): the object's joints are set, the robot is not moved. A
    grasp whose pose leaves the arm's reach partway loses the part there, whatever the search
    does: the base stands too far, too near or too low for the motion.

    Raises:
        ValueError: the robot has no arm IK (the floating gripper reaches everywhere).
    """
    env = _first_env(env)
    solver = getattr(env.robot_setup, "ik_solver", None)
    if solver is None:
        raise ValueError("reach_along_motion needs an arm with IK (not a floating gripper)")
    task = env.task
    positions = np.linspace(task.s_init, task.s_target, count)
    world_from_object = env.object_pose.sp
    base_from_world = env.robot_setup.base_pose.sp.inv()
    starts = [world_from_object * sapien.Pose(g[:3].tolist(), g[3:].tolist()) for g in genotypes.detach().cpu().numpy()]
    reached = np.zeros((len(starts), count), dtype=bool)
    link_at_start = None
    for p, value in enumerate(positions):
        _set_task_joint(env, float(value))
        env.sim_io.sync_kinematics()
        link = env.moving_link.pose.sp
        if link_at_start is None:
            link_at_start = link
        carry = link * link_at_start.inv()
        for g, start in enumerate(starts):
            if p > 0 and not reached[g, p - 1]:
                continue
            target = base_from_world * carry * start
            reached[g, p] = any(solver.solve_start(k, target) is not None for k in range(solver.num_starts))
    return ReachAlongMotion(positions, reached)
