"""The sources of a dataset: run folders and suite folders, resolved into the runs they hold.

A run folder holds a finished ``qdtraj run`` (``archive.pt``, ``config.yaml``, ``summary.json``);
a suite folder holds ``suite_results.csv`` and one run folder per task (its ``run_dir`` column,
relative to the suite folder). A suite's tasks that did not run, or whose archive holds no
successful elite, add nothing; a folder that is neither is refused.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.runs.layout import ARCHIVE_FILE, CONFIG_FILE, RunFolder, load_run
from qdtraj_maniskill.tasks import ActivationTask
from qdtraj_maniskill.uses.replay import ReplayInputError

SUITE_RESULTS_FILE = "suite_results.csv"
"""The results table a ``qdtraj suite`` folder holds (``experiments.suite`` writes it)."""


class DatasetInputError(ReplayInputError):
    """A source, option or output folder a dataset cannot be built from or into (the message says why)."""


@dataclass(frozen=True)
class SourceRun:
    """One run a dataset draws episodes from.

    Attributes:
        run: the loaded run folder.
        source: the source (run or suite folder) it came from, as given.
    """

    run: RunFolder
    source: str

    @property
    def task_name(self) -> str:
        return self.run.task.name

    @property
    def robot(self) -> str:
        return self.run.config.robot


def is_run_folder(path: Path) -> bool:
    """``path`` holds a run's ``archive.pt`` and ``config.yaml``."""
    return (path / ARCHIVE_FILE).is_file() and (path / CONFIG_FILE).is_file()


def suite_run_folders(suite: Path) -> list[Path]:
    """The run folders of a suite folder, in ``suite_results.csv``'s order (tasks that ran only)."""
    with open(suite / SUITE_RESULTS_FILE, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    if rows and "run_dir" not in rows[0]:
        raise DatasetInputError(f"{suite / SUITE_RESULTS_FILE}: no run_dir column: not a qdtraj suite's results")
    folders = []
    for row in rows:
        if row.get("status", "ok") != "ok" or not row.get("run_dir"):
            continue
        folder = suite / row["run_dir"]
        if is_run_folder(folder):
            folders.append(folder)
    return folders


def resolve_sources(sources: list[str | os.PathLike], *, accept_version_change: bool = False) -> list[SourceRun]:
    """Every run of ``sources`` with at least one successful elite, in the order given (a suite's in
    its results' order); a run named twice (directly and through its suite) counts once.

    Raises:
        DatasetInputError: no source, a source that is neither a run nor a suite folder, or no run
            with a successful elite in all of them.
        FingerprintMismatchError, CorruptFileError, ConfigError: a run's files do not match (``load_run``).
    """
    if not sources:
        raise DatasetInputError("no source given: name run folders or suite folders")
    runs: list[SourceRun] = []
    seen: set[Path] = set()
    for source in sources:
        path = Path(source)
        if is_run_folder(path):
            folders = [path]
        elif path.is_dir() and (path / SUITE_RESULTS_FILE).is_file():
            folders = suite_run_folders(path)
        else:
            what = "no such folder" if not path.exists() else "neither a qdtraj run folder nor a suite folder"
            raise DatasetInputError(
                f"{path}: {what} (a run folder holds {ARCHIVE_FILE} and {CONFIG_FILE}, a suite folder "
                f"{SUITE_RESULTS_FILE})"
            )
        for folder in folders:
            resolved = folder.resolve()
            if resolved in seen:
                continue
            seen.add(resolved)
            run = load_run(folder, accept_version_change=accept_version_change, action="build a dataset from")
            archive = run.archive
            if archive.num_elites == 0 or int((archive.best(archive.num_elites).success).sum()) == 0:
                continue
            runs.append(SourceRun(run=run, source=str(source)))
    if not runs:
        raise DatasetInputError(
            f"no run of {', '.join(map(str, sources))} holds a successful elite (fitness >= {SUCCESS_THRESHOLD})"
        )
    names: dict[str, Path] = {}
    for source_run in runs:
        other = names.setdefault(source_run.task_name, source_run.run.path)
        if other != source_run.run.path:
            raise DatasetInputError(
                f"two runs of task {source_run.task_name!r} ({other} and {source_run.run.path}): a dataset holds "
                "one run per task"
            )
    return runs


def task_text(task: ActivationTask) -> str:
    """What the task asks, in words: its ``description``, or one made from the direction, the object
    and the part (``"open the microwave door"``)."""
    if task.description.strip():
        return task.description.strip()
    lower = task.joint_limits[0]
    direction = "open" if abs(task.s_target - lower) > abs(task.s_init - lower) else "close"
    thing = split_words(task.category) if task.category else task.object_name or Path(task.urdf_path).stem
    part = (task.moving_link_label or task.moving_link).replace("_", " ")
    return f"{direction} the {thing} {part}".strip()


def split_words(name: str) -> str:
    """``"StorageFurniture"`` -> ``"storage furniture"``."""
    words, word = [], ""
    for char in name:
        if char.isupper() and word and not word[-1].isupper():
            words.append(word)
            word = ""
        word += char
    words.append(word)
    return " ".join(w.lower() for w in words if w).replace("_", " ")
