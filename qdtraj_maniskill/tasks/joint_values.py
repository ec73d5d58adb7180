"""Joint values and their units: plain numbers in URDF units, ``90deg``/``20cm``-style quantities,
and fractions of the range (``50%``), converted to joint units after scaling (see
:mod:`qdtraj_maniskill.tasks.loading` for the rules)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from qdtraj_maniskill.core.errors import excerpt
from qdtraj_maniskill.partnet import MOVABLE_JOINT_TYPES, URDFJoint
from qdtraj_maniskill.tasks.fields import Where, is_number

LIMIT_TOLERANCE = 1e-6
"""Joint values this far outside the limits (joint units) are clamped onto them; farther is an error."""
TASK_JOINT_TYPES = ("revolute", "prismatic")
_VALUE = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(deg|rad|mm|cm|m|%)?\s*")
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def movable_joint_names(joints: Mapping[str, URDFJoint]) -> list[str]:
    return [f"{j.name} ({j.type})" for j in joints.values() if j.type in MOVABLE_JOINT_TYPES]


def task_joint_and_limits(
    joints: Mapping[str, URDFJoint], raw: Any, urdf_path: Path, scale: float, where: Where
) -> tuple[URDFJoint, tuple[float, float]]:
    """Looks up the task's joint and returns it with its limits after scaling.

    Returns:
        ``(joint, (lower, upper))``.
    """
    movable = movable_joint_names(joints)
    if not isinstance(raw, str) or raw not in joints:
        raise where.error("joint", f"{excerpt(raw)} is not a joint of {urdf_path.name}; its movable joints: {movable}")
    joint = joints[raw]
    if joint.type == "continuous":
        raise where.error(
            "joint",
            f"'{raw}' is a continuous joint (no range); a task needs a revolute or prismatic joint with finite limits "
            "(knobs and dials are not supported yet)",
        )
    if joint.type not in TASK_JOINT_TYPES:
        raise where.error("joint", f"'{raw}' is a {joint.type} joint, not movable by a task; movable joints: {movable}")
    if joint.lower is None or joint.upper is None:
        raise where.error("joint", f"'{raw}' ({joint.type}) has no <limit lower upper> in {urdf_path.name}")
    lower, upper = scaled_limits(joint, scale)
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        raise where.error(
            "joint", f"'{raw}' has no usable range: limits [{lower:.6g}, {upper:.6g}] in {urdf_path.name}"
        )
    return joint, (lower, upper)


def scaled_limits(joint: URDFJoint, scale: float) -> tuple[float, float]:
    """A limited joint's ``(lower, upper)`` in joint units after scaling."""
    factor = scale if joint.type == "prismatic" else 1.0
    return joint.lower * factor, joint.upper * factor


def parse_joint_value(
    raw: Any, joint_type: str, limits: tuple[float, float], scale: float, where: Where, field: str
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
    if is_number(raw):
        number, unit = float(raw), None
    elif isinstance(raw, str) and (match := _VALUE.fullmatch(raw)):
        number, unit = float(match.group(1)), match.group(2)
    else:
        raise where.error(field, f"{excerpt(raw)} is not a joint value; for a {joint_type} joint use {forms}")
    if unit is None:
        value = number * (scale if joint_type == "prismatic" else 1.0)
    elif unit == "%":
        if joint_type == "continuous":
            raise where.error(
                field, f"{excerpt(raw)} is a fraction of the range, but a continuous joint has none; use {forms}"
            )
        value = lower + number / 100.0 * (upper - lower)
    elif angular and unit in _ANGLE_UNITS:
        value = number * _ANGLE_UNITS[unit]
    elif joint_type == "prismatic" and unit in _LENGTH_UNITS:
        value = number * _LENGTH_UNITS[unit]
    else:
        kind = "an angle" if unit in _ANGLE_UNITS else "a length"
        raise where.error(field, f"{excerpt(raw)} is {kind}, but the joint is {joint_type}; use {forms}")
    if not math.isfinite(value):
        raise where.error(field, f"{excerpt(raw)} is not finite")
    if not lower - LIMIT_TOLERANCE <= value <= upper + LIMIT_TOLERANCE:
        shown = f"{value:.6g} {unit_name}" if is_number(raw) else f"{excerpt(raw)} = {value:.6g} {unit_name}"
        scaled = f" (scaled by {scale:g})" if joint_type == "prismatic" and scale != 1.0 else ""
        raise where.error(field, f"{shown} is outside the joint's limits [{lower:.6g}, {upper:.6g}]{scaled}")
    return min(max(value, lower), upper)
