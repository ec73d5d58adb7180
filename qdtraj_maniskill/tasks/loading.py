"""Activation tasks: move one joint of an articulated object from ``s_init`` to ``s_target``.

A task names an object (a URDF, or a PartNet-Mobility object by id), one of its revolute or
prismatic joints, the start and target joint positions, the robot, where the object and the
robot stand in the world, and how the object is normalised (scale, masses, damping, where the
other joints are held). Tasks are grouped in YAML *suites* (``partnet_tasks/<suite>.yaml``,
shipped as package data, or any file) and referred to as ``"suite:task"`` (e.g.
``"experimental_box:hinge_close"``) or ``"path/to/file.yaml:task"``. A suite's name is its file's
stem; its optional ``suite:`` field is a label.

Every key of a suite file, its default and meaning is in the field table of
:mod:`qdtraj_maniskill.tasks.schema`, which the key checks here are derived from (the
documentation site's task YAML reference is generated from it too). Joint values (``s_init``,
``s_target``, ``hold``) are a plain number in the URDF's units (a prismatic one scaled with the
object), a number with a unit (``90deg``, ``20cm``: a world quantity, never scaled), or a
fraction of the joint's range (``"15%"``). A value may exceed the limits by at most
``LIMIT_TOLERANCE`` (rounding in a URDF) and is then clamped onto them. Every stored value is in
joint units after scaling: rad for revolute joints, world metres for prismatic ones. A joint
that no ``hold`` names is held at its rest position: 0 clamped into its limits.

A task's ``robot_pose`` is seven numbers, or ``auto`` (also what a task without one gets): the
base placed for the part's whole motion (:mod:`qdtraj_maniskill.tasks.robot_placement`; with
``robot_base_height`` metres of pedestal when given). The loader's own choices, this placement and
``collision: auto``'s decomposition and ``interaction: auto``'s press for a part too shallow to
pinch, are the task's ``remedies``; ``remedies=False`` (``--remedies off``) keeps the fixed base,
hulls and the run's interaction for the settings a task leaves out. A
category's default size that rescales an object by more than :data:`RESCALE_NOTE_FACTOR` is said
in one line.

Everything here reads files only (the URDF with :mod:`xml.etree.ElementTree`, meshes with
trimesh for PartNet sizes): no simulator is needed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from qdtraj_maniskill.core.errors import excerpt
from qdtraj_maniskill.core.safe_load import BoundedSafeLoader, CorruptFileError, load_yaml_file
from qdtraj_maniskill.partnet import (
    MOVABLE_JOINT_TYPES,
    PARTNET_DIR_ENV,
    PARTNET_MASS_CAP,
    PARTNET_MASS_FLOOR,
    PARTNET_PASSIVE_DAMPING,
    ObjectDescription,
    URDFError,
    describe_object,
    partnet_urdf,
)
from qdtraj_maniskill.tasks import schema
from qdtraj_maniskill.tasks.fields import (
    TaskError,
    Where,
    check_keys,
    check_mass_bounds,
    is_number,
    parse_optional_quantity,
    parse_pose,
    parse_scale,
    parse_string,
    parse_task_name,
)
from qdtraj_maniskill.tasks.joint_values import (
    LIMIT_TOLERANCE,
    movable_joint_names,
    parse_joint_value,
    scaled_limits,
    task_joint_and_limits,
)
from qdtraj_maniskill.tasks.model import (
    AUTO_COLLISION,
    AUTO_INTERACTION,
    BUILTIN_PREFIX,
    COLLISION_MODES,
    COOK_FAILURE_MODES,
    DEFAULT_OBJECT_POSE,
    DEFAULT_ROBOT,
    DEFAULT_ROBOT_POSE,
    DEFAULT_TASK,
    INLINE_SOURCE,
    TASK_INTERACTIONS,
    ActivationTask,
)
from qdtraj_maniskill.tasks.schema import AUTO_ROBOT_POSE

__all__ = ["TaskSuite", "available_suites", "load_suite", "load_task"]

_SUITE_KEYS = schema.keys(schema.SUITE_FIELDS)
_OBJECT_KEYS = schema.keys(schema.OBJECT_FIELDS)
_DEFAULTS_KEYS = schema.keys(schema.DEFAULTS_FIELDS)
_TASK_KEYS = schema.keys(schema.TASK_FIELDS)
_INLINE_KEYS = schema.keys(schema.INLINE_FIELDS)
_INLINE_OBJECT_KEYS = {
    "object_pose" if k == "pose" else k: v for k, v in _OBJECT_KEYS.items() if k not in ("name", "hold")
}
"""Required (True) and optional (False) keys of each YAML mapping and of an inline task dict."""


def _builtin_urdfs() -> dict[str, Path]:
    from qdtraj_maniskill.assets.experimental_box import experimental_box_urdf

    return {"experimental_box": experimental_box_urdf()}


def _resolve_urdf(raw: Any, base_dir: Path, where: Where, field: str) -> Path:
    """Resolves ``builtin:<name>`` or a path (relative to ``base_dir``) to an absolute URDF path."""
    parse_string(raw, where, field)
    if raw.startswith(BUILTIN_PREFIX):
        builtins = _builtin_urdfs()
        name = raw[len(BUILTIN_PREFIX) :]
        if name not in builtins:
            raise where.error(field, f"unknown built-in object {excerpt(name)}; built-in objects: {sorted(builtins)}")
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

    def resolve(self, where: Where, field: str) -> Path:
        if self.explicit is not None:
            return Path(self.explicit).expanduser().resolve()
        if self.configured is not None:
            raw = Path(parse_string(self.configured, where, self.configured_field)).expanduser()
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
    cook_failure: str
    hold: Mapping[str, Any]
    hold_field: str
    collision_given: bool = False
    """The mapping gives ``collision`` (else the loader chooses it: a remedy)."""
    placed: bool = False
    """The pose comes from :meth:`ObjectDescription.placement_pose` (not given): a task may lift it
    so that its parts clear the ground (:func:`qdtraj_maniskill.tasks.robot_placement.ground_lift`)."""


def _parse_partnet_id(raw: Any, where: Where, field: str) -> str:
    if is_number(raw) and isinstance(raw, int) and raw >= 0:
        return str(raw)
    if isinstance(raw, str) and raw.strip() and raw not in (".", "..") and "/" not in raw and os.sep not in raw:
        return raw.strip()
    raise where.error(field, f"must be a PartNet-Mobility id (a folder name such as 45213), got {excerpt(raw)}")


RESCALE_NOTE_FACTOR = 1.5
"""A category's default size that changes the file's largest dimension by more than this factor
(either way) is said in one line (:func:`_note_rescale`)."""
_RESCALES_NOTED: set[tuple[str, float]] = set()
logger = logging.getLogger("qdtraj_maniskill")


def _note_rescale(description: ObjectDescription, scale: float, where: Where, field: str) -> None:
    """One line, once per object and scale in a process, when the category's default size
    rescales the object by more than :data:`RESCALE_NOTE_FACTOR`: its largest dimension in the file
    (taken as metres) and after, and the field that keeps another size."""
    if (
        1 / RESCALE_NOTE_FACTOR <= scale <= RESCALE_NOTE_FACTOR
        or (str(description.urdf_path), scale) in _RESCALES_NOTED
    ):
        return
    _RESCALES_NOTED.add((str(description.urdf_path), scale))
    largest = float(description.unit_size().max())
    category = f" ({description.category})" if description.category else ""
    logger.warning(
        "qdtraj_maniskill: %s: object %s%s is rescaled from %.2f m to %.2f m largest dimension, its "
        "category's default size; "
        "set '%s:' to keep another size (scale: 1 keeps the file's)",
        where.file, description.object_id, category, largest, largest * scale, field,
    )  # fmt: skip


def _resolve_object(
    spec: Mapping[str, Any], names: Mapping[str, str], base_dir: Path, partnet_dir: _PartNetDir, where: Where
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
        raise where.error(
            names["urdf"], f"is required but missing (or give '{names['partnet']}: <id>' for a PartNet-Mobility object)"
        )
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
            scale = parse_scale(spec["scale"], where, names["scale"])
        elif is_partnet:
            default = description.default_scale()
            if default is None:
                raise where.error(
                    names["scale"],
                    f"PartNet-Mobility category {description.category!r} of object {description.object_id} has no "
                    "default size "
                    "(qdtraj_maniskill.partnet.CATEGORY_DEFAULTS): give the scale",
                )
            scale = default
            _note_rescale(description, scale, where, names["scale"])
        else:
            scale = 1.0
        pedestal = parse_optional_quantity(
            spec.get("pedestal_height"), where, names["pedestal_height"], allow_zero=True
        )
        if "pose" in spec:
            if pedestal is not None:
                raise where.error(
                    names["pedestal_height"], f"give either '{names['pose']}' or '{names['pedestal_height']}', not both"
                )
            pose = parse_pose(spec["pose"], where, names["pose"])
        elif is_partnet or pedestal is not None:
            pose = description.placement_pose(
                scale, description.default_pedestal_height() if pedestal is None else pedestal
            )
        else:
            pose = DEFAULT_OBJECT_POSE
    except URDFError as e:
        raise where.urdf_error(source_field, e) from e
    mass_cap = parse_optional_quantity(
        spec.get("mass_cap", PARTNET_MASS_CAP if is_partnet else None), where, names["mass_cap"]
    )
    mass_floor = parse_optional_quantity(
        spec.get("mass_floor", PARTNET_MASS_FLOOR if is_partnet else None), where, names["mass_floor"]
    )
    check_mass_bounds(mass_floor, mass_cap, where, names["mass_floor"])
    collision = spec.get("collision", AUTO_COLLISION)
    if collision not in (AUTO_COLLISION, *COLLISION_MODES):
        choices = [AUTO_COLLISION, *COLLISION_MODES]
        raise where.error(names["collision"], f"{excerpt(collision)} is not one of {choices}")
    cook_failure = spec.get("cook_failure", "error")
    if cook_failure not in COOK_FAILURE_MODES:
        raise where.error(names["cook_failure"], f"{excerpt(cook_failure)} is not one of {list(COOK_FAILURE_MODES)}")
    hold = spec.get("hold", {})
    if not isinstance(hold, Mapping):
        raise where.error(names["hold"], f"must map joint names to values, got {type(hold).__name__}")
    return _Object(
        name=parse_string(spec.get("name", description.object_id), where, names["name"]),
        urdf_path=urdf_path,
        description=description,
        scale=scale,
        pose=pose,
        density=parse_optional_quantity(spec.get("density"), where, names["density"]),
        mass_cap=mass_cap,
        mass_floor=mass_floor,
        passive_damping=parse_optional_quantity(
            spec.get("passive_damping", PARTNET_PASSIVE_DAMPING if is_partnet else None),
            where,
            names["passive_damping"],
            allow_zero=True,
        ),
        collision=collision,
        cook_failure=cook_failure,
        hold=hold,
        hold_field=names["hold"],
        collision_given="collision" in spec,
        placed="pose" not in spec and (is_partnet or pedestal is not None),
    )


def _parse_hold(
    obj: _Object, task_hold: Mapping[str, Any], task_joint: str, where: Where
) -> tuple[tuple[str, float], ...]:
    """Every movable joint but the task's, with its hold value: the task's ``hold``, else the
    object's, else the rest position."""
    joints = obj.description.joints
    values = obj.description.rest_qpos(obj.scale)
    del values[task_joint]
    movable = movable_joint_names(joints)
    given = [(obj.hold_field, name, value) for name, value in obj.hold.items() if name != task_joint]
    given += [("hold", name, value) for name, value in task_hold.items()]
    for field, name, value in given:
        if not isinstance(name, str) or name not in joints or joints[name].type not in MOVABLE_JOINT_TYPES:
            raise where.error(
                f"{field}.{name}", f"is not a movable joint of {obj.urdf_path.name}; its movable joints: {movable}"
            )
        if name == task_joint:
            raise where.error(f"{field}.{name}", "is the task's own joint, which starts at s_init: it cannot be held")
        joint = joints[name]
        if joint.type == "continuous":
            values[name] = parse_joint_value(
                value, "continuous", (-math.inf, math.inf), obj.scale, where, f"{field}.{name}"
            )
        elif joint.lower is None or joint.upper is None:
            raise where.error(
                f"{field}.{name}", f"'{name}' ({joint.type}) has no <limit lower upper> in {obj.urdf_path.name}"
            )
        else:
            values[name] = parse_joint_value(
                value, joint.type, scaled_limits(joint, obj.scale), obj.scale, where, f"{field}.{name}"
            )
    return tuple(values.items())


def _build_task(
    spec: Mapping[str, Any],
    *,
    name: str,
    suite: str,
    source: str,
    obj: _Object,
    defaults: Mapping[str, Any],
    where: Where,
    remedies: bool = True,
    robot: str | None = None,
) -> ActivationTask:
    """Resolves one task's fields (already key-checked) against its object; ``remedies``: the
    loader chooses the settings the task leaves to it (module docstring), else they take their
    plain defaults (the fixed base, hulls); ``robot``: the robot ``robot_pose: auto`` places the
    base for, in place of the task's own ``robot:`` (the task's robot then; a given base keeps the
    task's own)."""
    joints = obj.description.joints
    joint, limits = task_joint_and_limits(joints, spec["joint"], obj.urdf_path, obj.scale, where)
    s_init = parse_joint_value(spec["s_init"], joint.type, limits, obj.scale, where, "s_init")
    s_target = parse_joint_value(spec["s_target"], joint.type, limits, obj.scale, where, "s_target")
    if abs(s_target - s_init) <= LIMIT_TOLERANCE:
        same = f"{excerpt(spec['s_target'])} equals s_init {excerpt(spec['s_init'])}"
        raise where.error("s_target", f"{same}: the task has no travel")
    task_hold = spec.get("hold", {})
    if not isinstance(task_hold, Mapping):
        raise where.error("hold", f"must map joint names to values, got {type(task_hold).__name__}")
    own_robot = parse_string(spec.get("robot", defaults.get("robot", DEFAULT_ROBOT)), where, "robot")
    placing = own_robot if robot is None else robot
    hold = _parse_hold(obj, task_hold, joint.name, where)
    if obj.placed:
        from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, ground_lift

        try:
            lift = ground_lift(
                ObjectMotion(obj.description, obj.scale, obj.pose, joint.name, s_init, s_target, dict(hold))
            )
        except URDFError as e:
            raise where.urdf_error("object", e) from e
        if lift > 0:
            obj = dataclasses.replace(obj, pose=(*obj.pose[:2], obj.pose[2] + lift, *obj.pose[3:]))
    robot_pose, placement_line = _resolve_robot_pose(
        spec, defaults, obj, joint.name, s_init, s_target, hold, where, remedies, robot=placing
    )
    # A base placed for the robot makes it the task's; a given base keeps the task's own robot
    # (and the fingerprints of runs made on it with another --robot).
    robot = placing if placement_line else own_robot
    description = parse_string(spec.get("description", ""), where, "description", allow_empty=True)
    task = ActivationTask(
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
        hold=hold,
        density=obj.density,
        mass_cap=obj.mass_cap,
        mass_floor=obj.mass_floor,
        passive_damping=obj.passive_damping,
        collision="hull" if obj.collision == AUTO_COLLISION else obj.collision,
        cook_failure=obj.cook_failure,
        remedies=(("robot_pose", placement_line),) if placement_line else (),
    )
    if obj.collision == AUTO_COLLISION and (obj.collision_given or remedies):
        from qdtraj_maniskill.tasks.collision_overlap import collision_remedy, resolve_auto_collision

        try:
            task = resolve_auto_collision(task)
            if task.collision != "hull":
                task = dataclasses.replace(task, remedies=(*task.remedies, ("collision", collision_remedy(task))))
        except URDFError as e:
            raise where.urdf_error("object", e) from e
    return _resolve_interaction(task, spec, where, remedies)


def _resolve_interaction(task: ActivationTask, spec: Mapping[str, Any], where: Where, remedies: bool) -> ActivationTask:
    """``task`` with its ``interaction``: the one the task gives, else (``auto``: given, or left out
    with ``remedies``) ``press`` where the moving part is too shallow to pinch
    (:func:`qdtraj_maniskill.tasks.part_relief.press_remedy`), a remedy; else None, the run's."""
    raw = spec.get("interaction", AUTO_INTERACTION)
    if raw != AUTO_INTERACTION:
        if raw not in TASK_INTERACTIONS:
            raise where.error("interaction", f"{excerpt(raw)} is not one of {[AUTO_INTERACTION, *TASK_INTERACTIONS]}")
        if raw == "press" and task.joint_type != "prismatic":
            raise where.error("interaction", f"press pushes a sliding part; joint '{task.joint}' is {task.joint_type}")
        return dataclasses.replace(task, interaction=raw)
    if not (remedies or "interaction" in spec):
        return task
    from qdtraj_maniskill.tasks.part_relief import press_remedy

    line = press_remedy(task)
    if not line:
        return task
    return dataclasses.replace(task, interaction="press", remedies=(*task.remedies, ("interaction", line)))


def _resolve_robot_pose(
    spec: Mapping[str, Any],
    defaults: Mapping[str, Any],
    obj: _Object,
    joint: str,
    s_init: float,
    s_target: float,
    hold: tuple[tuple[str, float], ...],
    where: Where,
    remedies: bool = True,
    robot: str = DEFAULT_ROBOT,
) -> tuple[tuple[float, ...], str]:
    """The task's ``robot_pose`` (its own, else the defaults', else ``auto``; the fixed
    :data:`DEFAULT_ROBOT_POSE` without ``remedies``) and, when placed from the geometry
    (:func:`qdtraj_maniskill.tasks.robot_placement.place_robot`, on a pedestal of ``robot_base_height``
    metres when given), the line that says how; ``""`` for a given pose."""
    from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, PlacementError, lowest_of, place_robot, reach_of

    given = "robot_pose" in spec or "robot_pose" in defaults
    raw = spec.get("robot_pose", defaults.get("robot_pose", AUTO_ROBOT_POSE if remedies else DEFAULT_ROBOT_POSE))
    field = (
        "robot_pose" if "robot_pose" in spec else "defaults.robot_pose" if "robot_pose" in defaults else "robot_pose"
    )
    height_field = "robot_base_height" if "robot_base_height" in spec else "defaults.robot_base_height"
    height = parse_optional_quantity(
        spec.get("robot_base_height", defaults.get("robot_base_height")), where, height_field, allow_zero=True
    )
    if isinstance(raw, (list, tuple)) and AUTO_ROBOT_POSE in raw:
        raise where.error(
            field,
            f"give either '{AUTO_ROBOT_POSE}' or seven numbers [x, y, z, qw, qx, qy, qz], not both: got {list(raw)}",
        )
    if raw != AUTO_ROBOT_POSE:
        if height is not None:
            reason = (
                "a given robot_pose already sets the base height"
                if given
                else "--remedies off places the base at the fixed pose"
            )
            raise where.error(height_field, f"needs robot_pose: {AUTO_ROBOT_POSE} ({reason})")
        pose = parse_pose(raw, where, field)
        lowest = lowest_of(robot)
        if pose[2] < lowest - 1e-9:
            reach = f"its lift lowers the arm by {-lowest:g} m at most" if lowest else "it has no lift to lower"
            raise where.error(field, f"z = {pose[2]:g} m puts {robot}'s base below the ground ({reach})")
        return pose, ""

    try:
        placement = place_robot(
            ObjectMotion(obj.description, obj.scale, obj.pose, joint, s_init, s_target, dict(hold)),
            base_height=height,
            reach=reach_of(robot),
            lowest=lowest_of(robot),
        )
    except PlacementError as e:
        raise where.urdf_error(field, e) from e
    except URDFError as e:
        if given or height is not None:
            raise where.urdf_error(field, e) from e
        # Left to the loader, a part it cannot read the geometry of keeps the fixed base.
        return DEFAULT_ROBOT_POSE, ""
    return placement.pose, placement.how


class _UniqueKeyLoader(BoundedSafeLoader):
    """The package's safe YAML loader (bounded aliases) that also rejects duplicate keys
    (PyYAML keeps the last one silently)."""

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
    from importlib.resources import files

    return Path(str(files("qdtraj_maniskill.partnet_tasks")))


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
        raise TaskError(
            f"unknown task suite '{text}'; packaged suites: {available_suites()} (or pass a path to a .yaml file)"
        )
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

    def __init__(
        self, path_or_name: str | os.PathLike, partnet_dir: str | os.PathLike | None, *, remedies: bool = True
    ):
        path = _suite_path(path_or_name)
        self.path = path
        self.remedies = remedies
        self.where = Where(path.name)
        try:
            document = load_yaml_file(path, what="task suite", loader=_UniqueKeyLoader)
        except CorruptFileError as error:
            raise TaskError(str(error)) from None
        check_keys(document, _SUITE_KEYS, self.where, None)
        if "suite" in document:
            # A label only: the suite is named after its file, which is what the user points at.
            parse_string(document["suite"], self.where, "suite")
        self.object_spec = None
        if "object" in document:
            self.object_spec = check_keys(document["object"], _OBJECT_KEYS, self.where, "object")
        self.defaults = check_keys(document.get("defaults", {}), _DEFAULTS_KEYS, self.where, "defaults")
        if "robot" in self.defaults:
            parse_string(self.defaults["robot"], self.where, "defaults.robot")
        if "robot_pose" in self.defaults and self.defaults["robot_pose"] != AUTO_ROBOT_POSE:
            parse_pose(self.defaults["robot_pose"], self.where, "defaults.robot_pose")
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
            self._shared_object = _resolve_object(
                self.object_spec, _object_names("object"), path.parent, self.partnet_dir, self.where
            )

    def names(self) -> list[str]:
        return [parse_task_name(name, self.where) for name in self.task_specs]

    def task(self, name: str, robot: str | None = None) -> ActivationTask:
        """The task ``name``, for ``robot`` when given (else its own ``robot:``)."""
        where = Where(self.path.name, name)
        spec = check_keys(self.task_specs[name], _TASK_KEYS, where, None)
        if "object" in spec:
            obj_spec = check_keys(spec["object"], _OBJECT_KEYS, where, "object")
            obj = _resolve_object(obj_spec, _object_names("object"), self.path.parent, self.partnet_dir, where)
        elif self._shared_object is not None:
            obj = self._shared_object
        else:
            raise where.error("object", "is required: the suite has no top-level 'object:' for its tasks")
        return _build_task(
            spec,
            name=name,
            suite=self.path.stem,
            source=str(self.path),
            obj=obj,
            defaults=self.defaults,
            where=where,
            remedies=self.remedies,
            robot=robot,
        )


def load_suite(
    path_or_name: str | os.PathLike,
    *,
    partnet_dir: str | os.PathLike | None = None,
    remedies: bool = True,
    robot: str | None = None,
) -> dict[str, ActivationTask]:
    """Loads and validates every task of a YAML suite.

    Args:
        path_or_name: a path to a ``.yaml`` file, or the name of a packaged suite
            (``"experimental_box"`` is ``partnet_tasks/experimental_box.yaml``).
        partnet_dir: the PartNet-Mobility dataset folder for ``partnet:`` objects; overrides the
            suite's ``defaults.partnet_dir`` and ``QDTRAJ_PARTNET_DIR``.
        remedies: the loader chooses what a task leaves to it (the placement, the collision
            decomposition); ``False``: the fixed base and hulls (``--remedies off``).
        robot: the runs' robot (``--robot``): ``robot_pose: auto`` places this robot's base,
            with its reach (as :func:`load_task`'s).

    Returns:
        The tasks by name, in file order.

    Raises:
        TaskError: the suite is unknown or not valid YAML, or a key is unknown or missing, or a
            value is invalid, or a PartNet object has no dataset folder to come from (the message
            names the file, the task and the field).
        URDFError: an object's URDF, PartNet folder or mesh is missing or malformed.
    """
    suite = TaskSuite(path_or_name, partnet_dir, remedies=remedies)
    return {name: suite.task(name, robot) for name in suite.names()}


def _inline_task(
    spec: Mapping[str, Any], partnet_dir: str | os.PathLike | None, remedies: bool = True, robot: str | None = None
) -> ActivationTask:
    name = spec.get("name", "inline")
    where = Where(INLINE_SOURCE, name if isinstance(name, str) else None)
    check_keys(spec, _INLINE_KEYS, where, None)
    name = parse_task_name(name, where)
    canonical = {"pose" if key == "object_pose" else key: key for key in _INLINE_OBJECT_KEYS}
    obj_spec = {canon: spec[key] for canon, key in canonical.items() if key in spec}
    names = {**canonical, "name": "name", "hold": "hold"}
    settings = _PartNetDir(explicit=partnet_dir, configured=spec.get("partnet_dir"), configured_base=Path.cwd())
    obj = _resolve_object(obj_spec, names, Path.cwd(), settings, where)
    task_spec = {key: spec[key] for key in _TASK_KEYS if key in spec}
    return _build_task(
        task_spec,
        name=name,
        suite="inline",
        source=INLINE_SOURCE,
        obj=obj,
        defaults={},
        where=where,
        remedies=remedies,
        robot=robot,
    )


def load_task(
    ref: ActivationTask | Mapping[str, Any] | str,
    *,
    partnet_dir: str | os.PathLike | None = None,
    remedies: bool = True,
    robot: str | None = None,
) -> ActivationTask:
    """Resolves a task reference.

    Args:
        ref: one of

            * an :class:`ActivationTask`, returned as is;
            * a dict from :meth:`ActivationTask.to_dict` (recognised by its ``urdf_path`` key),
              rebuilt without reading the URDF again;
            * an inline task dict: one YAML task's keys and its object's (``object_pose`` for the
              object's ``pose``; paths relative to the working directory), the keys of
              ``schema.INLINE_FIELDS``; validated like a YAML task;
            * a string ``"suite:task"`` (packaged suite) or ``"path/to/file.yaml:task"``: only
              that task of the suite is built.
        partnet_dir: the PartNet-Mobility dataset folder for a ``partnet`` object; overrides
            the suite's or the inline dict's ``partnet_dir`` and ``QDTRAJ_PARTNET_DIR``.
        remedies: as :func:`load_suite`'s (a built task or a task dict keeps its own).
        robot: the run's robot (``--robot``): a base the loader places (``robot_pose: auto``) is
            placed for this robot's reach, and the task's ``robot`` is this one; a task with a
            given base keeps it and its own ``robot``. A built task or a task dict whose base
            was placed for another robot is built again from its suite file for this one.

    Returns:
        The task.

    Raises:
        TaskError: the reference is malformed, the suite or task is unknown (the message lists
            those that exist), or the task is invalid.
        URDFError: the object's URDF, PartNet folder or mesh is missing or malformed.
    """
    if isinstance(ref, ActivationTask):
        return _placed_for(ref, robot, partnet_dir)
    if isinstance(ref, Mapping):
        if "urdf_path" in ref:
            return _placed_for(ActivationTask.from_dict(ref), robot, partnet_dir)
        return _inline_task(ref, partnet_dir, remedies, robot)
    if not isinstance(ref, str):
        raise TaskError(
            f"a task reference must be an ActivationTask, a dict or a 'suite:task' string, got {type(ref).__name__}"
        )
    suite_ref, sep, name = ref.rpartition(":")
    if not sep or not suite_ref or not name:
        raise TaskError(
            f"task reference {ref!r} must be 'suite:task' or 'path/to/file.yaml:task' (default {DEFAULT_TASK!r})"
        )
    suite = TaskSuite(suite_ref, partnet_dir, remedies=remedies)
    names = suite.names()
    if name not in names:
        raise TaskError(f"{suite.path.name}: unknown task '{name}'; tasks in this suite: {names}")
    return suite.task(name, robot)


def _placed_for(task: ActivationTask, robot: str | None, partnet_dir: str | os.PathLike | None) -> ActivationTask:
    """``task`` for ``robot``: itself unless its base was placed from the geometry (``robot_pose:
    auto``) for another robot; then built again from its suite file, where the placement reads
    ``robot``'s reach. An inline task's base stays (its spec is not kept)."""
    if robot is None or robot == task.robot or "robot_pose" not in dict(task.remedies):
        return task
    if task.source == INLINE_SOURCE or not Path(task.source).is_file():
        return task
    return TaskSuite(task.source, partnet_dir, remedies=True).task(task.name, robot)
