"""Benchmark of ``GridArchive.add_batch``: ``python -m benchmarks.bench_archive``.

Times the insertion of batches of 10,000 random individuals (30 % grasping, uniform fitness)
into a 60 cm cube archive with 1 cm cells (216,000 cells), with and without per-elite
trajectories, and prints the median over repeats for an empty archive and for one already
holding tens of thousands of elites.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from qdtraj_maniskill.core.genotypes import random_genotypes
from qdtraj_maniskill.qd.archive import GridArchive

REGION_HALF_WIDTH = 0.3


def time_add_batch(*, batch_size: int, repeats: int, prefill_batches: int, trajectory_steps: int, seed: int) -> float:
    """Median seconds of one ``add_batch`` of ``batch_size`` individuals.

    Each repeat builds a fresh archive, fills it with ``prefill_batches`` batches, then times one
    more batch. ``trajectory_steps = 0`` stores no trajectories; otherwise ``[T + 1, 7]`` each.
    """
    generator = torch.Generator().manual_seed(seed)
    low, high = torch.full((3,), -REGION_HALF_WIDTH), torch.full((3,), REGION_HALF_WIDTH)

    def batch() -> tuple:
        genotypes = random_genotypes(batch_size, low, high, generator=generator)
        grasp = torch.rand(batch_size, generator=generator) < 0.3
        fitness = torch.where(grasp, torch.rand(batch_size, generator=generator), torch.zeros(batch_size))
        trajectories = (
            torch.rand(batch_size, trajectory_steps + 1, 7, generator=generator) if trajectory_steps else None
        )
        return genotypes, fitness, grasp, trajectories

    times = []
    for _ in range(repeats):
        archive = GridArchive(
            low=low, high=high, cell_size=0.01, trajectory_shape=(trajectory_steps + 1, 7) if trajectory_steps else None
        )
        for generation in range(prefill_batches):
            genotypes, fitness, grasp, trajectories = batch()
            archive.add_batch(
                genotypes, genotypes[:, :3], fitness, grasp, trajectories=trajectories, generation=generation
            )
        genotypes, fitness, grasp, trajectories = batch()
        start = time.perf_counter()
        archive.add_batch(
            genotypes, genotypes[:, :3], fitness, grasp, trajectories=trajectories, generation=prefill_batches
        )
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=11)
    parser.add_argument(
        "--trajectory-steps", type=int, default=48, help="T of the stored [T + 1, 7] trajectories (0: none)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    print(f"GridArchive.add_batch, {args.batch_size} individuals, 60 cm cube / 1 cm cells (216,000 cells), "
          f"{args.threads} thread(s), median of {args.repeats}")  # fmt: skip
    for steps in sorted({0, args.trajectory_steps}):
        for prefill in (0, 10):
            seconds = time_add_batch(
                batch_size=args.batch_size,
                repeats=args.repeats,
                prefill_batches=prefill,
                trajectory_steps=steps,
                seed=args.seed,
            )
            stored = f"trajectories [{steps + 1}, 7]" if steps else "no trajectories"
            print(f"  {stored:<24} archive prefilled with {prefill:>2} batches: {seconds * 1e3:7.2f} ms")


if __name__ == "__main__":
    main()
