"""The package's one error base.

Every error that ``qdtraj_maniskill`` raises about its inputs, files or runs (a bad task, genotype,
setting, URDF or run folder) derives from :class:`QDTrajError`, so a caller catches them all with
one ``except`` and the ``qdtraj`` command line reports each as one line with exit status 2.
Programming errors and simulator failures are not ``QDTrajError``: they keep their traceback.
"""

from __future__ import annotations


class QDTrajError(Exception):
    """A problem with what the caller gave (input, file, folder, setting); the message names it."""


class PathExistsError(QDTrajError, FileExistsError):
    """A file or folder the caller named already holds something that would be overwritten or mixed."""


class PathNotFoundError(QDTrajError, FileNotFoundError):
    """A file or folder the caller named (a run folder, a checkpoint, a shipped asset) is missing."""
