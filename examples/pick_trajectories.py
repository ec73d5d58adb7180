"""Load a run's archive and pick trajectories with pandas.

python examples/pick_trajectories.py RUN_DIR   (a `qdtraj run` output folder)
"""

import sys
from pathlib import Path

from qdtraj_maniskill.qd.archive import GridArchive

run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/qdtraj")
archive = GridArchive.load(run_dir / "archive.pt")
frame = archive.as_dataframe()  # one row per elite: cell, start pose (x..qz), fitness, grasp, ...
print(f"{len(frame)} elites, {int(frame['grasp'].sum())} grasping, {int((frame['fitness'] >= 0.65).sum())} successful")

# The successful ones, best first; the 5 highest starts among them.
successful = frame[frame["fitness"] >= 0.65].sort_values("fitness", ascending=False)
print(successful[["cell_x", "cell_y", "cell_z", "x", "y", "z", "fitness"]].head())
print("highest starts:\n", successful.nlargest(5, "z")[["x", "y", "z", "fitness"]])

# The full records (trajectories, joint paths) of the best elites, as tensors.
best = archive.best(3)
print(
    f"best 3: fitness {best.fitness.tolist()}, trajectories {tuple(best.trajectory.shape)} (TCP poses, object frame), "
    f"robot joint paths {tuple(best.extra['qpos'].shape)}"
)
