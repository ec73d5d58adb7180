"""A run's ``archive.pt`` as numpy arrays, read without importing torch.

``qdtraj view`` must show its page within seconds, and importing torch alone takes several on a
small machine. ``GridArchive.save`` writes a ``torch.save`` zip file whose pickle holds only
plain data and tensors; :func:`read_archive_arrays` unpickles it with a reader that rebuilds each
tensor as a numpy array from its raw storage and refuses every other Python object (as
``weights_only`` loading does). A file in another layout (an old serialisation, another byte
order) is read through :meth:`GridArchive.load` instead, which also gives the damaged-file errors.
"""

from __future__ import annotations

import ast
import collections
import importlib.util
import os
import pickle
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ARCHIVE_FORMAT = "qdtraj_maniskill.GridArchive"
"""``qd.archive.ARCHIVE_FORMAT`` (that module imports torch)."""
ARCHIVE_FORMAT_VERSION = 1

_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


def success_threshold() -> float:
    """``core.result.SUCCESS_THRESHOLD``, read from the module's source (it imports torch)."""
    spec = importlib.util.find_spec("qdtraj_maniskill.core.result")
    for node in ast.parse(Path(spec.origin).read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "SUCCESS_THRESHOLD" for t in node.targets
        ):
            return float(ast.literal_eval(node.value))
    raise LookupError(f"{spec.origin} assigns no SUCCESS_THRESHOLD")


@dataclass(frozen=True)
class ArchiveArrays:
    """An archive's elites, one row each by ascending cell id (``GridArchive.elites`` order).

    Attributes:
        low, high: ``[3]`` corners of the grid (object frame, metres).
        cell_size: metres, the side of a cell.
        dims: cells per axis.
        cell_index: ``[n, 3]`` int64 grid indices.
        genotype: ``[n, 7]`` float32 start poses (x, y, z, qw, qx, qy, qz), object frame.
        fitness: ``[n]`` float32.
        grasp: ``[n]`` bool.
        success: ``[n]`` bool, a grasp with fitness at least :attr:`threshold`.
        generation: ``[n]`` int64, the generation that found the elite.
        trajectory: ``[n, T + 1, 7]`` float32 TCP poses (object frame), ``None`` if not stored.
        extra: the other stored fields (``qpos``, ``joint_pos``, ``detach_step``...), by name.
        threshold: the success threshold.
    """

    low: np.ndarray
    high: np.ndarray
    cell_size: float
    dims: tuple[int, int, int]
    cell_index: np.ndarray
    genotype: np.ndarray
    fitness: np.ndarray
    grasp: np.ndarray
    success: np.ndarray
    generation: np.ndarray
    trajectory: np.ndarray | None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    threshold: float = 0.65

    def __len__(self) -> int:
        return int(self.genotype.shape[0])

    @property
    def num_cells(self) -> int:
        return int(np.prod(self.dims))


def read_archive_arrays(path: str | os.PathLike) -> ArchiveArrays:
    """Reads an ``archive.pt`` written by ``GridArchive.save`` (module docstring).

    Raises:
        MissingFileError: no file at ``path``.
        CorruptFileError: the file is not a complete qdtraj archive (the message names it).
    """
    path = Path(path)
    try:
        state = _read_plain_state(path)
    except _OtherLayout:
        state = None
    if (
        state is None
        or not isinstance(state, dict)
        or state.get("format") != ARCHIVE_FORMAT
        or state.get("version") != ARCHIVE_FORMAT_VERSION
    ):
        # Not this reader's layout: the archive's own loader reads it or says what is wrong.
        return _from_torch(path)
    try:
        return _arrays(state)
    except (KeyError, TypeError, ValueError, IndexError):
        return _from_torch(path)


class _OtherLayout(Exception):
    """The file is not a zip file of the layout :func:`_read_plain_state` reads."""


class _Storage:
    """A storage class named in the pickle (``torch.FloatStorage``): only its dtype matters."""

    def __init__(self, dtype: type) -> None:
        self.dtype = np.dtype(dtype)


def _rebuild_tensor(storage: np.ndarray, offset: int, size: tuple, stride: tuple, *_: object) -> np.ndarray:
    itemsize = storage.dtype.itemsize
    if not size:
        return storage[offset].copy()
    view = np.lib.stride_tricks.as_strided(
        storage[offset:], shape=tuple(size), strides=tuple(s * itemsize for s in stride)
    )
    return np.array(view)


class _PlainUnpickler(pickle.Unpickler):
    """Rebuilds tensors as numpy arrays from the zip's storages; refuses any other global."""

    def __init__(self, file, archive: zipfile.ZipFile, prefix: str) -> None:
        super().__init__(file)
        self._archive = archive
        self._prefix = prefix

    def find_class(self, module: str, name: str) -> object:
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch" and name in _STORAGE_DTYPES:
            return _Storage(_STORAGE_DTYPES[name])
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        raise _OtherLayout(f"{module}.{name}")

    def persistent_load(self, pid: tuple) -> np.ndarray:
        kind, storage, key, _location, numel = pid
        if kind != "storage" or not isinstance(storage, _Storage):
            raise _OtherLayout(f"persistent id {kind!r}")
        data = self._archive.read(f"{self._prefix}data/{key}")
        return np.frombuffer(data, dtype=storage.dtype, count=int(numel))


def _read_plain_state(path: Path) -> object:
    if not path.is_file() or sys.byteorder != "little":
        raise _OtherLayout(str(path))
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            pickles = [name for name in names if name.endswith("/data.pkl")]
            if len(pickles) != 1:
                raise _OtherLayout("no single data.pkl")
            prefix = pickles[0][: -len("data.pkl")]
            if f"{prefix}byteorder" in names and archive.read(f"{prefix}byteorder") != b"little":
                raise _OtherLayout("big-endian storages")
            with archive.open(pickles[0]) as handle:
                return _PlainUnpickler(handle, archive, prefix).load()
    except (
        zipfile.BadZipFile,
        pickle.UnpicklingError,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        AttributeError,
    ) as error:
        raise _OtherLayout(str(error)) from None


def _arrays(state: dict) -> ArchiveArrays:
    elites = state["elites"]
    dims = tuple(int(d) for d in state["dims"])
    cell_id = np.asarray(elites["cell_id"], dtype=np.int64)
    order = np.argsort(cell_id, kind="stable")
    cell_id = cell_id[order]
    n = len(cell_id)
    genotype = np.asarray(elites["genotype"], dtype=np.float32)[order].reshape(n, 7)
    fitness = np.asarray(elites["fitness"], dtype=np.float32)[order].reshape(n)
    grasp = np.asarray(elites["grasp"], dtype=bool)[order].reshape(n)
    trajectory = elites.get("trajectory")
    threshold = success_threshold()
    return ArchiveArrays(
        low=np.asarray(state["low"], dtype=np.float32).reshape(3),
        high=np.asarray(state["high"], dtype=np.float32).reshape(3),
        cell_size=float(state["cell_size"]),
        dims=dims,  # type: ignore[arg-type]
        cell_index=np.stack(
            [cell_id // (dims[1] * dims[2]), (cell_id // dims[2]) % dims[1], cell_id % dims[2]], axis=1
        ),
        genotype=genotype,
        fitness=fitness,
        grasp=grasp,
        success=grasp & (fitness >= threshold),
        generation=np.asarray(elites["generation"], dtype=np.int64)[order].reshape(n),
        trajectory=None if trajectory is None else np.asarray(trajectory)[order],
        extra={name: np.asarray(values)[order] for name, values in elites["extra"].items()},
        threshold=threshold,
    )


def _from_torch(path: Path) -> ArchiveArrays:
    from qdtraj_maniskill.qd.archive import GridArchive

    archive = GridArchive.load(path)
    elites = archive.elites
    numpy = {
        name: getattr(elites, name).numpy()
        for name in ("cell_index", "genotype", "fitness", "grasp", "success", "generation")
    }
    return ArchiveArrays(
        low=archive.low.numpy(),
        high=archive.high.numpy(),
        cell_size=archive.cell_size,
        dims=archive.dims,
        trajectory=None if elites.trajectory is None else elites.trajectory.numpy(),
        extra={name: values.numpy() for name, values in elites.extra.items()},
        threshold=success_threshold(),
        **numpy,
    )
