"""An ask/tell MAP-Elites loop on your own URDF: a small cabinet with a hinged lid, written here.

Point `urdf` at any articulated URDF; `joint` names the joint to move, the moving link is its
child. `qdtraj run` does the same with checkpoints, metrics and plots.

    python examples/map_elites_own_urdf.py [--generations 4] [--batch-size 16] [--out DIR]
"""

import argparse
import tempfile
from pathlib import Path

from qdtraj_maniskill.evaluation.evaluator import Evaluator
from qdtraj_maniskill.qd.map_elites import MapElites, archive_for
from qdtraj_maniskill.qd.mutation import Mutation
from qdtraj_maniskill.qd.selection import make_selection

URDF = """<?xml version="1.0"?>
<robot name="lid_box">
  <link name="base">
    <collision><origin xyz="0 0 0.15"/><geometry><box size="0.30 0.30 0.30"/></geometry></collision>
    <inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="lid">
    <collision><origin xyz="-0.15 0 0.01"/><geometry><box size="0.30 0.30 0.02"/></geometry></collision>
    <collision><origin xyz="-0.29 0 0.04"/><geometry><box size="0.02 0.16 0.02"/></geometry></collision>
    <inertial><origin xyz="-0.15 0 0.01"/><mass value="0.3"/>
      <inertia ixx="0.002" iyy="0.002" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="lid_hinge" type="revolute">
    <parent link="base"/><child link="lid"/>
    <origin xyz="0.15 0 0.30"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="1.2" effort="10" velocity="2"/>
  </joint>
</robot>
"""
# A 30 cm cube whose lid is hinged along its back top edge (+x); the lid's bar handle is on its
# front edge (-x), toward the robot; positive hinge angles lift it.

parser = argparse.ArgumentParser()
parser.add_argument("--generations", type=int, default=4)
parser.add_argument("--batch-size", type=int, default=16)
parser.add_argument("--out", default=None, help="where to save archive.pt (default: a temporary folder)")
args = parser.parse_args()

out = Path(args.out or tempfile.mkdtemp(prefix="qdtraj_example_"))
out.mkdir(parents=True, exist_ok=True)
urdf_path = out / "lid_box.urdf"
urdf_path.write_text(URDF)

# An inline task: the URDF, its pose in the world (front at x = -0.35, facing the robot at x = -0.8),
# and the joint travel to do: lift the lid from shut to 40 deg.
task = dict(
    name="lift_lid",
    urdf=str(urdf_path),
    object_pose=[-0.2, 0, 0, 1, 0, 0, 0],
    joint="lid_hinge",
    s_init=0.0,
    s_target=0.7,
)

# num_workers=0 evaluates in this process; use one worker per core for real runs.
evaluator = Evaluator(task, robot="panda", num_workers=0, seed=0)
low, high = evaluator.search_region()  # the lid's bounding box plus 5 cm, object frame
algorithm = MapElites(
    evaluator=evaluator,
    archive=archive_for(evaluator, cell_size=0.01),  # 1 cm cells over the start position; stores trajectories
    selection=make_selection("explore", low=low, high=high),  # QDTraj: half from elites, half fresh
    mutation=Mutation(low=low, high=high, position_step=0.01, max_rotation_deg=15.0),
    batch_size=args.batch_size,
    seed=0,
)
try:
    for generation in range(args.generations):
        genotypes, num_parents = algorithm.ask()  # [batch, 7] start poses, object frame
        result = evaluator.evaluate(genotypes)  # the compliant, object-guided evaluations
        algorithm.tell(genotypes, result)  # into the archive: a grasp beats none, then fitness
        stats = algorithm.archive.stats()
        print(
            f"generation {generation}: {num_parents} mutated parents, {int(result.grasp_success.sum())} grasps, "
            f"archive {stats.num_elites} cells, {stats.num_successes} successful, best fitness "
            f"{float(result.fitness.max()):.2f}"
        )
        algorithm.generation += 1  # ask/tell by hand: step() would count this
finally:
    evaluator.close()
algorithm.archive.save(out / "archive.pt")
print(f"archive -> {out / 'archive.pt'} (GridArchive.load to read it)")
