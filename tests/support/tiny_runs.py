"""Tiny hand-built run folders of the box tasks (the handle genotype and a few moved copies),
for tests that need a finished ``qdtraj run`` folder without running a search."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.experiments.run import RunConfig
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.map_elites import DEFAULT_EXTRA_FIELDS


def make_run(folder: Path, task: str, robot: str, offsets: list[tuple[int, float]]) -> Path:
    """Writes ``folder`` (archive.pt, config.yaml) whose archive holds ``task``'s handle genotype
    moved by each ``(axis, metres)``, evaluated by the env; returns ``folder``."""
    env = gym.make(
        "ArticulationActivation-v0", task=f"experimental_box:{task}", robot_uids=robot, render_backend="none"
    ).unwrapped
    genotypes = handle_genotype(task).repeat(len(offsets), 1)
    for row, (axis, metres) in enumerate(offsets):
        genotypes[row, axis] += metres
    result = EvaluationResult.concatenate([env.evaluate_genotypes(genotypes[i : i + 1]) for i in range(len(offsets))])
    low, high = env.search_region()
    env.close()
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
    folder.mkdir(parents=True)
    archive.save(folder / "archive.pt")
    (folder / "config.yaml").write_text(
        RunConfig(task=f"experimental_box:{task}", robot=robot, out=str(folder)).to_yaml()
    )
    return folder
