"""How far a pressed part stands proud of the object's surface around it: whether fingers can pinch it.

The evaluation grasps the moving part with two fingers and lets the object's drive carry the
compliant robot. A push button or a key set into a panel offers the fingers only the sides it
shows above the panel: the fingertips must stand between the panel and the part's top, and the
part must still show a side to hold when it has travelled the share of its stroke a success
needs. :func:`part_relief` measures that for a press (a prismatic part whose stroke is shorter
than :data:`PRESS_STROKE` and than its smallest side across the axis) from the object's
collision meshes and boxes (their triangles, not their convex hulls, which fill the recess a
button sits in), at ``s_init``:

* the part's outer face: its end along the axis that faces open space (a button's cap):
  the side where fewer rays cast outwards from the part's footprint meet the object;
* the surface around it: the object's other links seen from that side, in a ring just outside the
  part's footprint across the axis, the median height of the first faces rays cast towards the
  part meet (a wall beside the part or a neighbouring key does not lift it; the panel the part
  sits in does).

The answer is ``None`` where it has no meaning: a hinge, a part that slides further (a drawer, a
lever, a lid), a built-in object, a part with no mesh or box, or no surface
within :data:`RING_DEPTH` of the part's outer face.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.partnet.urdf import URDFError, urdf_transform
from qdtraj_maniskill.tasks.model import BUILTIN_PREFIX, ActivationTask

PRESS_STROKE = 0.02
"""Metres: a press moves its part less than this (a finger pad's length) and less than the part's
smallest side across its axis (a push button, a key); a drawer or a slider moves further."""
RING_WIDTH = 0.015
"""Metres across the axis around the part's footprint where the surface around it is read (about
a finger pad's width)."""
RING_DEPTH = 0.02
"""Metres along the axis below the part's top within which a face counts as the surface around
it (a finger pad's length); deeper faces are the object's inside."""
RING_CELL = 0.002
"""Metres: the spacing of the rays cast onto the ring."""
SIDE_RAYS = 16
"""Rays along the part's longer side when telling its outer face from its inner one."""
RAY_BATCH = 1_000_000
"""Ray-triangle pairs tested at once (bounds the memory of the test)."""


PINCH_RELIEF = 0.005
"""Metres: a press whose part stands less than this proud of the body around it, from s_init
until the share of its stroke a success needs, leaves two fingers too little side to pinch: the
panda's fingertips, squeezed onto a side this low, slide over the part's top or meet the body
(coffee-machine buttons 1.7-2.7 mm proud gave no grasp in any pose tried by hand,
docs/results/dev_suite.md)."""


@dataclasses.dataclass(frozen=True)
class PartRelief:
    """The relief of a sliding part (module docstring).

    Attributes:
        protrusion: metres the part's outer face stands above the surface around it at ``s_init``
            (negative: recessed).
        inward_stroke: metres the task moves the part into the surface (a press); negative for a
            motion out of it (a pull).
        footprint: metres, the part's extent across the axis (its two sides).
    """

    protrusion: float
    inward_stroke: float
    footprint: tuple[float, float]

    def left_at(self, fraction: float) -> float:
        """Metres the part stands proud after ``fraction`` of its travel."""
        return self.protrusion - fraction * self.inward_stroke

    def least_until(self, fraction: float) -> float:
        """Metres the part stands proud at least, from ``s_init`` until ``fraction`` of its travel:
        what a pinch has to hold on to."""
        return min(self.protrusion, self.left_at(fraction))

    @property
    def is_press(self) -> bool:
        """The task slides the part into the body by less than its smallest side (a push button, a key)."""
        return 0 < self.inward_stroke < min(self.footprint)

    @property
    def too_shallow_to_pinch(self) -> bool:
        """A press whose part stands less than :data:`PINCH_RELIEF` proud until the share of its
        stroke a success needs: two fingers cannot hold it, the ``press`` interaction pushes it."""
        from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD  # torch: only a press's check pays for it

        return self.is_press and self.least_until(SUCCESS_THRESHOLD) < PINCH_RELIEF


def press_remedy(task: ActivationTask) -> str:
    """The line that says why ``task`` is evaluated with the ``press`` interaction (its part too
    shallow to pinch, :attr:`PartRelief.too_shallow_to_pinch`), or ``""`` where a grasp can hold it."""
    relief = part_relief(task)
    if relief is None or not relief.too_shallow_to_pinch:
        return ""
    shape = (
        f"lies {1000 * -relief.protrusion:.1f} mm below the body's surface around it"
        if relief.protrusion <= 0
        else f"stands {1000 * relief.protrusion:.1f} mm proud of the body around it"
    )
    return (
        f"interaction: press (the moving link {shape}, too shallow for two fingers to pinch: the closed gripper "
        f"pushes it {1000 * relief.inward_stroke:.1f} mm along its joint's axis)"
    )


def part_relief(task: ActivationTask) -> PartRelief | None:
    """The relief of ``task``'s moving link along its prismatic joint, or ``None`` (module docstring).

    Read once per task and URDF modification time; never raises on a mesh it cannot read
    (the loader's cooking check names it).
    """
    if task.joint_type != "prismatic" or str(task.urdf_path).startswith(BUILTIN_PREFIX):
        return None
    if abs(task.travel) >= PRESS_STROKE:  # metres of a prismatic joint: not a press, no mesh read
        return None
    try:
        mtime = Path(task.urdf_path).stat().st_mtime_ns
    except OSError:
        return None
    return _part_relief(dataclasses.replace(task, collision="hull"), mtime)  # the meshes, whatever their collision


_BOX_CORNERS = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
_BOX_FACES = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4]]
    + [[1, 5, 7], [1, 7, 3]]
)
"""A unit box's corners (half-sides 1) and its 12 triangles."""


def _mesh_triangles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's ``(vertices [N, 3], faces [F, 3])``, read once per file version; empty if unreadable."""
    try:
        stat = path.stat()
    except OSError:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return _read_mesh(path, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=1024)
def _read_mesh(path: Path, _mtime_ns: int, _size: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception:  # trimesh raises many types on a broken file; the loader's cooking check names it
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def _triangles(task: ActivationTask, joint_value: float, links: set[str] | None = None) -> dict[str, list[np.ndarray]]:
    """Link -> ``[F, 3, 3]`` object-frame triangles of its collision meshes and boxes at
    ``joint_value`` (every link, or ``links``)."""
    description = describe_object(task.urdf_path)
    qpos = dict(task.hold)
    qpos[task.joint] = joint_value
    poses = description.link_poses(qpos, task.scale)
    out: dict[str, list[np.ndarray]] = {}
    for geometry in description.geometry:
        if links is not None and geometry.link not in links:
            continue
        if geometry.kind == "box":
            vertices, faces = _BOX_CORNERS * 0.5, _BOX_FACES
        elif geometry.kind == "mesh" and geometry.mesh is not None:
            vertices, faces = _mesh_triangles(geometry.mesh)
        else:  # spheres and cylinders: no flat side for a finger to read here
            continue
        if len(vertices) == 0 or len(faces) == 0:
            continue
        matrix = poses[geometry.link] @ urdf_transform(geometry.xyz, geometry.rpy, task.scale)
        world = (vertices * np.asarray(geometry.size) * task.scale) @ matrix[:3, :3].T + matrix[:3, 3]
        out.setdefault(geometry.link, []).append(world[faces])
    return out


@functools.lru_cache(maxsize=16)
def _part_relief(task: ActivationTask, _urdf_mtime_ns: int) -> PartRelief | None:
    try:
        start, end = _triangles(task, task.s_init), _triangles(task, task.s_target, {task.moving_link})
    except (URDFError, OSError, ValueError):
        return None
    others = [t for link, pieces in start.items() if link != task.moving_link for t in pieces]
    if task.moving_link not in start or not others:
        return None
    part = np.concatenate(start[task.moving_link]).reshape(-1, 3)
    shift = np.concatenate(end[task.moving_link]).reshape(-1, 3).mean(axis=0) - part.mean(axis=0)
    stroke = float(np.linalg.norm(shift))
    if stroke <= 0:
        return None
    axis = shift / stroke
    flat = part @ _across(axis)
    if stroke >= min(PRESS_STROKE, float((flat.max(axis=0) - flat.min(axis=0)).min())):
        return None  # not a press: a drawer, a lever, a lid slides further
    body = np.concatenate(others)
    # The outer face: the end of the part that faces open space (a button's cap, a drawer's
    # front), whichever way the task moves it: the side where fewer rays cast from the part's
    # footprint outwards meet the object; a tie takes the side the part moves away from (a press).
    up = max((-axis, axis), key=lambda side: -_blocked_share(body, part, side))
    across = _across(up)
    top = float((part @ up).max())
    flat = part @ across
    low, high = flat.min(axis=0), flat.max(axis=0)
    heights = _ring_heights(body, up, across, low, high, top)
    if len(heights) == 0:
        return None
    return PartRelief(
        protrusion=top - float(np.median(heights)),
        inward_stroke=-stroke * float(axis @ up),
        footprint=tuple(float(v) for v in high - low),
    )


def _across(up: np.ndarray) -> np.ndarray:
    """``[3, 2]`` two unit axes across ``up``."""
    return np.linalg.svd(np.eye(3) - np.outer(up, up))[0][:, :2]


def _grid(low: np.ndarray, high: np.ndarray, cell: float = RING_CELL) -> np.ndarray:
    """``[R, 2]`` cell centres covering ``[low, high]``."""
    axes = [np.arange(lo, hi, cell) + cell / 2 for lo, hi in zip(low, high)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)


def _blocked_share(triangles: np.ndarray, part: np.ndarray, up: np.ndarray) -> float:
    """The share of rays cast along ``up`` from the part's end on that side, over its footprint,
    that meet the object's other faces."""
    across = _across(up)
    flat = part @ across
    low, high = flat.min(axis=0), flat.max(axis=0)
    grid = _grid(low, high, max(RING_CELL, float((high - low).max()) / SIDE_RAYS))
    origins = grid @ across.T + float((part @ up).max()) * up
    return float(np.isfinite(_first_hits(triangles, origins, up, np.inf)).mean()) if len(grid) else 0.0


def _ring_heights(
    triangles: np.ndarray, up: np.ndarray, across: np.ndarray, low: np.ndarray, high: np.ndarray, top: float
) -> np.ndarray:
    """The height along ``up`` of the first face a ray met, cast against ``up`` from
    :data:`RING_DEPTH` above the part's top, at each :data:`RING_CELL` cell of the ring around the
    footprint ``[low, high]`` (cells whose ray meets nothing within ``2 * RING_DEPTH`` left out)."""
    grid = _grid(low - RING_WIDTH, high + RING_WIDTH)
    grid = grid[~np.all((grid > low) & (grid < high), axis=1)]
    start = top + RING_DEPTH
    hits = _first_hits(triangles, grid @ across.T + start * up, -up, 2 * RING_DEPTH)
    return start - hits[np.isfinite(hits)]


def _first_hits(triangles: np.ndarray, origins: np.ndarray, direction: np.ndarray, reach: float) -> np.ndarray:
    """``[R]`` the distance along ``direction`` at which each ray from ``origins`` first meets one of
    the ``[F, 3, 3]`` triangles, within ``reach``; ``inf`` where it meets none (Moller-Trumbore)."""
    nearest = np.full(len(origins), np.inf)
    if len(origins) == 0 or len(triangles) == 0:
        return nearest
    # Only the triangles whose shadow along the rays meets the rays' footprint, and in reach.
    across = _across(direction)
    flat, spots = triangles @ across, origins @ across
    near = np.all((flat.max(axis=1) > spots.min(axis=0)) & (flat.min(axis=1) < spots.max(axis=0)), axis=1)
    along = triangles @ direction
    start = origins @ direction
    near &= (along.max(axis=1) >= start.min()) & (along.min(axis=1) <= start.max() + reach)
    triangles = triangles[near]
    a, edge1, edge2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    p = np.cross(direction, edge2)
    det = (edge1 * p).sum(axis=1)
    usable = np.abs(det) > 1e-12
    a, edge1, edge2, p, det = a[usable], edge1[usable], edge2[usable], p[usable], det[usable]
    if len(a) == 0:
        return nearest
    chunk = max(1, RAY_BATCH // len(a))
    for first in range(0, len(origins), chunk):
        o = origins[first : first + chunk, None, :] - a[None]  # [r, F, 3]
        u = (o * p).sum(axis=2) / det
        q = np.cross(o, edge1[None])
        v = (q @ direction) / det
        t = (q * edge2[None]).sum(axis=2) / det
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t <= reach)
        nearest[first : first + chunk] = np.where(hit, t, np.inf).min(axis=1)
    return nearest
