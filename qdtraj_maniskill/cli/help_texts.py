"""What ``qdtraj --help`` and ``qdtraj COMMAND --help`` say, written for people: plain text, the
first line what the command does, then how it works, the files it writes and examples. The
options' own help, with their defaults, stays beside each option in ``commands.py``."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CommandHelp:
    """One command's help.

    Attributes:
        summary: one line, what the command does: its entry in ``qdtraj --help`` and the first
            line of its own help.
        details: paragraphs, wrapped by hand (the help prints them as written).
        examples: command lines, each shown after "Examples:".
    """

    summary: str
    details: str
    examples: tuple[str, ...]

    def description(self) -> str:
        first = self.summary[0].upper() + self.summary[1:] + "."
        return f"{first}\n\n{self.details.strip()}"

    def epilog(self) -> str:
        return "Examples:\n" + "\n".join(f"  {example}" for example in self.examples)


PROGRAM = CommandHelp(
    summary="QDTraj for ManiSkill3: diverse, physically grounded trajectories for articulated objects",
    details="""
Give it an articulated object and a joint to move: a MAP-Elites search over gripper start poses,
each evaluated by letting the object's joint guide the compliant robot, fills an archive with
diverse successful trajectories, which replay, export and deploy put to use.
Every command explains itself: qdtraj COMMAND --help.
""",
    examples=(
        "qdtraj run                                   (the built-in box's door, into runs/qdtraj)",
        "qdtraj inspect my_tasks.yaml:door_open       (why a task does or does not work)",
        "qdtraj export runs/qdtraj --out runs/dataset",
    ),
)

COMMANDS: dict[str, CommandHelp] = {
    "run": CommandHelp(
        summary="run QDTraj (MAP-Elites over gripper start poses) on one activation task",
        details="""
Each generation selects parents from the archive, mutates them, adds fresh samples, evaluates
the batch (the robot grasps at the start pose, turns compliant, and the object's joint guides
it) and keeps the best elite of every 1 cm cell of start positions. Writes archive.pt,
history.csv, summary.json, config.yaml, checkpoint.pt, archive_3d.png and filling_curve.png
to --out.

Settings come from the defaults, then --config, then the flags given. --task is a packaged
suite's task (experimental_box:hinge_close) or FILE.yaml:TASK. The run locks its folder;
--resume continues it from its last checkpoint and refuses a task or setting that changed.
""",
        examples=(
            "qdtraj run",
            "qdtraj run --task my_tasks.yaml:door_open --partnet-dir ../partnet-mobility --out runs/door",
            "qdtraj run --resume runs/door --generations 200",
        ),
    ),
    "bench": CommandHelp(
        summary="measure evaluation throughput on the built-in box",
        details="""
For the box's hinge (Gamma_1) and slider (Gamma_2) with both robots, it prints the evaluations
per second of random start poses around the handle, milliseconds per evaluation per core, the
shares of the workers' time inside PhysX steps and IK solves, the batch's start-collision, grasp
and success rates, and the cost of one full-length evaluation on one core with its PhysX share.
Most random starts end at reset (start collisions, unreachable poses), so the batch's PhysX
share is far lower than a full evaluation's.

--backend ray compares the Ray backend with the local one instead; --sim-backend physx_cuda
times the GPU env's sub-scenes.
""",
        examples=(
            "qdtraj bench",
            "qdtraj bench --workers 1 --evaluations 8 --full-repeats 15",
            "qdtraj bench --sim-backend physx_cuda --num-envs 1024,4096",
        ),
    ),
    "study": CommandHelp(
        summary="run the paper's comparison study (Table I): every selection x interaction x task x seed",
        details="""
Each combination is one resumable run; the study writes table.md, table.tex, results.csv and
filling_curves.png to --out. The defaults are a CPU budget: the box's Gamma_1 and Gamma_2, the
selections explore, success_unsolved and random, the interactions adaptive, where2act and
vatmart, 3 seeds of 20 generations x 64, the paper's uniform sampler.

Runs go --jobs at a time, each in its own process. The same command again skips finished runs
and resumes interrupted ones, after checking every existing run's task fingerprint. Exit status
1 when a run failed; the table is written all the same.
""",
        examples=(
            "qdtraj study --out runs/study",
            "qdtraj study --generations 175 --seeds 0-9 --batch-size 10000 --sim-backend physx_cuda --jobs 1",
        ),
    ),
    "suite": CommandHelp(
        summary="run QDTraj on every task of a suite file, then a per-task table and bar chart",
        details="""
SUITE is a YAML file of tasks or a packaged suite's name (experimental_box, partnet_sample,
partnet_dev). Every task is built before any runs; a task that fails to build or run is a row
with its error and the others go on (exit status 1). Each task is one run (explore, adaptive)
with the same budget and seed, --jobs at a time. Writes suite_table.md, suite_results.csv,
suite_bars.png and one run folder per task to --out; the same command again resumes.
""",
        examples=(
            "qdtraj suite my_tasks.yaml --generations 16 --batch-size 64",
            "qdtraj suite partnet_tasks/partnet_sample.yaml --partnet-dir ../shared/partnet-mobility --jobs 2",
        ),
    ),
    "replay": CommandHelp(
        summary="replay a run's successful trajectories robot-driven, with the object passive",
        details="""
Each successful elite's recorded path is commanded through ManiSkill's controller while the
task joint is passive: the joint variant sends the recorded joint positions (pd_joint_pos), the
ee variant the recorded gripper poses (pd_ee_delta_pose). Prints the share whose replay also
reaches the success fitness and writes it into the run's summary.json. Each replay is appended
to replay_<variant>.jsonl, so an interrupted replay continues where it stopped.
""",
        examples=(
            "qdtraj replay runs/qdtraj",
            "qdtraj replay runs/qdtraj --variant ee --limit 20 --video",
        ),
    ),
    "export": CommandHelp(
        summary="write a run's successful trajectories as a ManiSkill demonstration dataset",
        details="""
Each exported elite is replayed robot-driven under ManiSkill's RecordEpisode, which writes
trajectory.h5 (per episode: actions, env states, observations, success flags) and
trajectory.json into --out. Each episode's reset_kwargs carry its start pose, so ManiSkill's
replay_trajectory replays it (python -m mani_skill.trajectory.replay_trajectory --traj-path
OUT/trajectory.h5 --use-env-states) and convert_to_lerobot reads it (it needs the default
state_dict observations). The dataset is written into a staging folder and moved into place
when complete.
""",
        examples=(
            "qdtraj export runs/qdtraj --out runs/qdtraj_dataset",
            "qdtraj export runs/qdtraj --out runs/bc_data --obs-mode state --only-replay-successes",
        ),
    ),
    "dataset": CommandHelp(
        summary="build one training set from the successful trajectories of many runs and suites",
        details="""
Each SOURCE is a run folder or a suite folder (its suite_results.csv names one run folder per
task). Every chosen elite is replayed robot-driven, as export replays it, in --jobs worker
processes; the episodes go into --out as ManiSkill files (maniskill/TASK.h5 + .json, or one
trajectory.h5 with --maniskill-layout single) and a LeRobot v3.0 dataset (lerobot/), tagged with
the task's text and name, the object, the robot, the fitness, the replay's result, the source
run and the archive cell. README.md is the dataset card; dataset.json its settings.

Only replays that reach the success fitness are kept unless --keep-failed-replays; --per-task
caps each task, spread over the start poses (farthest-point, as deploy chooses). Each replay is
written whole into --out/.parts as it finishes: run the same command again after an
interruption and the build continues where it stopped, to the same files. A LeRobot dataset
(or a single ManiSkill file) takes runs of one robot only.
""",
        examples=(
            "qdtraj dataset runs/suite --out runs/suite_dataset",
            "qdtraj dataset runs/suite runs/qdtraj --out runs/bc_data --per-task 32 --format lerobot --jobs 2",
        ),
    ),
    "inspect": CommandHelp(
        summary="diagnose one activation task in seconds, without a search",
        details="""
Builds the task once and measures:
  free motion  the object's drive alone from s_init towards s_target, and what stops it;
  overlap      the share of the moving part inside other links' collision shapes at s_init;
  relief       for a press (a push button), how far the part stands proud of the body around
               it, at s_init and at 65% of its stroke; one too shallow to pinch is evaluated
               with the press interaction (the closed gripper pushes it), and says so;
  reach        the share of random start poses the arm reaches, and of those the share that
               start touching the object;
  outcomes     of random evaluations (unreachable, start collision, no grasp, partial,
               success), at least 64, until --enough-successes have succeeded;
  release      with partial grasps only: what the robot pressed on before it let go.
It ends with one verdict line, the most likely cause and its remedy, and draws the part at
s_init and s_target with the search region and the robot base (--picture).
""",
        examples=(
            "qdtraj inspect experimental_box:hinge_close",
            "qdtraj inspect my_tasks.yaml:door_open --partnet-dir ../partnet-mobility --json door.json",
        ),
    ),
    "deploy": CommandHelp(
        summary="find which of a run's trajectories an arm can execute from a given base",
        details="""
For every successful elite, the recorded gripper path is moved into the base's frame and checked
for the arm: a start solution, IK along the path, joint limits, continuity, and collisions (self,
the object, its moving part along the motion, the scene, the --obstacles boxes). The best and
most spread feasible ones are selected (--top, those with fitness >= --min-fitness first),
replayed at that base and written to --out: trajectories.json, trajectories.npz (gripper poses in
the base frame with timestamps, joint paths, fitness, replay result) and deployment.png. A base
from which nothing is feasible is an error that counts the causes.

The obstacle file is YAML: frame: object (or base), boxes: a list of {name, center, half_size,
quat}, quat as w x y z.
""",
        examples=(
            "qdtraj deploy runs/qdtraj",
            "qdtraj deploy runs/qdtraj --robot-base -0.85 0 0 1 0 0 0 --obstacles table.yaml --top 5",
        ),
    ),
    "view": CommandHelp(
        summary="see a run's archive in the browser: the object, the starts, the trajectories played, "
        "the grasp families",
        details="""
Serves a page (on viser) and prints its URL. The page shows the object as the task loads it (its
moving part in red, posed at s_init), the floor, the robot, and one dot per elite at its start
position: successful trajectories coloured by fitness, grasps without success in pink, starts
without a grasp (hidden by default) in grey. The panel filters the dots by fitness, picks an
elite (from a list of the best and of the most spread ones, or by a click next to a dot) and plays
its trajectory at the 20 Hz control rate (play, step, speed): the robot follows the recorded
gripper path, the moving part the recorded joint path. It lists the families of successful grasps
(starts grouped by the link they grasp and by region), each with its count and extent.
A suite folder (qdtraj suite) opens on the list of its tasks; each opens that run's page.
The server listens on 127.0.0.1 until Ctrl-C; a folder that is not a run or a suite, a run whose
object files moved (--partnet-dir) or a port in use is reported in one line before it starts.
""",
        examples=(
            "qdtraj view runs/qdtraj                     (then open http://127.0.0.1:8080)",
            "qdtraj view runs/suite_partnet_dev --port 8090",
        ),
    ),
}
"""Every command's help, by command name."""
