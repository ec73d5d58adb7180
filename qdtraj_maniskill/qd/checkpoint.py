"""Checkpoints of a MAP-Elites run: one atomically replaced ``.pt`` file that survives SIGKILL.

A checkpoint holds the whole :meth:`MapElites.state_dict` (archive, generator state, generation
and evaluation counters, metrics history) and the run's configuration. Because every random draw
comes from the checkpointed generator and the evaluator is deterministic, a run killed at any
point and resumed from its last checkpoint ends with exactly the archive of an uninterrupted run
with the same seed; the generations done after the checkpoint are simply redone.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from qdtraj_maniskill.core.atomic import atomic_torch_save
from qdtraj_maniskill.core.safe_load import CorruptFileError, load_torch_file, require_fields
from qdtraj_maniskill.core.validation import check_int
from qdtraj_maniskill.qd.map_elites import MapElites
from qdtraj_maniskill.qd.metrics import GenerationMetrics

CHECKPOINT_FORMAT = "qdtraj_maniskill.checkpoint"
CHECKPOINT_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint.

    Attributes:
        state: ``MapElites.state_dict()`` at the time of saving.
        config: the run's configuration as plain data (``RunConfig.to_dict()`` for ``run_qd``).
        fingerprint: the task fingerprint the run was made with
            (:func:`qdtraj_maniskill.runs.fingerprint.task_fingerprint`); ``None`` in checkpoints
            written before fingerprints existed.
    """

    state: dict
    config: dict
    fingerprint: dict | None = None

    @property
    def generation(self) -> int:
        """Generations done when the checkpoint was written."""
        return int(self.state["generation"])


def save_checkpoint(
    path: str | os.PathLike, *, algorithm: MapElites, config: Mapping, fingerprint: Mapping | None = None
) -> Path:
    """Writes the state of ``algorithm``, ``config`` and ``fingerprint`` to ``path`` atomically.

    File format: ``torch.save`` of ``{"format": CHECKPOINT_FORMAT, "version":
    CHECKPOINT_FORMAT_VERSION, "state": algorithm.state_dict(), "config": dict(config),
    "fingerprint": fingerprint}``; ``config`` and ``fingerprint`` must hold only plain data (str,
    numbers, bools, None, lists, dicts).

    Returns:
        ``path`` as a ``Path``.
    """
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_FORMAT_VERSION,
        "state": algorithm.state_dict(),
        "config": dict(config),
        "fingerprint": None if fingerprint is None else dict(fingerprint),
    }
    return atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Reads a checkpoint written by :func:`save_checkpoint` (``weights_only`` loading).

    Raises:
        MissingFileError: no file at ``path`` (a ``FileNotFoundError``).
        CorruptFileError: the file is a directory, empty, truncated, not a torch file, not a
            checkpoint, of an unsupported version, or lacks a field (the message says which).
    """
    what = "qdtraj checkpoint"
    payload = load_torch_file(path, what=what)
    if not isinstance(payload, Mapping) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CorruptFileError(f"{path}: not a {what} (a torch file of another kind)")
    if payload.get("version") != CHECKPOINT_FORMAT_VERSION:
        raise CorruptFileError(
            f"{path}: unsupported checkpoint version {payload.get('version')!r} (this code reads "
            f"{CHECKPOINT_FORMAT_VERSION})"
        )
    require_fields(payload, ("state", "config"), path=path, what=what)
    require_fields(
        payload["state"],
        ("format", "archive", "generator_state", "generation", "evaluations", "history"),
        path=path,
        what=f"{what} state",
    )
    if not isinstance(payload["config"], Mapping):
        raise CorruptFileError(
            f"{path}: not a complete {what}: its config is a {type(payload['config']).__name__}, not a mapping"
        )
    return Checkpoint(state=payload["state"], config=payload["config"], fingerprint=payload.get("fingerprint"))


def resume(algorithm: MapElites, checkpoint: Checkpoint | str | os.PathLike) -> Checkpoint:
    """Restores ``algorithm`` to the state of ``checkpoint`` (a loaded one or a path).

    Returns:
        The checkpoint used.

    Raises:
        QDInputError: see :func:`load_checkpoint` and :meth:`MapElites.load_state_dict`.
    """
    if not isinstance(checkpoint, Checkpoint):
        checkpoint = load_checkpoint(checkpoint)
    algorithm.load_state_dict(checkpoint.state)
    return checkpoint


class PeriodicCheckpoint:
    """A ``MapElites.run`` callback that saves a checkpoint every ``every`` generations.

    Args:
        path: the checkpoint file (replaced each time).
        every: save after generations ``every, 2 * every, ...`` (counted from the run's start,
            so a resumed run keeps the same schedule), ``>= 1``.
        config: the run's configuration, stored with each checkpoint.
        fingerprint: the run's task fingerprint, stored with each checkpoint.

    Raises:
        QDInputError: ``every < 1``.
    """

    def __init__(
        self, *, path: str | os.PathLike, every: int, config: Mapping, fingerprint: Mapping | None = None
    ) -> None:
        self.path = Path(path)
        self.every = check_int(every, name="every", minimum=1)
        self.config = dict(config)
        self.fingerprint = fingerprint

    def __call__(self, algorithm: MapElites, metrics: GenerationMetrics) -> None:
        if algorithm.generation % self.every == 0:
            save_checkpoint(self.path, algorithm=algorithm, config=self.config, fingerprint=self.fingerprint)
