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

_LAYOUTS = {count: struct.Struct(f"{count}f") for count in range(1, 5)}
"""The packings of the counts the evaluation rounds at once (a pose's quaternion: four)."""


def to_float32s(*values: float) -> tuple[float, ...]:
    """``values`` each rounded to float32, as Python floats, in one call."""
    layout = _LAYOUTS.get(len(values)) or struct.Struct(f"{len(values)}f")
    try:
        return layout.unpack(layout.pack(*values))
    except OverflowError:
        with np.errstate(over="ignore"):
            return tuple(np.array(values, dtype=np.float32).tolist())


def to_float32(value: float) -> float:
    """``value`` rounded to float32, as a Python float."""
    return to_float32s(value)[0]
