"""Activation tasks: move one joint of an articulated object from ``s_init`` to ``s_target``.

A task names a URDF, one of its revolute or prismatic joints, the start and target joint positions,
the robot and where the object and the robot stand in the world. Tasks are grouped in YAML
*suites* (``partnet_tasks/<suite>.yaml``, shipped as package data) and referred to as
``"suite:task"`` (e.g. ``"experimental_box:hinge_close"``) or ``"path/to/file.yaml:task"``.

Suite layout::

    suite: experimental_box             # optional; must equal the file name stem if given
    object:
      urdf: builtin:experimental_box    # or a path, relative to the YAML file
      scale: 1.0                        # optional, default 1.0
      pose: [0, 0, 0, 1, 0, 0, 0]       # optional, x y z qw qx qy qz in the world
    defaults:                           # optional, for every task
      robot: panda
      robot_pose: [-0.80, 0, 0, 1, 0, 0, 0]
    tasks:
      hinge_close: {joint: door_hinge, s_init: 90deg, s_target: 0deg, description: "..."}

Joint values (``s_init``, ``s_target``) are either

* a plain number, in the URDF's own units (rad, or URDF metres): like the URDF limits, it is
  multiplied by ``scale`` for a prismatic joint, so ``0.2`` on a drawer of a model loaded at scale
  0.5 is 0.1 m in the world;
* a number with a unit, a physical quantity in the world, never scaled: ``90deg``, ``1.2rad``
  (revolute joints), ``20cm``, ``200mm``, ``0.2m`` (prismatic joints);
* a fraction of the joint's range, ``0%`` to ``100%``: ``lower + f * (upper - lower)``.

A value may exceed the limits by at most ``LIMIT_TOLERANCE`` (rounding in a URDF, e.g. ``90deg``
against ``upper="1.5707963"``) and is then clamped onto them. Every stored value is in joint
units after scaling: rad for revolute joints, world metres for prismatic ones.

Everything here reads the URDF with :mod:`xml.etree.ElementTree`: no simulator is needed.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Hashable, Mapping
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import yaml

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

_URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic")

_SUITE_KEYS = {"suite": False, "object": True, "defaults": False, "tasks": True}
_OBJECT_KEYS = {"urdf": True, "scale": False, "pose": False}
_DEFAULTS_KEYS = {"robot": False, "robot_pose": False}
_TASK_KEYS = {"joint": True, "s_init": True, "s_target": True, "description": False, "robot": False, "robot_pose": False}
_INLINE_KEYS = {**_TASK_KEYS, "urdf": True, "name": False, "scale": False, "object_pose": False}
"""Required (True) and optional (False) keys of each YAML mapping and of an inline task dict."""

_TASK_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
_VALUE = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(deg|rad|mm|cm|m|%)?\s*")
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


class TaskError(ValueError):
    """A task or suite is invalid; the message names the file, the task and the field at fault."""


class URDFError(ValueError):
    """A URDF is missing or malformed (not XML, no joints, a joint naming an undefined link...)."""


@dataclass(frozen=True)
class URDFJoint:
    """One ``<joint>`` of a URDF, as written in the file (limits not scaled).

    ``lower`` / ``upper`` are None when the joint has no ``<limit>`` element; a missing attribute
    of a present ``<limit>`` is 0, the URDF default.
    """

    name: str
    type: str
    parent: str
    child: str
    lower: float | None
    upper: float | None


def read_urdf_joints(path: str | os.PathLike) -> dict[str, URDFJoint]:
    """Reads the joints of a URDF file.

    Args:
        path: the URDF file.

    Returns:
        The joints by name, in file order.

    Raises:
        URDFError: the file is missing, is not XML, its root is not ``<robot>``, it has no joint, or
            a link or joint lacks a name, a joint has an unknown type, lacks its parent or child or
            names a link the file does not define, or has a non-numeric limit.
    """
    path = Path(path)
    if not path.is_file():
        raise URDFError(f"{path}: URDF file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise URDFError(f"{path}: not valid XML: {e}") from e
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>, a URDF's is <robot>")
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
            raise URDFError(f"{path}: joint '{name}' has type {joint_type!r}, expected one of {list(_URDF_JOINT_TYPES)}")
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
        joints[name] = URDFJoint(name, joint_type, ends["parent"], ends["child"], lower, upper)
    if not joints:
        raise URDFError(f"{path}: the URDF has no <joint>, so nothing can be activated")
    return joints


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


def _parse_string(raw: Any, where: _Where, field: str, *, allow_empty: bool = False) -> str:
    if not isinstance(raw, str) or (not allow_empty and not raw.strip()):
        raise where.error(field, f"must be a {'' if allow_empty else 'non-empty '}string, got {raw!r}")
    return raw


def _parse_task_name(raw: Any, where: _Where) -> str:
    # ':' separates suite and task in references, so names keep to identifier-like characters.
    if not isinstance(raw, str) or not _TASK_NAME.fullmatch(raw):
        raise where.error(None, f"task name {raw!r} must be a string of letters, digits, '_' or '-', not starting with a digit")
    return raw


def _task_joint(
    joints: Mapping[str, URDFJoint], raw: Any, urdf_path: Path, scale: float, where: _Where
) -> tuple[URDFJoint, tuple[float, float]]:
    """Looks up the task's joint and returns it with its limits after scaling.

    Returns:
        ``(joint, (lower, upper))``.
    """
    movable = [f"{j.name} ({j.type})" for j in joints.values() if j.type in _MOVABLE_JOINT_TYPES]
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
    factor = scale if joint.type == "prismatic" else 1.0
    lower, upper = joint.lower * factor, joint.upper * factor
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        raise where.error("joint", f"'{raw}' has no usable range: limits [{lower:.6g}, {upper:.6g}] in {urdf_path.name}")
    return joint, (lower, upper)


def _parse_joint_value(
    raw: Any, joint_type: str, limits: tuple[float, float], scale: float, where: _Where, field: str
) -> float:
    """Converts a joint value (plain number, number with unit or percentage) to joint units after scaling."""
    unit_name = "rad" if joint_type == "revolute" else "m"
    forms = "a number, '90deg', '1.2rad' or '50%'" if joint_type == "revolute" else "a number, '20cm', '200mm', '0.2m' or '50%'"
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
        value = lower + number / 100.0 * (upper - lower)
    elif joint_type == "revolute" and unit in _ANGLE_UNITS:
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

    Raises:
        TaskError: on construction, when a field is inconsistent (unknown joint type, empty range,
            values outside the limits or equal, a pose that is not 7 numbers with a unit
            quaternion, a non-positive scale).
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

    def __post_init__(self) -> None:
        # Also runs for from_dict(), so a task received by a worker process is checked too.
        where = _Where(Path(self.source).name if self.source != INLINE_SOURCE else INLINE_SOURCE, self.name)
        for field in ("name", "suite", "source", "urdf_path", "joint", "moving_link", "robot"):
            _parse_string(getattr(self, field), where, field)
        _parse_string(self.description, where, "description", allow_empty=True)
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

    @property
    def travel(self) -> float:
        """``s_target - s_init``: signed, in joint units (rad or m)."""
        return self.s_target - self.s_init

    @property
    def ref(self) -> str:
        """``"suite:name"``; :func:`load_task` resolves it back for packaged suites."""
        return f"{self.suite}:{self.name}"

    def to_dict(self) -> dict[str, Any]:
        """The task as a JSON-serialisable dict (tuples become lists); inverse of :meth:`from_dict`."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}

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


def _read_joints_for(urdf_path: Path, where: _Where, field: str) -> dict[str, URDFJoint]:
    try:
        return read_urdf_joints(urdf_path)
    except URDFError as e:
        raise URDFError(where.prefix(field) + str(e)) from e


def _build_task(
    spec: Mapping[str, Any],
    *,
    name: str,
    suite: str,
    source: str,
    urdf_path: Path,
    joints: Mapping[str, URDFJoint],
    scale: float,
    object_pose: tuple[float, ...],
    defaults: Mapping[str, Any],
    where: _Where,
) -> ActivationTask:
    """Resolves one task's fields (already key-checked) against its URDF joints."""
    joint, limits = _task_joint(joints, spec["joint"], urdf_path, scale, where)
    s_init = _parse_joint_value(spec["s_init"], joint.type, limits, scale, where, "s_init")
    s_target = _parse_joint_value(spec["s_target"], joint.type, limits, scale, where, "s_target")
    if abs(s_target - s_init) <= LIMIT_TOLERANCE:
        raise where.error("s_target", f"{spec['s_target']!r} equals s_init {spec['s_init']!r}: the task has no travel")
    robot = _parse_string(spec.get("robot", defaults.get("robot", DEFAULT_ROBOT)), where, "robot")
    robot_pose = _parse_pose(spec.get("robot_pose", defaults.get("robot_pose", DEFAULT_ROBOT_POSE)), where, "robot_pose")
    description = _parse_string(spec.get("description", ""), where, "description", allow_empty=True)
    return ActivationTask(
        name=name,
        suite=suite,
        source=source,
        urdf_path=str(urdf_path),
        joint=joint.name,
        joint_type=joint.type,
        joint_limits=limits,
        moving_link=joint.child,
        s_init=s_init,
        s_target=s_target,
        robot=robot,
        object_pose=object_pose,
        robot_pose=robot_pose,
        scale=scale,
        description=description,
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
        return Path(__file__).resolve().parent.parent / "partnet_tasks"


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


def load_suite(path_or_name: str | os.PathLike) -> dict[str, ActivationTask]:
    """Loads and validates every task of a YAML suite.

    Args:
        path_or_name: a path to a ``.yaml`` file, or the name of a packaged suite
            (``"experimental_box"`` is ``partnet_tasks/experimental_box.yaml``).

    Returns:
        The tasks by name, in file order.

    Raises:
        TaskError: the suite is unknown or not valid YAML, or a key is unknown or missing, or a
            value is invalid (the message names the file, the task and the field).
        URDFError: the object's URDF is missing or malformed.
    """
    path = _suite_path(path_or_name)
    where = _Where(path.name)
    try:
        with open(path, encoding="utf-8") as f:
            document = yaml.load(f, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise TaskError(f"{path.name}: invalid YAML: {e}") from e
    if document is None:
        raise TaskError(f"{path.name}: the file is empty")
    _check_keys(document, _SUITE_KEYS, where, None)
    if "suite" in document and document["suite"] != path.stem:
        raise where.error(
            "suite", f"{document['suite']!r} differs from the file name stem {path.stem!r} (references 'suite:task' name the file)"
        )
    obj = _check_keys(document["object"], _OBJECT_KEYS, where, "object")
    defaults = _check_keys(document.get("defaults", {}), _DEFAULTS_KEYS, where, "defaults")
    if "robot" in defaults:
        _parse_string(defaults["robot"], where, "defaults.robot")
    if "robot_pose" in defaults:
        _parse_pose(defaults["robot_pose"], where, "defaults.robot_pose")
    urdf_path = _resolve_urdf(obj["urdf"], path.parent, where, "object.urdf")
    joints = _read_joints_for(urdf_path, where, "object.urdf")
    scale = _parse_scale(obj.get("scale", 1.0), where, "object.scale")
    object_pose = _parse_pose(obj.get("pose", DEFAULT_OBJECT_POSE), where, "object.pose")
    task_specs = document["tasks"]
    if not isinstance(task_specs, Mapping) or not task_specs:
        raise where.error("tasks", "must be a non-empty mapping of task name to task")
    tasks = {}
    for raw_name, spec in task_specs.items():
        name = _parse_task_name(raw_name, where)
        task_where = _Where(path.name, name)
        tasks[name] = _build_task(
            _check_keys(spec, _TASK_KEYS, task_where, None),
            name=name,
            suite=path.stem,
            source=str(path),
            urdf_path=urdf_path,
            joints=joints,
            scale=scale,
            object_pose=object_pose,
            defaults=defaults,
            where=task_where,
        )
    return tasks


def _inline_task(spec: Mapping[str, Any]) -> ActivationTask:
    name = spec.get("name", "inline")
    where = _Where(INLINE_SOURCE, name if isinstance(name, str) else None)
    _check_keys(spec, _INLINE_KEYS, where, None)
    name = _parse_task_name(name, where)
    urdf_path = _resolve_urdf(spec["urdf"], Path.cwd(), where, "urdf")
    return _build_task(
        spec,
        name=name,
        suite="inline",
        source=INLINE_SOURCE,
        urdf_path=urdf_path,
        joints=_read_joints_for(urdf_path, where, "urdf"),
        scale=_parse_scale(spec.get("scale", 1.0), where, "scale"),
        object_pose=_parse_pose(spec.get("object_pose", DEFAULT_OBJECT_POSE), where, "object_pose"),
        defaults={},
        where=where,
    )


def load_task(ref: ActivationTask | Mapping[str, Any] | str) -> ActivationTask:
    """Resolves a task reference.

    Args:
        ref: one of

            * an :class:`ActivationTask`, returned as is;
            * a dict from :meth:`ActivationTask.to_dict` (recognised by its ``urdf_path`` key),
              rebuilt without reading the URDF again;
            * an inline task dict: the keys of one YAML task (``joint``, ``s_init``, ``s_target``,
              optional ``description``, ``robot``, ``robot_pose``) plus ``urdf`` (a path, relative
              to the working directory, or ``builtin:<name>``) and optional ``name``, ``scale``,
              ``object_pose``, validated like a YAML task;
            * a string ``"suite:task"`` (packaged suite) or ``"path/to/file.yaml:task"``.

    Returns:
        The task.

    Raises:
        TaskError: the reference is malformed, the suite or task is unknown (the message lists
            those that exist), or the task is invalid.
        URDFError: the object's URDF is missing or malformed.
    """
    if isinstance(ref, ActivationTask):
        return ref
    if isinstance(ref, Mapping):
        return ActivationTask.from_dict(ref) if "urdf_path" in ref else _inline_task(ref)
    if not isinstance(ref, str):
        raise TaskError(f"a task reference must be an ActivationTask, a dict or a 'suite:task' string, got {type(ref).__name__}")
    suite, sep, name = ref.rpartition(":")
    if not sep or not suite or not name:
        raise TaskError(f"task reference {ref!r} must be 'suite:task' or 'path/to/file.yaml:task' (default {DEFAULT_TASK!r})")
    tasks = load_suite(suite)
    if name not in tasks:
        raise TaskError(f"{_suite_path(suite).name}: unknown task '{name}'; tasks in this suite: {list(tasks)}")
    return tasks[name]
