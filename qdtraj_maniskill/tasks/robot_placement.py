"""Where the robot (``robot_pose: auto``, the default of a task without a pose) and a placed object
stand for a task, from the task's geometry (URDF and meshes; no simulator).

A fixed base (x = -0.80 m, on the ground) suits a cabinet door at waist height, but it stands
inside the sweep of a large door opening towards it (a dishwasher's), below a lid on a tall body,
or too far from a part at the back of the object. :func:`place_robot` chooses the base for the
whole motion of the part, from ``s_init`` to ``s_target``:

* **reach along the motion**: points spread over the moving part's surface (the moving link and
  the links it carries; points deeper than :data:`EXPOSED_DEPTH` inside the object's body box,
  a drawer's sides and back, are left out) are carried along the motion; at each position the
  share of hand orientations the arm reaches there is read from the arm's reach map (its
  robot description's ``reach``, measured with the env's own IK by ``benchmarks/reach_map.py``). A
  point's *held reach* is its worst share over the motion: a base from which the part leaves
  the arm's reach at ``s_target`` scores low however well it reaches the start. The base's score
  is the mean held reach over the points;
* **out of the sweep**: no point of the object (the part at every position of its motion, the
  other links where they are held) comes within :data:`BASE_CLEARANCE` of the base's vertical
  axis, from the base up to :data:`BASE_COLUMN_HEIGHT` above it;
* **the arm out of the part's way**: at each position a point counts only if the straight line
  from the shoulder to it (the hand's last :data:`HAND_LENGTH` excepted) misses the part there,
  and does not run through the object's body box (:data:`BODY_CROSSING`): an arm reaching across
  a door that swings into it, or through the body, holds nothing.

Candidate bases lie on a grid in front of the object (its object-frame x below the body's front
less the clearance, its y across the part's footprint; :data:`GRID_STEP`, refined around the
best), on the ground or on pedestals up to the part's height (a task may fix the pedestal with
``robot_base_height``), each facing the object's front (objects stand front towards -x). The best
score wins, and a pedestal must earn its height (:data:`HEIGHT_PENALTY`): raising the shoulder to
a drawer's height leaves the open drawer pressed against it at the end of an opening, where the
arm cannot hold a grasp on the front plate. A best score under :data:`MIN_HELD_REACH` is an error
that names it (:class:`PlacementError`): no base keeps the motion within reach.

Why a fixed base loses tasks this wins: its distance suits one object size. A door opening
towards it sweeps over it (the arm starts inside the door's path), a lid on a tall body or at
the back of a deep one is beyond its reach, a small part on a pedestal is too far. Why a
placement from the start alone loses drawers: a drawer moves straight at the base, so a base
placed for the closed drawer has the open one pressed against the arm at the end of an opening,
and one placed behind the open drawer leaves the closed one out of reach; only the reach held
over the whole travel tells the two apart.

:func:`ground_lift` raises a placed object whose parts would pass through the ground on their
way from ``s_init`` to ``s_target``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.rotations import quaternion_matrix
from qdtraj_maniskill.partnet import ObjectDescription
from qdtraj_maniskill.partnet.urdf import URDFError, geometry_points, urdf_transform
from qdtraj_maniskill.robots import ROBOTS, ReachMap

FIXED_ROBOT_POSE = (-0.80, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
"""The fixed base of a task that gives ``robot_pose`` as numbers in the sample suites, and of a
task loaded without the tool's own choices (``remedies=False``)."""
OWN_BODY_RADIUS = 0.20
OWN_BODY_HEIGHT = 0.60
"""Metres: a TCP closer than this to the base's axis and lower than this above the base would be
inside the arm's own column: the reach map's IK, which ignores self-collision, counts it; the
placement does not."""
EXPOSED_DEPTH = 0.08
"""Metres: part points deeper than this inside the object's body box (a drawer's sides and back)
are out of every grasp and do not count."""
BASE_CLEARANCE = 0.25
"""Metres: no object point, the part anywhere along its motion included, comes closer to the
base's vertical axis, from the base up to :data:`BASE_COLUMN_HEIGHT`."""
BASE_COLUMN_HEIGHT = 0.90
HAND_LENGTH = 0.20
"""Metres: the end of the shoulder-to-point line the hand occupies, which may touch the part."""
SWEEP_VOXEL = 0.03
"""Metres: the grid the swept volume is rasterised on (dilated by one cell, the arm's thickness)."""
GRID_STEP = 0.10
FINE_STEP = 0.025
"""Metres: the candidate grid across the floor, and the refinement around the best candidate."""
HEIGHT_STEP = 0.10
MAX_BASE_HEIGHT = 0.80
"""Metres: pedestal heights tried, from the ground up to the part's top less the shoulder height."""
BODY_CROSSING = 0.3
"""A shoulder-to-point line with more than this share inside the body box (shrunk by 5 cm) runs
through the object (a base beside or behind it): the point does not count. A smaller share is an
arm passing over an edge, which its elbow clears."""
HEIGHT_PENALTY = 0.30
"""Score lost per metre of pedestal: a base is raised only where that holds clearly more reach."""
MIN_HELD_REACH = 0.05
"""Below this best score no base keeps the part within reach over its motion: an error."""
FINGER_OPENING = 0.07
PALM_DEPTH = 0.04
"""Metres: a graspable point's piece is at most this thick along the face normal (the open
panda fingers: 8 cm), and the piece's rim is at most this far across it (the fingertips' reach
past the rim)."""
GRASP_DRAWS = 8
"""Surface draws per graspable point kept."""
PART_POINTS = 120
SWEEP_POINTS = 1500
REACH_SAMPLES = 9
LINE_SAMPLES = 12
"""Surface points scored per part, points rasterised per position for the sweep, positions of
the joint from s_init to s_target at which the reach is read, and samples along each arm line."""
SWEEP_SAMPLES = 9
"""Joint positions from s_init to s_target at which :meth:`ObjectMotion.swept_boxes` reads boxes."""
GROUND_CLEARANCE = 0.01
"""Metres: :func:`ground_lift` keeps every object link this far above the ground over the motion."""


class PlacementError(URDFError):
    """``robot_pose: auto`` finds no base that keeps the part within the arm's reach."""


def _world(points: np.ndarray, object_pose: tuple[float, ...]) -> np.ndarray:
    return points @ quaternion_matrix(object_pose[3:]).T + np.asarray(object_pose[:3])


def _box_corners(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return np.array([[a, b, c] for a in (low[0], high[0]) for b in (low[1], high[1]) for c in (low[2], high[2])])


@dataclass(frozen=True)
class ObjectMotion:
    """A placed object whose task joint moves from ``s_init`` to ``s_target``: what the placements read.

    Attributes:
        description: the object.
        scale: its scale.
        object_pose: its root pose in the world.
        joint: the task joint; its child is the moving part.
        s_init, s_target: the task's joint values (rad or world metres).
        hold: the other joints' values.
    """

    description: ObjectDescription
    scale: float
    object_pose: tuple[float, ...]
    joint: str
    s_init: float
    s_target: float
    hold: Mapping[str, float]

    def swept_boxes(self, links: list[str] | None = None) -> list[np.ndarray]:
        """The world corners (``[8, 3]``) of the collision box of ``links`` (all if None) at each
        of :data:`SWEEP_SAMPLES` positions of the joint from ``s_init`` to ``s_target``."""
        qpos = dict(self.hold)
        boxes = []
        for value in np.linspace(self.s_init, self.s_target, SWEEP_SAMPLES):
            qpos[self.joint] = float(value)
            low, high = self.description.bounds(qpos, self.scale, links=links)
            boxes.append(_world(_box_corners(low, high), self.object_pose))
        return boxes

    @property
    def moving_part(self) -> list[str]:
        """The joint's child link and every link below it (handles, knobs: they move with it)."""
        part, stack = [self.description.joints[self.joint].child], [self.description.joints[self.joint].child]
        while stack:
            parent = stack.pop()
            for joint in self.description.joints.values():
                if joint.parent == parent:
                    part.append(joint.child)
                    stack.append(joint.child)
        return part

    def positions(self, count: int) -> np.ndarray:
        """``count`` joint values from ``s_init`` to ``s_target``."""
        return np.linspace(self.s_init, self.s_target, count)

    def link_frames(self, value: float) -> dict[str, np.ndarray]:
        """Every link's world transform (``4 x 4``) with the task joint at ``value``."""
        qpos = dict(self.hold)
        qpos[self.joint] = float(value)
        root = np.eye(4)
        root[:3, :3] = quaternion_matrix(self.object_pose[3:])
        root[:3, 3] = self.object_pose[:3]
        return {link: root @ pose for link, pose in self.description.link_poses(qpos, self.scale).items()}


@dataclass(frozen=True)
class _Surface:
    """Points on some links' collision hulls, each in its link's frame."""

    links: list[str]
    local: np.ndarray  # [N, 4] homogeneous, link frame
    link_index: np.ndarray  # [N]

    def at(self, frames: Mapping[str, np.ndarray]) -> np.ndarray:
        """``[N, 3]`` world points with the links at ``frames`` (:meth:`ObjectMotion.link_frames`)."""
        out = np.empty((len(self.local), 3))
        for i, link in enumerate(self.links):
            rows = self.link_index == i
            out[rows] = (self.local[rows] @ frames[link].T)[:, :3]
        return out


class _Hulls:
    """The convex hulls of some links' collision elements (the shapes SAPIEN builds), as
    triangles in each element's link frame."""

    def __init__(self, motion: ObjectMotion, links: list[str]):
        from scipy.spatial import ConvexHull, QhullError

        self.links = [link for link in links if any(g.link == link for g in motion.description.geometry)]
        triangles, owners, planes, hull_of = [], [], [], []
        for geometry in motion.description.geometry:
            if geometry.link not in self.links:
                continue
            try:
                points = geometry_points(geometry) * motion.scale
            except URDFError:
                continue
            transform = urdf_transform(geometry.xyz, geometry.rpy, motion.scale)
            points = points @ transform[:3, :3].T + transform[:3, 3]
            try:
                hull = ConvexHull(points)
            except (QhullError, ValueError):  # a flat piece: its points stand for it, never graspable
                faces, equations = np.repeat(points[:, None, :], 3, axis=1), np.zeros((0, 4))
                normals = np.zeros((len(faces), 3))
            else:
                faces, equations, normals = points[hull.simplices], hull.equations, hull.equations[:, :3]
            triangles.append(faces)
            owners.append(np.full(len(faces), self.links.index(geometry.link)))
            hull_of.append(np.full(len(faces), len(planes)))
            planes.append((equations, normals))
        if not triangles:
            raise URDFError(f"{motion.description.urdf_path}: links {links} have no collision geometry")
        self.faces = np.concatenate(triangles)
        self.owner = np.concatenate(owners)
        self.hull_of = np.concatenate(hull_of)
        self.planes = planes
        area = 0.5 * np.linalg.norm(
            np.cross(self.faces[:, 1] - self.faces[:, 0], self.faces[:, 2] - self.faces[:, 0]), axis=1
        )
        self.weights = area / area.sum() if area.sum() > 0 else np.full(len(area), 1.0 / len(area))

    def sample(self, count: int, seed: int, graspable: bool = False) -> _Surface:
        """``count`` points spread by area over the hulls, drawn from a fixed seed; with
        ``graspable``, only points where two open fingers could straddle the piece
        (:meth:`_graspable`), drawn from :data:`GRASP_DRAWS` times as many (all points when
        none is graspable)."""
        rng = np.random.default_rng(seed)
        draws = count * GRASP_DRAWS if graspable else count
        chosen = rng.choice(len(self.faces), size=draws, p=self.weights)
        u, v = rng.random(draws), rng.random(draws)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = self.faces[chosen]
        points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        if graspable:
            keep = self._graspable(points, chosen)
            if keep.any():
                points, chosen = points[keep], chosen[keep]
            points, chosen = points[:count], chosen[:count]
        return _Surface(self.links, np.concatenate([points, np.ones((len(points), 1))], axis=1), self.owner[chosen])

    def _graspable(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Points on a piece at most :data:`FINGER_OPENING` thick along their face's normal and
        within :data:`PALM_DEPTH` of the piece's rim across it: the shape of the grasps the
        surface sampler draws (``envs/link_surface.py``: fingers closing along the normal, the
        approach across it from the rim)."""
        keep = np.zeros(len(points), dtype=bool)
        for hull in np.unique(self.hull_of[faces]):
            equations, normals = self.planes[hull]
            if len(equations) == 0:
                continue
            rows = np.flatnonzero(self.hull_of[faces] == hull)
            p = points[rows]
            n = normals[self._face_in_hull(faces[rows], hull)]
            tangent = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
            tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
            other = np.cross(n, tangent)
            thin = _exit_distance(p, -n, equations) <= FINGER_OPENING
            rim = (
                np.min([_exit_distance(p, d, equations) for d in (tangent, -tangent, other, -other)], axis=0)
                <= PALM_DEPTH
            )
            keep[rows] = thin & rim
        return keep

    def _face_in_hull(self, faces: np.ndarray, hull: int) -> np.ndarray:
        return faces - int(np.flatnonzero(self.hull_of == hull)[0])


def _one_per_voxel(points: np.ndarray) -> np.ndarray:
    """``points`` thinned to one per :data:`SWEEP_VOXEL` cell (the first), in their order."""
    cells = np.floor(points / SWEEP_VOXEL).astype(np.int64)
    cells -= cells.min(axis=0)
    keys = np.ravel_multi_index(cells.T, tuple(cells.max(axis=0) + 1))
    _, first = np.unique(keys, return_index=True)
    return points[np.sort(first)]


def _exit_distance(points: np.ndarray, directions: np.ndarray, equations: np.ndarray) -> np.ndarray:
    """``[N]`` distance along each direction from each point (inside or on a convex hull with
    facet planes ``equations``, ``n . x + d <= 0`` inside) to where the ray leaves it."""
    along = directions @ equations[:, :3].T  # [N, F]
    room = -(points @ equations[:, :3].T + equations[:, 3])  # >= 0 inside
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = np.where(along > 1e-9, np.maximum(room, 0.0) / along, np.inf)
    return distance.min(axis=1)


DEFAULT_REACH = ROBOTS["panda"].reach
"""The reach a placement uses when it is not given one: the panda's."""


def lowest_of(robot: str) -> float:
    """Metres: the lowest base height ``robot_pose: auto`` tries for ``robot`` (below 0 where its
    arm has a lift, ``RobotDescription.lowest_base_height``; 0 otherwise)."""
    description = ROBOTS.get(robot)
    return 0.0 if description is None else description.lowest_base_height


def reach_of(robot: str) -> ReachMap:
    """The reach map ``robot_pose: auto`` places ``robot`` with: its description's; the panda's for
    a robot without an arm (a floating gripper's root goes to each start pose; its base pose only
    says where it would stand) or an unknown one (which the task's own check refuses)."""
    description = ROBOTS.get(robot)
    if description is None or description.reach is None:
        return DEFAULT_REACH
    return description.reach


def reach_share(
    azimuth: np.ndarray, distance: np.ndarray, height: np.ndarray, reach: ReachMap = DEFAULT_REACH
) -> np.ndarray:
    """The reach map ``reach`` at TCP positions given by ``azimuth`` (radians from the base's
    heading), ``distance`` (horizontal, from the base's axis) and ``height`` (above the base),
    interpolated linearly; 0 outside the map (behind the base included) and inside the arm's own
    column (:data:`OWN_BODY_RADIUS`, scaled by the map's extent against the panda's)."""
    table = np.asarray(reach.table)
    azimuths = np.radians(reach.azimuths)
    d0, d1, nd = reach.distances
    h0, h1, nh = reach.heights
    fa = np.interp(azimuth, azimuths, np.arange(len(azimuths)), left=-1.0, right=np.inf)
    fd = (np.asarray(distance) - d0) / (d1 - d0) * (nd - 1)
    fh = (np.asarray(height) - h0) / (h1 - h0) * (nh - 1)
    outside = (fa < 0) | (fa > len(azimuths) - 1) | (fd < 0) | (fd > nd - 1) | (fh < 0) | (fh > nh - 1)
    index, weight = [], []
    for value, size in ((fa, len(azimuths)), (fh, nh), (fd, nd)):
        value = np.clip(value, 0, size - 1)
        low = np.minimum(value.astype(int), size - 2)
        index.append(low)
        weight.append(value - low)
    value = 0.0
    for corner in range(8):
        bits = [(corner >> axis) & 1 for axis in range(3)]
        factor = 1.0
        for bit, w in zip(bits, weight):
            factor = factor * (w if bit else 1 - w)
        value = value + factor * table[index[0] + bits[0], index[1] + bits[1], index[2] + bits[2]]
    size = reach.distances[1] / DEFAULT_REACH.distances[1]
    own_body = (np.asarray(distance) < OWN_BODY_RADIUS * size) & (np.asarray(height) < OWN_BODY_HEIGHT * size)
    return np.where(outside | own_body, 0.0, value)


@dataclass(frozen=True)
class Placement:
    """A robot base for a task and how well it serves the motion.

    Attributes:
        pose: ``(x, y, z, qw, qx, qy, qz)``, the base facing the object's front.
        held_reach: the mean over the part's points of their worst reach share over the motion
            (module docstring): 0 (nothing reachable throughout) to 1.
        start_reach, target_reach: the mean reach share at ``s_init`` and at ``s_target``.
        how: one line saying how the base was chosen.
        base_in_sweep: the base's column (:data:`BASE_CLEARANCE`, :data:`BASE_COLUMN_HEIGHT`)
            holds a point the moving part passes through from ``s_init`` to ``s_target``.
    """

    pose: tuple[float, ...]
    held_reach: float
    start_reach: float
    target_reach: float
    how: str = ""
    base_in_sweep: bool = False


class _PlacementModel:
    """The task's geometry, read once, that every candidate base is scored against."""

    def __init__(self, motion: ObjectMotion, reach: ReachMap = DEFAULT_REACH):
        self.motion = motion
        self.reach_map = reach
        self.size = reach.distances[1] / DEFAULT_REACH.distances[1]
        """The arm's size against the panda's (its reach map's extent): the base's clearance, the
        hand's length and the candidate grid scale with it."""
        description = motion.description
        part = motion.moving_part
        hulls = _Hulls(motion, part)
        surface = hulls.sample(PART_POINTS, seed=0, graspable=True)
        frames = [motion.link_frames(v) for v in motion.positions(REACH_SAMPLES)]
        points = np.stack([surface.at(f) for f in frames])  # [K, N, 3] world
        self.object_frame = frames[0][description.root_link]
        self.to_object = np.linalg.inv(self.object_frame)
        self.heading = math.atan2(self.object_frame[1, 0], self.object_frame[0, 0])
        """Radians: the base faces the object's +x axis (objects stand front towards -x)."""
        # The body box, in the object frame: deep points are out of reach, and the arm stays out.
        self.body_low, self.body_high = description.body_bounds(motion.scale)
        depth = np.minimum(self._local(points[0]) - self.body_low, self.body_high - self._local(points[0])).min(axis=1)
        exposed = depth <= EXPOSED_DEPTH
        if exposed.mean() < 0.2:  # a part inside its body's box all over (a lid in a rim): keep all
            exposed[:] = True
        self.points = points[:, exposed]
        # The part's volume at each position (the arm's line must miss it) and over the whole
        # motion (the base must stand clear of it), rasterised from denser points.
        dense = hulls.sample(SWEEP_POINTS, seed=1)
        at_positions = [dense.at(f) for f in frames]
        farthest = max(np.linalg.norm(at_positions[-1] - at_positions[0], axis=1).max(), 1e-9)
        if description.joints[motion.joint].type in ("revolute", "continuous"):
            hinge = frames[0][description.joints[motion.joint].child][:3, 3]
            farthest = max(
                farthest, np.linalg.norm(at_positions[0] - hinge, axis=1).max() * abs(motion.s_target - motion.s_init)
            )
        count = int(np.clip(math.ceil(farthest / SWEEP_VOXEL) + 1, REACH_SAMPLES, 129))
        swept = np.concatenate([dense.at(motion.link_frames(v)) for v in motion.positions(count)])
        self.grid_low = swept.min(axis=0) - 2 * SWEEP_VOXEL
        shape = np.floor((swept.max(axis=0) + 2 * SWEEP_VOXEL - self.grid_low) / SWEEP_VOXEL).astype(int) + 1
        self.part_grids = np.stack([self._rasterise(p, shape) for p in at_positions])  # [K, X, Y, Z]
        others = [link for link in description.link_poses() if link not in part]
        try:
            fixed = _Hulls(motion, others).sample(SWEEP_POINTS, seed=2).at(frames[0])
        except URDFError:  # the part is all there is
            fixed = np.zeros((0, 3))
        self.swept = _one_per_voxel(swept)
        self.obstacles = _one_per_voxel(np.concatenate([swept, fixed]))

    def _local(self, points: np.ndarray) -> np.ndarray:
        return points @ self.to_object[:3, :3].T + self.to_object[:3, 3]

    def _rasterise(self, points: np.ndarray, shape: np.ndarray) -> np.ndarray:
        from scipy.ndimage import binary_dilation

        grid = np.zeros(tuple(shape), dtype=bool)
        cells = np.clip(np.floor((points - self.grid_low) / SWEEP_VOXEL).astype(int), 0, shape - 1)
        grid[tuple(cells.T)] = True
        return binary_dilation(grid)

    def _column_free(self, bases: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
        """``[B]``: no obstacle point (or none of ``points``) within :data:`BASE_CLEARANCE` of each base's column."""
        from scipy.spatial import cKDTree

        points = self.obstacles if points is None else points
        free = np.ones(len(bases), dtype=bool)
        for height in np.unique(bases[:, 2]):
            rows = bases[:, 2] == height
            floor = max(float(height), 0.0)  # a lowered lift keeps the base itself on the ground
            band = (points[:, 2] >= floor - 0.05) & (points[:, 2] <= floor + BASE_COLUMN_HEIGHT * self.size)
            if band.any():
                distance, _ = cKDTree(points[band, :2]).query(bases[rows, :2])
                free[rows] = distance >= BASE_CLEARANCE * self.size
        return free

    def reach(self, bases: np.ndarray, positions: slice | list[int] = slice(None)) -> np.ndarray:
        """``[B, K, N]`` reach shares of every point at every position (or at ``positions``) from
        each base ``[B, 3]``, the bases facing the object's front (its +x axis)."""
        rel = self.points[positions][None] - bases[:, None, None, :]
        azimuth = np.arctan2(rel[..., 1], rel[..., 0]) - self.heading
        azimuth = (azimuth + np.pi) % (2 * np.pi) - np.pi
        return reach_share(azimuth, np.hypot(rel[..., 0], rel[..., 1]), rel[..., 2], self.reach_map)

    def arm_clear(self, bases: np.ndarray) -> np.ndarray:
        """``[B, K, N]``: at each position the line from the base's shoulder to the point (the
        hand excepted) misses the part there and does not run through the body box."""
        shoulder = (bases + np.array([0.0, 0.0, self.reach_map.shoulder_height])).astype(np.float32)
        points = self.points.astype(np.float32)
        line = points[None] - shoulder[:, None, None]  # [B, K, N, 3]
        length = np.linalg.norm(line, axis=-1, keepdims=True)
        line *= np.clip(1.0 - HAND_LENGTH * self.size / np.maximum(length, 1e-9), 0.0, 1.0)
        steps = np.linspace(0.0, 1.0, LINE_SAMPLES, dtype=np.float32)[:, None]
        shape = np.asarray(self.part_grids.shape[1:])
        position = np.arange(len(self.part_grids))[None, :, None, None]
        samples = shoulder[:, None, None, None] + line[..., None, :] * steps  # [B, K, N, S, 3]
        cells = np.floor((samples - self.grid_low.astype(np.float32)) * (1.0 / SWEEP_VOXEL)).astype(np.int32)
        inside = np.all((cells >= 0) & (cells < shape), axis=-1)
        np.clip(cells, 0, shape - 1, out=cells)
        hit = inside & self.part_grids[position, cells[..., 0], cells[..., 1], cells[..., 2]]
        rotation, offset = self.to_object[:3, :3].astype(np.float32), self.to_object[:3, 3].astype(np.float32)
        local = samples @ rotation.T + offset
        margin = 0.05
        in_body = np.all((local > self.body_low + margin) & (local < self.body_high - margin), axis=-1)
        return ~hit.any(axis=-1) & (in_body.mean(axis=-1) <= BODY_CROSSING)

    def held(self, bases: np.ndarray, *, arm: bool = True) -> np.ndarray:
        """``[B, N]`` held reach of every point (module docstring) from each base."""
        reach = self.reach(bases)
        if arm:
            reach = reach * self.arm_clear(bases)
        return reach.min(axis=1)

    def placement(self, base: np.ndarray, how: str = "") -> Placement:
        reach = self.reach(base[None])[0]
        held = self.held(base[None])[0].mean()
        pose = (
            float(base[0]),
            float(base[1]),
            float(base[2]),
            math.cos(self.heading / 2),
            0.0,
            0.0,
            math.sin(self.heading / 2),
        )
        in_sweep = not bool(self._column_free(base[None], self.swept)[0])
        return Placement(pose, float(held), float(reach[0].mean()), float(reach[-1].mean()), how, in_sweep)

    def bases(self, xs: np.ndarray, ys: np.ndarray, heights: list[float]) -> np.ndarray:
        """World bases at object-frame floor coordinates ``xs`` x ``ys`` and world ``heights``,
        in front of the body (object frame x below the body's front less the clearance), clear of
        the object, and within the reach map's distance of some point of the part."""
        from scipy.spatial import cKDTree

        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        grid = grid[grid[:, 0] <= self.body_low[0] - BASE_CLEARANCE * self.size]
        local = np.concatenate([grid, np.zeros((len(grid), 1))], axis=1)
        world = local @ self.object_frame[:3, :3].T + self.object_frame[:3, 3]
        near, _ = cKDTree(self.points.reshape(-1, 3)[:, :2]).query(world[:, :2])
        world = world[near <= self.reach_map.distances[1]]
        bases = np.concatenate([np.concatenate([world[:, :2], np.full((len(world), 1), h)], axis=1) for h in heights])
        return bases[self._column_free(bases)]

    def best(self, bases: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The best of ``bases`` by score less the height penalty; ``None`` when there are none.
        The reach alone bounds each score from above, so the arm's lines are checked only while
        a candidate can still win."""
        if len(bases) == 0:
            return None, -np.inf
        # The worst of three positions is no lower than the worst of all: an upper bound too.
        ends = [0, len(self.points) // 2, len(self.points) - 1]
        bound = self.reach(bases, ends).min(axis=1).mean(axis=1) - HEIGHT_PENALTY * np.maximum(bases[:, 2], 0.0)
        order = np.argsort(-bound, kind="stable")
        best, best_value = None, -np.inf
        for first in range(0, len(order), 32):
            chunk = order[first : first + 32]
            if bound[chunk[0]] <= best_value:
                break
            values = self.held(bases[chunk]).mean(axis=1) - HEIGHT_PENALTY * np.maximum(bases[chunk, 2], 0.0)
            k = int(np.argmax(values))
            if values[k] > best_value:
                best, best_value = bases[chunk[k]], float(values[k])
        return best, best_value


def place_robot(
    motion: ObjectMotion, base_height: float | None = None, reach: ReachMap = DEFAULT_REACH, lowest: float = 0.0
) -> Placement:
    """The robot base for a task (module docstring).

    Args:
        motion: the object and its task joint's motion.
        base_height: metres, the pedestal under the robot; None: chosen with the base.
        reach: the arm's reach map (its robot description's ``reach``).
        lowest: metres, the lowest base height to try with ``base_height`` None: below 0, the
            arm's lift lowered (``RobotDescription.lowest_base_height``, :func:`lowest_of`).

    Returns:
        The :class:`Placement`.

    Raises:
        PlacementError: no candidate base keeps :data:`MIN_HELD_REACH` of the part in reach over
            the motion (the message gives the best found).
        URDFError: the part has no collision geometry, or a mesh cannot be read.
    """
    path = Path(motion.description.urdf_path)
    key = (
        str(path), path.stat().st_mtime_ns, motion.scale, tuple(motion.object_pose), motion.joint, motion.s_init,
        motion.s_target, tuple(sorted(motion.hold.items())), base_height, reach, lowest,
    )  # fmt: skip
    if key not in _PLACEMENTS:
        _PLACEMENTS[key] = _place_robot(motion, base_height, reach, lowest)
    return _PLACEMENTS[key]


_PLACEMENTS: dict[tuple, Placement] = {}
""":func:`place_robot`'s answers in this process: a run loads its task several times (its
preflight, its evaluator, its fingerprint), a suite once more to plan."""


def _place_robot(motion: ObjectMotion, base_height: float | None, reach_map: ReachMap, lowest: float) -> Placement:
    model = _PlacementModel(motion, reach_map)
    if base_height is not None:
        heights = [float(base_height)]
    else:
        top = float(model.points[..., 2].max())
        lowered = [-float(h) for h in np.arange(HEIGHT_STEP, -lowest - 1e-9, HEIGHT_STEP)]
        lowered += [lowest] if lowest else []
        heights = lowered + [
            float(h)
            for h in np.arange(0.0, min(MAX_BASE_HEIGHT, max(0.0, top - reach_map.shoulder_height)) + 1e-9, HEIGHT_STEP)
        ]
    local = model._local(model.points.reshape(-1, 3))
    reach = reach_map.distances[1]
    xs = np.arange(local[:, 0].min() - reach, model.body_low[0], GRID_STEP * model.size)
    # In front of the part's footprint over the motion: from the side, the approach directions
    # of a front-facing object's grasps turn across the arm.
    ys = np.arange(local[:, 1].min(), local[:, 1].max() + 1e-9, GRID_STEP * model.size)
    if len(ys) < 2:
        ys = np.array([local[:, 1].mean()])
    coarse, _ = model.best(model.bases(xs, ys, heights))
    if coarse is None:
        raise PlacementError(
            f"{motion.description.urdf_path.name}: robot_pose: auto finds no base in front of the object "
            f"{BASE_CLEARANCE * model.size:.2f} m clear of it and of the part's sweep, within reach of the part"
        )
    # The refinement in the object frame around the coarse best.
    centre = model._local(coarse[None])[0]
    offsets = np.arange(-GRID_STEP * model.size, GRID_STEP * model.size + 1e-9, FINE_STEP * model.size)
    fine_heights = [h for h in (coarse[2] - HEIGHT_STEP / 2, coarse[2], coarse[2] + HEIGHT_STEP / 2) if h >= lowest]
    fine = model.bases(centre[0] + offsets, centre[1] + offsets, fine_heights if base_height is None else heights)
    base, _ = model.best(np.concatenate([fine, coarse[None]]))
    placement = model.placement(base)
    if placement.held_reach < MIN_HELD_REACH:
        raise PlacementError(
            f"{motion.description.urdf_path.name}: robot_pose: auto finds no base that keeps the "
            "moving part within the arm's reach "
            f"from s_init to s_target: the best, at ({placement.pose[0]:.2f}, "
            f"{placement.pose[1]:.2f}, {placement.pose[2]:.2f}) m, "
            f"keeps {100 * placement.held_reach:.0f}% (start {100 * placement.start_reach:.0f}%, "
            f"target {100 * placement.target_reach:.0f}%); "
            "give robot_pose (seven numbers), another robot_base_height, or a shorter travel (s_init, s_target)"
        )
    fixed = model.placement(np.asarray(FIXED_ROBOT_POSE[:3]))
    how = (
        f"robot_pose: auto: base at ({placement.pose[0]:.2f}, {placement.pose[1]:.2f}, {placement.pose[2]:.2f}) m, "
        f"reach held over the motion {100 * placement.held_reach:.0f}% (start {100 * placement.start_reach:.0f}%, "
        f"target {100 * placement.target_reach:.0f}%; the fixed base at x = {FIXED_ROBOT_POSE[0]:.2f} "
        f"m: {100 * fixed.held_reach:.0f}%)"
    )
    return Placement(placement.pose, placement.held_reach, placement.start_reach, placement.target_reach, how)


def auto_robot_pose(motion: ObjectMotion, base_height: float | None = None) -> tuple[float, ...]:
    """:func:`place_robot`'s pose."""
    return place_robot(motion, base_height).pose


def assess_base(motion: ObjectMotion, pose: tuple[float, ...], reach: ReachMap = DEFAULT_REACH) -> Placement:
    """How a given base serves the motion: its held, start and target reach (the diagnosis's)."""
    model = _PlacementModel(motion, reach)
    placement = model.placement(np.asarray(pose[:3], dtype=float))
    return Placement(
        tuple(float(v) for v in pose),
        placement.held_reach,
        placement.start_reach,
        placement.target_reach,
        "given",
        placement.base_in_sweep,
    )


def ground_lift(motion: ObjectMotion) -> float:
    """Metres to raise a placed object so that no link goes below the ground during the task.

    A part hinged at its bottom edge (a flap door low on a cabinet, an oven door) can sweep
    through the floor: the drive then stops at the ground contact, or the part starts inside the
    ground. Every link's collision box is read at :data:`SWEEP_SAMPLES` joint positions from
    ``s_init`` to ``s_target`` (the other joints held).

    Returns:
        ``max(0, GROUND_CLEARANCE - lowest z)``: 0 when the object already clears the ground.
    """
    lowest = min([np.inf] + [float(corners[:, 2].min()) for corners in motion.swept_boxes()])
    return max(0.0, GROUND_CLEARANCE - lowest) if lowest < 0.0 else 0.0


def out_of_reach(motion: ObjectMotion, pose: tuple[float, ...], robot: str) -> str | None:
    """Why ``robot``'s arm cannot hold the part from the base at ``pose`` (world), or None.

    The part is out of reach when its reach map reads 0 at every exposed point of the part at
    ``s_init`` (no start to grasp from). A robot without an arm, an unknown one, or one whose map
    is not measured (all zeros) says nothing. The line gives the nearest part point's distance
    from the base and the arm's reach across the floor.
    """
    description = ROBOTS.get(robot)
    if description is None or description.reach is None or not np.asarray(description.reach.table).any():
        return None
    model = _PlacementModel(motion, description.reach)
    base = np.asarray(pose[:3], dtype=float)
    if model.reach(base[None], [0])[0].max() > 0:
        return None
    nearest = float(np.hypot(*(model.points[0][:, :2] - base[:2]).T).min())
    return (
        f"the part is beyond the {robot}'s reach from its base: its nearest point at s_init is {nearest:.2f} m "
        f"across the floor, the arm reaches {description.reach.radius:.2f} m"
    )
