"""Atomic file writes: a reader (or a run killed mid-write) sees the old file or the new one, never half of one.

Files are created with the permissions ``open()`` gives (``0o666`` less the umask, 0644 under the
usual 022), not ``mkstemp``'s private 0600: a run's results are meant to be read by colleagues and
services on a shared machine.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import torch


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (see :func:`atomic_write_with`)."""
    return atomic_write_with(path, lambda handle: handle.write(data))


def atomic_write_with(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Calls ``write(handle)`` on a temporary file in the same directory, then ``os.replace``.

    The temporary file lives next to the target so the final rename stays on one file system
    (``os.replace`` is atomic only there); it is fsynced before the rename so a crash right after
    cannot leave an empty file under the final name.

    Args:
        path: destination file; its parent directory must exist.
        write: writes the complete new content to the binary file handle it is given.

    Returns:
        ``path`` as a ``Path``.

    Raises:
        OSError: the directory is missing or not writable (the temporary file is removed).
    """
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        # BaseException: a KeyboardInterrupt mid-write must not leave temporary files behind either.
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
        raise
    return path


def current_umask() -> int:
    """The process's umask, read without changing it (``/proc``) where the system allows.

    ``os.umask`` can only be read by setting it, which races with threads creating files.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """UTF-8 text version of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_torch_save(obj: object, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` into ``path`` atomically (see :func:`atomic_write_with`).

    Saved straight into the temporary file: a memory buffer would cost one more copy of the
    archive at every checkpoint.
    """
    return atomic_write_with(path, lambda handle: torch.save(obj, handle))
