"""The families of successful grasps: where on the object an archive's successful trajectories start.

A family is a region of successful cells (fitness at least the success threshold) of the archive
grid that touch face to face, all grasping the same link of the moving part: a strip of grasps
along a handle bar, or along a door's free edge. Cells that touch only at an edge or a corner do
not join: a handle bar and the door edge beside it stay two families. A region of fewer than
:data:`MIN_FAMILY_CELLS` cells is not a family; such regions are counted together as scattered
starts. The grasped link is the moving-part link whose collision geometry at ``s_init`` lies
nearest the start (read from the URDF, no simulator); a moving part of one link needs no such
test. Families are listed largest first, each with its count, its centre and extent (of its
start positions, object frame) and its fitness range. ``qdtraj run`` writes them into
``summary.json`` (``grasp_families``) and prints them, ``qdtraj suite`` counts them per task and
``qdtraj view`` draws them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

MIN_FAMILY_CELLS = 5
"""A region of successful cells is a family from this many cells on (5 cm of a handle bar)."""
SUMMARY_KEY = "grasp_families"
_FACE_NEIGHBOURS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


@dataclass(frozen=True)
class GraspFamily:
    """One family of successful starts (module docstring).

    Attributes:
        link: the grasped link of the moving part; ``""`` where the task's geometry is unknown.
        count: successful starts (cells) in the family.
        centre: their mean start position, object frame, metres.
        low, high: the corners of their start positions' bounding box, object frame, metres.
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
    rows: np.ndarray = field(repr=False)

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


@dataclass(frozen=True)
class GraspFamilies:
    """An archive's families, largest first, and the successful starts in no family.

    Attributes:
        families: the families.
        scattered_starts: successful starts in regions smaller than :data:`MIN_FAMILY_CELLS`.
        scattered_regions: how many such regions.
    """

    families: list[GraspFamily]
    scattered_starts: int = 0
    scattered_regions: int = 0

    def __len__(self) -> int:
        return len(self.families)

    def __iter__(self):
        return iter(self.families)

    def __getitem__(self, index):
        return self.families[index]

    def to_summary(self) -> dict:
        """The ``summary.json`` value (:data:`SUMMARY_KEY`)."""
        return {
            "grouping": "successful cells sharing a face, on one link",
            "min_cells": MIN_FAMILY_CELLS,
            "families": [family.to_dict() for family in self.families],
            "scattered_starts": self.scattered_starts,
            "scattered_regions": self.scattered_regions,
        }


def describe_family(entry: dict) -> str:
    """A ``summary.json`` family entry in one line:
    ``door: 812 starts around (-0.23, -0.17, 0.35) m, 4 x 3 x 15 cm, fitness 0.65-0.99``."""
    centre = ", ".join(f"{v:.2f}" for v in entry["centre_m"])
    extent = " x ".join(f"{v:g}" for v in entry["extent_cm"])
    where = f"{entry['link']}: " if entry["link"] else ""
    fitness = f"{entry['fitness_min']:.2f}-{entry['fitness_max']:.2f}"
    return f"{where}{entry['count']} starts around ({centre}) m, {extent} cm, fitness {fitness}"


def grasp_families(
    cells: np.ndarray,
    positions: np.ndarray,
    fitness: np.ndarray,
    success: np.ndarray,
    *,
    links: Sequence[str] | np.ndarray | None = None,
    min_cells: int = MIN_FAMILY_CELLS,
) -> GraspFamilies:
    """Groups the successful starts into families (module docstring).

    Args:
        cells: ``[n, 3]`` integer grid indices of the elites (one elite per cell).
        positions: ``[n, 3]`` start positions (object frame).
        fitness: ``[n]`` fitness.
        success: ``[n]`` bool, the starts to group.
        links: ``[n]`` the grasped link of each start (:func:`grasped_links`); ``None``: one link.
        min_cells: the smallest family.

    Returns:
        The families, largest first (ties: the lower first member); their
        :attr:`GraspFamily.rows` index the arrays given.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    fitness = np.asarray(fitness, dtype=np.float64).reshape(-1)
    rows = np.flatnonzero(np.asarray(success, dtype=bool))
    names = np.full(len(cells), "", dtype=object) if links is None else np.asarray(links, dtype=object)
    families, scattered_starts, scattered_regions = [], 0, 0
    for link in sorted(set(names[rows].tolist())):
        members = rows[names[rows] == link]
        for region in face_connected_regions(cells[members]):
            chosen = members[region]
            if len(chosen) < min_cells:
                scattered_starts += len(chosen)
                scattered_regions += 1
                continue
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
    return GraspFamilies(families, scattered_starts, scattered_regions)


def face_connected_regions(cells: np.ndarray) -> list[np.ndarray]:
    """The regions of ``[n, 3]`` distinct integer cells joined through shared faces: each a
    sorted array of row indices, in the order of their first row."""
    n = len(cells)
    if n == 0:
        return []
    shifted = cells - cells.min(axis=0) + 1
    span = shifted.max(axis=0) + 2
    keys = (shifted[:, 0] * span[1] + shifted[:, 1]) * span[2] + shifted[:, 2]
    order = np.argsort(keys)
    sorted_keys = keys[order]
    first, second = [], []
    for step in _FACE_NEIGHBOURS[::2]:  # one direction per axis: each pair once
        target = keys + (step[0] * span[1] + step[1]) * span[2] + step[2]
        at = np.minimum(np.searchsorted(sorted_keys, target), n - 1)
        found = sorted_keys[at] == target
        first.append(np.flatnonzero(found))
        second.append(order[at[found]])
    first, second = np.concatenate(first), np.concatenate(second)
    labels = np.arange(n)
    while True:
        # Each cell takes its neighbours' smallest label, then each label its own label's: a strip
        # of k cells settles in about log(k) rounds.
        before = labels.copy()
        np.minimum.at(labels, first, labels[second])
        np.minimum.at(labels, second, labels[first])
        labels = labels[labels]
        if np.array_equal(labels, before):
            break
    return [np.flatnonzero(labels == label) for label in dict.fromkeys(labels.tolist())]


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

    return [task.moving_link] + [
        link for link in description.link_poses() if link != task.moving_link and below(link) and link in with_geometry
    ]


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
    from scipy.spatial import ConvexHull, QhullError

    from qdtraj_maniskill.partnet import describe_object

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


def task_families(
    task, cells: np.ndarray, positions: np.ndarray, fitness: np.ndarray, success: np.ndarray
) -> GraspFamilies:
    """:func:`grasp_families` with each start's grasped link read from ``task``'s geometry
    (an :class:`~qdtraj_maniskill.tasks.ActivationTask`); any other task (a test's stand-in)
    groups by region alone."""
    from qdtraj_maniskill.tasks import ActivationTask

    links = None
    success = np.asarray(success, dtype=bool)
    if isinstance(task, ActivationTask) and np.any(success):
        links = np.full(len(positions), "", dtype=object)
        links[success] = grasped_links(task, np.asarray(positions)[success])
    return grasp_families(cells, positions, fitness, success, links=links)


def family_lines(summary: dict, *, shown: int = 5) -> list[str]:
    """What ``qdtraj run`` prints from :meth:`GraspFamilies.to_summary`'s value: a heading, the
    ``shown`` largest families one line each, and the scattered starts."""
    families = summary["families"]
    heading = (
        f"grasp families (successful cells sharing a face, on one link, at least {summary['min_cells']} cells; "
        f"object frame): {len(families)}"
    )
    lines = [heading]
    lines += [f"  {k + 1}. {describe_family(entry)}" for k, entry in enumerate(families[:shown])]
    if len(families) > shown:
        rest = families[shown:]
        lines.append(f"  ... and {len(rest)} smaller ({sum(entry['count'] for entry in rest)} starts)")
    if summary["scattered_starts"]:
        lines.append(
            f"  scattered: {summary['scattered_starts']} successful starts "
            f"in {summary['scattered_regions']} smaller regions"
        )
    return lines
