"""Obstacle boxes around a deployment (``qdtraj deploy --obstacles FILE``).

The file is a small YAML::

    frame: object          # or "base": the frame the boxes' poses are given in (default: object)
    boxes:
      - name: table        # optional; defaults to box0, box1, ...
        center: [0.0, 0.0, -0.02]
        half_size: [0.6, 0.8, 0.02]
        quat: [1, 0, 0, 0] # optional (w, x, y, z), default identity

"object" is the frame of the genotypes and of ``--robot-base`` (the object's root frame);
"base" is the robot base frame, for obstacles measured from the robot.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.errors import QDTrajError, excerpt
from qdtraj_maniskill.core.safe_load import CorruptFileError, load_yaml_file

OBSTACLE_FRAMES = ("object", "base")


class ObstacleFileError(QDTrajError):
    """An obstacle YAML that cannot be read or is malformed (the message names the entry)."""


@dataclass(frozen=True)
class ObstacleBox:
    """One box obstacle.

    Attributes:
        name: shown in infeasibility reports.
        pose: ``(x, y, z, qw, qx, qy, qz)`` of the box centre in ``frame``.
        half_size: ``(hx, hy, hz)`` metres, all > 0.
        frame: ``"object"`` or ``"base"``.
    """

    name: str
    pose: tuple[float, ...]
    half_size: tuple[float, float, float]
    frame: str = "object"


def load_obstacles(path: str | os.PathLike) -> list[ObstacleBox]:
    """Reads and validates an obstacle YAML (format in the module docstring).

    Raises:
        ObstacleFileError: the file is missing, not UTF-8 YAML, or an entry is malformed (unknown key,
            wrong length, non-finite number, non-positive half size, zero quaternion).
    """
    path = Path(path)
    if not path.is_file():
        raise ObstacleFileError(f"{path}: no such obstacle file")
    try:
        spec = load_yaml_file(path, what="file of obstacle boxes", allow_empty=True)
    except CorruptFileError as error:
        raise ObstacleFileError(str(error)) from None
    if spec is None:
        return []
    if not isinstance(spec, dict) or set(spec) - {"frame", "boxes"}:
        raise ObstacleFileError(f"{path}: expected a mapping with 'frame' and 'boxes', got {excerpt(spec)}")
    frame = spec.get("frame", "object")
    if frame not in OBSTACLE_FRAMES:
        raise ObstacleFileError(f"{path}: frame must be one of {list(OBSTACLE_FRAMES)}, got {excerpt(frame)}")
    boxes = spec.get("boxes") or []
    if not isinstance(boxes, list):
        raise ObstacleFileError(f"{path}: 'boxes' must be a list, got {type(boxes).__name__}")
    out = []
    for i, box in enumerate(boxes):
        where = f"{path}: boxes[{i}]"
        if (
            not isinstance(box, dict)
            or set(box) - {"name", "center", "half_size", "quat"}
            or not {"center", "half_size"} <= set(box)
        ):
            raise ObstacleFileError(
                f"{where}: expected keys center, half_size and optionally name, quat; got {excerpt(box)}"
            )
        center = _vector(box["center"], 3, f"{where}.center")
        half_size = _vector(box["half_size"], 3, f"{where}.half_size")
        if np.any(half_size <= 0):
            raise ObstacleFileError(f"{where}.half_size must be > 0, got {half_size.tolist()}")
        quat = _vector(box.get("quat", [1.0, 0.0, 0.0, 0.0]), 4, f"{where}.quat")
        norm = float(np.linalg.norm(quat))
        if norm < 1e-6:
            raise ObstacleFileError(f"{where}.quat is zero")
        name = str(box.get("name", f"box{i}"))
        out.append(
            ObstacleBox(
                name=name,
                pose=tuple(center.tolist() + (quat / norm).tolist()),
                half_size=tuple(half_size.tolist()),
                frame=frame,
            )
        )
    return out


def _vector(value, length: int, where: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ObstacleFileError(f"{where} must be {length} numbers, got {excerpt(value)}") from None
    if array.shape != (length,) or not np.all(np.isfinite(array)):
        raise ObstacleFileError(f"{where} must be {length} finite numbers, got {excerpt(value)}")
    return array
