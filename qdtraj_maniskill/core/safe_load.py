"""Reading the package's own files with errors that name the file and say what is wrong.

``torch.load`` and PyYAML report a damaged file in their own terms: ``PytorchStreamReader failed
reading zip archive``, an ``UnpicklingError`` that advises ``weights_only=False`` (an unsafe
load of a file this package never writes), ``IsADirectoryError``, or a YAML error located in
``<unicode string>``. :func:`load_torch_file` and :func:`load_yaml_file` turn each of these into
a :class:`CorruptFileError` (or :class:`MissingFileError`) whose message starts with the file's
path and says whether it is empty, truncated, not a torch file at all, holds objects other than
tensors and plain data, is not UTF-8, has a YAML syntax error (one line: line and column), or
lacks a field.

Every YAML file the package reads (run configs, task suites, obstacle files) goes through
:func:`load_yaml_file` with :class:`BoundedSafeLoader`: a safe loader that refuses a document
whose aliases expand it by more than :data:`MAX_ALIAS_EXPANSION` values, so a few hundred bytes
of nested aliases ("billion laughs") are refused at once instead of being walked by a check or
echoed by an error message.
"""

from __future__ import annotations

import os
import pickle
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from qdtraj_maniskill.core.errors import QDTrajError

_ZIP_MAGIC = b"PK\x03\x04"
MAX_ALIAS_EXPANSION = 10_000
"""Values a YAML document may gain through its aliases (each alias counts the size of what it
repeats); a suite that shares a few settings by anchor stays far below it."""


class CorruptFileError(QDTrajError, ValueError):
    """A file exists but cannot be read as what it should be (the message says why)."""


class MissingFileError(QDTrajError, FileNotFoundError):
    """A file the caller named, or a run folder needs, does not exist."""


def _check_regular_file(path: Path, what: str) -> None:
    if not path.exists():
        raise MissingFileError(f"{path}: no such file ({what})")
    if path.is_dir():
        raise CorruptFileError(f"{path}: is a directory, not a {what}")
    if not path.is_file():
        raise CorruptFileError(f"{path}: is not a regular file ({what} expected)")
    if path.stat().st_size == 0:
        raise CorruptFileError(f"{path}: the file is empty (a {what} was expected; an interrupted copy?)")


def load_torch_file(path: str | os.PathLike, *, what: str) -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)`` with file-level errors.

    Args:
        path: the ``.pt`` file.
        what: what the file should be (``"qdtraj checkpoint"``), for messages.

    Raises:
        MissingFileError: no file at ``path``.
        CorruptFileError: a directory, an empty, truncated or foreign file, or one holding
            objects other than tensors and plain data.
    """
    import torch

    path = Path(path)
    _check_regular_file(path, what)
    try:
        with warnings.catch_warnings():
            # Foreign pickles make torch warn about their protocol before it refuses them.
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        if _looks_like_zip(path):
            raise CorruptFileError(
                f"{path}: holds Python objects other than tensors and plain data, which this package never writes: "
                f"refused (not a {what})"
            ) from None
        raise CorruptFileError(f"{path}: not a torch file (unrecognised bytes; not a {what})") from None
    except Exception as error:  # noqa: BLE001  (random bytes raise anything the unpickler meets: KeyError, IndexError...)
        if _looks_like_zip(path):
            raise CorruptFileError(
                f"{path}: truncated or damaged torch file ({type(error).__name__}); not a complete {what}"
            ) from None
        raise CorruptFileError(f"{path}: not a torch file (unrecognised bytes; not a {what})") from None


def _looks_like_zip(path: Path) -> bool:
    try:
        with open(path, "rb") as handle:
            return handle.read(4) == _ZIP_MAGIC
    except OSError:
        return False


class BoundedSafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses documents whose aliases expand them by more than
    :data:`MAX_ALIAS_EXPANSION` values, or that refer to themselves (module docstring)."""

    def compose_document(self):
        node = super().compose_document()
        _check_alias_expansion(node)
        return node


def _check_alias_expansion(root: yaml.Node | None) -> None:
    """Raises a ``ComposerError`` at the first alias if expanding every alias of ``root`` adds
    more than :data:`MAX_ALIAS_EXPANSION` values (sizes are memoised per node: linear time)."""
    if root is None:
        return
    sizes: dict[int, int] = {}
    seen_twice: list[yaml.Node] = []
    in_progress: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            seen_twice.append(node)
            return sizes[key]
        if key in in_progress:
            raise yaml.composer.ComposerError(
                None, None, "a recursive alias (a value that contains itself): refused", node.start_mark
            )
        in_progress.add(key)
        if isinstance(node, yaml.SequenceNode):
            total = 1 + sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total = 1 + sum(size(k) + size(v) for k, v in node.value)
        else:
            total = 1
        in_progress.discard(key)
        sizes[key] = total
        return total

    expanded = size(root)
    if expanded - len(sizes) > MAX_ALIAS_EXPANSION:
        problem = f"its aliases expand it by more than {MAX_ALIAS_EXPANSION:,} values (an alias bomb?): refused"
        raise yaml.composer.ComposerError(None, None, problem, seen_twice[0].start_mark)


def load_yaml_file(
    path: str | os.PathLike, *, what: str, loader: type = BoundedSafeLoader, allow_empty: bool = False
) -> Any:
    """The YAML document in ``path`` (safe loading), with file-level errors.

    Args:
        path: the YAML file.
        what: what the file should be (``"run config"``), for messages.
        loader: a safe PyYAML loader class (:class:`BoundedSafeLoader` or a subclass).
        allow_empty: an empty file, or one of comments only, is ``None`` instead of an error.

    Raises:
        MissingFileError: no file at ``path``.
        CorruptFileError: a directory, an empty file, not UTF-8, a YAML syntax error (the
            message gives the line and column), or aliases that expand too far.
    """
    path = Path(path)
    if allow_empty and path.is_file() and path.stat().st_size == 0:
        return None
    _check_regular_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise CorruptFileError(f"{path}: not UTF-8 text (byte {error.start}); not a {what}") from None
    except OSError as error:
        raise CorruptFileError(f"{path}: cannot be read ({error.strerror}); not a {what}") from None
    return parse_yaml_text(text, source=str(path), what=what, loader=loader, allow_empty=allow_empty)


def parse_yaml_text(
    text: str, *, source: str, what: str, loader: type = BoundedSafeLoader, allow_empty: bool = False
) -> Any:
    """``yaml.load(text, loader)`` with errors in one line located in ``source`` (the line and
    column of the problem) instead of PyYAML's several lines about ``<unicode string>``.

    Raises:
        CorruptFileError: a YAML syntax error, aliases that expand too far, or (unless
            ``allow_empty``) an empty document.
    """
    try:
        document = yaml.load(text, Loader=loader)  # noqa: S506  (loader is a SafeLoader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = " ".join((getattr(error, "problem", None) or str(error)).split())
        context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
        if context and mark is not None and context_mark is not None and context_mark.line != mark.line:
            problem += f" ({' '.join(context.split())} at line {context_mark.line + 1})"
        raise CorruptFileError(f"{source}: invalid YAML{where}: {problem}") from None
    if document is None and not allow_empty:
        raise CorruptFileError(f"{source}: the file holds no YAML document ({what} expected)")
    return document


def require_fields(mapping: Any, fields: Iterable[str], *, path: str | os.PathLike, what: str) -> Mapping:
    """``mapping`` if it is a mapping holding every key of ``fields``.

    Raises:
        CorruptFileError: not a mapping, or a field missing (all missing ones are named).
    """
    if not isinstance(mapping, Mapping):
        raise CorruptFileError(f"{path}: not a {what} (it holds a {type(mapping).__name__}, not a mapping)")
    missing = [name for name in fields if name not in mapping]
    if missing:
        raise CorruptFileError(f"{path}: not a complete {what}: missing field(s) {missing}")
    return mapping
