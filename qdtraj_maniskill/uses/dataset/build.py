"""``qdtraj dataset``: one training set over the successful elites of many runs and suites.

The build, in order:

1. checks everything it can before writing anything: the options, the output folder (absent,
   empty, or a dataset of the same settings, whose build then continues), the sources
   (:func:`~.sources.resolve_sources`) and, for a LeRobot dataset or a single ManiSkill file,
   that every run has the same robot;
2. writes ``dataset.json`` (the settings) and replays the chosen elites (:mod:`.selection`) in
   ``jobs`` worker processes into episode parts under ``.parts/`` (:mod:`.episodes`), each part
   written whole; parts already there are kept, so a killed build continues where it stopped;
3. writes the formats from the parts in a fixed order (:mod:`.writers`), the card ``README.md``
   (:mod:`.card`), marks ``dataset.json`` complete and removes the parts.

The same sources and settings give the same files, whether the build ran through or was killed
and restarted any number of times.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import shlex
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from tqdm import tqdm

from qdtraj_maniskill.core.errors import PathExistsError
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.envs.rendering import available_render_backend
from qdtraj_maniskill.runs.lock import RunFolderLock, make_output_parent
from qdtraj_maniskill.tasks.fields import is_number
from qdtraj_maniskill.uses.dataset.card import dataset_card
from qdtraj_maniskill.uses.dataset.episodes import (
    ReplayJob,
    close_cached,
    part_path,
    read_outcome,
    remove_staging,
    replay_into_parts,
    worker_init,
)
from qdtraj_maniskill.uses.dataset.selection import candidate_order, kept_indices, next_round
from qdtraj_maniskill.uses.dataset.sources import DatasetInputError, SourceRun, resolve_sources, task_text
from qdtraj_maniskill.uses.dataset.writers import (
    LEROBOT_DIR,
    MANISKILL_DIR,
    DatasetEpisode,
    write_lerobot,
    write_maniskill,
)
from qdtraj_maniskill.uses.replay import check_control_mode, replay_env_kwargs, successful_recordings
from qdtraj_maniskill.uses.settings import (
    DATASET_FORMATS,
    DATASET_MANISKILL_LAYOUTS,
    DATASET_OBS_MODES,
    DEFAULT_CONTROL_MODE,
    DEFAULT_DATASET_OBS_MODE,
)

FORMATS = DATASET_FORMATS
MANISKILL_LAYOUTS = DATASET_MANISKILL_LAYOUTS
SETTINGS_FILE = "dataset.json"
CARD_FILE = "README.md"
PARTS_DIR = ".parts"
MAX_CHUNK = 8
"""Episodes a worker replays per job at most (a job builds one env; smaller jobs balance the workers)."""


@dataclass(frozen=True)
class DatasetReport:
    """What :func:`build_dataset` wrote.

    Attributes:
        out_dir: the dataset folder.
        tasks: tasks with at least one episode.
        episodes: episodes in the dataset; ``frames``: their control steps.
        replayed: elites replayed (this build and earlier interrupted ones).
        replay_successes: replays reaching fitness >= ``SUCCESS_THRESHOLD``.
        resumed_parts: episodes found already replayed when this build started.
        seconds: this build's wall time.
        files: the dataset's files, relative to ``out_dir``.
    """

    out_dir: Path
    tasks: int
    episodes: int
    frames: int
    replayed: int
    replay_successes: int
    resumed_parts: int
    seconds: float
    files: tuple[str, ...]

    def to_dict(self) -> dict:
        return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(self).items()}


def dataset_settings(
    sources, *, formats, maniskill_layout, control_mode, obs_mode, min_fitness, per_task, only_replay_successes
) -> dict:
    """The settings a dataset is made with (``dataset.json``): a restart must give the same."""
    return {
        "sources": [str(Path(s).resolve()) for s in sources],
        "formats": list(formats),
        "maniskill_layout": maniskill_layout,
        "control_mode": control_mode,
        "obs_mode": obs_mode,
        "min_fitness": min_fitness,
        "per_task": per_task,
        "only_replay_successes": only_replay_successes,
    }


def check_options(*, formats, maniskill_layout, control_mode, obs_mode, min_fitness, per_task, jobs) -> None:
    """Raises :class:`DatasetInputError` for an option a dataset cannot be built with."""
    if not formats or any(f not in FORMATS for f in formats):
        raise DatasetInputError(f"unknown format in {list(formats)}: one or more of {list(FORMATS)}")
    if maniskill_layout not in MANISKILL_LAYOUTS:
        raise DatasetInputError(f"unknown ManiSkill layout {maniskill_layout!r}: one of {list(MANISKILL_LAYOUTS)}")
    check_control_mode(control_mode)
    if obs_mode not in DATASET_OBS_MODES:
        raise DatasetInputError(f"unknown observation mode {obs_mode!r}: one of {list(DATASET_OBS_MODES)}")
    if min_fitness is not None and not (is_number(min_fitness) and math.isfinite(min_fitness)):
        raise DatasetInputError(f"min_fitness must be a finite number or None, got {min_fitness!r}")
    for name, value in (("per_task", per_task), ("jobs", jobs)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise DatasetInputError(f"{name} must be a positive integer or None, got {value!r}")


def check_output(out: Path, settings: dict) -> dict | None:
    """The output folder's ``dataset.json`` when it is a dataset of ``settings`` (``None``: absent or empty).

    Raises:
        PathExistsError: ``out`` is a file, a dangling link, or a non-empty folder that is not a
            dataset of the same settings (the differing settings named).
    """
    if out.is_symlink() and not out.exists():
        raise PathExistsError(f"{out} is a symbolic link to {os.readlink(out)}, which does not exist")
    if not out.exists():
        return None
    if not out.is_dir():
        raise PathExistsError(f"{out} exists and is not a folder: choose another output folder")
    if not any(out.iterdir()):
        return None
    try:
        record = json.loads((out / SETTINGS_FILE).read_text(encoding="utf-8"))
        recorded = record["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        raise PathExistsError(
            f"{out} exists, is not empty and is not a qdtraj dataset (no readable {SETTINGS_FILE}): choose another "
            "output folder"
        ) from None
    differing = [key for key in sorted(set(settings) | set(recorded)) if settings.get(key) != recorded.get(key)]
    if differing:
        listed = ", ".join(f"{key} ({recorded.get(key)!r} there, {settings.get(key)!r} now)" for key in differing)
        raise PathExistsError(f"{out} is a dataset of other settings: {listed}: choose another output folder")
    return record


def check_one_robot(runs: list[SourceRun], why: str) -> None:
    robots: dict[str, list[str]] = {}
    for source_run in runs:
        robots.setdefault(source_run.robot, []).append(source_run.task_name)
    if len(robots) > 1:
        listed = "; ".join(f"{robot}: {', '.join(tasks)}" for robot, tasks in robots.items())
        raise DatasetInputError(f"runs of different robots cannot share {why}: {listed}")


def build_dataset(
    sources: list[str | os.PathLike],
    out: str | os.PathLike,
    *,
    formats: tuple[str, ...] = FORMATS,
    maniskill_layout: str = "per-task",
    control_mode: str = DEFAULT_CONTROL_MODE,
    obs_mode: str = DEFAULT_DATASET_OBS_MODE,
    min_fitness: float | None = None,
    per_task: int | None = None,
    only_replay_successes: bool = True,
    jobs: int | None = None,
    progress: bool = False,
    accept_version_change: bool = False,
    command: str | None = None,
) -> DatasetReport:
    """Builds (or continues building) the dataset ``out`` from ``sources`` (module docstring).

    Args:
        sources: run folders and suite folders.
        out: the dataset folder: absent, empty, or a dataset of the same settings.
        formats: ``"maniskill"`` and/or ``"lerobot"``.
        maniskill_layout: ``"per-task"`` (one h5 + json per task) or ``"single"`` (one for all).
        control_mode: the actions' (``pd_joint_pos`` or ``pd_ee_delta_pose``).
        obs_mode: ``"state_dict"`` or ``"state"``.
        min_fitness: take only elites at or above this archive fitness.
        per_task: at most this many episodes per task, spread over the start poses.
        only_replay_successes: keep only episodes whose replay reaches fitness >= 0.65.
        jobs: worker processes (default: one per core).
        progress: a tqdm bar on stderr.
        accept_version_change: read runs made with other package versions.
        command: the command line for the card (default: this process's).

    Raises:
        DatasetInputError: a bad option or source, runs of different robots where one is needed,
            or no episode left to write.
        PathExistsError: ``out`` is not a place for this dataset (:func:`check_output`).
        RunLockedError: another build writes ``out``.
    """
    started = time.perf_counter()
    formats = tuple(formats)
    check_options(
        formats=formats, maniskill_layout=maniskill_layout, control_mode=control_mode, obs_mode=obs_mode,
        min_fitness=min_fitness, per_task=per_task, jobs=jobs,
    )  # fmt: skip
    out = Path(out)
    settings = dataset_settings(
        sources, formats=formats, maniskill_layout=maniskill_layout, control_mode=control_mode, obs_mode=obs_mode,
        min_fitness=min_fitness, per_task=per_task, only_replay_successes=only_replay_successes,
    )  # fmt: skip
    record = check_output(out, settings)
    runs = resolve_sources(list(sources), accept_version_change=accept_version_change)
    if "lerobot" in formats:
        check_one_robot(runs, "one LeRobot dataset (its state and action have one size): build one per robot")
    if "maniskill" in formats and maniskill_layout == "single":
        check_one_robot(runs, "one ManiSkill file: use the per-task layout")
    if record is not None and record.get("complete"):
        done = record["report"]
        return DatasetReport(
            out_dir=out, tasks=done["tasks"], episodes=done["episodes"], frames=done["frames"],
            replayed=done["replayed"], replay_successes=done["replay_successes"], resumed_parts=done["episodes"],
            seconds=time.perf_counter() - started, files=tuple(done["files"]),
        )  # fmt: skip

    created = not out.exists()
    make_output_parent(out)
    out.mkdir(exist_ok=True)
    with RunFolderLock(out, purpose="qdtraj dataset") as lock:
        try:
            report = _build_locked(
                runs, out, settings, jobs=jobs or os.cpu_count() or 1, progress=progress,
                accept_version_change=accept_version_change,
                command=command or shlex.join(["qdtraj", *sys.argv[1:]]), started=started,
            )  # fmt: skip
        except DatasetInputError:
            if record is None:
                _remove_unfinished(out)
            raise
        finally:
            lock.release()
            lock.path.unlink(missing_ok=True)
            if created and not any(out.iterdir()):
                out.rmdir()
    return report


def _remove_unfinished(out: Path) -> None:
    """Takes back what a build that ends without an episode wrote into a folder it found absent or
    empty, so the error leaves no half dataset behind (a restart would end the same way)."""
    shutil.rmtree(out / PARTS_DIR, ignore_errors=True)
    (out / SETTINGS_FILE).unlink(missing_ok=True)


def _write_settings(out: Path, settings: dict, *, complete: bool, report: dict | None = None) -> None:
    record = {"format": "qdtraj-dataset/1", "settings": settings, "complete": complete}
    if report is not None:
        record["report"] = report
    tmp = out / f".{SETTINGS_FILE}.tmp"
    tmp.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out / SETTINGS_FILE)


def _build_locked(runs, out, settings, *, jobs, progress, accept_version_change, command, started) -> DatasetReport:
    _write_settings(out, settings, complete=False)
    parts = out / PARTS_DIR
    per_task, keep_failures = settings["per_task"], not settings["only_replay_successes"]
    orders, outcomes = [], []
    resumed = 0
    for source_run in runs:
        task_dir = parts / source_run.task_name
        task_dir.mkdir(parents=True, exist_ok=True)
        remove_staging(task_dir)
        recordings = successful_recordings(source_run.run, purpose="build a dataset from")
        orders.append(candidate_order(recordings, min_fitness=settings["min_fitness"], per_task=per_task))
        found = {}
        for index in orders[-1]:
            if part_path(task_dir, index).is_dir():
                found[index] = read_outcome(part_path(task_dir, index))
        resumed += len(found)
        outcomes.append(found)

    def kept(outcome: dict) -> bool:
        return keep_failures or bool(outcome["replay_success"])

    executor = None
    bar = tqdm(disable=not progress, desc="dataset", unit="episode", initial=resumed)
    try:
        while True:
            pending = [
                (r, next_round(orders[r], {i: kept(o) for i, o in outcomes[r].items()}, per_task=per_task,
                               keep_failures=keep_failures))
                for r in range(len(runs))
            ]  # fmt: skip
            pending = [(r, indices) for r, indices in pending if indices]
            if not pending:
                break
            total = sum(len(indices) for _, indices in pending)
            chunk = max(1, min(MAX_CHUNK, math.ceil(total / (2 * jobs))))
            work = [
                (r, ReplayJob(
                    run_dir=str(runs[r].run.path), task_dir=str(parts / runs[r].task_name),
                    indices=tuple(indices[k : k + chunk]), control_mode=settings["control_mode"],
                    obs_mode=settings["obs_mode"], accept_version_change=accept_version_change,
                ))
                for r, indices in pending
                for k in range(0, len(indices), chunk)
            ]  # fmt: skip
            bar.total = resumed + sum(len(o) for o in outcomes) - resumed + total
            if jobs == 1 or len(work) == 1:
                results = ((r, replay_into_parts(job)) for r, job in work)
            else:
                if executor is None:
                    executor = ProcessPoolExecutor(
                        max_workers=jobs, mp_context=multiprocessing.get_context("spawn"), initializer=worker_init
                    )
                futures = [(r, executor.submit(replay_into_parts, job)) for r, job in work]
                results = ((r, future.result()) for r, future in futures)
            for r, done in results:
                outcomes[r].update(dict(done))
                bar.update(len(done))
    finally:
        bar.close()
        close_cached()
        if executor is not None:
            executor.shutdown(cancel_futures=True)

    episodes: list[DatasetEpisode] = []
    tasks = []
    for r, source_run in enumerate(runs):
        run = source_run.run
        chosen = kept_indices(orders[r], {i: kept(o) for i, o in outcomes[r].items()}, per_task=per_task)
        text = task_text(run.task)
        env_kwargs = replay_env_kwargs(run, settings["control_mode"], settings["obs_mode"])
        members = [
            DatasetEpisode(
                part=part_path(parts / source_run.task_name, i), task_name=source_run.task_name, task_text=text,
                object_id=run.task.object_name, robot=source_run.robot, control_mode=settings["control_mode"],
                source_run=str(run.path.resolve()), outcome=outcomes[r][i], env_kwargs=env_kwargs,
            )
            for i in chosen
        ]  # fmt: skip
        episodes += members
        successes = sum(bool(o["replay_success"]) for o in outcomes[r].values())
        tasks.append({
            "task_name": source_run.task_name, "task_text": text, "object_id": run.task.object_name,
            "robot": source_run.robot, "source_run": str(run.path.resolve()), "candidates": len(orders[r]),
            "replayed": len(outcomes[r]), "replay_successes": successes, "episodes": len(members),
            "frames": len(members) * _steps(chosen, parts / source_run.task_name),
        })  # fmt: skip
    if not episodes:
        raise DatasetInputError(
            f"no replay of the chosen elites reached fitness >= {SUCCESS_THRESHOLD}: no episode to write"
        )

    files = []
    if "maniskill" in settings["formats"]:
        source_desc = (
            "QDTraj archive elites, each replayed robot-driven with the object joint passive: the stiff robot follows "
            f"the recorded {'joint path' if settings['control_mode'] == 'pd_joint_pos' else 'TCP path'} in "
            f"{settings['control_mode']}."
        )
        for path in write_maniskill(episodes, out, layout=settings["maniskill_layout"], source_desc=source_desc):
            files += [f"{MANISKILL_DIR}/{path.name}", f"{MANISKILL_DIR}/{path.with_suffix('.json').name}"]
    if "lerobot" in settings["formats"]:
        write_lerobot(episodes, out, robot_type=episodes[0].robot)
        files.append(f"{LEROBOT_DIR}/")
    backend = available_render_backend()
    images_reason = (
        "No render device here (no CUDA device and no Vulkan driver SAPIEN can use), so nothing can be rendered."
        if backend == "none"
        else f"A render device exists ({backend}), but this build records state observations only."
    )
    card = dataset_card(
        episodes, tasks, settings=settings, command=command, images_reason=images_reason,
        files=[*files, SETTINGS_FILE],
    )  # fmt: skip
    (out / f".{CARD_FILE}.tmp").write_text(card, encoding="utf-8")
    os.replace(out / f".{CARD_FILE}.tmp", out / CARD_FILE)
    summary = {
        "tasks": sum(1 for t in tasks if t["episodes"]),
        "episodes": len(episodes),
        "frames": sum(t["frames"] for t in tasks),
        "replayed": sum(t["replayed"] for t in tasks),
        "replay_successes": sum(t["replay_successes"] for t in tasks),
        "files": tuple([*files, CARD_FILE, SETTINGS_FILE]),
    }
    _write_settings(
        out, settings, complete=True, report={**summary, "files": list(summary["files"]), "per_task": tasks}
    )
    shutil.rmtree(parts, ignore_errors=True)
    return DatasetReport(out_dir=out, resumed_parts=resumed, seconds=time.perf_counter() - started, **summary)


def _steps(chosen: list[int], task_dir: Path) -> int:
    """Control steps per episode of one task (its schedule's, the same for every episode)."""
    if not chosen:
        return 0
    import h5py

    with h5py.File(part_path(task_dir, chosen[0]) / "trajectory.h5", "r") as f:
        return int(f["traj_0/actions"].shape[0])
