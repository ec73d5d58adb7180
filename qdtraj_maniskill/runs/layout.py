"""The files of a run folder, and a finished run loaded from one.

A ``qdtraj run`` output folder holds (every file written atomically):

* ``config.yaml``: the run's settings (:class:`~qdtraj_maniskill.runs.config.RunConfig`).
* ``checkpoint.pt``: the run's state every ``checkpoint_every`` generations and at the end
  (``qdtraj_maniskill.qd.checkpoint``); ``qdtraj run --resume`` continues from it.
* ``history.csv``: one row of generation metrics per generation, appended after each.
* ``archive.pt``: the final archive (``GridArchive.load``).
* ``summary.json``: final archive statistics, counts, timings, grid, task and configuration.
* ``archive_3d.png``, ``filling_curve.png``: the archive's pictures (``experiments/plots.py``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from qdtraj_maniskill.core.errors import PathNotFoundError
from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.runs.config import ConfigError, RunConfig
from qdtraj_maniskill.runs.fingerprint import check_run_record, evaluated_interaction, task_fingerprint
from qdtraj_maniskill.tasks import ActivationTask

CONFIG_FILE = "config.yaml"
CHECKPOINT_FILE = "checkpoint.pt"
HISTORY_FILE = "history.csv"
ARCHIVE_FILE = "archive.pt"
SUMMARY_FILE = "summary.json"
ARCHIVE_PLOT_FILE = "archive_3d.png"
FILLING_PLOT_FILE = "filling_curve.png"


@dataclass(frozen=True)
class RunFolder:
    """A finished ``qdtraj run`` output folder, loaded.

    Attributes:
        path: the folder.
        config: its ``config.yaml``.
        task: the resolved activation task.
        archive: its ``archive.pt``.
    """

    path: Path
    config: RunConfig
    task: ActivationTask
    archive: GridArchive

    @property
    def task_kwarg(self) -> str | dict:
        """The env's ``task`` kwarg: the run's reference, or the resolved task where that needs a
        PartNet folder the reference alone does not name or the run turned the loader's remedies
        off (the env loads a reference with them). Both are JSON-serialisable."""
        if self.config.partnet_dir is None and self.config.remedies == "auto":
            return self.config.task
        return self.task.to_dict()


def load_run(run_dir: str | os.PathLike, *, accept_version_change: bool = False, action: str = "replay") -> RunFolder:
    """Loads a finished ``qdtraj run`` folder, checked as ``qdtraj run --resume`` checks one
    (:func:`~qdtraj_maniskill.runs.fingerprint.check_run_record`): its ``config.yaml`` holds the
    settings its ``summary.json`` records, the task they name has the fingerprint the run was
    made with, and ``archive.pt`` is the archive the run wrote.

    Args:
        run_dir: the run folder.
        accept_version_change: let a run made with other package versions pass (nothing else may).
        action: what the caller does with the run (``"replay"``, ``"export"``, ``"deploy"``), for messages.

    Raises:
        PathNotFoundError: the folder, its ``archive.pt``, ``config.yaml`` or ``summary.json`` is missing.
        CorruptFileError: a file cannot be read, or ``archive.pt`` is not the one the run wrote.
        ConfigError: the config is invalid, or differs from the settings the run recorded.
        FingerprintMismatchError: the task or settings changed since the run was made.
        TaskError, URDFError: its task no longer resolves.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise PathNotFoundError(f"{path}: no such run folder")
    for name in (ARCHIVE_FILE, CONFIG_FILE, SUMMARY_FILE):
        if (path / name).exists() and not (path / name).is_file():
            raise CorruptFileError(f"{path / name}: is a folder or a device, not the run's {name}")
    for name in (ARCHIVE_FILE, CONFIG_FILE):
        if not (path / name).is_file():
            raise PathNotFoundError(f"{path} holds no {name}: not the folder of a finished qdtraj run")
    if not (path / SUMMARY_FILE).is_file():
        raise PathNotFoundError(
            f"{path} holds no {SUMMARY_FILE}: not the folder of a finished qdtraj run "
            f"(an interrupted run finishes with `qdtraj run --resume {path}`)"
        )
    summary = read_summary_file(path / SUMMARY_FILE)
    config = RunConfig.load_yaml(path / CONFIG_FILE)
    if isinstance(summary.get("config"), dict):
        recorded = RunConfig.from_stored(summary["config"])
        differences = recorded.fixed_settings_differing_from(config, task_by_content=True)
        if differences:
            listed = ", ".join(f"{name} ({before!r} -> {after!r})" for name, before, after in differences)
            differs = f"its {CONFIG_FILE} differs from the settings the run was made with"
            raise ConfigError(f"cannot {action} {path}: {differs}: {listed}")
    task = config.load_task()
    interaction = evaluated_interaction(task, config.interaction)
    current = task_fingerprint(task, robot=config.robot, interaction=interaction, sim_backend=config.sim_backend)
    # Loaded before its digest is compared: a damaged file is named for what is wrong with it.
    archive = GridArchive.load(path / ARCHIVE_FILE)
    check_run_record(
        summary, current, run_dir=path, archive_path=path / ARCHIVE_FILE, action=action,
        accept_version_change=accept_version_change,
    )  # fmt: skip
    return RunFolder(path=path, config=config, task=task, archive=archive)


def read_summary_file(path: Path) -> dict:
    """A run's ``summary.json``.

    Raises:
        CorruptFileError: not UTF-8 JSON holding a mapping.
    """
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise CorruptFileError(f"{path}: not valid JSON (a run's summary expected)") from None
    if not isinstance(summary, dict):
        raise CorruptFileError(f"{path}: holds a {type(summary).__name__}, not a run's summary")
    return summary
