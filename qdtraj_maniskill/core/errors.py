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


class ClosedError(QDTrajError, RuntimeError):
    """An env or evaluator was used after its ``close()``."""


EXCERPT_LENGTH = 80
"""Characters of a value an error message echoes at most (:func:`excerpt`)."""


def excerpt(value: object, limit: int = EXCERPT_LENGTH) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for error messages: a value read from a
    file (a 20,000-number list, a deeply nested structure) is named, not echoed whole. Nested
    containers are abbreviated as they are walked, so a huge value costs no more than a small one."""
    import reprlib

    shortener = reprlib.Repr()
    shortener.maxlevel, shortener.maxstring, shortener.maxother = 3, limit, limit
    shortener.maxlist = shortener.maxtuple = shortener.maxdict = shortener.maxset = 8
    text = shortener.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
