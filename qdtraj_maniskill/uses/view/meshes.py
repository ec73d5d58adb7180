"""URDF geometry elements (``partnet.urdf.CollisionGeometry``, visual or collision) as triangles.

A mesh file is read with trimesh, once per file version; a box, sphere or cylinder is built at
its size. :func:`element_triangles` places an element in its link's frame (its ``<origin>``, its
mesh scale and the object's scale), as SAPIEN's URDF loader does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.partnet import CollisionGeometry, URDFError
from qdtraj_maniskill.partnet.urdf import urdf_transform

SPHERE_SUBDIVISIONS = 2
CYLINDER_SECTIONS = 24


@dataclass(frozen=True)
class Triangles:
    """A triangle mesh: ``[V, 3]`` float32 vertices and ``[F, 3]`` int32 vertex indices."""

    vertices: np.ndarray
    faces: np.ndarray

    def transformed(self, matrix: np.ndarray) -> Triangles:
        """The mesh moved by a 4x4 pose."""
        vertices = self.vertices.astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
        return Triangles(vertices.astype(np.float32), self.faces)

    @staticmethod
    def merged(parts: list[Triangles]) -> Triangles:
        """One mesh holding every part's triangles."""
        offsets = np.cumsum([0] + [len(part.vertices) for part in parts[:-1]])
        return Triangles(
            np.concatenate([part.vertices for part in parts]).astype(np.float32) if parts else np.zeros((0, 3), np.float32),
            np.concatenate([part.faces + offset for part, offset in zip(parts, offsets)]).astype(np.int32) if parts else np.zeros((0, 3), np.int32),
        )


_FILE_CACHE: dict[tuple[Path, int, int], Triangles] = {}


def mesh_file_triangles(path: Path) -> Triangles:
    """A mesh file's triangles (every part of a scene file, in the file's frame).

    Raises:
        URDFError: the file cannot be read or holds no triangles.
    """
    stat = path.stat()
    key = (path, stat.st_mtime_ns, stat.st_size)
    if key not in _FILE_CACHE:
        import trimesh

        try:
            mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
        except Exception as error:  # noqa: BLE001  (trimesh raises many types on a broken file)
            raise URDFError(f"{path}: cannot read the mesh: {error}") from None
        faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int32).reshape(-1, 3)
        if len(faces) == 0:
            raise URDFError(f"{path}: the mesh has no triangles")
        _FILE_CACHE[key] = Triangles(np.asarray(mesh.vertices, dtype=np.float32).reshape(-1, 3), faces)
    return _FILE_CACHE[key]


def primitive_triangles(kind: str, size: tuple[float, float, float]) -> Triangles:
    """A URDF ``box`` (``size``: its sides), ``sphere`` (``(r, r, r)``) or ``cylinder``
    (``(r, r, length)``, along z), centred on its frame."""
    if kind == "box":
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        vertices = signs * np.asarray(size) / 2
        faces = np.array(
            [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
        )
        return Triangles(vertices.astype(np.float32), faces.astype(np.int32))
    import trimesh

    if kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=size[0])
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=size[0], height=size[2], sections=CYLINDER_SECTIONS)
    else:
        raise URDFError(f"unsupported geometry <{kind}>")
    return Triangles(np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.int32))


def element_triangles(element: CollisionGeometry, scale: float) -> Triangles:
    """A geometry element's triangles in its link's frame, at the object's ``scale``."""
    if element.kind == "mesh":
        local = mesh_file_triangles(element.mesh)
        local = Triangles(local.vertices * np.asarray(element.size, dtype=np.float32) * np.float32(scale), local.faces)
    else:
        local = primitive_triangles(element.kind, tuple(v * scale for v in element.size))
    return local.transformed(urdf_transform(element.xyz, element.rpy, scale))
