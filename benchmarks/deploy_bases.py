"""From where can the arm execute a run's trajectories? ``python -m benchmarks.deploy_bases RUN_DIR``.

Runs the deployment feasibility check (:func:`qdtraj_maniskill.uses.deploy.deploy_run`, without the
replay) for a grid of robot base poses around the run task's own base: offsets along the object
frame's x (toward the object: positive), y and z, and turns about z. Prints one row per base:
its pose in the object frame, how many of the ``--limit`` best successful elites the arm can
follow, and the causes that stop the others. ``qdtraj deploy RUN_DIR --robot-base ...`` then
gives the full query, with its replay check, from the base chosen.

The search with the floating gripper knows no arm, so its archive holds grasps an arm reaches
only from some bases; this answers from which.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import sapien

from qdtraj_maniskill.uses.deploy import NothingFeasibleError, default_base_pose, deploy_run
from qdtraj_maniskill.uses.replay import load_run


def base_grid(
    default: tuple[float, ...], dx: list[float], dy: list[float], dz: list[float], yaw_deg: list[float]
) -> list[tuple[tuple[float, ...], float]]:
    """``(base pose (x, y, z, qw, qx, qy, qz), yaw)`` pairs: the default base moved by every offset
    combination (object frame) and turned about its own z by every angle (degrees)."""
    origin = sapien.Pose(default[:3], default[3:])
    poses = []
    for yaw in yaw_deg:
        half = math.radians(yaw) / 2
        turned = origin * sapien.Pose(q=[math.cos(half), 0.0, 0.0, math.sin(half)])
        for x in dx:
            for y in dy:
                for z in dz:
                    p = turned.p + [x, y, z]
                    poses.append((tuple(float(v) for v in (*p, *turned.q)), yaw))
    return poses


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument(
        "--limit", type=int, default=30, help="check the K best successful elites (default: %(default)s)"
    )
    parser.add_argument("--dx", default="-0.2,-0.1,0,0.1,0.2", help="metres, comma-separated (default: %(default)s)")
    parser.add_argument("--dy", default="-0.2,0,0.2", help="metres (default: %(default)s)")
    parser.add_argument("--dz", default="0", help="metres (default: %(default)s)")
    parser.add_argument("--yaw-deg", default="0", help="degrees about the base's z (default: %(default)s)")
    args = parser.parse_args(argv)

    def numbers(text: str) -> list[float]:
        return [float(v) for v in text.split(",") if v.strip()]

    run = load_run(args.run_dir)
    default = default_base_pose(run.task)
    bases = base_grid(default, numbers(args.dx), numbers(args.dy), numbers(args.dz), numbers(args.yaw_deg))
    print(
        f"{run.config.task} ({run.config.robot} archive), {args.limit} best successful elites, default base "
        f"{[round(v, 3) for v in default]}"
    )
    print("| base x y z (object frame) | yaw deg | feasible | infeasible causes |")
    print("|---|---|---|---|")
    best = None
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="qdtraj_bases_") as scratch:
        for index, (base, yaw) in enumerate(bases):
            try:
                report = deploy_run(
                    args.run_dir, robot_base=base, limit=args.limit, out=Path(scratch) / str(index), verify=False
                )
                feasible, total, causes = report.feasible, report.successful_elites, report.infeasible_causes
            except NothingFeasibleError as error:
                feasible, total, causes = 0, sum(error.counts.values()), error.counts
            listed = ", ".join(f"{cause} {count}" for cause, count in causes.items()) or "-"
            print(
                f"| {base[0]:.2f} {base[1]:.2f} {base[2]:.2f} | {yaw:g} | {feasible}/{total} | {listed} |", flush=True
            )
            if best is None or feasible > best[0]:
                best = (feasible, base)
    print(
        f"most feasible: {best[0]} from --robot-base {' '.join(f'{v:.4f}' for v in best[1])} "
        f"({time.perf_counter() - started:.0f} s)"
    )


if __name__ == "__main__":
    main()
