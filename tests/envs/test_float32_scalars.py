"""float32 arithmetic on Python floats (the single-scene bookkeeping's) equals numpy's, bit for bit."""

from __future__ import annotations

import warnings

import numpy as np

from qdtraj_maniskill.envs.cpu_io import summed_impulse
from qdtraj_maniskill.envs.float32_scalars import to_float32, to_float32s


def _bits(values) -> bytes:
    return np.asarray(values, dtype=np.float32).tobytes()


def _random_float32(rng, n: int) -> np.ndarray:
    """Signed values over most of float32's exponent range, with zeros, subnormals and extremes."""
    values = (rng.normal(size=n) * 10.0 ** rng.integers(-44, 39, size=n)).astype(np.float32)
    values[rng.random(n) < 0.05] = rng.choice(np.array([0.0, -0.0, 1e-45, -1e-45, 3.4028235e38, -3.4028235e38], np.float32), size=1)
    return values


def test_rounded_float64_operations_equal_float32_operations():
    rng = np.random.default_rng(0)
    a, b = _random_float32(rng, 50_000), _random_float32(rng, 50_000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy's overflow warnings: inf is the value compared
        for operation in (np.add, np.subtract, np.multiply, np.divide):
            keep = b != 0 if operation is np.divide else slice(None)
            expected = operation(a[keep], b[keep])
            got = [to_float32(float(operation(float(x), float(y)))) for x, y in zip(a[keep].tolist(), b[keep].tolist())]
            assert _bits(got) == _bits(expected), operation.__name__
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert np.isinf(to_float32(3.5e38)) and to_float32(-3.5e38) < 0, "beyond float32's range: inf, as numpy"
        assert np.isnan(to_float32(float("nan")))
        assert _bits(to_float32s(1e39, -0.0, 0.1)) == _bits(np.array([1e39, -0.0, 0.1]).astype(np.float32))


class _Point:
    def __init__(self, impulse):
        self.impulse = np.asarray(impulse, dtype=np.float32)


def test_summed_impulse_equals_numpy_adds_in_order():
    rng = np.random.default_rng(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(2_000):
            points = [_Point(_random_float32(rng, 3)) for _ in range(rng.integers(1, 6))]
            expected = points[0].impulse
            for point in points[1:]:
                expected = expected + point.impulse
            assert _bits(summed_impulse(points)) == _bits(expected)
