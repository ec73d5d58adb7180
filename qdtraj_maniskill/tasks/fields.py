"""Checked task fields: each parser takes a raw YAML or dict value and returns it typed, or raises
a :class:`TaskError` whose message says where the value came from (file, task, field)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from qdtraj_maniskill.core.errors import QDTrajError, excerpt
from qdtraj_maniskill.partnet import URDFError

POSE_QUATERNION_NORM_TOLERANCE = 1e-3
"""Task pose quaternions (``object_pose``, ``robot_pose``) whose norm is off 1 by at most this are
normalised; others are rejected (a pose typed into YAML is exact or a mistake)."""

_TASK_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


class TaskError(QDTrajError, ValueError):
    """A task or suite is invalid; the message names the file, the task and the field at fault."""


class Where:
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


def is_number(value: Any) -> bool:
    # YAML turns yes/no/true into bools, which are ints to Python but never a meant number.
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_keys(mapping: Any, spec: dict[str, bool], where: Where, field: str | None) -> Mapping:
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


def parse_pose(raw: Any, where: Where, field: str) -> tuple[float, ...]:
    """A 7-number pose (x, y, z, qw, qx, qy, qz) as floats, with its quaternion normalised."""
    if not isinstance(raw, (list, tuple)):
        raise where.error(field, f"must be a list of 7 numbers [x, y, z, qw, qx, qy, qz], got {type(raw).__name__}")
    if len(raw) != 7:
        raise where.error(field, f"must be 7 numbers [x, y, z, qw, qx, qy, qz], got {len(raw)}")
    if not all(is_number(v) and math.isfinite(v) for v in raw):
        raise where.error(field, f"must be 7 finite numbers [x, y, z, qw, qx, qy, qz], got {excerpt(list(raw))}")
    norm = math.sqrt(sum(float(v) ** 2 for v in raw[3:]))
    if abs(norm - 1.0) > POSE_QUATERNION_NORM_TOLERANCE:
        raise where.error(field, f"quaternion {list(raw[3:])} (qw, qx, qy, qz) has norm {norm:.6g}, expected 1")
    # Leave an already unit quaternion untouched: dividing again could move its last bits, and
    # to_dict()/from_dict() must round-trip exactly.
    divisor = norm if abs(norm - 1.0) > 1e-12 else 1.0
    return tuple(float(v) for v in raw[:3]) + tuple(float(v) / divisor for v in raw[3:])


def parse_scale(raw: Any, where: Where, field: str) -> float:
    if not (is_number(raw) and math.isfinite(raw) and raw > 0):
        raise where.error(field, f"must be a positive number, got {excerpt(raw)}")
    return float(raw)


def parse_optional_quantity(raw: Any, where: Where, field: str, *, allow_zero: bool = False) -> float | None:
    """None, or a finite number > 0 (>= 0 with ``allow_zero``), as a float."""
    if raw is None:
        return None
    if not (is_number(raw) and math.isfinite(raw) and (raw >= 0 if allow_zero else raw > 0)):
        kind = "non-negative" if allow_zero else "positive"
        raise where.error(field, f"must be a {kind} number or null, got {excerpt(raw)}")
    return float(raw)


def parse_string(raw: Any, where: Where, field: str, *, allow_empty: bool = False) -> str:
    if not isinstance(raw, str) or (not allow_empty and not raw.strip()):
        raise where.error(field, f"must be a {'' if allow_empty else 'non-empty '}string, got {excerpt(raw)}")
    return raw


def parse_task_name(raw: Any, where: Where) -> str:
    # ':' separates suite and task in references, so names keep to identifier-like characters.
    if not isinstance(raw, str) or not _TASK_NAME.fullmatch(raw):
        rule = "must be a string of letters, digits, '_' or '-', not starting with a digit"
        raise where.error(None, f"task name {excerpt(raw)} {rule}")
    return raw


def check_mass_bounds(mass_floor: float | None, mass_cap: float | None, where: Where, field: str) -> None:
    if mass_floor is not None and mass_cap is not None and mass_floor > mass_cap:
        raise where.error(field, f"mass_floor {mass_floor:g} kg exceeds mass_cap {mass_cap:g} kg")
