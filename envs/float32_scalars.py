"""float32 arithmetic on Python floats, bit for bit as numpy's float32 scalars and arrays do it.

After a PhysX step every numpy call runs cold (~5-40 us each), far more than the few values the
single-scene bookkeeping handles. Python floats are float64: the float64 sum, difference,
product or quotient of two float32 values, rounded to float32, is the float32 result of the
operation (53 >= 2 * 24 + 2 bits, so rounding twice is exact for these operations). Rounding
to float32 goes through ``struct``'s C float conversion (round to nearest even), and falls back
to numpy where a finite value is beyond float32's range (``struct`` refuses it, numpy gives
inf).
"""

from __future__ import annotations

import struct

import numpy as np

_ONE = struct.Struct("f")
_THREE = struct.Struct("3f")
_FOUR = struct.Struct("4f")


def to_float32(value: float) -> float:
    """``value`` rounded to float32, as a Python float."""
    try:
        return _ONE.unpack(_ONE.pack(value))[0]
    except OverflowError:
        with np.errstate(over="ignore"):
            return float(np.float32(value))


def to_float32_triple(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Three values rounded to float32 in one call."""
    try:
        return _THREE.unpack(_THREE.pack(x, y, z))
    except OverflowError:
        with np.errstate(over="ignore"):
            return tuple(np.array([x, y, z], dtype=np.float32).tolist())


def to_float32_quadruple(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Four values rounded to float32 in one call."""
    try:
        return _FOUR.unpack(_FOUR.pack(w, x, y, z))
    except OverflowError:
        with np.errstate(over="ignore"):
            return tuple(np.array([w, x, y, z], dtype=np.float32).tolist())
