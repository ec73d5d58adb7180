"""Start-pose candidates cached on disk by everything they are computed from.

The grasp and press start candidates (:mod:`.link_surface`) are pure functions of the object's
collision geometry at ``s_init``, the gripper's geometry, the push and a fixed seed: seconds of
geometry for an object decomposed into many pieces (a push button's candidates were the largest
share of ``qdtraj inspect`` on a seen object). :func:`cached_candidates` keys them by a hash of
those inputs, of the code that computes them and of the numeric libraries it runs on, so that a
second env, run, suite task or inspect of the same task reads the same poses back, bit for bit,
and a change to any input or to the code computes them afresh. The cache lives next to CoACD's
(:func:`candidate_cache_dir`); a cache that cannot be written is skipped.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy

from qdtraj_maniskill.core import result
from qdtraj_maniskill.core.atomic import atomic_write_bytes

from . import link_surface
from .object_loading import decomposition_cache_dir

_log = logging.getLogger(__name__)


def candidate_cache_dir() -> Path:
    """``candidates`` beside CoACD's cache folder (:func:`~.object_loading.decomposition_cache_dir`)."""
    return decomposition_cache_dir().parent / "candidates"


def cached_candidates(compute: Callable[..., np.ndarray], **inputs) -> np.ndarray:
    """``compute(**inputs)``, read from the cache when the same inputs were computed before.

    Args:
        compute: a module-level function returning an array, deterministic in its inputs.
        inputs: its keyword arguments: arrays, lists or tuples of them, numbers, strings or None.

    Returns:
        The array ``compute(**inputs)`` returns, or the one it returned for the same key.
    """
    path = candidate_cache_dir() / f"{candidates_key(compute, inputs)}.npy"
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        pass
    except (OSError, ValueError) as error:  # a truncated or foreign file: computed again, then replaced
        _log.warning("start candidates cache %s unreadable (%s): computing them again", path, error)
    poses = compute(**inputs)
    buffer = io.BytesIO()
    np.save(buffer, poses, allow_pickle=False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, buffer.getvalue())
    except OSError as error:
        _log.debug("start candidates not cached (%s)", error)
    return poses


def candidates_key(compute: Callable[..., np.ndarray], inputs: dict) -> str:
    """The hex digest naming ``compute(**inputs)``'s cache file: the inputs, the source of
    ``compute``'s module, of :mod:`.link_surface` and of the success threshold's module, numpy's
    and scipy's versions."""
    digest = hashlib.sha256()
    # The candidates' code: compute's module, link_surface and what it reads from core.result (SUCCESS_THRESHOLD).
    sources = {inspect.getsourcefile(module) for module in (link_surface, result)} | {inspect.getsourcefile(compute)}
    for source in sorted(sources):
        digest.update(Path(source).read_bytes())
    digest.update(f"{compute.__module__}.{compute.__qualname__}|{np.__version__}|{scipy.__version__}".encode())
    for name in sorted(inputs):
        digest.update(f"|{name}=".encode())
        _feed(digest, inputs[name])
    return digest.hexdigest()


def _feed(digest, value) -> None:
    """Adds ``value`` to ``digest``, its type and shape included (``[1, 2]`` and ``[[1, 2]]`` differ)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        digest.update(f"{type(value).__name__}:{value!r};".encode())
    elif isinstance(value, (list, tuple)):
        digest.update(f"list{len(value)}[".encode())
        for item in value:
            _feed(digest, item)
        digest.update(b"]")
    else:
        array = np.ascontiguousarray(value)
        digest.update(f"array{array.dtype.str}{array.shape}:".encode())
        digest.update(array.tobytes())
