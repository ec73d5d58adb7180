"""Tiny hand-built run folders of the box tasks (the handle genotype and a few moved copies),
for tests that need a finished ``qdtraj run`` folder without running a search."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.experiments.run import RunConfig
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.map_elites import DEFAULT_EXTRA_FIELDS
from qdtraj_maniskill.runs.fingerprint import ARCHIVE_DIGEST_KEY, file_sha256, task_fingerprint
from qdtraj_maniskill.tasks import load_task


def write_run_record(folder: Path, config: RunConfig) -> None:
    """Writes ``folder``'s config.yaml and a summary.json with what a finished run records for the
    commands that read it (its settings, task fingerprint and archive digest); the archive must
    be in ``folder`` already."""
    (folder / "config.yaml").write_text(config.to_yaml())
    task = load_task(config.task)
    settings = dict(robot=config.robot, interaction=config.interaction, sim_backend=config.sim_backend)
    fingerprint = task_fingerprint(task, **settings)
    record = {
        "task": config.task,
        "robot": config.robot,
        "config": config.to_dict(),
        "fingerprint": fingerprint,
        ARCHIVE_DIGEST_KEY: file_sha256(folder / "archive.pt"),
    }
    (folder / "summary.json").write_text(json.dumps(record, indent=2) + "\n")


def make_run(folder: Path, task: str, robot: str, offsets: list[tuple[int, float]]) -> Path:
    """Writes ``folder`` (archive.pt, config.yaml, summary.json) whose archive holds ``task``'s handle
    genotype moved by each ``(axis, metres)``, evaluated by the env; returns ``folder``."""
    env = gym.make(
        "ArticulationActivation-v0", task=f"experimental_box:{task}", robot_uids=robot, render_backend="none"
    ).unwrapped
    genotypes = handle_genotype(task).repeat(len(offsets), 1)
    for row, (axis, metres) in enumerate(offsets):
        genotypes[row, axis] += metres
    result = EvaluationResult.concatenate([env.evaluate_genotypes(genotypes[i : i + 1]) for i in range(len(offsets))])
    low, high = env.search_region()
    env.close()
    archive = archive_holding(result, low, high)
    folder.mkdir(parents=True)
    archive.save(folder / "archive.pt")
    write_run_record(folder, RunConfig(task=f"experimental_box:{task}", robot=robot, out=str(folder)))
    return folder


def archive_holding(result: EvaluationResult, low, high) -> GridArchive:
    """An archive over the search region ``low``..``high`` holding every row of ``result``."""
    layout = EvaluationResult.layout(result.trajectory.shape[1] - 1, result.qpos.shape[2])
    archive = GridArchive(
        low=low,
        high=high,
        trajectory_shape=layout["trajectory"][0],
        extra_fields={n: layout[n] for n in DEFAULT_EXTRA_FIELDS},
    )
    archive.add_batch(
        result.genotypes,
        result.genotypes[:, :3],
        result.fitness,
        result.grasp_success,
        trajectories=result.trajectory,
        extra={n: getattr(result, n) for n in DEFAULT_EXTRA_FIELDS},
    )
    return archive
