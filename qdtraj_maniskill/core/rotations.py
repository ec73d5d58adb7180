"""Rotations as numpy arrays, importable without torch (the task loader and the placement use them)."""

from __future__ import annotations

import numpy as np


def quaternion_matrix(q) -> np.ndarray:
    """The ``[3, 3]`` float64 rotation matrix of the unit quaternion ``q`` (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
