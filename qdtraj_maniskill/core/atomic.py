"""Safe file writes: atomic (a reader, or a run killed mid-write, sees the old file or the new one,
never half of one), never through a symbolic link, and a full disk named as such.

Files are created with the permissions ``open()`` gives (``0o666`` less the umask, 0644 under the
usual 022), not ``mkstemp``'s private 0600: a run's results are meant to be read by colleagues and
services on a shared machine.

Every file the package writes in place (the run lock, ``history.csv`` rows, replay log lines) is
opened with :func:`open_fd_no_follow` (:func:`open_no_follow` for a file object), and every file
it replaces (:func:`atomic_write_with`) is checked with ``lstat`` first: a link planted where an
output belongs (``.qdtraj.lock`` pointing at a file outside the folder) is refused with
:class:`LinkRefusedError` instead of written through. A write that fails for lack of space
(``ENOSPC``, ``EDQUOT``, also when torch reports it as its own error) raises
:class:`DiskFullError`; the file it would have replaced is left as it was.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, BinaryIO

import torch

from qdtraj_maniskill.core.errors import QDTrajError

_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
_OPEN_FLAGS = {
    "r": os.O_RDONLY,
    "rb": os.O_RDONLY,
    "r+b": os.O_RDWR,
    "a": os.O_WRONLY | os.O_CREAT | os.O_APPEND,
    "ab": os.O_WRONLY | os.O_CREAT | os.O_APPEND,
    "w": os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
    "wb": os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
}


class LinkRefusedError(QDTrajError, OSError):
    """A file the package would write (or a lock it would take) is a symbolic link: refused, so
    nothing outside the folder is written through it."""


class DiskFullError(QDTrajError, OSError):
    """A write failed for lack of disk space (or quota); the file it would have replaced is intact."""


def refuse_link(path: str | os.PathLike, what: str = "file") -> None:
    """Raises :class:`LinkRefusedError` if ``path`` is a symbolic link (dangling or not)."""
    try:
        if stat.S_ISLNK(os.lstat(path).st_mode):
            raise LinkRefusedError(
                f"{path}: the {what} is a symbolic link (to {os.readlink(path)}): refused, "
                "nothing is written through links"
            )
    except FileNotFoundError:
        pass


def open_fd_no_follow(path: str | os.PathLike, flags: int, *, what: str = "file") -> int:
    """``os.open(path, flags | O_NOFOLLOW | O_CLOEXEC, 0o666)``: a file descriptor, never through a
    symbolic link; created files get ``0o666`` less the umask, as ``open()`` gives.

    Raises:
        LinkRefusedError: ``path`` is a symbolic link (``what`` names it in the message).
        OSError: any other failure to open it.
    """
    try:
        return os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except OSError as error:
        if error.errno == errno.ELOOP:
            refuse_link(path, what)
        raise


def open_no_follow(
    path: str | os.PathLike, mode: str = "r", *, encoding: str | None = "utf-8", what: str = "file"
) -> IO:
    """``open(path, mode)`` that refuses a symbolic link at ``path`` (:func:`open_fd_no_follow`).

    Args:
        mode: one of ``r``, ``rb``, ``r+b``, ``a``, ``ab``, ``w``, ``wb``.
        encoding: for the text modes.
        what: what the file is, for the message.

    Raises:
        LinkRefusedError: ``path`` is a symbolic link.
        OSError: any other failure to open it.
    """
    fd = open_fd_no_follow(path, _OPEN_FLAGS[mode], what=what)
    return os.fdopen(fd, mode, encoding=None if "b" in mode else encoding)


def disk_full_cause(error: BaseException) -> OSError | None:
    """The ``ENOSPC`` / ``EDQUOT`` error behind ``error`` (itself, or one it was raised while
    handling: torch reports a failed write as a ``RuntimeError`` of its own), else ``None``."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, OSError) and error.errno in _DISK_FULL_ERRNOS:
            return error
        error = error.__cause__ or error.__context__
    return None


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
        LinkRefusedError: ``path`` is a symbolic link.
        DiskFullError: no space left (``path`` keeps its old content).
        OSError: the directory is missing or not writable (the temporary file is removed).
    """
    path = Path(path)
    refuse_link(path)
    try:
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        _raise_if_disk_full(error, path)
        raise
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException as error:
        # BaseException: a KeyboardInterrupt mid-write must not leave temporary files behind either.
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
        _raise_if_disk_full(error, path)
        raise
    return path


def _raise_if_disk_full(error: BaseException, path: Path) -> None:
    cause = disk_full_cause(error)
    if cause is not None:
        full = DiskFullError(f"disk full: cannot write {path} ({cause.strerror})")
        full.errno = cause.errno
        raise full from None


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
