"""The panda's reach map that ``robot_pose: auto`` places the base with (``tasks/robot_placement.py``).

    python benchmarks/reach_map.py --partnet-dir ../shared/partnet-mobility

Hand orientations are those the search starts from: grasp candidates (``env.grasp_candidates()``,
the surface sampler's) on the moving parts of :data:`CALIBRATION_TASKS`, objects standing front
towards -x as every placed object does; :data:`ORIENTATIONS` of them are drawn with a fixed seed.
For each cell of a grid of TCP positions in the base frame (azimuth from the base's heading,
horizontal distance from its vertical axis, height above it), the map holds the share of those
orientations the env's own multi-start IK (:class:`~qdtraj_maniskill.envs.placement.ArmIKSolver`,
20 starts, its tolerances) reaches. It prints the table as ``PANDA_REACH_MAP`` holds it.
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

AZIMUTHS = (-90.0, -45.0, 0.0, 45.0, 90.0)
DISTANCES = tuple(np.round(np.arange(0.0, 1.001, 0.1), 3))
HEIGHTS = tuple(np.round(np.arange(-0.4, 1.201, 0.1), 3))
ORIENTATIONS = 32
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


def _env(task):
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env)

    return gym.make(
        "ArticulationActivation-v0",
        task=task,
        robot_uids="panda",
        sim_backend="physx_cpu",
        render_backend="none",
        obs_mode="none",
    ).unwrapped


def candidate_orientations(partnet_dir: str, per_task: int = 16, seed: int = 0) -> np.ndarray:
    """``[ORIENTATIONS, 4]`` world quaternions of grasp candidates, drawn from the calibration tasks."""
    from qdtraj_maniskill.tasks import load_task

    rng = np.random.default_rng(seed)
    pool = []
    for ref in CALIBRATION_TASKS:
        task = load_task(ref, partnet_dir=partnet_dir)
        env = _env(task)
        env.reset(seed=0)
        candidates = env.grasp_candidates().numpy()
        env.close()
        if len(candidates):
            pool.append(candidates[rng.choice(len(candidates), size=min(per_task, len(candidates)), replace=False), 3:])
    pool = np.concatenate(pool)
    return pool[rng.choice(len(pool), size=ORIENTATIONS, replace=False)]


def reach_map(quaternions: np.ndarray) -> np.ndarray:
    """``[len(AZIMUTHS), len(HEIGHTS), len(DISTANCES)]`` shares of ``quaternions`` reached."""
    import sapien

    env = _env("experimental_box:hinge_close")
    env.reset(seed=0)
    solver = env.robot_setup.ik_solver
    table = np.zeros((len(AZIMUTHS), len(HEIGHTS), len(DISTANCES)))
    for a, azimuth in enumerate(np.radians(AZIMUTHS)):
        for i, height in enumerate(HEIGHTS):
            for j, distance in enumerate(DISTANCES):
                position = [float(distance * np.cos(azimuth)), float(distance * np.sin(azimuth)), float(height)]
                reached = sum(
                    any(solver.solve_start(k, sapien.Pose(position, q)) is not None for k in range(solver.num_starts))
                    for q in quaternions
                )
                table[a, i, j] = reached / len(quaternions)
    env.close()
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--partnet-dir", required=True)
    args = parser.parse_args()
    started = time.perf_counter()
    table = reach_map(candidate_orientations(args.partnet_dir))
    print(f"# {ORIENTATIONS} grasp-candidate orientations per cell, {time.perf_counter() - started:.0f} s")
    print(f"REACH_MAP_AZIMUTHS = {AZIMUTHS}")
    print(f"REACH_MAP_DISTANCES = ({DISTANCES[0]}, {DISTANCES[-1]}, {len(DISTANCES)})")
    print(f"REACH_MAP_HEIGHTS = ({HEIGHTS[0]}, {HEIGHTS[-1]}, {len(HEIGHTS)})")
    print("PANDA_REACH_MAP = (")
    for azimuth, block in zip(AZIMUTHS, table):
        print(f"    (  # azimuth {azimuth:+.0f} deg; rows: heights {HEIGHTS[0]:+.1f} to {HEIGHTS[-1]:+.1f} m")
        for row in block:
            print("        (" + ", ".join(f"{v:.2f}" for v in row) + "),")
        print("    ),")
    print(")")


if __name__ == "__main__":
    main()
