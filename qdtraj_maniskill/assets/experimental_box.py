"""The built-in experimental box: a cabinet with a hinged door and a drawer, generated from boxes.

Object frame: origin at the centre of the footprint on the ground, z up, the front facing -x (a
robot at about (-0.80, 0, 0) looking +x faces it). Units: metres, kilograms.

Links and joints:

* ``cabinet`` (root, fixed by the environment): a 2 cm carcass, outer box x in [-0.20, 0.20],
  y in [-0.22, 0.22], z in [0.10, 0.80], open at the front, with a shelf at z in [0.59, 0.61]
  between the upper (drawer) and lower (door) compartments, on a plinth from z = 0 to 0.10.
* ``door`` on ``door_hinge`` (revolute, limits [0, pi/2]): a vertical hinge at the front-left edge
  (x = -0.21, y = +0.22); positive q swings the free edge outwards towards -x. Vertical bar
  handle 2 x 2 x 14 cm at y = -0.17, z centred on 0.35, with a 3 cm gap behind it.
* ``drawer`` on ``drawer_slider`` (prismatic along -x, limits [0, 0.30]): front panel, a tray in
  the upper compartment, and a horizontal 14 cm bar handle at z = 0.70 with a 3 cm gap behind it.

Collision geometry is one URDF ``<box>`` per panel, bar and standoff post, so contacts are exact.
Visual geometry is one OBJ mesh per link made of the same boxes, with no material (``mtllib``
lines and URDF ``<material>`` elements need a render device). Every link gets an ``<inertial>``
computed from its boxes at uniform density.

The generator is deterministic: numbers are written with a fixed rounding and no timestamps, so
regenerating gives byte-identical files. ``python -m qdtraj_maniskill.assets.experimental_box``
rewrites the copy shipped next to this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.errors import PathNotFoundError

URDF_NAME = "experimental_box.urdf"
MESH_DIR = "meshes"
SHIPPED_DIR = Path(__file__).resolve().parent / "experimental_box"

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class _Box:
    """An axis-aligned box given by its corners in the cabinet frame with every joint at q = 0."""

    name: str
    lo: Vec3
    hi: Vec3

    @property
    def size(self) -> np.ndarray:
        return np.subtract(self.hi, self.lo)

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2.0

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))


@dataclass(frozen=True)
class _Link:
    name: str
    mass: float
    boxes: tuple[_Box, ...]
    # Where the link frame sits in the cabinet frame at q = 0 (the child frame of its joint); link
    # frames are never rotated at q = 0, so box coordinates only need this offset.
    origin: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: Vec3
    axis: Vec3
    lower: float
    upper: float
    effort: float
    velocity: float
    damping: float
    friction: float


# Cabinet: 2 cm panels; the side panels span the full depth and height, the top, bottom and back
# fit between them, and the shelf stops at the back panel.
_CABINET = _Link(
    name="cabinet",
    mass=20.0,
    boxes=(
        _Box("plinth", (-0.18, -0.20, 0.00), (0.18, 0.20, 0.10)),
        _Box("side_left", (-0.20, 0.20, 0.10), (0.20, 0.22, 0.80)),
        _Box("side_right", (-0.20, -0.22, 0.10), (0.20, -0.20, 0.80)),
        _Box("bottom", (-0.20, -0.20, 0.10), (0.20, 0.20, 0.12)),
        _Box("top", (-0.20, -0.20, 0.78), (0.20, 0.20, 0.80)),
        _Box("back", (0.18, -0.20, 0.12), (0.20, 0.20, 0.78)),
        _Box("shelf", (-0.20, -0.20, 0.59), (0.18, 0.20, 0.61)),
    ),
)

DOOR_HINGE_ORIGIN: Vec3 = (-0.21, 0.22, 0.35)
_DOOR = _Link(
    name="door",
    mass=2.0,
    origin=DOOR_HINGE_ORIGIN,
    boxes=(
        _Box("door_panel", (-0.22, -0.22, 0.11), (-0.20, 0.22, 0.59)),
        _Box("door_handle_bar", (-0.27, -0.18, 0.28), (-0.25, -0.16, 0.42)),
        # The posts stop at the bar's ends, leaving a 3 cm deep, 10 cm tall gap for the fingers.
        _Box("door_handle_post_top", (-0.25, -0.18, 0.40), (-0.22, -0.16, 0.42)),
        _Box("door_handle_post_bottom", (-0.25, -0.18, 0.28), (-0.22, -0.16, 0.30)),
    ),
)

DRAWER_SLIDER_ORIGIN: Vec3 = (-0.21, 0.0, 0.70)
_DRAWER = _Link(
    name="drawer",
    mass=1.5,
    origin=DRAWER_SLIDER_ORIGIN,
    boxes=(
        _Box("drawer_front", (-0.22, -0.215, 0.61), (-0.20, 0.215, 0.79)),
        # The tray keeps 5 mm clearance from the carcass (sides at y = +-0.20, shelf top at 0.61)
        # and stays 13 cm inside the compartment at full extension (back at x = 0.17 - 0.30).
        _Box("drawer_tray_bottom", (-0.20, -0.195, 0.615), (0.17, 0.195, 0.625)),
        _Box("drawer_tray_left", (-0.20, 0.185, 0.625), (0.17, 0.195, 0.715)),
        _Box("drawer_tray_right", (-0.20, -0.195, 0.625), (0.17, -0.185, 0.715)),
        _Box("drawer_tray_back", (0.16, -0.185, 0.625), (0.17, 0.185, 0.715)),
        _Box("drawer_handle_bar", (-0.27, -0.07, 0.69), (-0.25, 0.07, 0.71)),
        _Box("drawer_handle_post_left", (-0.25, 0.05, 0.69), (-0.22, 0.07, 0.71)),
        _Box("drawer_handle_post_right", (-0.25, -0.07, 0.69), (-0.22, -0.05, 0.71)),
    ),
)

_LINKS = (_CABINET, _DOOR, _DRAWER)

_JOINTS = (
    _Joint(
        name="door_hinge",
        type="revolute",
        parent="cabinet",
        child="door",
        origin=DOOR_HINGE_ORIGIN,
        # Pointing down, so that positive q turns the free edge (at -y) towards -x (outwards).
        axis=(0.0, 0.0, -1.0),
        lower=0.0,
        upper=math.pi / 2,
        effort=100.0,
        velocity=3.0,
        damping=0.5,
        friction=0.0,
    ),
    _Joint(
        name="drawer_slider",
        type="prismatic",
        parent="cabinet",
        child="drawer",
        origin=DRAWER_SLIDER_ORIGIN,
        axis=(-1.0, 0.0, 0.0),
        lower=0.0,
        upper=0.30,
        effort=100.0,
        velocity=1.0,
        damping=2.0,
        friction=0.0,
    ),
)


def _num(value: float) -> str:
    """Formats a float reproducibly: rounded to 1e-9, shortest round-trip form, no negative zero."""
    return repr(round(float(value), 9) + 0.0)


def _vec(values) -> str:
    return " ".join(_num(v) for v in values)


def _inertial(link: _Link) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (link frame) and inertia tensor about it, for the link's boxes at uniform density.

    Returns:
        ``(com, inertia)``: a 3-vector and a symmetric 3 x 3 matrix.
    """
    volumes = np.array([b.volume for b in link.boxes])
    masses = link.mass * volumes / volumes.sum()
    centres = np.array([b.centre for b in link.boxes]) - np.asarray(link.origin)
    com = (masses[:, None] * centres).sum(axis=0) / link.mass
    inertia = np.zeros((3, 3))
    for box, m, c in zip(link.boxes, masses, centres):
        sx, sy, sz = box.size
        own = np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2]) * m / 12.0
        d = c - com
        inertia += own + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return com, inertia


def _link_xml(link: _Link) -> list[str]:
    com, inertia = _inertial(link)
    lines = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>',
        f'      <mass value="{_num(link.mass)}"/>',
        f'      <inertia ixx="{_num(inertia[0, 0])}" ixy="{_num(inertia[0, 1])}" ixz="{_num(inertia[0, 2])}"'
        f' iyy="{_num(inertia[1, 1])}" iyz="{_num(inertia[1, 2])}" izz="{_num(inertia[2, 2])}"/>',
        "    </inertial>",
        f'    <visual name="{link.name}_visual">',
        '      <origin xyz="0 0 0" rpy="0 0 0"/>',
        f'      <geometry><mesh filename="{MESH_DIR}/{link.name}.obj"/></geometry>',
        "    </visual>",
    ]
    for box in link.boxes:
        centre = box.centre - np.asarray(link.origin)
        lines += [
            f'    <collision name="{box.name}">',
            f'      <origin xyz="{_vec(centre)}" rpy="0 0 0"/>',
            f'      <geometry><box size="{_vec(box.size)}"/></geometry>',
            "    </collision>",
        ]
    lines.append("  </link>")
    return lines


def _joint_xml(joint: _Joint) -> list[str]:
    return [
        f'  <joint name="{joint.name}" type="{joint.type}">',
        f'    <parent link="{joint.parent}"/>',
        f'    <child link="{joint.child}"/>',
        f'    <origin xyz="{_vec(joint.origin)}" rpy="0 0 0"/>',
        f'    <axis xyz="{_vec(joint.axis)}"/>',
        f'    <limit lower="{_num(joint.lower)}" upper="{_num(joint.upper)}"'
        f' effort="{_num(joint.effort)}" velocity="{_num(joint.velocity)}"/>',
        f'    <dynamics damping="{_num(joint.damping)}" friction="{_num(joint.friction)}"/>',
        "  </joint>",
    ]


def _urdf_text() -> str:
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by qdtraj_maniskill.assets.experimental_box: do not edit, regenerate. -->",
        '<robot name="experimental_box">',
    ]
    for link in _LINKS:
        lines += _link_xml(link)
    for joint in _JOINTS:
        lines += _joint_xml(joint)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# Corner i of a box has x from bit 0, y from bit 1, z from bit 2 (0 = low, 1 = high).
# Triangles are wound counter-clockwise seen from outside, so normals point outwards.
_BOX_FACES = (
    (0, 2, 3),
    (0, 3, 1),  # -z
    (4, 5, 7),
    (4, 7, 6),  # +z
    (0, 1, 5),
    (0, 5, 4),  # -y
    (2, 6, 7),
    (2, 7, 3),  # +y
    (0, 4, 6),
    (0, 6, 2),  # -x
    (1, 3, 7),
    (1, 7, 5),  # +x
)


def _obj_text(link: _Link) -> str:
    """The link's boxes as one Wavefront OBJ (vertices and triangles only, in the link frame).

    Written by hand rather than through trimesh's exporter so the bytes do not depend on the
    trimesh version.
    """
    origin = np.asarray(link.origin)
    lines = [f"# {link.name} of the experimental box, generated by qdtraj_maniskill.assets.experimental_box"]
    for index, box in enumerate(link.boxes):
        lo = np.asarray(box.lo) - origin
        hi = np.asarray(box.hi) - origin
        lines.append(f"o {box.name}")
        for corner in range(8):
            lines.append(f"v {_vec(hi[k] if corner >> k & 1 else lo[k] for k in range(3))}")
        # OBJ indices are 1-based and count vertices across the whole file.
        lines += [f"f {' '.join(str(8 * index + i + 1) for i in tri)}" for tri in _BOX_FACES]
    return "\n".join(lines) + "\n"


def write_experimental_box(out_dir: str | Path) -> Path:
    """Writes the experimental box URDF and its meshes into ``out_dir``.

    Args:
        out_dir: directory to write into (created if missing). It receives ``experimental_box.urdf``
            and ``meshes/{cabinet,door,drawer}.obj``; existing files of those names are overwritten.

    Returns:
        The path of the written URDF.
    """
    out_dir = Path(out_dir)
    (out_dir / MESH_DIR).mkdir(parents=True, exist_ok=True)
    for link in _LINKS:
        # newline="\n" keeps the bytes identical on every platform.
        with open(out_dir / MESH_DIR / f"{link.name}.obj", "w", encoding="utf-8", newline="\n") as f:
            f.write(_obj_text(link))
    urdf_path = out_dir / URDF_NAME
    with open(urdf_path, "w", encoding="utf-8", newline="\n") as f:
        f.write(_urdf_text())
    return urdf_path


def experimental_box_urdf() -> Path:
    """The path of the shipped experimental box URDF (its meshes are in ``meshes/`` beside it).

    Returns:
        The absolute path of ``qdtraj_maniskill/assets/experimental_box/experimental_box.urdf``.

    Raises:
        FileNotFoundError: the shipped copy is missing (regenerate it with
            ``python -m qdtraj_maniskill.assets.experimental_box``).
    """
    path = SHIPPED_DIR / URDF_NAME
    if not path.is_file():
        raise PathNotFoundError(
            f"{path} is missing: regenerate it with `python -m qdtraj_maniskill.assets.experimental_box`"
        )
    return path


if __name__ == "__main__":
    print(write_experimental_box(SHIPPED_DIR))
