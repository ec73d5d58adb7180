"""URDF geometry elements (``partnet.urdf.CollisionGeometry``, visual or collision) as triangles.

A mesh file is read once per file version: a Wavefront OBJ (PartNet-Mobility's and the built-in
box's meshes) by :func:`read_obj`, its vertex and face lines only, any other format with trimesh
(whose import alone takes seconds, most of the viewer's start on a small machine); a box,
sphere or cylinder is built at its size. :func:`element_triangles` places an element in its
link's frame (its ``<origin>``, its mesh scale and the object's scale), as SAPIEN's URDF loader does.
"""

from __future__ import annotations

import re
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
            np.concatenate([part.vertices for part in parts]).astype(np.float32)
            if parts
            else np.zeros((0, 3), np.float32),
            np.concatenate([part.faces + offset for part, offset in zip(parts, offsets)]).astype(np.int32)
            if parts
            else np.zeros((0, 3), np.int32),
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
        if path.suffix.lower() == ".obj":
            triangles = read_obj(path)
        else:
            import trimesh

            try:
                mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
            except Exception as error:  # noqa: BLE001  (trimesh raises many types on a broken file)
                raise URDFError(f"{path}: cannot read the mesh: {error}") from None
            faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int32).reshape(-1, 3)
            triangles = Triangles(np.asarray(mesh.vertices, dtype=np.float32).reshape(-1, 3), faces)
        if len(triangles.faces) == 0:
            raise URDFError(f"{path}: the mesh has no triangles")
        _FILE_CACHE[key] = triangles
    return _FILE_CACHE[key]


def read_obj(path: Path) -> Triangles:
    """A Wavefront OBJ file's triangles: its ``v`` and ``f`` lines (polygons split into fans,
    negative indices counted from the last vertex), every other line ignored.

    Raises:
        URDFError: a vertex or face line that is not numbers, or a face naming a missing vertex.
    """
    try:
        lines = path.read_bytes().splitlines()
    except OSError as error:
        raise URDFError(f"{path}: cannot read the mesh: {error.strerror or error}") from None
    vertex_lines = [line[2:] for line in lines if line.startswith(b"v ")]
    face_lines = [line[2:] for line in lines if line.startswith(b"f ")]
    try:
        tokens = b" ".join(vertex_lines).split()
        if len(tokens) == 3 * len(vertex_lines):
            points = np.array(tokens, dtype=np.float64).reshape(-1, 3)
        else:  # vertex colours or weights after x y z
            points = np.array([line.split()[:3] for line in vertex_lines], dtype=np.float64).reshape(-1, 3)
        if all(len(line.split()) == 3 for line in face_lines):
            corners = _SLASHED.sub(b"", b" ".join(face_lines)).split()
            indices = np.array(corners, dtype=np.int64).reshape(-1, 3)
            indices = np.where(indices > 0, indices - 1, indices + len(points))
        else:
            indices = _fan_faces(face_lines, len(points))
    except ValueError as error:
        raise URDFError(f"{path}: not a readable OBJ mesh ({error})") from None
    if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
        raise URDFError(f"{path}: a face names a vertex the file does not define")
    return Triangles(points.astype(np.float32), indices.astype(np.int32))


_SLASHED = re.compile(rb"/\S*")
"""What follows a face corner's vertex index (``/texture/normal``)."""


def _fan_faces(face_lines: list[bytes], count: int) -> np.ndarray:
    """Faces of any number of corners, each split into a fan of triangles."""
    faces = []
    for line in face_lines:
        corners = [int(item.split(b"/", 1)[0]) for item in line.split()]
        corners = [c - 1 if c > 0 else count + c for c in corners]
        faces.extend((corners[0], corners[k], corners[k + 1]) for k in range(1, len(corners) - 1))
    return np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def primitive_triangles(kind: str, size: tuple[float, float, float]) -> Triangles:
    """A URDF ``box`` (``size``: its sides), ``sphere`` (``(r, r, r)``) or ``cylinder``
    (``(r, r, length)``, along z), centred on its frame."""
    if kind == "box":
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        vertices = signs * np.asarray(size) / 2
        faces = np.array(
            [
                [0, 1, 3],
                [0, 3, 2],
                [4, 6, 7],
                [4, 7, 5],
                [0, 4, 5],
                [0, 5, 1],
                [2, 3, 7],
                [2, 7, 6],
                [0, 2, 6],
                [0, 6, 4],
                [1, 5, 7],
                [1, 7, 3],
            ]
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
