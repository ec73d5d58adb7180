"""A URDF reader for articulated objects, without a simulator: joints, collision and visual
geometry and forward kinematics of the link frames.

Geometry is read as SAPIEN builds it: one convex hull per collision mesh file, whose bounds are
those of the file's vertices; a joint axis is normalised (PartNet 45213's ``joint_1`` has
``axis="0 0 0.1"``); a prismatic joint moves by its value along that unit axis, and a URDF scale
multiplies meshes, origins and prismatic values but never angles.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.errors import QDTrajError

MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic")
_URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


class URDFError(QDTrajError, ValueError):
    """A URDF is missing or malformed (not XML, no joints, a joint naming an undefined link, a
    missing mesh file...), or a PartNet-Mobility folder is missing or has a malformed side file."""


@dataclass(frozen=True)
class URDFJoint:
    """One ``<joint>`` of a URDF, as written in the file (limits and origin not scaled).

    ``lower`` / ``upper`` are None when the joint has no ``<limit>`` element; a missing attribute
    of a present ``<limit>`` is 0, the URDF default. ``axis`` is normalised (the URDF default
    ``1 0 0`` when absent or degenerate, as SAPIEN does); ``xyz`` / ``rpy`` are the ``<origin>``.
    """

    name: str
    type: str
    parent: str
    child: str
    lower: float | None
    upper: float | None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)


@dataclass(frozen=True)
class CollisionGeometry:
    """One ``<collision>`` element of a link (or ``<visual>``: :func:`read_link_geometry` reads both).

    Attributes:
        link: the link's name.
        kind: ``"mesh"``, ``"box"``, ``"sphere"`` or ``"cylinder"``.
        xyz, rpy: its ``<origin>`` in the link frame (not scaled).
        mesh: the mesh file, absolute (``kind == "mesh"`` only).
        size: the mesh's ``scale`` (1 1 1 if absent), the box's ``size``, ``(r, r, r)`` for a
            sphere, ``(r, r, length)`` for a cylinder.
    """

    link: str
    kind: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    mesh: Path | None
    size: tuple[float, float, float]


def _floats(text: str | None, count: int, default: tuple[float, ...], what: str, path: Path) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError as e:
        raise URDFError(f"{path}: {what} {text!r} is not {count} numbers") from e
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise URDFError(f"{path}: {what} {text!r} is not {count} finite numbers")
    return values


def _origin(element: ET.Element, what: str, path: Path) -> tuple[tuple[float, ...], tuple[float, ...]]:
    origin = element.find("origin")
    if origin is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return (
        _floats(origin.get("xyz"), 3, (0.0, 0.0, 0.0), f"{what} <origin xyz>", path),
        _floats(origin.get("rpy"), 3, (0.0, 0.0, 0.0), f"{what} <origin rpy>", path),
    )


def parse_urdf(path: Path) -> ET.Element:
    if not path.is_file():
        raise URDFError(f"{path}: URDF file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise URDFError(f"{path}: not valid XML: {e}") from e
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>, a URDF's is <robot>")
    return root


def read_urdf_joints(path: str | os.PathLike) -> dict[str, URDFJoint]:
    """Reads the joints of a URDF file.

    Args:
        path: the URDF file.

    Returns:
        The joints by name, in file order.

    Raises:
        URDFError: the file is missing, is not XML, its root is not ``<robot>``, it has no joint, or
            a link or joint lacks a name, a joint has an unknown type, lacks its parent or child or
            names a link the file does not define, or has a non-numeric limit, origin or axis.
    """
    path = Path(path)
    root = parse_urdf(path)
    links = set()
    for link in root.findall("link"):
        if not link.get("name"):
            raise URDFError(f"{path}: a <link> has no name")
        links.add(link.get("name"))
    joints: dict[str, URDFJoint] = {}
    for element in root.findall("joint"):
        name = element.get("name")
        if not name:
            raise URDFError(f"{path}: a <joint> has no name")
        if name in joints:
            raise URDFError(f"{path}: joint '{name}' is defined twice")
        joint_type = element.get("type")
        if joint_type not in _URDF_JOINT_TYPES:
            raise URDFError(
                f"{path}: joint '{name}' has type {joint_type!r}, expected one of {list(_URDF_JOINT_TYPES)}"
            )
        ends = {}
        for end in ("parent", "child"):
            end_element = element.find(end)
            link_name = end_element.get("link") if end_element is not None else None
            if not link_name:
                raise URDFError(f"{path}: joint '{name}' has no <{end} link=...>")
            if link_name not in links:
                raise URDFError(f"{path}: joint '{name}' has {end} link '{link_name}', which the file does not define")
            ends[end] = link_name
        lower = upper = None
        limit = element.find("limit")
        if limit is not None:
            try:
                lower = float(limit.get("lower", 0.0))
                upper = float(limit.get("upper", 0.0))
            except ValueError as e:
                raise URDFError(f"{path}: joint '{name}' has a non-numeric <limit>: {e}") from e
        xyz, rpy = _origin(element, f"joint '{name}'", path)
        axis_element = element.find("axis")
        axis = _floats(
            axis_element.get("xyz") if axis_element is not None else None,
            3,
            (1.0, 0.0, 0.0),
            f"joint '{name}' <axis xyz>",
            path,
        )
        norm = math.sqrt(sum(a * a for a in axis))
        # SAPIEN's loader: an axis shorter than 1e-3 becomes x.
        axis = tuple(a / norm for a in axis) if norm >= 1e-3 else (1.0, 0.0, 0.0)
        joints[name] = URDFJoint(name, joint_type, ends["parent"], ends["child"], lower, upper, xyz, rpy, axis)
    if not joints:
        raise URDFError(f"{path}: the URDF has no <joint>, so nothing can be activated")
    return joints


def _find_mesh(filename: str, urdf_dir: Path) -> Path | None:
    """The mesh file a URDF names, resolved as SAPIEN's loader does; None when it is missing."""
    if filename.startswith("package://"):
        # SAPIEN strips the scheme and searches the URDF's folder and each folder above it.
        relative = filename[len("package://") :]
        for folder in (urdf_dir, *urdf_dir.parents):
            if (folder / relative).is_file():
                return (folder / relative).resolve()
        return None
    path = urdf_dir / filename
    return path.resolve() if path.is_file() else None


def read_link_geometry(
    path: Path, root: ET.Element
) -> tuple[tuple[CollisionGeometry, ...], tuple[CollisionGeometry, ...], tuple[tuple[str, str, Path], ...]]:
    """Every link's collision geometry, its visual geometry, and every mesh file named as
    ``(what, filename, path)``; checks that each visual and collision mesh file exists."""
    read: dict[str, list[CollisionGeometry]] = {"visual": [], "collision": []}
    meshes = []
    for link in root.findall("link"):
        link_name = link.get("name")
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                what = f"link '{link_name}' <{tag}>"
                shape = element.find("geometry")
                if shape is None or len(shape) == 0:
                    raise URDFError(f"{path}: {what} has no <geometry>")
                shape = shape[0]
                mesh = None
                if shape.tag == "mesh":
                    filename = shape.get("filename")
                    if not filename:
                        raise URDFError(f"{path}: {what} <mesh> has no filename")
                    mesh = _find_mesh(filename, path.parent)
                    if mesh is None:
                        raise URDFError(f"{path}: {what} mesh file '{filename}' not found (looked in {path.parent})")
                    meshes.append((what, filename, mesh))
                    size = _floats(shape.get("scale"), 3, (1.0, 1.0, 1.0), f"{what} <mesh scale>", path)
                elif shape.tag == "box":
                    size = _floats(shape.get("size"), 3, (0.0, 0.0, 0.0), f"{what} <box size>", path)
                elif shape.tag in ("sphere", "cylinder"):
                    radius = _floats(shape.get("radius"), 1, (0.0,), f"{what} <{shape.tag} radius>", path)[0]
                    length = _floats(shape.get("length"), 1, (0.0,), f"{what} <{shape.tag} length>", path)[0]
                    size = (radius, radius, radius if shape.tag == "sphere" else length)
                else:
                    raise URDFError(f"{path}: {what} has unsupported geometry <{shape.tag}>")
                xyz, rpy = _origin(element, what, path)
                read[tag].append(CollisionGeometry(link_name, shape.tag, xyz, rpy, mesh, size))
    return tuple(read["collision"]), tuple(read["visual"]), tuple(meshes)


def _rotation(rpy: tuple[float, ...]) -> np.ndarray:
    """URDF fixed-axis roll, pitch, yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def urdf_transform(xyz: tuple[float, ...], rpy: tuple[float, ...], scale: float) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = _rotation(rpy)
    matrix[:3, 3] = np.asarray(xyz) * scale
    return matrix


def joint_motion(joint: URDFJoint, value: float) -> np.ndarray:
    """The child's motion in the joint frame at ``value`` (rad, or metres already scaled)."""
    motion = np.eye(4)
    axis = np.asarray(joint.axis)
    if joint.type == "prismatic":
        motion[:3, 3] = axis * value
    elif joint.type in ("revolute", "continuous"):
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        motion[:3, :3] = np.eye(3) + math.sin(value) * k + (1 - math.cos(value)) * (k @ k)
    return motion


_MESH_CACHE: dict[tuple[Path, int, int], np.ndarray] = {}


def _mesh_vertices(path: Path) -> np.ndarray:
    """A mesh file's vertices, ``[N, 3]``, read once per file version."""
    stat = path.stat()
    key = (path, stat.st_mtime_ns, stat.st_size)
    if key not in _MESH_CACHE:
        import trimesh

        try:
            # Only the vertices matter (SAPIEN hulls them); materials would load textures.
            mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
        except Exception as e:  # trimesh raises many types on a broken file
            raise URDFError(f"{path}: cannot read the mesh: {e}") from e
        vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
        if len(vertices) == 0:
            raise URDFError(f"{path}: the mesh has no vertices")
        _MESH_CACHE[key] = vertices
    return _MESH_CACHE[key]


def geometry_points(geometry: CollisionGeometry) -> np.ndarray:
    """Points, in the geometry's own frame at unit scale, whose bounds are the shape's."""
    size = np.asarray(geometry.size)
    if geometry.kind == "mesh":
        return _mesh_vertices(geometry.mesh) * size
    if geometry.kind == "box":
        half = size / 2
    elif geometry.kind == "cylinder":  # (r, r, length), along z
        half = np.array([size[0], size[1], size[2] / 2])
    else:  # sphere: (r, r, r)
        half = size
    return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half


def root_link(path: Path, root: ET.Element, joints: Mapping[str, URDFJoint]) -> str:
    links = [link.get("name") for link in root.findall("link")]
    children = [j.child for j in joints.values()]
    twice = sorted({c for c in children if children.count(c) > 1})
    if twice:
        raise URDFError(f"{path}: links {twice} are the child of more than one joint")
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise URDFError(
            f"{path}: expected one root link (a link no joint moves), found {roots}: the object must be one "
            "articulation"
        )
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        parent = stack.pop()
        for joint in joints.values():
            if joint.parent == parent and joint.child not in reached:
                reached.add(joint.child)
                stack.append(joint.child)
    if len(reached) != len(links):
        raise URDFError(
            f"{path}: links {sorted(set(links) - reached)} form a loop not attached to the root link '{roots[0]}'"
        )
    return roots[0]
