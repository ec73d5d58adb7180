"""Articulated objects on disk: PartNet-Mobility folders and any other URDF, without a simulator.

A PartNet-Mobility object is a folder ``<id>/`` holding ``mobility.urdf``, ``semantics.txt``
(one line per part, ``link_i <kind> <label>``: kind ``hinge``/``slider``/``free``/``heavy``/
``static``, label ``rotation_door``, ``drawer``, ``lid``...) and ``meta.json`` (``model_cat``: the
category). :func:`describe_object` reads such a folder, or a bare URDF whose labels and category
are then empty, into an :class:`ObjectDescription`: its joints by URDF name, the semantic label of
each joint's child link, and the bounds of its collision geometry at any joint configuration,
from which :meth:`ObjectDescription.default_scale` and :meth:`ObjectDescription.placement_pose`
give the metric scale and a pose on the ground in front of the robot.

Frames: the *object frame* is the URDF root link's frame, which SAPIEN puts at the articulation's
root pose. PartNet meshes are Y-up, normalised so that the largest dimension is 1.3 to 2 units;
the fixed root joint ``base -> body`` (rpy ``pi/2 0 -pi/2``) turns them Z-up with the front
(doors, drawer fronts, the control panel) facing -x. Geometry is read as SAPIEN builds it: one
convex hull per collision mesh file, whose bounds are those of the file's vertices; a joint axis
is normalised (45213's ``joint_1`` has ``axis="0 0 0.1"``); a prismatic joint moves by its value
along that unit axis, and a URDF scale multiplies meshes, origins and prismatic values but never
angles.

Masses: SAPIEN gives a link without ``<inertial>`` the mass of its hulls at 1000 kg/m^3, so an
unscaled PartNet link weighs up to tonnes (KitchenPot 100032's body: 1893 kg) and a button a few
grams or less. Scaled to metric size, doors, drawers and lids weigh 0.9-6.7 kg and buttons,
levers and switches 0.00001-0.05 kg; the tasks of PartNet objects clamp link masses into
[:data:`PARTNET_MASS_FLOOR`, :data:`PARTNET_MASS_CAP`] by default.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qdtraj_maniskill.partnet.urdf import (
    MOVABLE_JOINT_TYPES,
    CollisionGeometry,
    URDFError,
    URDFJoint,
    geometry_points,
    joint_motion,
    parse_urdf,
    read_link_geometry,
    read_urdf_joints,
    root_link,
    urdf_transform,
)

PARTNET_DIR_ENV = "QDTRAJ_PARTNET_DIR"
"""Environment variable naming the PartNet-Mobility dataset folder (the one holding ``<id>/``)."""
PARTNET_URDF = "mobility.urdf"
FRONT_X = -0.22
"""Metres: :meth:`ObjectDescription.placement_pose` puts the object's front (its -x face) on the
plane x = FRONT_X, 0.58 m in front of the default robot base (x = -0.80, facing +x)."""
PARTNET_MASS_CAP = 3.0
"""kg: default upper bound on a PartNet link's mass, so a door or lid stays movable by a gripper."""
PARTNET_MASS_FLOOR = 0.02
"""kg: default lower bound on a PartNet link's mass; buttons come out at 1e-5 kg, too light for
stable contacts against a stiff joint drive."""
PARTNET_PASSIVE_DAMPING = 1.0
"""Default damping (N m s/rad, or N s/m) of every PartNet joint's drive at build time. Undamped,
a joint nothing drives swings or falls freely (103498's toaster lever drops 5 cm in 10 steps); at
1 the lever (38 g) sinks at most m g / d = 0.37 m/s, and a cabinet door turned at 1 rad/s resists
with 1 N m. It slows joints, it does not hold them: ArticulationActivation-v0 holds every joint
with a stiff drive."""


@dataclass(frozen=True)
class CategoryDefaults:
    """Metric defaults of one PartNet-Mobility category.

    Attributes:
        largest_dimension: metres: the object's largest bounding-box side at its rest
            configuration once scaled.
        pedestal_height: metres: the height of the object's lowest point above the ground; small
            objects stand on a pedestal so that the panda reaches them from the side.
    """

    largest_dimension: float
    pedestal_height: float


CATEGORY_DEFAULTS: dict[str, CategoryDefaults] = {
    # Checked on the shared sample objects (scale = largest_dimension / unit size at q = 0):
    "StorageFurniture": CategoryDefaults(0.80, 0.0),  # a base cabinet; 45213 comes out 0.64 x 0.44 x 0.80 m
    "Microwave": CategoryDefaults(0.50, 0.30),
    "Faucet": CategoryDefaults(0.25, 0.30),
    "KitchenPot": CategoryDefaults(0.30, 0.30),
    # A house door (2 m) is out of the panda's reach: a 1 m door, like a tall cupboard's.
    "Door": CategoryDefaults(1.00, 0.0),
    "Box": CategoryDefaults(0.30, 0.30),
    "CoffeeMachine": CategoryDefaults(0.35, 0.30),
    "Toaster": CategoryDefaults(0.30, 0.30),
    "Laptop": CategoryDefaults(0.35, 0.30),
    # The other PartNet-Mobility categories, typical real sizes (not checked on data here):
    "Bottle": CategoryDefaults(0.25, 0.30),
    "Bucket": CategoryDefaults(0.35, 0.20),
    "Camera": CategoryDefaults(0.15, 0.35),
    "Cart": CategoryDefaults(0.90, 0.0),
    "Chair": CategoryDefaults(0.90, 0.0),
    "Clock": CategoryDefaults(0.30, 0.30),
    "Dishwasher": CategoryDefaults(0.85, 0.0),
    "Dispenser": CategoryDefaults(0.20, 0.30),
    "Display": CategoryDefaults(0.60, 0.30),
    "Eyeglasses": CategoryDefaults(0.15, 0.35),
    "Fan": CategoryDefaults(0.40, 0.30),
    "FoldingChair": CategoryDefaults(0.85, 0.0),
    "Globe": CategoryDefaults(0.35, 0.30),
    "Kettle": CategoryDefaults(0.25, 0.30),
    "Keyboard": CategoryDefaults(0.45, 0.35),
    "Knife": CategoryDefaults(0.20, 0.35),
    "Lamp": CategoryDefaults(0.50, 0.30),
    "Lighter": CategoryDefaults(0.08, 0.35),
    "Mouse": CategoryDefaults(0.12, 0.35),
    "Oven": CategoryDefaults(0.60, 0.10),
    "Pen": CategoryDefaults(0.15, 0.35),
    "Phone": CategoryDefaults(0.15, 0.35),
    "Pliers": CategoryDefaults(0.20, 0.35),
    "Printer": CategoryDefaults(0.45, 0.30),
    "Refrigerator": CategoryDefaults(1.20, 0.0),
    "Remote": CategoryDefaults(0.20, 0.35),
    "Safe": CategoryDefaults(0.50, 0.20),
    "Scissors": CategoryDefaults(0.20, 0.35),
    "Stapler": CategoryDefaults(0.18, 0.35),
    "Suitcase": CategoryDefaults(0.60, 0.20),
    "Switch": CategoryDefaults(0.12, 0.35),
    "Table": CategoryDefaults(0.90, 0.0),
    "Toilet": CategoryDefaults(0.75, 0.0),
    "TrashCan": CategoryDefaults(0.60, 0.0),
    "USB": CategoryDefaults(0.06, 0.35),
    "WashingMachine": CategoryDefaults(0.85, 0.0),
    "Window": CategoryDefaults(1.00, 0.0),
}
"""PartNet-Mobility category (``meta.json`` ``model_cat``) -> metric defaults."""


@dataclass(frozen=True)
class PartLabel:
    """A ``semantics.txt`` line: the part's kind (``hinge``, ``slider``, ``free``, ``heavy``,
    ``static``) and label (``rotation_door``, ``drawer``, ``button``...)."""

    kind: str
    label: str


def _read_semantics(path: Path) -> dict[str, PartLabel]:
    labels = {}
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        if len(words) != 3:
            raise URDFError(f"{path}: line {number}: expected '<link> <kind> <label>', got {line!r}")
        labels[words[0]] = PartLabel(words[1], words[2])
    return labels


def _read_category(path: Path) -> str:
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise URDFError(f"{path}: not valid JSON: {e}") from e
    category = meta.get("model_cat", "") if isinstance(meta, dict) else ""
    return category if isinstance(category, str) else ""


@dataclass(frozen=True, eq=False)
class ObjectDescription:
    """An articulated object read from disk (see the module docstring for frames and units).

    Attributes:
        urdf_path: the URDF, absolute.
        object_id: the PartNet id (the folder's name) for a ``mobility.urdf``, else the URDF's stem.
        category: ``meta.json``'s ``model_cat``; ``""`` without ``meta.json``.
        root_link: the link no joint moves: the object frame.
        joints: every joint by URDF name, in file order.
        labels: ``semantics.txt`` by link name; empty without ``semantics.txt``.
        geometry: every collision element.
        visuals: every visual element (what a renderer draws).
        mesh_files: every visual and collision mesh as ``(element, filename as written, path)``.
    """

    urdf_path: Path
    object_id: str
    category: str
    root_link: str
    joints: Mapping[str, URDFJoint]
    labels: Mapping[str, PartLabel]
    geometry: tuple[CollisionGeometry, ...] = field(repr=False)
    mesh_files: tuple[tuple[str, str, Path], ...] = field(repr=False)
    visuals: tuple[CollisionGeometry, ...] = field(default=(), repr=False)

    def check_mesh_files(self) -> None:
        """Checks that every mesh file the URDF names still exists.

        Raises:
            URDFError: naming the URDF, the link and element, and the file as written.
        """
        for what, filename, path in self.mesh_files:
            if not path.is_file():
                raise URDFError(
                    f"{self.urdf_path}: {what} mesh file '{filename}' not found (looked in {self.urdf_path.parent})"
                )

    @property
    def movable_joints(self) -> dict[str, URDFJoint]:
        """The revolute, continuous and prismatic joints by name, in file order."""
        return {name: j for name, j in self.joints.items() if j.type in MOVABLE_JOINT_TYPES}

    def joint_label(self, joint: str) -> str:
        """The semantic label of the joint's child link (``"drawer"``), ``""`` if unlabelled.

        Raises:
            KeyError: ``joint`` is not a joint of the object.
        """
        return self.labels.get(self.joints[joint].child, PartLabel("", "")).label

    def rest_qpos(self, scale: float = 1.0) -> dict[str, float]:
        """Each movable joint's start position when none is given: 0, clamped into its limits.

        Args:
            scale: the object's scale (prismatic limits scale with it).

        Returns:
            Joint name -> value (rad, or world metres), in file order.
        """
        rest = {}
        for name, joint in self.movable_joints.items():
            if joint.type == "continuous" or joint.lower is None or joint.upper is None:
                rest[name] = 0.0
            else:
                factor = scale if joint.type == "prismatic" else 1.0
                rest[name] = min(max(0.0, joint.lower * factor), joint.upper * factor)
        return rest

    def link_poses(self, qpos: Mapping[str, float] | None = None, scale: float = 1.0) -> dict[str, np.ndarray]:
        """Forward kinematics: every link's 4x4 pose in the object frame.

        Args:
            qpos: joint name -> value (rad, or world metres); joints not given are at
                :meth:`rest_qpos`.
            scale: the object's scale.

        Returns:
            Link name -> 4x4 matrix, the root first.

        Raises:
            KeyError: ``qpos`` names a joint that is not movable.
        """
        values = self.rest_qpos(scale)
        for name, value in (qpos or {}).items():
            if name not in values:
                raise KeyError(
                    f"{name!r} is not a movable joint of {self.urdf_path.name}; movable joints: {list(values)}"
                )
            values[name] = float(value)
        children: dict[str, list[URDFJoint]] = {}
        for joint in self.joints.values():
            children.setdefault(joint.parent, []).append(joint)
        poses = {self.root_link: np.eye(4)}
        stack = [self.root_link]
        while stack:
            parent = stack.pop()
            for joint in children.get(parent, []):
                motion = joint_motion(joint, values.get(joint.name, 0.0))
                poses[joint.child] = poses[parent] @ urdf_transform(joint.xyz, joint.rpy, scale) @ motion
                stack.append(joint.child)
        return poses

    def bounds(
        self, qpos: Mapping[str, float] | None = None, scale: float = 1.0, links: list[str] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of the collision geometry in the object frame.

        Args:
            qpos: joint values (see :meth:`link_poses`); rest configuration by default.
            scale: the object's scale.
            links: only these links' geometry; every link by default.

        Returns:
            ``(low, high)``, ``[3]`` each, metres at ``scale``.

        Raises:
            URDFError: the selected links have no collision geometry, or a mesh cannot be read.
        """
        shapes = self.shape_points(qpos, scale, links)
        points = [shape for link_shapes in shapes.values() for shape in link_shapes]
        if not points:
            which = "the object" if links is None else f"links {links}"
            raise URDFError(f"{self.urdf_path}: {which} have no collision geometry")
        stacked = np.concatenate(points)
        return stacked.min(axis=0), stacked.max(axis=0)

    def shape_points(
        self, qpos: Mapping[str, float] | None = None, scale: float = 1.0, links: list[str] | None = None
    ) -> dict[str, list[np.ndarray]]:
        """Every collision shape as the points whose convex hull SAPIEN builds, in the object frame.

        Args:
            qpos: joint values (see :meth:`link_poses`); rest configuration by default.
            scale: the object's scale.
            links: only these links' geometry; every link by default.

        Returns:
            Link name -> one ``[K, 3]`` array per collision element (metres at ``scale``); links
            without collision geometry are left out.

        Raises:
            URDFError: a mesh cannot be read.
        """
        poses = self.link_poses(qpos, scale)
        shapes: dict[str, list[np.ndarray]] = {}
        for geometry in self.geometry:
            if links is not None and geometry.link not in links:
                continue
            local = geometry_points(geometry) * scale
            matrix = poses[geometry.link] @ urdf_transform(geometry.xyz, geometry.rpy, scale)
            shapes.setdefault(geometry.link, []).append(local @ matrix[:3, :3].T + matrix[:3, 3])
        return shapes

    @property
    def static_links(self) -> list[str]:
        """The object's body: the root link and every link fixed to it through fixed joints only."""
        static, stack = [self.root_link], [self.root_link]
        while stack:
            parent = stack.pop()
            for joint in self.joints.values():
                if joint.parent == parent and joint.type == "fixed":
                    static.append(joint.child)
                    stack.append(joint.child)
        return static

    def body_bounds(self, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the body's collision geometry (:attr:`static_links`), which no joint moves.

        Sizes and placement use the body, not the whole object at some configuration: q = 0 is
        not "closed" on every object (8867's door is 47 deg open there, 100189's lid 40 deg).
        An object without a body with geometry falls back to the whole object at rest.

        Args:
            scale: the object's scale.

        Returns:
            ``(low, high)``, ``[3]`` each, metres at ``scale``, in the object frame.

        Raises:
            URDFError: the object has no collision geometry, or a mesh cannot be read.
        """
        static = set(self.static_links)
        if any(g.link in static for g in self.geometry):
            return self.bounds(scale=scale, links=sorted(static))
        return self.bounds(scale=scale)

    def unit_size(self) -> np.ndarray:
        """``[3]`` sides of the body's bounding box at scale 1 (URDF units)."""
        low, high = self.body_bounds()
        return high - low

    def default_scale(self) -> float | None:
        """The scale that gives the object's body its category's largest dimension.

        Returns:
            ``CATEGORY_DEFAULTS[category].largest_dimension / max(unit_size())``, or None when the
            category has no entry (a bare URDF, or a category not in the table).
        """
        defaults = CATEGORY_DEFAULTS.get(self.category)
        return None if defaults is None else defaults.largest_dimension / float(self.unit_size().max())

    def default_pedestal_height(self) -> float:
        """The category's pedestal height in metres; 0 (on the ground) without a table entry."""
        defaults = CATEGORY_DEFAULTS.get(self.category)
        return 0.0 if defaults is None else defaults.pedestal_height

    def placement_pose(self, scale: float, pedestal_height: float = 0.0) -> tuple[float, ...]:
        """The root pose that stands the object, front towards -x, in front of the robot.

        At ``scale`` the body's (:meth:`body_bounds`) lowest point is at ``z = pedestal_height``,
        its front face at ``x = FRONT_X`` and its bounding box centred on ``y = 0``; the object
        is not rotated. Parts may stand proud of the body (handles, an open door).

        Args:
            scale: the object's scale.
            pedestal_height: metres above the ground.

        Returns:
            ``(x, y, z, qw, qx, qy, qz)`` in the world.
        """
        low, high = self.body_bounds(scale)
        return (
            float(FRONT_X - low[0]),
            float(-(low[1] + high[1]) / 2),
            float(pedestal_height - low[2]),
            1.0,
            0.0,
            0.0,
            0.0,
        )


_DESCRIPTION_CACHE: dict[tuple, ObjectDescription] = {}


def describe_object(path: str | os.PathLike) -> ObjectDescription:
    """Reads an articulated object: a PartNet-Mobility folder or any URDF file.

    ``semantics.txt`` and ``meta.json`` are read from the URDF's folder when present. Meshes are
    only checked to exist here (on every call); :meth:`ObjectDescription.bounds` reads them
    (once per file version).

    Args:
        path: a folder holding ``mobility.urdf``, or a URDF file.

    Returns:
        The description (cached while the URDF, ``semantics.txt`` and ``meta.json`` keep their content).

    Raises:
        URDFError: the URDF is missing or malformed (see :func:`read_urdf_joints`), is not one
            tree of links, names a mesh file that does not exist, or ``semantics.txt`` /
            ``meta.json`` is malformed.
    """
    path = Path(path).expanduser().resolve()
    urdf_path = path / PARTNET_URDF if path.is_dir() else path
    semantics, meta = urdf_path.parent / "semantics.txt", urdf_path.parent / "meta.json"
    if not urdf_path.is_file():
        raise URDFError(f"{urdf_path}: URDF file not found")
    # Content, not modification times: rewriting a file within one timer tick keeps its mtime.
    key = tuple(
        (p, hashlib.sha256(p.read_bytes()).digest() if p.is_file() else None) for p in (urdf_path, semantics, meta)
    )
    if key not in _DESCRIPTION_CACHE:
        joints = read_urdf_joints(urdf_path)
        root = parse_urdf(urdf_path)
        geometry, visuals, mesh_files = read_link_geometry(urdf_path, root)
        _DESCRIPTION_CACHE[key] = ObjectDescription(
            urdf_path=urdf_path,
            object_id=urdf_path.parent.name if urdf_path.name == PARTNET_URDF else urdf_path.stem,
            category=_read_category(meta) if meta.is_file() else "",
            root_link=root_link(urdf_path, root, joints),
            joints=joints,
            labels=_read_semantics(semantics) if semantics.is_file() else {},
            geometry=geometry,
            mesh_files=mesh_files,
            visuals=visuals,
        )
    description = _DESCRIPTION_CACHE[key]
    description.check_mesh_files()
    return description


def partnet_urdf(object_id: str | int, partnet_dir: str | os.PathLike) -> Path:
    """The ``mobility.urdf`` of a PartNet-Mobility object.

    Args:
        object_id: the object's id, its folder's name (``45213``).
        partnet_dir: the dataset folder holding ``<id>/`` folders.

    Returns:
        ``partnet_dir/<id>/mobility.urdf``, absolute.

    Raises:
        URDFError: ``partnet_dir`` is not a folder, or it has no ``<id>/mobility.urdf``.
    """
    directory = Path(partnet_dir).expanduser().resolve()
    if not directory.is_dir():
        raise URDFError(f"{directory}: PartNet-Mobility folder not found")
    urdf_path = directory / str(object_id) / PARTNET_URDF
    if not urdf_path.is_file():
        present = sorted(p.name for p in directory.iterdir() if (p / PARTNET_URDF).is_file())
        shown = present[:20] + (["..."] if len(present) > 20 else [])
        raise URDFError(
            f"{directory}: no PartNet-Mobility object '{object_id}' (no {object_id}/{PARTNET_URDF}); objects there: "
            f"{shown}"
        )
    return urdf_path
