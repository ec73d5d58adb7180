"""Replaying elites into episode parts: one folder per replayed elite, written whole or not at all.

A part is ``PARTS/<task>/<index>/`` holding the ``trajectory.h5`` / ``trajectory.json`` that
ManiSkill's ``RecordEpisode`` writes for the one episode (as ``qdtraj export`` writes them) and
``outcome.json`` (the replay's fitness and success, the control frequency). It is recorded into a
staging folder next to it and renamed into place when complete, so a killed build leaves whole
parts and, at most, staging folders that the next build removes; a part that exists is never
replayed again.

Workers run :func:`replay_into_parts` in separate processes (spawned: each builds its own env,
kept for the next job of the same run).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

from qdtraj_maniskill.runs.layout import load_run
from qdtraj_maniskill.uses.export import dataset_recorder
from qdtraj_maniskill.uses.replay import ENV_ID, replay_env_kwargs, replay_episode, successful_recordings

OUTCOME_FILE = "outcome.json"
STAGING_SUFFIX = ".staging"


@dataclass(frozen=True)
class ReplayJob:
    """Elites of one run to replay into parts (picklable: it goes to a worker process).

    Attributes:
        run_dir: the run folder.
        task_dir: the task's parts folder.
        indices: indices into the run's successful elites (``successful_recordings`` order).
        control_mode, obs_mode: the episodes' actions and observations.
        accept_version_change: passed to ``load_run``.
    """

    run_dir: str
    task_dir: str
    indices: tuple[int, ...]
    control_mode: str
    obs_mode: str
    accept_version_change: bool = False


class KeepOpen(gym.Wrapper):
    """An env wrapper whose ``close`` leaves the env open: one ``RecordEpisode`` per episode, each
    closed (its files finished) after its episode, around one env built once per job."""

    def close(self):
        pass


def part_path(task_dir: str | os.PathLike, index: int) -> Path:
    return Path(task_dir) / f"{index:06d}"


def read_outcome(part: Path) -> dict:
    return json.loads((part / OUTCOME_FILE).read_text(encoding="utf-8"))


def remove_staging(task_dir: Path) -> None:
    """Removes the staging folders a killed build left in ``task_dir``."""
    for staging in task_dir.glob(f"*{STAGING_SUFFIX}"):
        shutil.rmtree(staging, ignore_errors=True)


def worker_init() -> None:
    """A replay worker's start: one torch thread (the env's tensors are small; threads of several
    workers on shared cores spin against each other)."""
    import torch

    torch.set_num_threads(1)


_cache: dict = {}
"""This process's last run, its elites and its replay env, kept between jobs of the same run
(a worker takes the jobs of one run one after another; building the env is the slow part)."""


def _run_and_env(job: ReplayJob):
    key = (job.run_dir, job.control_mode, job.obs_mode, job.accept_version_change)
    if _cache.get("key") != key:
        close_cached()
        run = load_run(job.run_dir, accept_version_change=job.accept_version_change, action="build a dataset from")
        env = gym.make(ENV_ID, **replay_env_kwargs(run, job.control_mode, job.obs_mode), render_backend="none")
        _cache.update(key=key, run=run, recordings=successful_recordings(run), env=env)
    return _cache["run"], _cache["recordings"], _cache["env"]


def close_cached() -> None:
    """Closes the env :func:`replay_into_parts` keeps, if any."""
    env = _cache.pop("env", None)
    _cache.clear()
    if env is not None:
        env.close()


def replay_into_parts(job: ReplayJob) -> list[tuple[int, dict]]:
    """Replays ``job``'s elites that have no part yet, each into its part; returns ``(index, outcome)``
    for every index of the job, read from the parts."""
    task_dir = Path(job.task_dir)
    todo = [i for i in job.indices if not part_path(task_dir, i).is_dir()]
    if todo:
        run, recordings, env = _run_and_env(job)
        control_freq = int(env.unwrapped.control_freq)
        for index in todo:
            part = part_path(task_dir, index)
            staging = part.with_name(part.name + STAGING_SUFFIX)
            shutil.rmtree(staging, ignore_errors=True)
            recorder = dataset_recorder(KeepOpen(env), staging)
            outcome = replay_episode(recorder, recordings, index, seed=run.config.seed)
            recorder.flush_trajectory()
            recorder.close()
            record = {
                "index": index,
                "genotype": recordings.genotype[index].tolist(),
                "cell_index": recordings.cell_index[index].tolist(),
                "archive_fitness": float(recordings.fitness[index]),
                "replay_fitness": outcome.fitness,
                "replay_success": outcome.success,
                "final_success": outcome.final_success,
                "control_freq": control_freq,
            }
            (staging / OUTCOME_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
            os.replace(staging, part)
    return [(i, read_outcome(part_path(task_dir, i))) for i in job.indices]
