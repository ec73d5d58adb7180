"""One writer per run folder: an exclusive OS lock held for the whole life of a run.

A run (``qdtraj run``, each run of ``qdtraj study`` / ``qdtraj suite``, ``qdtraj replay``) takes
:class:`RunFolderLock` on its folder before it writes anything there. The lock is an ``flock`` on
the file ``.qdtraj.lock`` inside the folder: the kernel releases it when the holder exits in any
way (return, exception, SIGKILL, a crash of the machine's process), so a lock file left behind by
a dead run is stale by construction and the next run simply takes it. The file records the
holder's pid, host and start time, which the refusal of a second writer names. The descriptor is
not inherited by child processes (Python opens files non-inheritable), so a worker that outlives
its run cannot keep the folder locked.

``flock`` is local to one machine on most network file systems; two hosts writing one folder on
NFS are not excluded (the holder's host is recorded for that case's post-mortem).

The lock file is opened without following links (a ``.qdtraj.lock`` that is a symbolic link is
refused, its target untouched), and a folder that is not writable is named as such before
anything is tried there.

A fresh run writes only into a folder that is absent, empty (a lock file aside) or marked as a
run's own by the file ``.qdtraj-run`` that a run writes first (:func:`check_new_run_folder`,
:func:`mark_run_folder`): a folder holding a user's files is refused before anything is written.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Collection
from pathlib import Path

from qdtraj_maniskill.core.atomic import LinkRefusedError, atomic_write_text, open_fd_no_follow, refuse_link
from qdtraj_maniskill.core.errors import QDTrajError

LOCK_FILE = ".qdtraj.lock"
RUN_MARKER = ".qdtraj-run"
"""The file that marks a folder as made by a run (:func:`mark_run_folder`)."""
_MARKER_TEXT = json.dumps({"format": "qdtraj_maniskill.run_folder", "version": 1}) + "\n"
_HOLDER_WAIT_S = 1.0
"""How long a refused writer waits for a just-started holder to write its pid into the file."""


class RunLockedError(QDTrajError):
    """The run folder is locked by another live process (the message names its pid and host)."""


class RunFolderError(QDTrajError, OSError):
    """The run folder cannot be created or written (permissions, a file in the way, ...)."""


class RunFolderLock:
    """An exclusive, non-blocking lock on one folder (module docstring).

    Use as a context manager or with :meth:`acquire` / :meth:`release`; the folder must exist.

    Args:
        folder: the folder to lock.
        purpose: what the holder does (``"qdtraj run"``), recorded for the refusal message.
        lock_file: the lock file, if not ``folder/.qdtraj.lock`` (a staging folder that is
            renamed into place is locked from a file next to it).

    Raises (``acquire``):
        RunLockedError: another process holds the lock.
        RunFolderError: the folder is not writable, or the lock file is a symbolic link or
            cannot be created.
    """

    def __init__(
        self, folder: str | os.PathLike, *, purpose: str = "qdtraj run", lock_file: str | os.PathLike | None = None
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE if lock_file is None else Path(lock_file)
        self.purpose = purpose
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunFolderLock:
        if self._fd is not None:
            return self
        check_writable(self.path.parent)
        try:
            fd = open_fd_no_follow(self.path, os.O_RDWR | os.O_CREAT, what="run lock")
        except LinkRefusedError as error:
            raise RunFolderError(f"{error} (remove it)") from None
        except OSError as error:
            message = f"{self.folder}: cannot create the run lock {self.path.name}: {error.strerror}"
            raise RunFolderError(message) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            os.close(fd)
            if error.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunFolderError(f"{self.folder}: cannot lock {LOCK_FILE}: {error.strerror}") from None
            raise RunLockedError(
                f"{self.folder} is in use by another writer ({describe_holder(self.path)}): wait for it or choose "
                "another folder"
            ) from None
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "purpose": self.purpose,
            "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode("utf-8"), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Releases the lock (the file stays: unlinking a lock file races with a waiting taker)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        except OSError:
            pass
        os.close(fd)  # closing the descriptor releases the flock

    def __enter__(self) -> RunFolderLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def check_writable(folder: str | os.PathLike) -> None:
    """Raises :class:`RunFolderError` naming ``folder`` if this process cannot create files in it
    (permissions, a read-only file system)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RunFolderError(f"{folder} is not writable (permissions or a read-only file system): nothing was written")


def describe_holder(lock_path: str | os.PathLike) -> str:
    """``"pid 123 on host h, qdtraj run since ..."`` from a held lock file (waits briefly for a
    holder that has just taken the lock and not yet written itself)."""
    deadline = time.monotonic() + _HOLDER_WAIT_S
    while True:
        try:
            holder = json.loads(Path(lock_path).read_text(encoding="utf-8") or "null")
        except (OSError, ValueError):
            holder = None
        if isinstance(holder, dict) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    if not isinstance(holder, dict):
        return "holder unknown"
    return f"pid {holder.get('pid')} on host {holder.get('host')}, {holder.get('purpose')} since {holder.get('since')}"


def is_locked(folder: str | os.PathLike, *, lock_file: str | os.PathLike | None = None) -> bool:
    """Whether a live process holds ``folder``'s lock (or ``lock_file``) now (a probe: takes and drops it)."""
    path = Path(folder) / LOCK_FILE if lock_file is None else Path(lock_file)
    if not path.is_file():
        return False
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


class RunExistsError(QDTrajError, FileExistsError):
    """A fresh run was asked for in a folder that already holds one."""


def make_run_folder(folder: str | os.PathLike) -> bool:
    """Creates ``folder`` (and its parents) for a run; ``True`` if this call created it.

    Raises:
        RunFolderError: a file or a dangling link is in the way, or a parent is not writable.
    """
    folder = Path(folder)
    _refuse_dangling_link(folder)
    try:
        folder.mkdir(parents=True)
        return True
    except FileExistsError:
        if not folder.is_dir():
            raise RunFolderError(f"{folder} exists and is not a folder") from None
        return False
    except OSError as error:
        raise RunFolderError(f"cannot create the run folder {folder}: {error.strerror}") from None


def _refuse_dangling_link(folder: Path) -> None:
    if folder.is_symlink() and not folder.exists():
        raise RunFolderError(
            f"{folder} is a symbolic link to {os.readlink(folder)}, which does not exist: "
            "create that folder or choose another"
        )


def make_output_parent(out: str | os.PathLike) -> Path:
    """Creates the parent folder of the output folder ``out`` (a dataset, a deployment) and checks
    that it is writable: the output is staged next to ``out`` and renamed into place.

    Raises:
        RunFolderError: the parent cannot be created or is not writable (named as ``out``'s).
    """
    parent = Path(out).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        message = f"cannot create {out}: its parent folder {parent} cannot be created ({error.strerror})"
        raise RunFolderError(message) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunFolderError(
            f"cannot create {out}: its parent folder {parent} is not writable (permissions or a read-only file system)"
        )
    return parent


def check_new_run_folder(folder: str | os.PathLike, *, run_files: Collection[str] = ()) -> None:
    """Checks that a fresh run may write into ``folder``: absent, empty (or holding only a lock
    file), or marked by :data:`RUN_MARKER` as a run's own (module docstring). Nothing is written.

    Args:
        folder: the run folder.
        run_files: files that also make it a run's folder (one made before the marker existed);
            the caller refuses or resumes such a run itself.

    Raises:
        RunFolderError: a file or a dangling link is in the way, or the folder holds files that
            no run wrote (they are named).
    """
    folder = Path(folder)
    _refuse_dangling_link(folder)
    if not folder.exists():
        return
    if not folder.is_dir():
        raise RunFolderError(f"{folder} exists and is not a folder")
    try:
        names = sorted(entry.name for entry in folder.iterdir())
    except OSError as error:
        raise RunFolderError(f"{folder}: cannot be listed ({error.strerror})") from None
    if RUN_MARKER in names or set(names) & set(run_files) or all(name == LOCK_FILE for name in names):
        return
    shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
    raise RunFolderError(
        f"{folder} is not a qdtraj run folder (it holds {shown}): a new run writes only into an absent or empty folder "
        "or one a run made; choose another output folder"
    )


def mark_run_folder(folder: str | os.PathLike) -> None:
    """Writes :data:`RUN_MARKER` into ``folder`` (a run's first file), if it is not there yet."""
    path = Path(folder) / RUN_MARKER
    refuse_link(path, "run folder marker")
    if not path.is_file():
        atomic_write_text(path, _MARKER_TEXT)


def remove_unstarted_run_folder(folder: str | os.PathLike) -> None:
    """Removes a folder a run created but never started in: only if it holds nothing but its lock
    file and marker (a user's file, or another run's, is never deleted)."""
    folder = Path(folder)
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    if all(entry.name in (LOCK_FILE, RUN_MARKER) for entry in entries):
        for entry in entries:
            entry.unlink(missing_ok=True)
        try:
            folder.rmdir()
        except OSError:
            pass
