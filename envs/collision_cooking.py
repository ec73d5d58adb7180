"""Every collision mesh of a task's object must cook: PhysX's failures made loud.

SAPIEN's builder catches the ``RuntimeError`` PhysX raises for a convex mesh it cannot cook
("failed to add convex mesh from vertices", logged as ``[SAPIEN] [critical]
Cooking::cookConvexMesh: user-provided convex mesh descriptor is invalid!``) and drops the
shape: the search would then run on the wrong geometry, and a smaller search region. Degenerate
meshes (flat, a line, one point) do cook (PhysX inflates them); what fails is a mesh file with
no usable vertices: empty, damaged, or in a format the mesh reader does not take.

:func:`check_collision_cooking` cooks each convex collision record of the object once per
process and file before the builder does, and raises :class:`MeshCookingError` naming the link
and the mesh, unless the task's ``cook_failure`` is ``"fallback_hull"``: then the record is
replaced by the convex hull of the link's visual meshes, with a warning.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
import os
from pathlib import Path

import numpy as np
import sapien
import sapien.physx as physx
from mani_skill.utils.building.articulation_builder import ArticulationBuilder
from scipy.spatial import ConvexHull, QhullError

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.tasks import COOK_FAILURE_MODES

_CONVEX_RECORDS = ("convex_mesh", "multiple_convex_meshes")

logger = logging.getLogger("qdtraj_maniskill")


class MeshCookingError(QDTrajError):
    """A collision mesh of the task's object cannot be cooked by PhysX (the message names it)."""


@functools.cache
def _cooks(filename: str, scale: tuple[float, float, float], mtime_ns: int) -> bool:
    # mtime_ns: a file rewritten in place is probed again.
    material = physx.PhysxMaterial(0.3, 0.3, 0.0)
    # A mesh that does not cook makes SAPIEN log its own error lines first; the caller's error
    # (or fallback warning) names the mesh instead. SAPIEN has no getter: "warn" is its default,
    # and what ManiSkill restores after silencing it the same way.
    sapien.set_log_level("off")
    try:
        if filename.lower().endswith((".convex.stl", ".glb", ".gltf")):
            physx.PhysxCollisionShapeConvexMesh.load_multiple(
                filename=filename, scale=np.asarray(scale, np.float32), material=material
            )
        else:
            physx.PhysxCollisionShapeConvexMesh(
                filename=filename, scale=np.asarray(scale, np.float32), material=material
            )
    except RuntimeError:
        return False
    finally:
        sapien.set_log_level("warn")
    return True


def mesh_cooks(filename: str | os.PathLike, scale=(1.0, 1.0, 1.0)) -> bool:
    """Whether PhysX cooks ``filename`` at ``scale`` into a convex mesh (cached per process)."""
    path = Path(filename)
    try:
        mtime = path.stat().st_mtime_ns
    except OSError:
        return False
    return _cooks(str(path), tuple(float(s) for s in np.broadcast_to(np.asarray(scale, float), 3)), mtime)


def check_collision_cooking(builder: ArticulationBuilder, cook_failure: str, fallback_dir: Path) -> None:
    """Raises on (or, with ``fallback_hull``, replaces) every convex collision record that PhysX cannot cook.

    Args:
        builder: the parsed object, before ``build()``.
        cook_failure: one of ``tasks.COOK_FAILURE_MODES``.
        fallback_dir: where fallback hulls are written (content-addressed ``.obj`` files).

    Raises:
        MeshCookingError: a mesh does not cook (``error``), or no fallback hull can be made
            (the link's visual meshes give no 4 non-coplanar points).
    """
    if cook_failure not in COOK_FAILURE_MODES:
        raise ValueError(f"cook_failure must be one of {list(COOK_FAILURE_MODES)}, got {cook_failure!r}")
    for link_builder in builder.link_builders:
        records = []
        for record in link_builder.collision_records:
            if record.type not in _CONVEX_RECORDS or mesh_cooks(record.filename, record.scale):
                records.append(record)
                continue
            where = f"link '{link_builder.name}': collision mesh {record.filename}"
            if cook_failure != "fallback_hull":
                raise MeshCookingError(
                    f"{where}: PhysX cannot cook it (no usable vertices: an empty, damaged or unsupported mesh file); "
                    "fix the mesh, or set the object's cook_failure: fallback_hull to use the hull of the link's "
                    "visual meshes"
                )
            hull = _visual_hull_file(link_builder, fallback_dir)
            if hull is None:
                raise MeshCookingError(
                    f"{where}: PhysX cannot cook it, and the link's visual meshes give no fallback hull"
                )
            logger.warning(
                "qdtraj_maniskill: %s: PhysX cannot cook it; using the convex hull of the link's visual meshes", where
            )
            # The hull is in the link frame, at the loader's scale already.
            records.append(
                dataclasses.replace(
                    record, type="convex_mesh", filename=str(hull), scale=(1.0, 1.0, 1.0), pose=sapien.Pose()
                )
            )
        link_builder.collision_records = records


def _visual_hull_file(link_builder, fallback_dir: Path) -> Path | None:
    """An ``.obj`` of the points of ``link_builder``'s visual meshes (in the link frame, before
    the record's own scale), which PhysX turns into their convex hull; ``None`` without points."""
    import trimesh

    clouds = []
    for visual in getattr(link_builder, "visual_records", []):
        if getattr(visual, "type", None) != "file" or not visual.filename:
            continue
        try:
            mesh = trimesh.load(visual.filename, force="mesh")
        except Exception:  # noqa: BLE001  (an unreadable visual mesh gives no points)
            continue
        vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
        if len(vertices):
            pose = visual.pose
            rotation = _quat_to_matrix(np.asarray(pose.q, dtype=np.float64))
            clouds.append(
                (vertices * np.asarray(visual.scale, dtype=np.float64)) @ rotation.T
                + np.asarray(pose.p, dtype=np.float64)
            )
    if not clouds:
        return None
    points = np.concatenate(clouds)
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):  # fewer than 4 points, or all coplanar
        return None
    vertices = "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in points[hull.vertices])
    index = {int(v): i + 1 for i, v in enumerate(hull.vertices)}
    faces = "".join(f"f {index[int(a)]} {index[int(b)]} {index[int(c)]}\n" for a, b, c in hull.simplices)
    text = vertices + faces
    fallback_dir.mkdir(parents=True, exist_ok=True)
    path = fallback_dir / f"hull_{hashlib.sha256(text.encode()).hexdigest()[:24]}.obj"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="ascii")
        os.replace(tmp, path)
    return path


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
