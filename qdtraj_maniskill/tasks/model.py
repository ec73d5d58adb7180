"""The activation task data model: :class:`ActivationTask`, fully resolved and checked."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

from qdtraj_maniskill.core.errors import excerpt
from qdtraj_maniskill.core.interactions import SEARCH_INTERACTIONS
from qdtraj_maniskill.robots import ROBOTS, RobotUnavailableError, robot_description
from qdtraj_maniskill.tasks.fields import (
    Where,
    check_keys,
    check_mass_bounds,
    is_number,
    parse_optional_quantity,
    parse_pose,
    parse_scale,
    parse_string,
)
from qdtraj_maniskill.tasks.joint_values import LIMIT_TOLERANCE, TASK_JOINT_TYPES

DEFAULT_TASK = "experimental_box:hinge_close"
DEFAULT_ROBOT = ROBOTS["panda"].name
DEFAULT_OBJECT_POSE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
DEFAULT_ROBOT_POSE = (-0.80, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
BUILTIN_PREFIX = "builtin:"
INLINE_SOURCE = "<inline>"
COLLISION_MODES = ("hull", "coacd", "coacd_moving_link", "coacd_overlap")
"""``hull``: one convex hull per collision mesh file (SAPIEN's default); ``coacd``: CoACD convex
decomposition of every link's meshes; ``coacd_moving_link``: of the task's moving link and the
links it carries (a handle link) only; ``coacd_overlap``: of the other links' pieces whose hulls
swallow part of the moving link at s_init."""
AUTO_COLLISION = "auto"
"""The task files' default ``collision``: ``coacd_overlap`` where another link's hull swallows
part of the moving link, else ``hull`` (``tasks/collision_overlap.py``); a loaded
:class:`ActivationTask` holds the resolved mode, one of :data:`COLLISION_MODES`."""
TASK_INTERACTIONS = SEARCH_INTERACTIONS
"""The interactions a task may name: every search interaction."""
AUTO_INTERACTION = "auto"
"""The task files' default ``interaction``: ``press`` where the moving part is too shallow to pinch
(``tasks/part_relief.py``), else the run's; a loaded :class:`ActivationTask` holds ``press``, a
name the task gives, or None."""
COOK_FAILURE_MODES = ("error", "fallback_hull")
"""A collision mesh PhysX cannot cook: ``error`` (the default) names it; ``fallback_hull`` uses
the convex hull of the link's visual meshes instead, with a warning (``envs/collision_cooking.py``)."""


def _normalise_hold(raw: Any, task_joint: str, where: Where) -> tuple[tuple[str, float], ...]:
    """``hold`` as a tuple of ``(joint, value)`` pairs, from a mapping or a sequence of pairs."""
    items = raw.items() if isinstance(raw, Mapping) else raw
    try:
        pairs = [(name, value) for name, value in items]
    except (TypeError, ValueError):
        raise where.error("hold", f"must map joint names to values, got {excerpt(raw)}") from None
    seen = set()
    for name, value in pairs:
        if not isinstance(name, str) or not name:
            raise where.error("hold", f"joint names must be non-empty strings, got {excerpt(name)}")
        if name in seen:
            raise where.error("hold", f"joint '{name}' appears twice")
        seen.add(name)
        if name == task_joint:
            raise where.error("hold", f"'{name}' is the task's own joint, which starts at s_init: it cannot be held")
        if not (is_number(value) and math.isfinite(value)):
            raise where.error("hold", f"'{name}': {excerpt(value)} is not a finite number")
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
        cook_failure: one of :data:`COOK_FAILURE_MODES`.
        interaction: the interaction the task is evaluated with in place of QDTraj's adaptive
            one (:meth:`evaluated_with`), one of :data:`TASK_INTERACTIONS`; None: the run's.
        remedies: ``(field, line)`` pairs: the settings the loader chose itself because the task
            left them to it (``robot_pose`` placed from the geometry, ``collision`` decomposed
            where a hull swallows the part, ``interaction: press`` for a part too shallow to
            pinch), each with the one line that says why; a dict in :meth:`to_dict`. Runs print
            them and record them in ``summary.json`` and the fingerprint.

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
    cook_failure: str = "error"
    interaction: str | None = None
    remedies: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        # Also runs for from_dict(), so a task received by a worker process is checked too.
        where = Where(Path(self.source).name if self.source != INLINE_SOURCE else INLINE_SOURCE, self.name)
        for field in ("name", "suite", "source", "urdf_path", "joint", "moving_link", "robot"):
            parse_string(getattr(self, field), where, field)
        for field in ("description", "object_name", "category", "moving_link_label"):
            parse_string(getattr(self, field), where, field, allow_empty=True)
        if self.robot not in ROBOTS:
            try:
                robot_description(self.robot, check_assets=False)
            except RobotUnavailableError as error:
                raise where.error("robot", str(error)) from None
        if self.joint_type not in TASK_JOINT_TYPES:
            raise where.error("joint_type", f"{excerpt(self.joint_type)} is not one of {list(TASK_JOINT_TYPES)}")
        limits = self.joint_limits
        if not (
            isinstance(limits, (list, tuple))
            and len(limits) == 2
            and all(is_number(v) and math.isfinite(v) for v in limits)
            and limits[0] < limits[1]
        ):
            raise where.error("joint_limits", f"must be two finite numbers lower < upper, got {excerpt(limits)}")
        object.__setattr__(self, "joint_limits", (float(limits[0]), float(limits[1])))
        lower, upper = self.joint_limits
        for field in ("s_init", "s_target"):
            value = getattr(self, field)
            if not (is_number(value) and lower - LIMIT_TOLERANCE <= value <= upper + LIMIT_TOLERANCE):
                raise where.error(field, f"{excerpt(value)} is outside the joint's limits [{lower:.6g}, {upper:.6g}]")
            object.__setattr__(self, field, float(value))
        if abs(self.s_target - self.s_init) <= LIMIT_TOLERANCE:
            raise where.error("s_target", f"equals s_init ({self.s_init:.6g}): the task has no travel")
        object.__setattr__(self, "object_pose", parse_pose(self.object_pose, where, "object_pose"))
        object.__setattr__(self, "robot_pose", parse_pose(self.robot_pose, where, "robot_pose"))
        object.__setattr__(self, "scale", parse_scale(self.scale, where, "scale"))
        object.__setattr__(self, "hold", _normalise_hold(self.hold, self.joint, where))
        for field in ("density", "mass_cap", "mass_floor"):
            object.__setattr__(self, field, parse_optional_quantity(getattr(self, field), where, field))
        check_mass_bounds(self.mass_floor, self.mass_cap, where, "mass_floor")
        object.__setattr__(
            self,
            "passive_damping",
            parse_optional_quantity(self.passive_damping, where, "passive_damping", allow_zero=True),
        )
        if self.collision not in COLLISION_MODES:
            raise where.error("collision", f"{excerpt(self.collision)} is not one of {list(COLLISION_MODES)}")
        if self.cook_failure not in COOK_FAILURE_MODES:
            raise where.error("cook_failure", f"{excerpt(self.cook_failure)} is not one of {list(COOK_FAILURE_MODES)}")
        if self.interaction is not None and self.interaction not in TASK_INTERACTIONS:
            raise where.error("interaction", f"{excerpt(self.interaction)} is not one of {list(TASK_INTERACTIONS)}")
        remedies = self.remedies.items() if isinstance(self.remedies, Mapping) else self.remedies
        try:
            pairs = tuple((str(name), str(line)) for name, line in remedies)
        except (TypeError, ValueError):
            raise where.error("remedies", f"must map setting names to lines, got {excerpt(self.remedies)}") from None
        object.__setattr__(self, "remedies", pairs)

    @property
    def travel(self) -> float:
        """``s_target - s_init``: signed, in joint units (rad or m)."""
        return self.s_target - self.s_init

    def evaluated_with(self, interaction: str) -> str:
        """The interaction a run that asks for ``interaction`` evaluates this task with: the task's
        own in place of QDTraj's ``adaptive`` (the default of every run); a run that asks for a
        baseline (a comparison study) keeps it."""
        return self.interaction if self.interaction is not None and interaction == "adaptive" else interaction

    @property
    def ref(self) -> str:
        """``"suite:name"``; :func:`load_task` resolves it back for packaged suites."""
        return f"{self.suite}:{self.name}"

    def to_dict(self) -> dict[str, Any]:
        """The task as a JSON-serialisable dict (tuples become lists, ``hold`` a dict); inverse of :meth:`from_dict`."""
        d = {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v for f in fields(self)}
        d["hold"] = dict(self.hold)
        d["remedies"] = dict(self.remedies)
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
        where = Where(INLINE_SOURCE, d.get("name") if isinstance(d, Mapping) else None)
        return cls(**check_keys(d, spec, where, None))
