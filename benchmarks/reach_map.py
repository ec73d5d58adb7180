"""A robot's reach map, which ``robot_pose: auto`` places its base with (``tasks/robot_placement.py``).

    python benchmarks/reach_map.py --robot panda --partnet-dir ../shared/partnet-mobility
    python benchmarks/reach_map.py --robot so100            # orientations of the box's tasks

Hand orientations are those the search starts from: grasp candidates (``env.grasp_candidates()``,
the surface sampler's) on the moving parts of :data:`CALIBRATION_TASKS`, objects standing front
towards -x as every placed object does; :data:`ORIENTATIONS` of them are drawn with a fixed seed.
For each cell of a grid of TCP positions in the base frame (azimuth from the base's heading,
horizontal distance from its vertical axis, height above it), the map holds the share of those
orientations the env's own multi-start IK (:class:`~qdtraj_maniskill.envs.placement.ArmIKSolver`,
its starts, the robot's IK settings) reaches. The grid is the robot's own reach map's axes
(``qdtraj_maniskill/robots/<robot>.py``); it prints the table as that module holds it. Without
``--partnet-dir`` the orientations come from the box's tasks (:data:`BOX_TASKS`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __name__ == "__main__":
    _here = Path(__file__).resolve().parent
    sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != _here]

import numpy as np  # noqa: E402

ORIENTATIONS = 32
BOX_TASKS = (
    "experimental_box:hinge_close",
    "experimental_box:slider_open",
    "experimental_box_small:hinge_close",
    "experimental_box_small:slider_open",
)
CALIBRATION_TASKS = (
    "partnet_dev:cabinet_45213_door_open",
    "partnet_dev:cabinet_45213_top_drawer_open",
    "partnet_dev:sinkbase_44781_drawer_close",
    "partnet_dev:microwave_7128_door_close",
    "partnet_dev:box_100189_lid_open",
    "partnet_dev:laptop_10101_screen_close",
    "partnet_dev:oven_101943_door_open",
    "partnet_dev:cabinet_46108_upper_door2_open",
    "partnet_dev:dishwasher_11622_door_close",
    "partnet_dev:fridge_11178_door_open",
    "partnet_dev:toilet_102622_lid_open",
    "partnet_dev:trashcan_102155_lid_close",
    "partnet_dev:suitcase_100550_lid_close",
    "partnet_dev:table_19179_drawer_open",
)
"""A door, drawer or lid of each kind of object in the dev suite: where the orientations come from."""


def _env(task, robot: str = "panda", ik_starts: int = 20):
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env)

    return gym.make(
        "ArticulationActivation-v0",
        task=task,
        robot_uids=robot,
        ik_starts=ik_starts,
        sim_backend="physx_cpu",
        render_backend="none",
        obs_mode="none",
    ).unwrapped


def candidate_orientations(
    partnet_dir: str | None, per_task: int = 16, seed: int = 0, count: int = ORIENTATIONS
) -> np.ndarray:
    """``[count, 4]`` world quaternions of grasp candidates, drawn from the calibration tasks
    (the box's without ``partnet_dir``)."""
    from qdtraj_maniskill.tasks import load_task

    rng = np.random.default_rng(seed)
    pool = []
    for ref in CALIBRATION_TASKS if partnet_dir else BOX_TASKS:
        task = load_task(ref, partnet_dir=partnet_dir)
        env = _env(task)
        env.reset(seed=0)
        candidates = env.grasp_candidates().numpy()
        env.close()
        if len(candidates):
            pool.append(candidates[rng.choice(len(candidates), size=min(per_task, len(candidates)), replace=False), 3:])
    pool = np.concatenate(pool)
    return pool[rng.choice(len(pool), size=count, replace=False)]


def reach_map(quaternions: np.ndarray, robot: str = "panda", ik_starts: int = 20) -> np.ndarray:
    """``[azimuths, heights, distances]`` shares of ``quaternions`` the robot's IK reaches, on
    its reach map's axes (positions in the frame a task's ``robot_pose`` gives: x towards the object)."""
    import sapien

    from qdtraj_maniskill.envs import pose_arrays
    from qdtraj_maniskill.robots import ROBOTS

    axes = ROBOTS[robot].reach
    azimuths, distances, heights = axes.azimuths, np.linspace(*axes.distances), np.linspace(*axes.heights)
    env = _env("experimental_box:hinge_close", robot, ik_starts)
    env.reset(seed=0)
    solver = env.robot_setup.ik_solver
    # From the task's robot_pose frame into the robot root's (its base_mount turns some robots).
    mount_inverse = pose_arrays.inverse(np.asarray(ROBOTS[robot].base_mount, dtype=np.float32)[None])
    table = np.zeros((len(azimuths), len(heights), len(distances)))
    for a, azimuth in enumerate(np.radians(azimuths)):
        for i, height in enumerate(heights):
            for j, distance in enumerate(distances):
                position = [float(distance * np.cos(azimuth)), float(distance * np.sin(azimuth)), float(height)]
                targets = pose_arrays.multiply(
                    mount_inverse,
                    np.concatenate([np.tile(position, (len(quaternions), 1)), quaternions], axis=1).astype(np.float32),
                )
                reached = sum(
                    any(solver.solve_start(k, sapien.Pose(t[:3], t[3:])) is not None for k in range(solver.num_starts))
                    for t in targets
                )
                table[a, i, j] = reached / len(quaternions)
    env.close()
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda", help="a described robot with an arm (default: panda)")
    parser.add_argument("--partnet-dir", default=None, help="orientations from the dev suite (default: the box's)")
    parser.add_argument("--orientations", type=int, default=ORIENTATIONS, help="orientations per cell")
    parser.add_argument("--ik-starts", type=int, default=20, help="IK starts per target (the env's default: 20)")
    args = parser.parse_args()
    from qdtraj_maniskill.robots import ROBOTS, robot_description

    axes = robot_description(args.robot).reach
    started = time.perf_counter()
    table = reach_map(candidate_orientations(args.partnet_dir, count=args.orientations), args.robot, args.ik_starts)
    print(f"# {args.orientations} grasp-candidate orientations per cell, {args.ik_starts} IK starts, "
          f"{time.perf_counter() - started:.0f} s")  # fmt: skip
    name = ROBOTS[args.robot].name.split("-")[0].upper()  # koch-v1.1: KOCH, as its module names it
    print(f"{name}_REACH_MAP = (")
    for azimuth, block in zip(axes.azimuths, table):
        print(f"    (  # azimuth {azimuth:+.0f} deg; rows: heights {axes.heights[0]:+.2f} to {axes.heights[1]:+.2f} m")
        for row in block:
            print("        (" + ", ".join(f"{v:.2f}" for v in row) + "),")
        print("    ),")
    print(")")


if __name__ == "__main__":
    main()
