"""Which of a run's trajectories can my panda execute from where it stands, with a table next to it?

    python examples/deploy_query.py RUN_DIR [OUT_DIR]

The base pose is given in the object frame (the frame of the genotypes); here the run's own base
moved 5 cm back. The obstacle file lists boxes; `qdtraj deploy` is the same query on the command line.
"""

import sys
import tempfile
from pathlib import Path

from qdtraj_maniskill.uses.deploy import NothingFeasibleError, default_base_pose, deploy_run
from qdtraj_maniskill.uses.replay import load_run

run_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/qdtraj")
out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path(tempfile.mkdtemp(prefix="qdtraj_deploy_")) / "deploy"

x, y, z, *quaternion = default_base_pose(load_run(run_dir).task)
base = (x - 0.05, y, z, *quaternion)
obstacles = out.parent / "obstacles.yaml"
obstacles.write_text(
    "frame: base\n"  # measured from the robot: a table top 10 cm to its left
    "boxes:\n"
    "  - {name: side_table, center: [0.3, 0.55, 0.2], half_size: [0.25, 0.15, 0.02]}\n"
)
try:
    report = deploy_run(run_dir, robot_base=base, obstacles=obstacles, top=5, out=out)
except NothingFeasibleError as error:
    print(f"nothing feasible from {base}: {error.counts}")  # e.g. {'out_of_reach': 12, 'joint_limits': 3}
    sys.exit(0)
print(f"{report.feasible}/{report.successful_elites} feasible, causes of the rest: {report.infeasible_causes}")
print(f"{report.selected} selected; replay at the base: {report.replay_successes}/{report.selected} succeed")
print(f"-> {out}/trajectories.npz (tcp_poses_base [K, T+1, 7], timestamps, joint_paths, ...), deployment.png")
