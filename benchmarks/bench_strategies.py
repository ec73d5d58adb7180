"""Selection strategies head to head: ``python -m benchmarks.bench_strategies``.

Runs ``explore``, ``success`` and ``random`` with the same seed and evaluation budget (6,400
evaluations by default: 100 generations of 64) on one task, and prints for each the archive's
successful-trajectory cells and grasping cells (the paper's "nbr traj" and "nbr grasps"), the
evaluation rate and the driver's own share of the wall time. The paper (Table I, 175 generations
of 10,000) found explore about 4.5x success on the hinge and 9x on the slider, random far below.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from qdtraj_maniskill.experiments.run import RunConfig, run_qd
from qdtraj_maniskill.qd.initialisation import SAMPLERS
from qdtraj_maniskill.qd.selection import SELECTIONS


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_strategies", description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="experimental_box:hinge_close")
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-workers", type=int, default=None)
    parser.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default="uniform",
        help="fresh genotypes (default: uniform, the paper's, as the README's table)",
    )
    parser.add_argument("--out", default=None, help="keep the runs here (default: a temporary folder)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.out or scratch)
        print(
            f"{args.task}, {args.robot}, seed {args.seed}, {args.sampler} sampler: {args.generations} x "
            f"{args.batch_size} = {args.generations * args.batch_size} evaluations per strategy"
        )
        print(f"{'selection':10s} {'successes':>9s} {'grasps':>7s} {'eval/s':>7s} {'driver share':>12s}")
        for selection in SELECTIONS:
            config = RunConfig(
                task=args.task,
                robot=args.robot,
                selection=selection,
                generations=args.generations,
                batch_size=args.batch_size,
                seed=args.seed,
                num_workers=args.num_workers,
                out=str(root / selection),
                sampler=args.sampler,
            )
            summary = run_qd(config, progress=False).summary
            final = summary["final"]
            print(
                f"{selection:10s} {final['num_successes']:9d} {final['num_grasps']:7d} "
                f"{summary['evaluations_per_second']:7.1f} {summary['driver_share']:12.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
