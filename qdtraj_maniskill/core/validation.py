"""The package's argument checks: the QD core, the experiments and the evaluator check their
inputs with these (numbers :func:`check_int` / :func:`check_number`, names :func:`check_choice`,
strings :func:`check_text`, lists :func:`check_list`, tensors :func:`check_tensor` /
:func:`check_region`) rather than by hand, and raise :class:`QDInputError` (a
:class:`~qdtraj_maniskill.core.errors.QDTrajError` and a ``ValueError``) naming the argument; a
caller with its own error class re-raises the message as that. Genotypes have their own, stricter
check (:func:`qdtraj_maniskill.core.genotypes.validate_genotypes`) and task files theirs, which names
the file, task and field (:mod:`qdtraj_maniskill.tasks.fields`); both raise ``QDTrajError``
subclasses too.

The scalar checks load without torch (run settings and the command line's parser use them);
:func:`check_tensor` and :func:`check_region` import it when called."""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Sequence
from typing import TYPE_CHECKING

from qdtraj_maniskill.core.errors import QDTrajError, excerpt

if TYPE_CHECKING:
    import torch


class QDInputError(QDTrajError, ValueError):
    """An argument has the wrong type, shape, dtype, device or value; the message names it."""


_KINDS = ("float", "bool", "int")


def check_tensor(
    value: object,
    *,
    name: str,
    shape: Sequence[int | None],
    kind: str,
    device: torch.device | str | None = None,
    finite: bool = True,
) -> torch.Tensor:
    """Checks a tensor argument and returns it on ``device``.

    Args:
        value: the argument.
        name: how errors refer to it.
        shape: the required shape; ``None`` entries accept any size. An empty sequence means a
            scalar (0-d) tensor.
        kind: ``"float"`` (any floating dtype), ``"bool"`` or ``"int"`` (any integer dtype, bool
            excluded).
        device: where to move the tensor; ``None`` keeps it where it is.
        finite: for floats, reject NaN and infinite entries.

    Returns:
        ``value`` (moved to ``device`` if given), dtype unchanged.

    Raises:
        QDInputError: not a tensor, wrong number of dimensions or size, wrong dtype kind, or
            (``finite``) non-finite float entries.
    """
    import torch

    if kind not in _KINDS:
        raise ValueError(f"kind must be one of {_KINDS}, got {kind!r}")
    if not isinstance(value, torch.Tensor):
        raise QDInputError(f"{name} must be a torch.Tensor of shape {_shape_text(shape)}, got {type(value).__name__}")
    if value.ndim != len(shape) or any(want is not None and got != want for got, want in zip(value.shape, shape)):
        raise QDInputError(f"{name} must have shape {_shape_text(shape)}, got {list(value.shape)}")
    if kind == "float" and not torch.is_floating_point(value):
        raise QDInputError(f"{name} must be a floating point tensor, got dtype {value.dtype}")
    if kind == "bool" and value.dtype != torch.bool:
        raise QDInputError(f"{name} must be a bool tensor, got dtype {value.dtype}")
    if kind == "int" and (torch.is_floating_point(value) or value.is_complex() or value.dtype == torch.bool):
        raise QDInputError(f"{name} must be an integer tensor, got dtype {value.dtype}")
    if device is not None:
        value = value.to(device)
    if kind == "float" and finite and not bool(torch.isfinite(value).all()):
        raise QDInputError(f"{name} contains NaN or infinite values")
    return value


def check_region(low: object, high: object, *, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """Checks a 3-D box ``[low, high]`` and returns its corners as float32 tensors.

    Args:
        low, high: ``[3]`` tensors or sequences of 3 numbers (object frame, metres).
        device: where the returned corners live.

    Returns:
        ``(low, high)``, two ``[3]`` float32 tensors on ``device``.

    Raises:
        QDInputError: not 3 finite numbers each, or ``low >= high`` on some axis.
    """
    import torch

    corners = []
    for name, corner in (("low", low), ("high", high)):
        if not isinstance(corner, torch.Tensor):
            try:
                corner = torch.as_tensor(corner, dtype=torch.float32)
            except (TypeError, ValueError, RuntimeError) as error:
                raise QDInputError(f"{name} must be 3 numbers, got {excerpt(corner)}") from error
        corners.append(check_tensor(corner, name=name, shape=(3,), kind="float", device=device).to(torch.float32))
    low_t, high_t = corners
    if not bool((low_t < high_t).all()):
        raise QDInputError(f"low must be below high on every axis, got low={low_t.tolist()} high={high_t.tolist()}")
    return low_t, high_t


def check_int(value: object, *, name: str, minimum: int | None = None) -> int:
    """Checks a Python ``int`` (bools rejected), at least ``minimum`` if given, and returns it.

    Raises:
        QDInputError: not an int, or below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise QDInputError(f"{name} must be an int, got {excerpt(value)}")
    if minimum is not None and value < minimum:
        raise QDInputError(f"{name} must be an int >= {minimum}, got {excerpt(value)}")
    return value


def check_number(
    value: object, *, name: str, minimum: float, maximum: float = math.inf, open_minimum: bool = False
) -> float:
    """Checks a finite Python number in ``[minimum, maximum]`` (``(minimum, maximum]`` if
    ``open_minimum``) and returns it as a float.

    Raises:
        QDInputError: not an int or float (bools rejected), not finite, or out of range.
    """
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if (
        not is_number
        or not math.isfinite(value)
        or not (minimum < value if open_minimum else minimum <= value)
        or value > maximum
    ):
        if maximum == math.inf:
            allowed = f"{'>' if open_minimum else '>='} {minimum}"
        else:
            allowed = f"in {'(' if open_minimum else '['}{minimum}, {maximum}]"
        raise QDInputError(f"{name} must be a finite number {allowed}, got {excerpt(value)}")
    return float(value)


def check_choice(value: object, choices: Collection[str], *, name: str) -> str:
    """Checks that ``value`` is one of ``choices`` (names such as ``"explore"``) and returns it.

    Raises:
        QDInputError: any other value; the message lists the choices.
    """
    if not isinstance(value, str) or value not in choices:
        raise QDInputError(f"{name} must be one of {tuple(choices)}, got {excerpt(value)}")
    return value


def check_text(value: object, *, name: str, optional: bool = False) -> str | None:
    """Checks a non-empty string (or, if ``optional``, ``None``) and returns it.

    Raises:
        QDInputError: anything else.
    """
    if optional and value is None:
        return None
    if not isinstance(value, str) or not value:
        raise QDInputError(f"{name} must be a non-empty string{' or None' if optional else ''}, got {excerpt(value)}")
    return value


def check_list(
    values: object, *, name: str, choices: Collection[object] | None = None, empty_hint: str | None = None
) -> tuple:
    """Checks a non-empty list (any iterable but a string) of distinct entries, each one of
    ``choices`` if given, and returns it as a tuple.

    Args:
        values: the argument.
        name: how errors refer to it (a plural: ``"selections"``).
        choices: the allowed entries; ``None``: any (the caller checks each entry).
        empty_hint: added to the message for an empty list (what to pass instead).

    Raises:
        QDInputError: a string or not iterable, empty, a repeated entry, or an unknown one.
    """
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise QDInputError(f"{name} must be a list, got {excerpt(values)}")
    values = tuple(values)
    if not values:
        raise QDInputError(f"{name} must not be empty" + (f" ({empty_hint})" if empty_hint else ""))
    if len(set(values)) != len(values):
        raise QDInputError(f"{name} has repeated entries: {list(values)}")
    unknown = [value for value in values if choices is not None and value not in choices]
    if unknown:
        raise QDInputError(f"unknown {name} {unknown}; known: {list(choices)}")
    return values


def _shape_text(shape: Sequence[int | None]) -> str:
    return "[" + ", ".join("*" if size is None else str(size) for size in shape) + "]"
