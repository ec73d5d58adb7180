"""Everything ``qdtraj view`` draws, as plain arrays built from a run folder (no browser, no server).

* The object: every link's visual meshes as the task loads the object (its scale, its pose, the
  other joints at their held values), the moving part (the task joint's child and the links
  below it) posed at ``s_init``, and at any other joint value for the playback.
* The elites: one point per elite at its start position (world frame), coloured by fitness where
  it succeeded (:data:`FITNESS_RAMP` from the success threshold to 1), :data:`GRASP_COLOUR`
  where it grasped without success, :data:`NO_GRASP_COLOUR` where it did not grasp.
* A trajectory's frames (:meth:`ViewScene.frames`): per recorded control step, the TCP pose, the
  robot's links (the whole arm where the archive holds its joint path, else the gripper) and the
  moving part at the recorded joint position.
* The families of successful grasps (:mod:`.families`).

Poses are 4x4 matrices in the world frame (the floor is ``z = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.robots import ROBOTS

from .families import task_families
from .meshes import Triangles, element_triangles
from .robot import RobotModel, load_robot_model
from .run_data import ViewRun

SUCCESS, GRASP, NO_GRASP = 0, 1, 2
"""Elite kinds: a successful trajectory, a grasp without success, no grasp."""
FITNESS_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64)
"""Colours of a successful elite from fitness = threshold (first) to 1 (last): matplotlib's viridis."""
GRASP_COLOUR = (235, 110, 200)
NO_GRASP_COLOUR = (150, 150, 150)
BODY_COLOUR = (205, 200, 190)
MOVING_PART_COLOUR = (200, 85, 61)
NUM_BEST = 10
NUM_SPREAD = 10


def pose_matrices(poses: np.ndarray | tuple) -> np.ndarray:
    """``[..., 7]`` poses (x, y, z, qw, qx, qy, qz) as ``[..., 4, 4]`` float64 matrices."""
    p = np.asarray(poses, dtype=np.float64)
    q = p[..., 3:7] / np.linalg.norm(p[..., 3:7], axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.zeros(p.shape[:-1] + (4, 4))
    m[..., 0, :3] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1)
    m[..., 1, :3] = np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1)
    m[..., 2, :3] = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    m[..., :3, 3] = p[..., :3]
    m[..., 3, 3] = 1.0
    return m


def wxyz_position(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 4x4 pose as viser's ``(wxyz, position)``."""
    r = matrix[:3, :3]
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    return np.asarray(q), matrix[:3, 3].copy()


def fitness_colours(fitness: np.ndarray, threshold: float) -> np.ndarray:
    """``[n, 3]`` uint8 :data:`FITNESS_RAMP` colours of successful fitness values."""
    t = np.clip((np.asarray(fitness, dtype=np.float64) - threshold) / max(1.0 - threshold, 1e-9), 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, len(FITNESS_RAMP))
    return np.stack([np.interp(t, stops, FITNESS_RAMP[:, c]) for c in range(3)], axis=1).round().astype(np.uint8)


@dataclass(frozen=True)
class LinkMesh:
    """One object link's visual meshes, merged, in the link's frame."""

    link: str
    triangles: Triangles
    moving: bool

    @property
    def colour(self) -> tuple[int, int, int]:
        return MOVING_PART_COLOUR if self.moving else BODY_COLOUR


@dataclass(frozen=True)
class TrajectoryFrames:
    """One elite's recorded path, frame by frame (index 0: the start, then one per control step).

    Attributes:
        row: the elite's archive row.
        tcp: ``[F, 4, 4]`` TCP world poses.
        robot: shown robot link -> ``[F, 4, 4]`` world poses (empty without a robot model).
        moving_part: moving-part link -> ``[F, 4, 4]`` world poses.
        joint_pos: ``[F]`` the task joint's recorded positions; ``None`` when not stored (the
            moving part then stays at ``s_init``).
        whole_arm: the robot is drawn from its recorded joint path (else: the gripper at rest).
    """

    row: int
    tcp: np.ndarray
    robot: dict[str, np.ndarray]
    moving_part: dict[str, np.ndarray]
    joint_pos: np.ndarray | None
    whole_arm: bool

    def __len__(self) -> int:
        return len(self.tcp)


class ObjectModel:
    """The task's object: visual meshes per link and link poses at a joint value (world frame)."""

    def __init__(self, task) -> None:
        self.task = task
        self.description = describe_object(task.urdf_path)
        self.root = pose_matrices(task.object_pose)
        self.moving_links = _moving_part(self.description, task.moving_link)
        meshes: dict[str, list[Triangles]] = {}
        for element in self.description.visuals:
            meshes.setdefault(element.link, []).append(element_triangles(element, task.scale))
        self.meshes = [
            LinkMesh(link, Triangles.merged(parts), link in self.moving_links) for link, parts in meshes.items()
        ]

    def link_poses(self, joint_value: float | None = None) -> dict[str, np.ndarray]:
        """Every link's world pose with the task joint at ``joint_value`` (``None``: ``s_init``)
        and the other joints at their held values."""
        value = self.task.s_init if joint_value is None else float(joint_value)
        local = self.description.link_poses({**dict(self.task.hold), self.task.joint: value}, self.task.scale)
        return {link: self.root @ pose for link, pose in local.items()}


def _moving_part(description, moving_link: str) -> frozenset[str]:
    parent = {joint.child: joint.parent for joint in description.joints.values()}
    part = set()
    for link in description.link_poses():
        walk = link
        while walk is not None and walk != moving_link:
            walk = parent.get(walk)
        if walk is not None:
            part.add(link)
    return frozenset(part)


class ViewScene:
    """What the page draws for one run (module docstring).

    Args:
        run: the run folder, read.

    Raises:
        URDFError: a mesh file of the object cannot be read.
    """

    def __init__(self, run: ViewRun) -> None:
        self.run = run
        self.task = run.task
        archive = run.archive
        self.archive = archive
        self.object = ObjectModel(run.task)
        self.robot: RobotModel | None = load_robot_model(run.config.robot)
        description = ROBOTS.get(run.config.robot)
        base = run.task.robot_pose if description is None else description.standing_pose(run.task.robot_pose)
        self.robot_base = pose_matrices(base)
        positions = archive.genotype[:, :3].astype(np.float64)
        root = self.object.root
        self.starts = positions @ root[:3, :3].T + root[:3, 3]
        """``[n, 3]`` start positions, world frame."""
        self.kind = np.where(archive.success, SUCCESS, np.where(archive.grasp, GRASP, NO_GRASP)).astype(np.int8)
        colours = np.empty((len(archive), 3), dtype=np.uint8)
        colours[:] = NO_GRASP_COLOUR
        colours[self.kind == GRASP] = GRASP_COLOUR
        colours[self.kind == SUCCESS] = fitness_colours(archive.fitness[self.kind == SUCCESS], archive.threshold)
        self.colours = colours
        self.families = task_families(run.task, archive.cell_index, positions, archive.fitness, archive.success)
        self.family_of = np.full(len(archive), -1, dtype=np.int64)
        """``[n]`` each elite's index in :attr:`families`, ``-1`` outside every family."""
        for k, family in enumerate(self.families):
            self.family_of[family.rows] = k
        self.ranking = np.lexsort((np.arange(len(archive)), -archive.fitness.astype(np.float64), ~archive.grasp))
        """Rows best first (a grasp before none, then the higher fitness, then the lower cell id):
        ``GridArchive.best``'s order."""

    def shown(self, *, min_fitness: float = 0.0, grasps: bool = True, no_grasps: bool = False) -> np.ndarray:
        """``[n]`` bool: the elites the page shows under these filters."""
        kind = self.kind
        mask = (kind == SUCCESS) | ((kind == GRASP) & grasps) | ((kind == NO_GRASP) & no_grasps)
        return mask & (self.archive.fitness >= min_fitness)

    def best_rows(self, k: int = NUM_BEST) -> np.ndarray:
        """The ``k`` best successful elites (or grasps, without successes), best first."""
        ranked = self.ranking[self.kind[self.ranking] != NO_GRASP]
        return ranked[:k]

    def spread_rows(self, k: int = NUM_SPREAD) -> np.ndarray:
        """``k`` successful elites far apart: from the best, each next one the start farthest
        from those already chosen (farthest-point sampling)."""
        candidates = self.ranking[self.kind[self.ranking] == SUCCESS]
        if len(candidates) == 0:
            return candidates
        chosen = [int(candidates[0])]
        distance = np.linalg.norm(self.starts[candidates] - self.starts[chosen[0]], axis=1)
        while len(chosen) < min(k, len(candidates)):
            pick = int(np.argmax(distance))
            chosen.append(int(candidates[pick]))
            distance = np.minimum(
                distance, np.linalg.norm(self.starts[candidates] - self.starts[candidates[pick]], axis=1)
            )
        return np.asarray(chosen)

    def nearest_to_ray(self, origin, direction, shown: np.ndarray, *, max_distance: float = 0.02) -> int | None:
        """The shown elite whose start lies nearest a picking ray (within ``max_distance``
        metres of it, in front of the origin), the nearest to the origin among ties; ``None``."""
        origin, direction = np.asarray(origin, dtype=np.float64), np.asarray(direction, dtype=np.float64)
        direction = direction / np.linalg.norm(direction)
        rows = np.flatnonzero(shown)
        if len(rows) == 0:
            return None
        offset = self.starts[rows] - origin
        along = offset @ direction
        across = np.linalg.norm(offset - along[:, None] * direction, axis=1)
        ok = (along > 0) & (across <= max_distance)
        if not np.any(ok):
            return None
        candidates = np.flatnonzero(ok)
        best = candidates[np.lexsort((along[candidates], np.round(across[candidates], 3)))[0]]
        return int(rows[best])

    def frames(self, row: int) -> TrajectoryFrames:
        """Elite ``row``'s recorded path (:class:`TrajectoryFrames`)."""
        archive = self.archive
        if archive.trajectory is None:
            path = np.repeat(archive.genotype[row][None].astype(np.float64), 1, axis=0)
        else:
            path = _forward_filled(archive.trajectory[row].astype(np.float64), archive.genotype[row])
        tcp = self.object.root @ pose_matrices(path)
        qpos = archive.extra.get("qpos")
        qpos = None if qpos is None or archive.trajectory is None else _forward_filled(qpos[row].astype(np.float64))
        joint = archive.extra.get("joint_pos")
        joint = (
            None
            if joint is None or archive.trajectory is None
            else _forward_filled(joint[row].astype(np.float64)[:, None])[:, 0]
        )
        robot = {}
        if self.robot is not None:
            poses = self.robot.path_poses(tcp, qpos)
            drawn = {visual.link for visual in self.robot.visuals}
            keep = drawn if qpos is not None else drawn & self.robot.gripper_links
            robot = {link: value for link, value in poses.items() if link in keep}
        moving = {}
        values = joint if joint is not None else np.full(len(tcp), self.task.s_init)
        for t, value in enumerate(values):
            poses = self.object.link_poses(value)
            for link in self.object.moving_links:
                moving.setdefault(link, np.empty((len(values), 4, 4)))[t] = poses[link]
        return TrajectoryFrames(
            row=int(row), tcp=tcp, robot=robot, moving_part=moving, joint_pos=joint, whole_arm=qpos is not None
        )

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World corners around the object at ``s_init``, the shown starts and the robot base."""
        poses = self.object.link_poses()
        points = [mesh.triangles.transformed(poses[mesh.link]).vertices for mesh in self.object.meshes]
        points.append(self.starts[self.kind != NO_GRASP])
        stacked = np.concatenate([p.reshape(-1, 3) for p in points if len(p)] or [np.zeros((1, 3))])
        return stacked.min(axis=0), stacked.max(axis=0)


def _forward_filled(values: np.ndarray, first: np.ndarray | None = None) -> np.ndarray:
    """Rows with a NaN (unstable physics) replaced by the last finite row before them (or ``first``)."""
    values = values.copy()
    bad = ~np.isfinite(values).all(axis=1)
    if bad[0]:
        values[0] = first if first is not None else np.nan_to_num(values[0])
    for t in np.flatnonzero(bad):
        if t > 0:
            values[t] = values[t - 1]
    return values
