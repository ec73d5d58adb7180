"""Export a run as a ManiSkill demonstration dataset, then replay it with ManiSkill's own tool.

python examples/export_and_replay.py RUN_DIR [OUT_DIR] [--limit K]
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from qdtraj_maniskill.uses.export import export_run

parser = argparse.ArgumentParser()
parser.add_argument("run_dir")
parser.add_argument("out", nargs="?", default=None)
parser.add_argument("--limit", type=int, default=None, help="export only the K best successful elites")
args = parser.parse_args()
out = Path(args.out or Path(tempfile.mkdtemp(prefix="qdtraj_export_")) / "dataset")

# Flat state observations and joint-position actions: what behaviour cloning reads.
report = export_run(args.run_dir, out, control_mode="pd_joint_pos", obs_mode="state", limit=args.limit)
print(f"{report.exported} episodes -> {report.trajectory_path}")

# ManiSkill's replay tool recreates each episode from its recorded env states and checks success.
subprocess.run(
    [
        sys.executable,
        "-m",
        "mani_skill.trajectory.replay_trajectory",
        "--traj-path",
        str(report.trajectory_path),
        "--use-env-states",
    ],
    check=True,
)
