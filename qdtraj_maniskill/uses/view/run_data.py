"""A ``qdtraj run`` folder as the viewer reads it: its settings, its task, its archive, its summary
and its replay logs, without torch or the simulator.

The task is the one the run searched: ``summary.json``'s ``task_info`` (the task resolved when the
run started) where its object files are still in place, else the run's task reference resolved
again as ``qdtraj replay`` resolves it (``config.yaml``'s ``task`` and ``partnet_dir``). With
``partnet_dir`` given, a PartNet-Mobility object is looked up in that folder instead: the way to
open a run whose dataset folder moved.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.partnet import PARTNET_URDF, describe_object, partnet_urdf
from qdtraj_maniskill.runs.config import RunConfig
from qdtraj_maniskill.runs.fingerprint import file_sha256
from qdtraj_maniskill.tasks import ActivationTask, TaskError, URDFError
from qdtraj_maniskill.uses.settings import REPLAY_VARIANTS

from .archive_arrays import ArchiveArrays, read_archive_arrays

CONFIG_FILE = "config.yaml"
ARCHIVE_FILE = "archive.pt"
SUMMARY_FILE = "summary.json"
CHECKPOINT_FILE = "checkpoint.pt"


class ViewInputError(QDTrajError, ValueError):
    """A folder ``qdtraj view`` cannot show (the message says why and what to do)."""


@dataclass(frozen=True)
class ReplayResult:
    """One elite's replay from a ``replay_<variant>.jsonl`` log of ``qdtraj replay``.

    Attributes:
        variant: ``joint`` or ``ee``.
        fitness: the replay's fitness.
        final_success: the env's success after the last step.
        trajectory: ``[T + 1, 7]`` replayed TCP poses, object frame.
    """

    variant: str
    fitness: float
    final_success: bool
    trajectory: np.ndarray


@dataclass(frozen=True)
class ViewRun:
    """A run folder, read (module docstring).

    Attributes:
        path: the folder.
        config: its ``config.yaml``.
        task: the task it searched.
        archive: its ``archive.pt``.
        summary: its ``summary.json``; empty when there is none.
        replays: per replay variant, the replayed elites by start pose (the genotype's seven
            floats); empty without replay logs.
    """

    path: Path
    config: RunConfig
    task: ActivationTask
    archive: ArchiveArrays
    summary: dict = field(default_factory=dict)
    replays: dict[str, dict[tuple[float, ...], ReplayResult]] = field(default_factory=dict)

    def replays_of(self, row: int) -> list[ReplayResult]:
        """The replays of archive row ``row`` (one per variant that replayed it)."""
        key = tuple(self.archive.genotype[row].tolist())
        return [rows[key] for rows in self.replays.values() if key in rows]


def is_run_folder(path: Path) -> bool:
    """``path`` holds a finished run's ``archive.pt`` and ``config.yaml``."""
    return (path / ARCHIVE_FILE).is_file() and (path / CONFIG_FILE).is_file()


def check_run_folder(path: Path) -> None:
    """Raises :class:`ViewInputError` unless ``path`` is a finished run's folder, saying what it is instead."""
    if not path.exists():
        raise ViewInputError(f"{path}: no such folder")
    if not path.is_dir():
        raise ViewInputError(
            f"{path}: not a folder; give a qdtraj run folder (archive.pt, config.yaml) or a suite folder"
        )
    if is_run_folder(path):
        return
    if (path / CHECKPOINT_FILE).is_file():
        raise ViewInputError(
            f"{path}: the run has not finished (a checkpoint, no {ARCHIVE_FILE} yet); "
            f"view it when qdtraj run has written {ARCHIVE_FILE}"
        )
    raise ViewInputError(
        f"{path}: not a qdtraj run folder (no {ARCHIVE_FILE} and {CONFIG_FILE}) "
        "nor a suite folder (no run folders inside)"
    )


def load_view_run(path: str | os.PathLike, *, partnet_dir: str | os.PathLike | None = None) -> ViewRun:
    """Reads a run folder for the viewer.

    Args:
        path: a ``qdtraj run`` output folder.
        partnet_dir: where the PartNet-Mobility objects are now, when the run's folder moved.

    Raises:
        ViewInputError: not a finished run's folder, or its object files are missing (the
            message names the missing path and says that ``--partnet-dir`` finds them elsewhere).
        CorruptFileError, ConfigError: a damaged ``archive.pt``, ``config.yaml`` or ``summary.json``.
    """
    path = Path(path)
    check_run_folder(path)
    config = RunConfig.load_yaml(path / CONFIG_FILE)
    summary = _read_summary(path / SUMMARY_FILE)
    task = _run_task(path, config, summary, partnet_dir)
    archive_path = path / ARCHIVE_FILE
    return ViewRun(
        path=path,
        config=config,
        task=task,
        archive=read_archive_arrays(archive_path),
        summary=summary,
        replays=_read_replays(path, archive_path),
    )


def _read_summary(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise CorruptFileError(f"{path}: not valid JSON") from None
    return summary if isinstance(summary, dict) else {}


def _run_task(path: Path, config: RunConfig, summary: dict, partnet_dir: str | os.PathLike | None) -> ActivationTask:
    """The task the run searched (module docstring)."""
    recorded = None
    if isinstance(summary.get("task_info"), dict):
        try:
            recorded = ActivationTask.from_dict(summary["task_info"])
        except TaskError:
            recorded = None
    missing: URDFError | TaskError | None = None
    if recorded is not None:
        if partnet_dir is not None and Path(recorded.urdf_path).name == PARTNET_URDF:
            try:
                moved = partnet_urdf(Path(recorded.urdf_path).parent.name, partnet_dir)
                describe_object(moved)
                return ActivationTask.from_dict({**recorded.to_dict(), "urdf_path": str(moved)})
            except URDFError as error:
                raise ViewInputError(f"{path}: {error}") from None
        try:
            describe_object(recorded.urdf_path)
            return recorded
        except URDFError as error:
            missing = error
    try:
        # The run's own settings (its remedies included), only the object folder overridden.
        return (config if partnet_dir is None else config.replace(partnet_dir=str(partnet_dir))).load_task()
    except (URDFError, TaskError) as error:
        reason = missing if missing is not None else error
        raise ViewInputError(
            f"{path}: the run's object files are not where the run found them ({reason}); "
            "if they moved, pass --partnet-dir DIR (the folder that now holds the PartNet-Mobility objects)"
        ) from None


def _read_replays(path: Path, archive_path: Path) -> dict[str, dict[tuple[float, ...], ReplayResult]]:
    """The rows of each ``replay_<variant>.jsonl`` written for this archive, read only."""
    replays: dict[str, dict[tuple[float, ...], ReplayResult]] = {}
    digest = None
    for variant in REPLAY_VARIANTS:
        log = path / f"replay_{variant}.jsonl"
        if not log.is_file():
            continue
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
        try:
            header = json.loads(lines[0]) if lines else {}
        except ValueError:
            continue
        digest = digest or file_sha256(archive_path)
        if not isinstance(header, dict) or header.get("archive_sha256") != digest or header.get("variant") != variant:
            continue  # written for another archive (the run was extended since): not these elites
        rows = {}
        for line in lines[1:]:
            try:
                row = json.loads(line)
                rows[tuple(float(v) for v in row["genotype"])] = ReplayResult(
                    variant=variant,
                    fitness=float(row["fitness"]),
                    final_success=bool(row["final_success"]),
                    trajectory=np.asarray(row["trajectory"], dtype=np.float32),
                )
            except (ValueError, KeyError, TypeError):
                break  # a line cut by a kill
        replays[variant] = rows
    return replays
