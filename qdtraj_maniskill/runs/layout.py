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

import os
from dataclasses import dataclass
from pathlib import Path

from qdtraj_maniskill.core.errors import PathNotFoundError
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.runs.config import RunConfig
from qdtraj_maniskill.tasks import ActivationTask, load_task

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
        PartNet folder the reference alone does not name. Both are JSON-serialisable."""
        return self.config.task if self.config.partnet_dir is None else self.task.to_dict()


def load_run(run_dir: str | os.PathLike) -> RunFolder:
    """Loads a run folder written by ``qdtraj run``.

    Raises:
        FileNotFoundError: the folder, its ``archive.pt`` or its ``config.yaml`` is missing.
        ConfigError: the config is invalid.
        TaskError, URDFError: its task no longer resolves.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise PathNotFoundError(f"{path}: no such run folder")
    for name in (ARCHIVE_FILE, CONFIG_FILE):
        if not (path / name).is_file():
            raise PathNotFoundError(f"{path} holds no {name}: not the folder of a finished qdtraj run")
    config = RunConfig.load_yaml(path / CONFIG_FILE)
    task = load_task(config.task, partnet_dir=config.partnet_dir)
    return RunFolder(path=path, config=config, task=task, archive=GridArchive.load(path / ARCHIVE_FILE))
