"""The families of successful grasps: where on the object an archive's successful trajectories start.

A family is a set of successful starts (fitness at least the success threshold) on the same link
of the moving part, each within :data:`FAMILY_LINK_DISTANCE` of another member: a strip of grasps
along a handle bar, or along a door's free edge. The grasped link is the moving-part link whose
collision geometry at ``s_init`` lies nearest the start (read from the URDF, no simulator); a
moving part of one link needs no such test. Families are listed largest first, each with its
count, its centre and extent (object frame) and its fitness range. ``qdtraj run`` writes them into
``summary.json`` (``grasp_families``) and prints them, ``qdtraj suite`` counts them per task and
``qdtraj view`` draws them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

FAMILY_LINK_DISTANCE = 0.03
"""Metres: two successful starts this close (or closer) on the same link are in one family.
Three 1 cm cells: a strip with a missing cell or two stays one family."""
SUMMARY_KEY = "grasp_families"


@dataclass(frozen=True)
class GraspFamily:
    """One family of successful starts (module docstring).

    Attributes:
        link: the grasped link of the moving part; ``""`` where the task's geometry is unknown.
        count: successful starts in the family.
        centre: their mean position, object frame, metres.
        low, high: the corners of their bounding box, object frame, metres.
        fitness_min, fitness_max: the fitness range of its trajectories.
        rows: the members, as indices into the arrays :func:`grasp_families` was given.
    """

    link: str
    count: int
    centre: tuple[float, float, float]
    low: tuple[float, float, float]
    high: tuple[float, float, float]
    fitness_min: float
    fitness_max: float
    rows: np.ndarray

    @property
    def extent_cm(self) -> tuple[float, float, float]:
        """Sides of the bounding box in centimetres."""
        return tuple(round(100.0 * (h - lo), 1) for lo, h in zip(self.low, self.high))  # type: ignore[return-value]

    def to_dict(self) -> dict:
        """The ``summary.json`` entry (no member rows)."""
        return {
            "link": self.link,
            "count": self.count,
            "centre_m": [round(v, 4) for v in self.centre],
            "extent_cm": list(self.extent_cm),
            "fitness_min": round(self.fitness_min, 4),
            "fitness_max": round(self.fitness_max, 4),
        }

    def describe(self) -> str:
        """One line (:func:`describe_family`)."""
        return describe_family(self.to_dict())


def describe_family(entry: dict) -> str:
    """A ``summary.json`` family entry in one line:
    ``door: 812 starts around (-0.23, -0.17, 0.35) m, 4 x 3 x 15 cm, fitness 0.65-0.99``."""
    centre = ", ".join(f"{v:.2f}" for v in entry["centre_m"])
    extent = " x ".join(f"{v:g}" for v in entry["extent_cm"])
    where = f"{entry['link']}: " if entry["link"] else ""
    return f"{where}{entry['count']} starts around ({centre}) m, {extent} cm, fitness {entry['fitness_min']:.2f}-{entry['fitness_max']:.2f}"


def grasp_families(
    positions: np.ndarray,
    fitness: np.ndarray,
    success: np.ndarray,
    *,
    links: Sequence[str] | np.ndarray | None = None,
    link_distance: float = FAMILY_LINK_DISTANCE,
) -> list[GraspFamily]:
    """Groups the successful starts into families, largest first (ties: the lower first member).

    Args:
        positions: ``[n, 3]`` start positions (object frame).
        fitness: ``[n]`` fitness.
        success: ``[n]`` bool, the starts to group.
        links: ``[n]`` the grasped link of each start (:func:`grasped_links`); ``None``: one link.
        link_distance: metres, see :data:`FAMILY_LINK_DISTANCE`.

    Returns:
        The families; :attr:`GraspFamily.rows` index ``positions``.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
    rows = np.flatnonzero(np.asarray(success, dtype=bool))
    names = np.full(len(positions), "", dtype=object) if links is None else np.asarray(links, dtype=object)
    families = []
    for link in sorted(set(names[rows].tolist())):
        members = rows[names[rows] == link]
        for component in _components(positions[members], link_distance):
            chosen = members[component]
            points = positions[chosen]
            families.append(
                GraspFamily(
                    link=str(link),
                    count=len(chosen),
                    centre=tuple(float(v) for v in points.mean(axis=0)),
                    low=tuple(float(v) for v in points.min(axis=0)),
                    high=tuple(float(v) for v in points.max(axis=0)),
                    fitness_min=float(fitness[chosen].min()),
                    fitness_max=float(fitness[chosen].max()),
                    rows=chosen,
                )
            )
    families.sort(key=lambda family: (-family.count, int(family.rows[0])))
    return families


def _components(points: np.ndarray, distance: float) -> list[np.ndarray]:
    """Connected components of the graph joining points at most ``distance`` apart (each sorted)."""
    n = len(points)
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    # Points hashed into cubes of side ``distance``: neighbours lie in the 27 cubes around.
    buckets: dict[tuple[int, int, int], list[int]] = {}
    keys = np.floor(points / distance).astype(np.int64)
    for i, key in enumerate(map(tuple, keys)):
        buckets.setdefault(key, []).append(i)
    limit = distance * distance * (1 + 1e-9)
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    for key, members in buckets.items():
        near = [j for offset in offsets for j in buckets.get((key[0] + offset[0], key[1] + offset[1], key[2] + offset[2]), ())]
        near_points = points[near]
        for i in members:
            close = np.asarray(near)[((near_points - points[i]) ** 2).sum(axis=1) <= limit]
            for j in close:
                a, b = root(i), root(int(j))
                if a != b:
                    parent[max(a, b)] = min(a, b)
    roots = np.array([root(i) for i in range(n)], dtype=np.int64)
    return [np.flatnonzero(roots == r) for r in dict.fromkeys(roots.tolist())]


def moving_part_links(task) -> list[str]:
    """The task's moving link and the links below it with collision geometry (the env's
    ``moving_part``), read from the URDF."""
    from qdtraj_maniskill.partnet import describe_object

    description = describe_object(task.urdf_path)
    parent = {joint.child: joint.parent for joint in description.joints.values()}
    with_geometry = {geometry.link for geometry in description.geometry}

    def below(link: str | None) -> bool:
        while link is not None:
            if link == task.moving_link:
                return True
            link = parent.get(link)
        return False

    return [task.moving_link] + [link for link in description.link_poses() if link != task.moving_link and below(link) and link in with_geometry]


def grasped_links(task, positions: np.ndarray) -> np.ndarray:
    """``[n]`` the moving-part link nearest each start position (object frame), by the collision
    geometry at ``s_init`` with the other joints held.

    The distance to a convex shape is read from its hull's planes (the largest signed plane
    distance: exact inside and where a face is nearest, a lower bound near an edge), which tells
    a handle from the door it is mounted on.
    """
    links = moving_part_links(task)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(links) == 1:
        return np.full(len(positions), links[0], dtype=object)
    from qdtraj_maniskill.partnet import describe_object
    from scipy.spatial import ConvexHull, QhullError

    description = describe_object(task.urdf_path)
    shapes = description.shape_points({**dict(task.hold), task.joint: task.s_init}, task.scale, links)
    distances = np.full((len(positions), len(links)), np.inf)
    for k, link in enumerate(links):
        for points in shapes.get(link, []):
            try:
                planes = ConvexHull(points).equations
                distance = (positions @ planes[:, :3].T + planes[:, 3]).max(axis=1)
            except (QhullError, ValueError):
                distance = np.sqrt(((positions[:, None, :] - points[None]) ** 2).sum(axis=2)).min(axis=1)
            distances[:, k] = np.minimum(distances[:, k], distance)
    return np.asarray(links, dtype=object)[distances.argmin(axis=1)]


def task_families(task, positions: np.ndarray, fitness: np.ndarray, success: np.ndarray) -> list[GraspFamily]:
    """:func:`grasp_families` with each start's grasped link read from ``task``'s geometry
    (an :class:`~qdtraj_maniskill.tasks.ActivationTask`); any other task (a test's stand-in)
    groups by region alone."""
    from qdtraj_maniskill.tasks import ActivationTask

    links = None
    if isinstance(task, ActivationTask) and np.any(success):
        links = np.full(len(positions), "", dtype=object)
        rows = np.flatnonzero(success)
        links[rows] = grasped_links(task, np.asarray(positions)[rows])
    return grasp_families(positions, fitness, success, links=links)


def families_summary(families: list[GraspFamily]) -> dict:
    """The ``summary.json`` value: the grouping distance and the families."""
    return {"link_distance_m": FAMILY_LINK_DISTANCE, "families": [family.to_dict() for family in families]}


def family_lines(summary: dict, *, shown: int = 5) -> list[str]:
    """What ``qdtraj run`` prints from :func:`families_summary`'s value: a heading and the
    ``shown`` largest families, one line each."""
    families = summary["families"]
    if not families:
        return ["grasp families: none (no successful trajectory)"]
    distance = 100 * summary["link_distance_m"]
    lines = [f"grasp families (successful starts within {distance:g} cm of each other, per grasped link, object frame): {len(families)}"]
    lines += [f"  {k + 1}. {describe_family(entry)}" for k, entry in enumerate(families[:shown])]
    if len(families) > shown:
        rest = families[shown:]
        lines.append(f"  ... and {len(rest)} smaller ({sum(entry['count'] for entry in rest)} starts)")
    return lines
