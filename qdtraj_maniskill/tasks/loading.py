"""Activation tasks: move one joint of an articulated object from ``s_init`` to ``s_target``.

A task names an object (a URDF, or a PartNet-Mobility object by id), one of its revolute or
prismatic joints, the start and target joint positions, the robot, where the object and the
robot stand in the world, and how the object is normalised (scale, masses, damping, where the
other joints are held). Tasks are grouped in YAML *suites* (``partnet_tasks/<suite>.yaml``,
shipped as package data) and referred to as ``"suite:task"`` (e.g.
``"experimental_box:hinge_close"``) or ``"path/to/file.yaml:task"``.

Suite layout::

    suite: experimental_box             # optional; must equal the file name stem if given
    object:                             # the object of every task that names none
      urdf: builtin:experimental_box    # or a path, relative to the YAML file
      scale: 1.0                        # optional, default 1.0
      pose: [0, 0, 0, 1, 0, 0, 0]       # optional, x y z qw qx qy qz in the world
    defaults:                           # optional, for every task
      robot: panda
      robot_pose: [-0.80, 0, 0, 1, 0, 0, 0]
      partnet_dir: /data/partnet-mobility   # optional, relative to the YAML file
    tasks:
      hinge_close: {joint: door_hinge, s_init: 90deg, s_target: 0deg, description: "..."}
      lid_open:                         # a task may bring its own object (YAML anchors share one)
        object: {partnet: 100189}
        joint: joint_0
        s_init: 0%
        s_target: 50%

An object mapping has exactly one of

* ``urdf:`` a URDF path or ``builtin:<name>``; defaults: ``scale`` 1, ``pose`` the identity (the
  URDF is taken as metric and placed), no mass bounds or damping change;
* ``partnet: <id>``: ``<partnet_dir>/<id>/mobility.urdf``. The dataset folder is, first found:
  the ``partnet_dir`` argument of :func:`load_suite` / :func:`load_task` (the CLI's
  ``--partnet-dir``), the suite's ``defaults.partnet_dir`` (an inline task's ``partnet_dir``),
  the environment variable ``QDTRAJ_PARTNET_DIR``. Defaults: ``scale`` from the category table
  (:data:`qdtraj_maniskill.partnet.CATEGORY_DEFAULTS`), ``pose`` on the ground or the category's
  pedestal in front of the robot (:meth:`~qdtraj_maniskill.partnet.ObjectDescription.placement_pose`),
  ``mass_cap`` / ``mass_floor`` / ``passive_damping`` from :mod:`qdtraj_maniskill.partnet`;

and optionally ``name`` (for reports; default the PartNet id or the URDF's stem), ``scale``,
``pose``, ``pedestal_height`` (metres: stand the object's body that high, front towards the
robot; not with ``pose``), ``density`` (kg/m^3 for links without ``<inertial>``; SAPIEN's default
1000), ``mass_cap`` / ``mass_floor`` (kg: every link's mass is clamped into them, its inertia
scaled alike; ``null`` for none), ``passive_damping`` (joint damping, N m s/rad or N s/m),
``hold`` (joint -> value for the joints outside the task; a task's own ``hold`` overrides it
joint by joint), ``collision`` (``hull``: one convex hull per mesh file; ``coacd``: convex
decomposition of every link's meshes; ``coacd_moving_link``: only the task's moving link).

Joint values (``s_init``, ``s_target``, ``hold`` values) are either

* a plain number, in the URDF's own units (rad, or URDF metres): like the URDF limits, it is
  multiplied by ``scale`` for a prismatic joint, so ``0.2`` on a drawer of a model loaded at scale
  0.5 is 0.1 m in the world;
* a number with a unit, a physical quantity in the world, never scaled: ``90deg``, ``1.2rad``
  (revolute joints), ``20cm``, ``200mm``, ``0.2m`` (prismatic joints);
* a fraction of the joint's range, ``0%`` to ``100%``: ``lower + f * (upper - lower)`` (not for
  continuous joints, which have none).

A value may exceed the limits by at most ``LIMIT_TOLERANCE`` (rounding in a URDF, e.g. ``90deg``
against ``upper="1.5707963"``) and is then clamped onto them. Every stored value is in joint
units after scaling: rad for revolute joints, world metres for prismatic ones. A joint that no
``hold`` names is held at its rest position: 0 clamped into its limits.

Everything here reads files only (the URDF with :mod:`xml.etree.ElementTree`, meshes with
trimesh for PartNet sizes): no simulator is needed.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Hashable, Mapping
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from qdtraj_maniskill.partnet import (
    MOVABLE_JOINT_TYPES,
    PARTNET_DIR_ENV,
    PARTNET_MASS_CAP,
    PARTNET_MASS_FLOOR,
    PARTNET_PASSIVE_DAMPING,
    ObjectDescription,
    URDFError,
    URDFJoint,
    describe_object,
    partnet_urdf,
    read_urdf_joints,
)

__all__ = [
    "COLLISION_MODES",
    "DEFAULT_TASK",
    "ActivationTask",
    "TaskError",
    "URDFError",
    "URDFJoint",
    "available_suites",
    "load_suite",
    "load_task",
    "read_urdf_joints",
]

DEFAULT_TASK = "experimental_box:hinge_close"
DEFAULT_ROBOT = "panda"
DEFAULT_OBJECT_POSE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
DEFAULT_ROBOT_POSE = (-0.80, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
LIMIT_TOLERANCE = 1e-6
"""Joint values this far outside the limits (joint units) are clamped onto them; farther is an error."""
QUATERNION_NORM_TOLERANCE = 1e-3
"""Pose quaternions whose norm is off 1 by at most this are normalised; others are rejected."""
BUILTIN_PREFIX = "builtin:"
INLINE_SOURCE = "<inline>"
TASK_JOINT_TYPES = ("revolute", "prismatic")
COLLISION_MODES = ("hull", "coacd", "coacd_moving_link")
"""``hull``: one convex hull per collision mesh file (SAPIEN's default); ``coacd``: CoACD convex
decomposition of every link's meshes; ``coacd_moving_link``: of the task's moving link only."""

_SUITE_KEYS = {"suite": False, "object": False, "defaults": False, "tasks": True}
_OBJECT_KEYS = {
    "urdf": False,
    "partnet": False,
    "name": False,
    "scale": False,
    "pose": False,
    "pedestal_height": False,
    "density": False,
    "mass_cap": False,
    "mass_floor": False,
    "passive_damping": False,
    "hold": False,
    "collision": False,
}
_DEFAULTS_KEYS = {"robot": False, "robot_pose": False, "partnet_dir": False}
_TASK_KEYS = {
    "joint": True,
    "s_init": True,
    "s_target": True,
    "description": False,
    "robot": False,
    "robot_pose": False,
    "object": False,
    "hold": False,
}
_INLINE_OBJECT_KEYS = {"object_pose" if k == "pose" else k: v for k, v in _OBJECT_KEYS.items() if k not in ("name", "hold")}
_INLINE_KEYS = {**{k: v for k, v in _TASK_KEYS.items() if k != "object"}, **_INLINE_OBJECT_KEYS, "name": False, "partnet_dir": False}
"""Required (True) and optional (False) keys of each YAML mapping and of an inline task dict."""

_TASK_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
_VALUE = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(deg|rad|mm|cm|m|%)?\s*")
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


class TaskError(ValueError):
    """A task or suite is invalid; the message names the file, the task and the field at fault."""


class _Where:
    """Where a value comes from, to prefix error messages: file, then task, then field."""

    def __init__(self, file: str, task: str | None = None):
        self.file = file
        self.task = task

    def prefix(self, field: str | None = None) -> str:
        parts = [self.file]
        if self.task is not None:
            parts.append(f"task '{self.task}'")
        if field is not None:
            parts.append(f"field '{field}'")
        return ": ".join(parts) + ": "

    def error(self, field: str | None, message: str) -> TaskError:
        return TaskError(self.prefix(field) + message)

    def urdf_error(self, field: str | None, error: URDFError) -> URDFError:
        return URDFError(self.prefix(field) + str(error))


def _is_number(value: Any) -> bool:
    # YAML turns yes/no/true into bools, which are ints to Python but never a meant number.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_keys(mapping: Any, spec: dict[str, bool], where: _Where, field: str | None) -> Mapping:
    """Checks that ``mapping`` is a mapping with every required key of ``spec`` and no other key."""
    if not isinstance(mapping, Mapping):
        raise where.error(field, f"must be a mapping, got {type(mapping).__name__}")
    for key in mapping:
        if key not in spec:
            name = key if field is None else f"{field}.{key}"
            raise where.error(name, f"unknown key; allowed keys here: {sorted(spec)}")
    for key, required in spec.items():
        if required and key not in mapping:
            name = key if field is None else f"{field}.{key}"
            raise where.error(name, "is required but missing")
    return mapping


def _parse_pose(raw: Any, where: _Where, field: str) -> tuple[float, ...]:
    """A 7-number pose (x, y, z, qw, qx, qy, qz) as floats, with its quaternion normalised."""
    if not isinstance(raw, (list, tuple)):
        raise where.error(field, f"must be a list of 7 numbers [x, y, z, qw, qx, qy, qz], got {type(raw).__name__}")
    if len(raw) != 7:
        raise where.error(field, f"must be 7 numbers [x, y, z, qw, qx, qy, qz], got {len(raw)}")
    if not all(_is_number(v) and math.isfinite(v) for v in raw):
        raise where.error(field, f"must be 7 finite numbers [x, y, z, qw, qx, qy, qz], got {list(raw)}")
    norm = math.sqrt(sum(float(v) ** 2 for v in raw[3:]))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise where.error(field, f"quaternion {list(raw[3:])} (qw, qx, qy, qz) has norm {norm:.6g}, expected 1")
    # Leave an already unit quaternion untouched: dividing again could move its last bits, and
    # to_dict()/from_dict() must round-trip exactly.
    divisor = norm if abs(norm - 1.0) > 1e-12 else 1.0
    return tuple(float(v) for v in raw[:3]) + tuple(float(v) / divisor for v in raw[3:])


def _parse_scale(raw: Any, where: _Where, field: str) -> float:
    if not (_is_number(raw) and math.isfinite(raw) and raw > 0):
        raise where.error(field, f"must be a positive number, got {raw!r}")
    return float(raw)


def _parse_optional_quantity(raw: Any, where: _Where, field: str, *, allow_zero: bool = False) -> float | None:
    """None, or a finite number > 0 (>= 0 with ``allow_zero``), as a float."""
    if raw is None:
        return None
    if not (_is_number(raw) and math.isfinite(raw) and (raw >= 0 if allow_zero else raw > 0)):
        kind = "non-negative" if allow_zero else "positive"
        raise where.error(field, f"must be a {kind} number or null, got {raw!r}")
    return float(raw)


def _parse_string(raw: Any, where: _Where, field: str, *, allow_empty: bool = False) -> str:
    if not isinstance(raw, str) or (not allow_empty and not raw.strip()):
        raise where.error(field, f"must be a {'' if allow_empty else 'non-empty '}string, got {raw!r}")
    return raw


def _parse_task_name(raw: Any, where: _Where) -> str:
    # ':' separates suite and task in references, so names keep to identifier-like characters.
    if not isinstance(raw, str) or not _TASK_NAME.fullmatch(raw):
        raise where.error(None, f"task name {raw!r} must be a string of letters, digits, '_' or '-', not starting with a digit")
    return raw


def _check_mass_bounds(mass_floor: float | None, mass_cap: float | None, where: _Where, field: str) -> None:
    if mass_floor is not None and mass_cap is not None and mass_floor > mass_cap:
        raise where.error(field, f"mass_floor {mass_floor:g} kg exceeds mass_cap {mass_cap:g} kg")


def _movable_names(joints: Mapping[str, URDFJoint]) -> list[str]:
    return [f"{j.name} ({j.type})" for j in joints.values() if j.type in MOVABLE_JOINT_TYPES]


def _task_joint(
    joints: Mapping[str, URDFJoint], raw: Any, urdf_path: Path, scale: float, where: _Where
) -> tuple[URDFJoint, tuple[float, float]]:
    """Looks up the task's joint and returns it with its limits after scaling.

    Returns:
        ``(joint, (lower, upper))``.
    """
    movable = _movable_names(joints)
    if not isinstance(raw, str) or raw not in joints:
        raise where.error("joint", f"{raw!r} is not a joint of {urdf_path.name}; its movable joints: {movable}")
    joint = joints[raw]
    if joint.type == "continuous":
        raise where.error(
            "joint", f"'{raw}' is a continuous joint (no range); a task needs a revolute or prismatic joint with finite limits"
        )
    if joint.type not in TASK_JOINT_TYPES:
        raise where.error("joint", f"'{raw}' is a {joint.type} joint, not movable by a task; movable joints: {movable}")
    if joint.lower is None or joint.upper is None:
        raise where.error("joint", f"'{raw}' ({joint.type}) has no <limit lower upper> in {urdf_path.name}")
    lower, upper = _scaled_limits(joint, scale)
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        raise where.error("joint", f"'{raw}' has no usable range: limits [{lower:.6g}, {upper:.6g}] in {urdf_path.name}")
    return joint, (lower, upper)


def _scaled_limits(joint: URDFJoint, scale: float) -> tuple[float, float]:
    """A limited joint's ``(lower, upper)`` in joint units after scaling."""
    factor = scale if joint.type == "prismatic" else 1.0
    return joint.lower * factor, joint.upper * factor


def _parse_joint_value(
    raw: Any, joint_type: str, limits: tuple[float, float], scale: float, where: _Where, field: str
) -> float:
    """Converts a joint value (plain number, number with unit or percentage) to joint units after scaling.

    ``joint_type`` is ``"revolute"``, ``"prismatic"`` or ``"continuous"`` (limits ``(-inf, inf)``,
    no percentages).
    """
    angular = joint_type in ("revolute", "continuous")
    unit_name = "rad" if angular else "m"
    if joint_type == "continuous":
        forms = "a number, '90deg' or '1.2rad'"
    elif angular:
        forms = "a number, '90deg', '1.2rad' or '50%'"
    else:
        forms = "a number, '20cm', '200mm', '0.2m' or '50%'"
    lower, upper = limits
    if _is_number(raw):
        number, unit = float(raw), None
    elif isinstance(raw, str) and (match := _VALUE.fullmatch(raw)):
        number, unit = float(match.group(1)), match.group(2)
    else:
        raise where.error(field, f"{raw!r} is not a joint value; for a {joint_type} joint use {forms}")
    if unit is None:
        value = number * (scale if joint_type == "prismatic" else 1.0)
    elif unit == "%":
        if joint_type == "continuous":
            raise where.error(field, f"{raw!r} is a fraction of the range, but a continuous joint has none; use {forms}")
        value = lower + number / 100.0 * (upper - lower)
    elif angular and unit in _ANGLE_UNITS:
        value = number * _ANGLE_UNITS[unit]
    elif joint_type == "prismatic" and unit in _LENGTH_UNITS:
        value = number * _LENGTH_UNITS[unit]
    else:
        kind = "an angle" if unit in _ANGLE_UNITS else "a length"
        raise where.error(field, f"{raw!r} is {kind}, but the joint is {joint_type}; use {forms}")
    if not math.isfinite(value):
        raise where.error(field, f"{raw!r} is not finite")
    if not lower - LIMIT_TOLERANCE <= value <= upper + LIMIT_TOLERANCE:
        shown = f"{value:.6g} {unit_name}" if _is_number(raw) else f"{raw!r} = {value:.6g} {unit_name}"
        scaled = f" (scaled by {scale:g})" if joint_type == "prismatic" and scale != 1.0 else ""
        raise where.error(field, f"{shown} is outside the joint's limits [{lower:.6g}, {upper:.6g}]{scaled}")
    return min(max(value, lower), upper)


def _normalise_hold(raw: Any, task_joint: str, where: _Where) -> tuple[tuple[str, float], ...]:
    """``hold`` as a tuple of ``(joint, value)`` pairs, from a mapping or a sequence of pairs."""
    items = raw.items() if isinstance(raw, Mapping) else raw
    try:
        pairs = [(name, value) for name, value in items]
    except (TypeError, ValueError):
        raise where.error("hold", f"must map joint names to values, got {raw!r}") from None
    seen = set()
    for name, value in pairs:
        if not isinstance(name, str) or not name:
            raise where.error("hold", f"joint names must be non-empty strings, got {name!r}")
        if name in seen:
            raise where.error("hold", f"joint '{name}' appears twice")
        seen.add(name)
        if name == task_joint:
            raise where.error("hold", f"'{name}' is the task's own joint, which starts at s_init: it cannot be held")
        if not (_is_number(value) and math.isfinite(value)):
            raise where.error("hold", f"'{name}': {value!r} is not a finite number")
    return tuple((name, float(value)) for name, value in pairs)


@dataclass(frozen=True)
class ActivationTask:
    """One activation task, fully resolved: every value in joint units after scaling.

    Attributes:
        name: the task's name in its suite.
        suite: the suite's name (its YAML file stem), or ``"inline"``.
        source: the YAML file's absolute path, or ``"<inline>"``.
        urdf_path: the object's URDF, absolute.
        joint: the URDF joint to move.
        joint_type: ``"revolute"`` or ``"prismatic"``.
        joint_limits: ``(lower, upper)`` in rad, or world metres (URDF limits times ``scale``).
        moving_link: the joint's child link: the part the robot must hold.
        s_init: the joint position at the start, within ``joint_limits``.
        s_target: the joint position to reach, within ``joint_limits``, not equal to ``s_init``.
        robot: the ManiSkill robot uid.
        object_pose: the object's root pose in the world (x, y, z, qw, qx, qy, qz).
        robot_pose: the robot base's pose in the world (x, y, z, qw, qx, qy, qz).
        scale: the object's scale factor.
        description: free text.
        object_name: the object's name in reports (the PartNet id, or the URDF's stem, unless
            the suite names it).
        category: the PartNet-Mobility category (``meta.json``), ``""`` for other URDFs.
        moving_link_label: the moving link's ``semantics.txt`` label (``"drawer"``), or ``""``.
        hold: ``(joint, value)`` pairs: where each other movable joint is held, in joint units
            after scaling; a dict in :meth:`to_dict`. Joints it omits are held at their rest
            position (:func:`qdtraj_maniskill.envs.object_loading.object_hold_qpos`).
        density: kg/m^3 for the links whose mass comes from their collision hulls; None keeps
            SAPIEN's 1000.
        mass_cap: kg: links heavier than this are scaled down to it (mass and inertia); None: no cap.
        mass_floor: kg: links lighter than this are scaled up to it; None: no floor.
        passive_damping: damping of every object joint's drive at build time (N m s/rad or
            N s/m); None keeps the URDF's ``<dynamics damping>``.
        collision: one of :data:`COLLISION_MODES`.

    Raises:
        TaskError: on construction, when a field is inconsistent (unknown joint type, empty range,
            values outside the limits or equal, a pose that is not 7 numbers with a unit
            quaternion, a non-positive scale, a malformed hold, non-positive mass bounds or a
            floor above the cap, negative damping, an unknown collision mode).
    """

    name: str
    suite: str
    source: str
    urdf_path: str
    joint: str
    joint_type: str
    joint_limits: tuple[float, float]
    moving_link: str
    s_init: float
    s_target: float
    robot: str = DEFAULT_ROBOT
    object_pose: tuple[float, ...] = DEFAULT_OBJECT_POSE
    robot_pose: tuple[float, ...] = DEFAULT_ROBOT_POSE
    scale: float = 1.0
    description: str = ""
    object_name: str = ""
    category: str = ""
    moving_link_label: str = ""
    hold: tuple[tuple[str, float], ...] = ()
    density: float | None = None
    mass_cap: float | None = None
    mass_floor: float | None = None
    passive_damping: float | None = None
    collision: str = "hull"

    def __post_init__(self) -> None:
        # Also runs for from_dict(), so a task received by a worker process is checked too.
        where = _Where(Path(self.source).name if self.source != INLINE_SOURCE else INLINE_SOURCE, self.name)
        for field in ("name", "suite", "source", "urdf_path", "joint", "moving_link", "robot"):
            _parse_string(getattr(self, field), where, field)
        for field in ("description", "object_name", "category", "moving_link_label"):
            _parse_string(getattr(self, field), where, field, allow_empty=True)
        if self.joint_type not in TASK_JOINT_TYPES:
            raise where.error("joint_type", f"{self.joint_type!r} is not one of {list(TASK_JOINT_TYPES)}")
        limits = self.joint_limits
        if not (
            isinstance(limits, (list, tuple))
            and len(limits) == 2
            and all(_is_number(v) and math.isfinite(v) for v in limits)
            and limits[0] < limits[1]
        ):
            raise where.error("joint_limits", f"must be two finite numbers lower < upper, got {limits!r}")
        object.__setattr__(self, "joint_limits", (float(limits[0]), float(limits[1])))
        lower, upper = self.joint_limits
        for field in ("s_init", "s_target"):
            value = getattr(self, field)
            if not (_is_number(value) and lower - LIMIT_TOLERANCE <= value <= upper + LIMIT_TOLERANCE):
                raise where.error(field, f"{value!r} is outside the joint's limits [{lower:.6g}, {upper:.6g}]")
            object.__setattr__(self, field, float(value))
        if abs(self.s_target - self.s_init) <= LIMIT_TOLERANCE:
            raise where.error("s_target", f"equals s_init ({self.s_init:.6g}): the task has no travel")
        object.__setattr__(self, "object_pose", _parse_pose(self.object_pose, where, "object_pose"))
        object.__setattr__(self, "robot_pose", _parse_pose(self.robot_pose, where, "robot_pose"))
        object.__setattr__(self, "scale", _parse_scale(self.scale, where, "scale"))
        object.__setattr__(self, "hold", _normalise_hold(self.hold, self.joint, where))
        for field in ("density", "mass_cap", "mass_floor"):
            object.__setattr__(self, field, _parse_optional_quantity(getattr(self, field), where, field))
        _check_mass_bounds(self.mass_floor, self.mass_cap, where, "mass_floor")
        object.__setattr__(self, "passive_damping", _parse_optional_quantity(self.passive_damping, where, "passive_damping", allow_zero=True))
        if self.collision not in COLLISION_MODES:
            raise where.error("collision", f"{self.collision!r} is not one of {list(COLLISION_MODES)}")

    @property
    def travel(self) -> float:
        """``s_target - s_init``: signed, in joint units (rad or m)."""
        return self.s_target - self.s_init

    @property
    def ref(self) -> str:
        """``"suite:name"``; :func:`load_task` resolves it back for packaged suites."""
        return f"{self.suite}:{self.name}"

    def to_dict(self) -> dict[str, Any]:
        """The task as a JSON-serialisable dict (tuples become lists, ``hold`` a dict); inverse of :meth:`from_dict`."""
        d = {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}
        d["hold"] = dict(self.hold)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ActivationTask:
        """Rebuilds a task from :meth:`to_dict`'s output (the URDF is not read again).

        Args:
            d: a mapping with every field without a default, and optionally the others.

        Returns:
            The task.

        Raises:
            TaskError: ``d`` is not a mapping, has an unknown or lacks a required key, or its values
                are inconsistent (see the class).
        """
        spec = {f.name: f.default is MISSING for f in fields(cls)}
        where = _Where(INLINE_SOURCE, d.get("name") if isinstance(d, Mapping) else None)
        return cls(**_check_keys(d, spec, where, None))


def _builtin_urdfs() -> dict[str, Path]:
    from qdtraj_maniskill.assets.experimental_box import experimental_box_urdf

    return {"experimental_box": experimental_box_urdf()}


def _resolve_urdf(raw: Any, base_dir: Path, where: _Where, field: str) -> Path:
    """Resolves ``builtin:<name>`` or a path (relative to ``base_dir``) to an absolute URDF path."""
    _parse_string(raw, where, field)
    if raw.startswith(BUILTIN_PREFIX):
        builtins = _builtin_urdfs()
        name = raw[len(BUILTIN_PREFIX) :]
        if name not in builtins:
            raise where.error(field, f"unknown built-in object {name!r}; built-in objects: {sorted(builtins)}")
        return builtins[name]
    path = Path(raw).expanduser()
    return (path if path.is_absolute() else base_dir / path).resolve()


@dataclass(frozen=True)
class _PartNetDir:
    """Where a PartNet dataset folder setting came from, to resolve it and to say so in errors."""

    explicit: str | os.PathLike | None = None
    """The ``partnet_dir`` argument (CLI ``--partnet-dir``): relative to the working directory."""
    configured: Any = None
    """The suite's ``defaults.partnet_dir`` or an inline task's ``partnet_dir``, unparsed."""
    configured_base: Path | None = None
    """What a relative ``configured`` is relative to (the YAML file's folder, or the working directory)."""
    configured_field: str = "partnet_dir"

    def resolve(self, where: _Where, field: str) -> Path:
        if self.explicit is not None:
            return Path(self.explicit).expanduser().resolve()
        if self.configured is not None:
            raw = Path(_parse_string(self.configured, where, self.configured_field)).expanduser()
            return (raw if raw.is_absolute() else self.configured_base / raw).resolve()
        if os.environ.get(PARTNET_DIR_ENV):
            return Path(os.environ[PARTNET_DIR_ENV]).expanduser().resolve()
        raise where.error(
            field,
            f"a PartNet-Mobility object needs the dataset folder: pass partnet_dir (CLI --partnet-dir), "
            f"set 'partnet_dir:' (a suite's defaults, or the inline task), or set {PARTNET_DIR_ENV}",
        )


@dataclass(frozen=True)
class _Object:
    """An object mapping, resolved: everything but the per-task hold values."""

    name: str
    urdf_path: Path
    description: ObjectDescription
    scale: float
    pose: tuple[float, ...]
    density: float | None
    mass_cap: float | None
    mass_floor: float | None
    passive_damping: float | None
    collision: str
    hold: Mapping[str, Any]
    hold_field: str


def _parse_partnet_id(raw: Any, where: _Where, field: str) -> str:
    if _is_number(raw) and isinstance(raw, int) and raw >= 0:
        return str(raw)
    if isinstance(raw, str) and raw.strip() and raw not in (".", "..") and "/" not in raw and os.sep not in raw:
        return raw.strip()
    raise where.error(field, f"must be a PartNet-Mobility id (a folder name such as 45213), got {raw!r}")


def _resolve_object(
    spec: Mapping[str, Any], names: Mapping[str, str], base_dir: Path, partnet_dir: _PartNetDir, where: _Where
) -> _Object:
    """Resolves an object mapping (already key-checked).

    Args:
        spec: the object's keys under their canonical names (``urdf``, ``partnet``, ``pose``...).
        names: canonical name -> the field name errors show (``object.pose``, ``object_pose``).
        base_dir: what a relative ``urdf`` is relative to.
        partnet_dir: the dataset folder settings.
        where: the file and task, for errors.
    """
    if "urdf" in spec and "partnet" in spec:
        raise where.error(names["partnet"], f"give either '{names['urdf']}' or '{names['partnet']}', not both")
    if "urdf" not in spec and "partnet" not in spec:
        raise where.error(names["urdf"], f"is required but missing (or give '{names['partnet']}: <id>' for a PartNet-Mobility object)")
    is_partnet = "partnet" in spec
    if is_partnet:
        object_id = _parse_partnet_id(spec["partnet"], where, names["partnet"])
        try:
            urdf_path = partnet_urdf(object_id, partnet_dir.resolve(where, names["partnet"]))
        except URDFError as e:
            raise where.urdf_error(names["partnet"], e) from e
        source_field = names["partnet"]
    else:
        urdf_path = _resolve_urdf(spec["urdf"], base_dir, where, names["urdf"])
        source_field = names["urdf"]
    try:
        description = describe_object(urdf_path)
        if "scale" in spec:
            scale = _parse_scale(spec["scale"], where, names["scale"])
        elif is_partnet:
            default = description.default_scale()
            if default is None:
                raise where.error(
                    names["scale"],
                    f"PartNet-Mobility category {description.category!r} of object {description.object_id} has no default size "
                    "(qdtraj_maniskill.partnet.CATEGORY_DEFAULTS): give the scale",
                )
            scale = default
        else:
            scale = 1.0
        pedestal = _parse_optional_quantity(spec.get("pedestal_height"), where, names["pedestal_height"], allow_zero=True)
        if "pose" in spec:
            if pedestal is not None:
                raise where.error(names["pedestal_height"], f"give either '{names['pose']}' or '{names['pedestal_height']}', not both")
            pose = _parse_pose(spec["pose"], where, names["pose"])
        elif is_partnet or pedestal is not None:
            pose = description.placement_pose(scale, description.default_pedestal_height() if pedestal is None else pedestal)
        else:
            pose = DEFAULT_OBJECT_POSE
    except URDFError as e:
        raise where.urdf_error(source_field, e) from e
    mass_cap = _parse_optional_quantity(spec.get("mass_cap", PARTNET_MASS_CAP if is_partnet else None), where, names["mass_cap"])
    mass_floor = _parse_optional_quantity(spec.get("mass_floor", PARTNET_MASS_FLOOR if is_partnet else None), where, names["mass_floor"])
    _check_mass_bounds(mass_floor, mass_cap, where, names["mass_floor"])
    collision = spec.get("collision", "hull")
    if collision not in COLLISION_MODES:
        raise where.error(names["collision"], f"{collision!r} is not one of {list(COLLISION_MODES)}")
    hold = spec.get("hold", {})
    if not isinstance(hold, Mapping):
        raise where.error(names["hold"], f"must map joint names to values, got {type(hold).__name__}")
    return _Object(
        name=_parse_string(spec.get("name", description.object_id), where, names["name"]),
        urdf_path=urdf_path,
        description=description,
        scale=scale,
        pose=pose,
        density=_parse_optional_quantity(spec.get("density"), where, names["density"]),
        mass_cap=mass_cap,
        mass_floor=mass_floor,
        passive_damping=_parse_optional_quantity(
            spec.get("passive_damping", PARTNET_PASSIVE_DAMPING if is_partnet else None), where, names["passive_damping"], allow_zero=True
        ),
        collision=collision,
        hold=hold,
        hold_field=names["hold"],
    )


def _parse_hold(obj: _Object, task_hold: Mapping[str, Any], task_joint: str, where: _Where) -> tuple[tuple[str, float], ...]:
    """Every movable joint but the task's, with its hold value: the task's ``hold``, else the
    object's, else the rest position."""
    joints = obj.description.joints
    values = obj.description.rest_qpos(obj.scale)
    del values[task_joint]
    movable = _movable_names(joints)
    given = [(obj.hold_field, name, value) for name, value in obj.hold.items() if name != task_joint]
    given += [("hold", name, value) for name, value in task_hold.items()]
    for field, name, value in given:
        if not isinstance(name, str) or name not in joints or joints[name].type not in MOVABLE_JOINT_TYPES:
            raise where.error(f"{field}.{name}", f"is not a movable joint of {obj.urdf_path.name}; its movable joints: {movable}")
        if name == task_joint:
            raise where.error(f"{field}.{name}", "is the task's own joint, which starts at s_init: it cannot be held")
        joint = joints[name]
        if joint.type == "continuous":
            values[name] = _parse_joint_value(value, "continuous", (-math.inf, math.inf), obj.scale, where, f"{field}.{name}")
        elif joint.lower is None or joint.upper is None:
            raise where.error(f"{field}.{name}", f"'{name}' ({joint.type}) has no <limit lower upper> in {obj.urdf_path.name}")
        else:
            values[name] = _parse_joint_value(value, joint.type, _scaled_limits(joint, obj.scale), obj.scale, where, f"{field}.{name}")
    return tuple(values.items())


def _build_task(
    spec: Mapping[str, Any], *, name: str, suite: str, source: str, obj: _Object, defaults: Mapping[str, Any], where: _Where
) -> ActivationTask:
    """Resolves one task's fields (already key-checked) against its object."""
    joints = obj.description.joints
    joint, limits = _task_joint(joints, spec["joint"], obj.urdf_path, obj.scale, where)
    s_init = _parse_joint_value(spec["s_init"], joint.type, limits, obj.scale, where, "s_init")
    s_target = _parse_joint_value(spec["s_target"], joint.type, limits, obj.scale, where, "s_target")
    if abs(s_target - s_init) <= LIMIT_TOLERANCE:
        raise where.error("s_target", f"{spec['s_target']!r} equals s_init {spec['s_init']!r}: the task has no travel")
    task_hold = spec.get("hold", {})
    if not isinstance(task_hold, Mapping):
        raise where.error("hold", f"must map joint names to values, got {type(task_hold).__name__}")
    robot = _parse_string(spec.get("robot", defaults.get("robot", DEFAULT_ROBOT)), where, "robot")
    robot_pose = _parse_pose(spec.get("robot_pose", defaults.get("robot_pose", DEFAULT_ROBOT_POSE)), where, "robot_pose")
    description = _parse_string(spec.get("description", ""), where, "description", allow_empty=True)
    return ActivationTask(
        name=name,
        suite=suite,
        source=source,
        urdf_path=str(obj.urdf_path),
        joint=joint.name,
        joint_type=joint.type,
        joint_limits=limits,
        moving_link=joint.child,
        s_init=s_init,
        s_target=s_target,
        robot=robot,
        object_pose=obj.pose,
        robot_pose=robot_pose,
        scale=obj.scale,
        description=description,
        object_name=obj.name,
        category=obj.description.category,
        moving_link_label=obj.description.joint_label(joint.name),
        hold=_parse_hold(obj, task_hold, joint.name, where),
        density=obj.density,
        mass_cap=obj.mass_cap,
        mass_floor=obj.mass_floor,
        passive_damping=obj.passive_damping,
        collision=obj.collision,
    )


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that rejects duplicate keys (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, Hashable):
                if key in seen:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep)


def _packaged_suite_dir() -> Path:
    try:
        from importlib.resources import files

        return Path(str(files("qdtraj_maniskill.partnet_tasks")))
    except ModuleNotFoundError:
        # A source checkout that is not installed: partnet_tasks/ sits at the repository root.
        return Path(__file__).resolve().parents[2] / "partnet_tasks"


def available_suites() -> list[str]:
    """The names of the packaged task suites.

    Returns:
        The stems of ``partnet_tasks/*.yaml``, sorted.
    """
    return sorted(p.stem for p in _packaged_suite_dir().glob("*.yaml"))


def _suite_path(path_or_name: str | os.PathLike) -> Path:
    text = os.fspath(path_or_name)
    if isinstance(path_or_name, os.PathLike) or text.endswith((".yaml", ".yml")) or "/" in text or os.sep in text:
        path = Path(text).expanduser().resolve()
        if not path.is_file():
            raise TaskError(f"{text}: task suite file not found")
        return path
    path = _packaged_suite_dir() / f"{text}.yaml"
    if not path.is_file():
        raise TaskError(f"unknown task suite '{text}'; packaged suites: {available_suites()} (or pass a path to a .yaml file)")
    return path


def _object_names(prefix: str) -> dict[str, str]:
    return {key: f"{prefix}.{key}" for key in _OBJECT_KEYS}


class TaskSuite:
    """A suite file, checked at the top level, whose tasks are built one by one on demand.

    ``load_suite`` builds every task and stops at the first that fails; ``TaskSuite`` lets a
    caller (``qdtraj suite``) report a broken task and go on with the others.
    ``names()`` lists the tasks in file order; ``task(name)`` builds one (raising ``TaskError``
    or ``URDFError`` like ``load_suite``).
    """

    def __init__(self, path_or_name: str | os.PathLike, partnet_dir: str | os.PathLike | None):
        path = _suite_path(path_or_name)
        self.path = path
        self.where = _Where(path.name)
        try:
            with open(path, encoding="utf-8") as f:
                document = yaml.load(f, Loader=_UniqueKeyLoader)
        except yaml.YAMLError as e:
            raise TaskError(f"{path.name}: invalid YAML: {e}") from e
        if document is None:
            raise TaskError(f"{path.name}: the file is empty")
        _check_keys(document, _SUITE_KEYS, self.where, None)
        if "suite" in document and document["suite"] != path.stem:
            raise self.where.error(
                "suite", f"{document['suite']!r} differs from the file name stem {path.stem!r} (references 'suite:task' name the file)"
            )
        self.object_spec = None
        if "object" in document:
            self.object_spec = _check_keys(document["object"], _OBJECT_KEYS, self.where, "object")
        self.defaults = _check_keys(document.get("defaults", {}), _DEFAULTS_KEYS, self.where, "defaults")
        if "robot" in self.defaults:
            _parse_string(self.defaults["robot"], self.where, "defaults.robot")
        if "robot_pose" in self.defaults:
            _parse_pose(self.defaults["robot_pose"], self.where, "defaults.robot_pose")
        self.partnet_dir = _PartNetDir(
            explicit=partnet_dir,
            configured=self.defaults.get("partnet_dir"),
            configured_base=path.parent,
            configured_field="defaults.partnet_dir",
        )
        self.task_specs = document["tasks"]
        if not isinstance(self.task_specs, Mapping) or not self.task_specs:
            raise self.where.error("tasks", "must be a non-empty mapping of task name to task")
        self._shared_object: _Object | None = None
        if self.object_spec is not None:
            # The suite's object is resolved once, and up front so that its errors name no task.
            self._shared_object = _resolve_object(self.object_spec, _object_names("object"), path.parent, self.partnet_dir, self.where)

    def names(self) -> list[str]:
        return [_parse_task_name(name, self.where) for name in self.task_specs]

    def task(self, name: str) -> ActivationTask:
        where = _Where(self.path.name, name)
        spec = _check_keys(self.task_specs[name], _TASK_KEYS, where, None)
        if "object" in spec:
            obj_spec = _check_keys(spec["object"], _OBJECT_KEYS, where, "object")
            obj = _resolve_object(obj_spec, _object_names("object"), self.path.parent, self.partnet_dir, where)
        elif self._shared_object is not None:
            obj = self._shared_object
        else:
            raise where.error("object", "is required: the suite has no top-level 'object:' for its tasks")
        return _build_task(spec, name=name, suite=self.path.stem, source=str(self.path), obj=obj, defaults=self.defaults, where=where)


def load_suite(path_or_name: str | os.PathLike, *, partnet_dir: str | os.PathLike | None = None) -> dict[str, ActivationTask]:
    """Loads and validates every task of a YAML suite.

    Args:
        path_or_name: a path to a ``.yaml`` file, or the name of a packaged suite
            (``"experimental_box"`` is ``partnet_tasks/experimental_box.yaml``).
        partnet_dir: the PartNet-Mobility dataset folder for ``partnet:`` objects; overrides the
            suite's ``defaults.partnet_dir`` and ``QDTRAJ_PARTNET_DIR``.

    Returns:
        The tasks by name, in file order.

    Raises:
        TaskError: the suite is unknown or not valid YAML, or a key is unknown or missing, or a
            value is invalid, or a PartNet object has no dataset folder to come from (the message
            names the file, the task and the field).
        URDFError: an object's URDF, PartNet folder or mesh is missing or malformed.
    """
    suite = TaskSuite(path_or_name, partnet_dir)
    return {name: suite.task(name) for name in suite.names()}


def _inline_task(spec: Mapping[str, Any], partnet_dir: str | os.PathLike | None) -> ActivationTask:
    name = spec.get("name", "inline")
    where = _Where(INLINE_SOURCE, name if isinstance(name, str) else None)
    _check_keys(spec, _INLINE_KEYS, where, None)
    name = _parse_task_name(name, where)
    canonical = {"pose" if key == "object_pose" else key: key for key in _INLINE_OBJECT_KEYS}
    obj_spec = {canon: spec[key] for canon, key in canonical.items() if key in spec}
    names = {**canonical, "name": "name", "hold": "hold"}
    settings = _PartNetDir(explicit=partnet_dir, configured=spec.get("partnet_dir"), configured_base=Path.cwd())
    obj = _resolve_object(obj_spec, names, Path.cwd(), settings, where)
    task_spec = {key: spec[key] for key in _TASK_KEYS if key in spec}
    return _build_task(task_spec, name=name, suite="inline", source=INLINE_SOURCE, obj=obj, defaults={}, where=where)


def load_task(ref: ActivationTask | Mapping[str, Any] | str, *, partnet_dir: str | os.PathLike | None = None) -> ActivationTask:
    """Resolves a task reference.

    Args:
        ref: one of

            * an :class:`ActivationTask`, returned as is;
            * a dict from :meth:`ActivationTask.to_dict` (recognised by its ``urdf_path`` key),
              rebuilt without reading the URDF again;
            * an inline task dict: the keys of one YAML task (``joint``, ``s_init``, ``s_target``,
              optional ``description``, ``robot``, ``robot_pose``, ``hold``) plus the object's:
              ``urdf`` (a path, relative to the working directory, or ``builtin:<name>``) or
              ``partnet`` (an id, with optional ``partnet_dir``), and optional ``name`` (the
              task's), ``scale``, ``object_pose``, ``pedestal_height``, ``density``, ``mass_cap``,
              ``mass_floor``, ``passive_damping``, ``collision``; validated like a YAML task;
            * a string ``"suite:task"`` (packaged suite) or ``"path/to/file.yaml:task"``: only
              that task of the suite is built.
        partnet_dir: the PartNet-Mobility dataset folder for a ``partnet`` object; overrides
            the suite's or the inline dict's ``partnet_dir`` and ``QDTRAJ_PARTNET_DIR``.

    Returns:
        The task.

    Raises:
        TaskError: the reference is malformed, the suite or task is unknown (the message lists
            those that exist), or the task is invalid.
        URDFError: the object's URDF, PartNet folder or mesh is missing or malformed.
    """
    if isinstance(ref, ActivationTask):
        return ref
    if isinstance(ref, Mapping):
        return ActivationTask.from_dict(ref) if "urdf_path" in ref else _inline_task(ref, partnet_dir)
    if not isinstance(ref, str):
        raise TaskError(f"a task reference must be an ActivationTask, a dict or a 'suite:task' string, got {type(ref).__name__}")
    suite_ref, sep, name = ref.rpartition(":")
    if not sep or not suite_ref or not name:
        raise TaskError(f"task reference {ref!r} must be 'suite:task' or 'path/to/file.yaml:task' (default {DEFAULT_TASK!r})")
    suite = TaskSuite(suite_ref, partnet_dir)
    names = suite.names()
    if name not in names:
        raise TaskError(f"{suite.path.name}: unknown task '{name}'; tasks in this suite: {names}")
    return suite.task(name)
