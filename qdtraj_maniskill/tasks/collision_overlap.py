"""Which collision pieces hide a task's moving link: the meshes ``collision: coacd_overlap`` decomposes,
and what ``collision: auto`` (a loaded task's default) resolves to.

SAPIEN makes one convex hull per collision mesh file. A concave body piece (a control panel
around its buttons, a frame around a recessed handle) then fills its concavity, and a moving
part lying in it is inside a hull no finger can enter (``qdtraj inspect``'s overlap). Decomposing
every mesh of an object with CoACD fixes that but costs minutes per object; the pieces that
matter are the few whose hull swallows part of the moving link. :func:`overlapping_mesh_files`
finds them from the URDF alone (vertices, forward kinematics at ``s_init``, hull containment),
in well under a second, so :func:`resolve_auto_collision` can decide per task at load time: an
object whose hulls hide nothing keeps SAPIEN's hulls (and needs no CoACD), one with such pieces
gets them decomposed.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.partnet.urdf import URDFError, geometry_points, urdf_transform
from qdtraj_maniskill.tasks.model import ActivationTask

SWALLOW_DEPTH = 1e-3
"""Metres: a moving-link vertex at least this deep inside another piece's hull is hidden by it."""


def _piece_points(task: ActivationTask) -> list[tuple[str, Path | None, np.ndarray]]:
    """``(link, mesh file, [K, 3] object-frame points)`` of every collision element at s_init."""
    description = describe_object(task.urdf_path)
    qpos = dict(task.hold)
    qpos[task.joint] = task.s_init
    poses = description.link_poses(qpos, task.scale)
    pieces = []
    for geometry in description.geometry:
        matrix = poses[geometry.link] @ urdf_transform(geometry.xyz, geometry.rpy, task.scale)
        try:
            local = geometry_points(geometry) * task.scale
        except URDFError:
            # An unreadable mesh hides nothing here; the loader's cooking check names it
            # (an error, or its cook_failure fallback).
            continue
        pieces.append((geometry.link, geometry.mesh, local @ matrix[:3, :3].T + matrix[:3, 3]))
    return pieces


def overlapping_mesh_files(task: ActivationTask) -> set[Path]:
    """The mesh files to decompose: every other link's piece whose convex hull holds at least one
    of the moving link's vertices :data:`SWALLOW_DEPTH` deep at s_init (the moving link keeps its
    hulls: ``coacd_moving_link`` decomposes those).

    Loading a task and building its object both ask; the answer is kept per task (its collision
    mode aside, which the answer decides) and URDF modification time.

    Returns:
        Resolved mesh paths (a file used by several links counts once).
    """
    return set(
        _overlapping_mesh_files(dataclasses.replace(task, collision="hull"), Path(task.urdf_path).stat().st_mtime_ns)
    )


@functools.lru_cache(maxsize=16)
def _overlapping_mesh_files(task: ActivationTask, _urdf_mtime_ns: int) -> frozenset[Path]:
    pieces = _piece_points(task)
    moving = [points for link, _, points in pieces if link == task.moving_link]
    files: set[Path] = set()
    if not moving:
        return frozenset(files)
    targets = np.concatenate(moving)
    for link, mesh, points in pieces:
        if link == task.moving_link or mesh is None or len(points) < 4:
            continue
        try:
            equations = ConvexHull(points).equations
        except QhullError:
            continue
        depth = targets @ equations[:, :3].T + equations[:, 3]
        if bool((depth <= -SWALLOW_DEPTH).all(axis=1).any()):
            files.add(mesh.resolve())
    return frozenset(files)


def resolve_auto_collision(task: ActivationTask) -> ActivationTask:
    """``task`` with ``collision`` resolved from :data:`~qdtraj_maniskill.tasks.model.AUTO_COLLISION`:
    ``coacd_overlap`` when :func:`overlapping_mesh_files` finds a piece hiding the moving link,
    else ``hull``. Runs, fingerprints and summaries record the resolved mode.

    Args:
        task: a task whose ``collision`` is the provisional ``hull`` the loader built it with.
    """
    return dataclasses.replace(task, collision="coacd_overlap" if overlapping_mesh_files(task) else "hull")


def collision_remedy(task: ActivationTask) -> str:
    """The line that says why ``collision: auto`` decomposed pieces of ``task`` (``coacd_overlap``)."""
    files = sorted(overlapping_mesh_files(task))
    names = ", ".join(path.name for path in files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
    return (
        f"collision: auto: coacd_overlap: the convex hulls of {len(files)} body piece(s) ({names}) "
        "swallow part of the moving link "
        "at s_init, so those pieces are decomposed with CoACD"
    )
