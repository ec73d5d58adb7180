"""The deployment query (``qdtraj deploy``): which of a run's trajectories can my arm execute from here?

:func:`deploy_run` takes a finished run folder and a robot base pose in the object frame
(the frame of the genotypes; default: the run task's own base), and for every successful elite

1. expresses its recorded TCP path in the base frame;
2. checks the arm can follow it (:class:`~qdtraj_maniskill.uses.deploy.feasibility.PathChecker`: IK
   along the path from a start solution, joint limits, continuous joint motion, self-collision,
   collisions with the object's static links, its moving part (the arm outside the gripper),
   the scene's static bodies and the obstacle boxes);
3. picks ``top`` of the feasible ones, the fittest first and then the most spread over start
   positions (:func:`~qdtraj_maniskill.uses.deploy.selection.farthest_point_selection`), among those
   with fitness >= ``min_fitness`` while there are any (elites at the success threshold replay
   less reliably, and farthest-point would favour them: they sit on the archive's outskirts);
4. replays each selected joint path in ``interaction="replay"`` with the arm at that base
   (:func:`qdtraj_maniskill.uses.replay.replay_episode`, ``pd_joint_pos``) and counts the replays that
   reach fitness >= 0.65 (obstacles are not in the replay scene: they only constrain the check);
5. writes ``trajectories.json``, ``trajectories.npz`` and ``deployment.png`` into ``out``
   (schema in :mod:`qdtraj_maniskill.uses.deploy.output`).

Archives found with either robot work: a floating-gripper archive's TCP paths are followed by
the panda just the same; a panda archive deployed at its own base starts from each
recording's own first configuration.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from tqdm import tqdm

from qdtraj_maniskill.core.errors import excerpt
from qdtraj_maniskill.robots import ROBOTS
from qdtraj_maniskill.runs.lock import make_output_parent
from qdtraj_maniskill.uses.replay import (
    ENV_ID,
    Recordings,
    ReplayInputError,
    load_run,
    replay_episode,
    successful_recordings,
)
from qdtraj_maniskill.uses.settings import DEFAULT_MIN_FITNESS, DEFAULT_TOP, DEPLOY_ROBOTS

from .collision import DEFAULT_PENETRATION_TOLERANCE, CollisionWorld
from .errors import DeployError, NothingFeasibleError
from .feasibility import PathChecker
from .obstacles import ObstacleBox, load_obstacles
from .output import check_out_dir, write_outputs
from .selection import farthest_point_selection

DEFAULT_OUT_NAME = "deploy"
"""``out`` default: ``RUN_DIR/deploy``."""


@dataclass(frozen=True)
class DeployReport:
    """What :func:`deploy_run` found and wrote.

    Attributes:
        out_dir: the output folder.
        robot: the deployed arm.
        base_pose: ``(x, y, z, qw, qx, qy, qz)`` of the base in the object frame.
        successful_elites: elites checked (the archive's successful ones).
        feasible: how many the arm can follow.
        infeasible_causes: cause -> elites it stopped.
        selected: how many were picked (``min(top, feasible)``).
        replay_successes: selected trajectories whose replay reached fitness >= 0.65 (``None``
            without verification).
        replay_success_rate: ``replay_successes / selected``.
        seconds: wall time of the whole query (check, selection, replay, files).
        check_seconds: of which the feasibility checks.
    """

    out_dir: str
    robot: str
    base_pose: tuple[float, ...]
    successful_elites: int
    feasible: int
    infeasible_causes: dict[str, int]
    selected: int
    replay_successes: int | None
    replay_success_rate: float | None
    seconds: float
    check_seconds: float
    extra: dict = field(default_factory=dict)

    @property
    def feasible_share(self) -> float:
        return self.feasible / self.successful_elites

    def to_dict(self) -> dict:
        return {**asdict(self), "base_pose": list(self.base_pose), "feasible_share": self.feasible_share}


def default_base_pose(task) -> tuple[float, ...]:
    """The task's robot base pose in its object frame (where ``qdtraj run`` put the robot)."""
    object_pose = sapien.Pose(task.object_pose[:3], task.object_pose[3:])
    robot_pose = sapien.Pose(task.robot_pose[:3], task.robot_pose[3:])
    base = object_pose.inv() * robot_pose
    return tuple(float(v) for v in (*base.p, *base.q))


def target_base(base_world: sapien.Pose, robot: str) -> list[float]:
    """The deployment's ``robot_pose`` for ``robot``: ``base_world``, no lower than ``robot``'s lift
    lowers its arm (a base on the ground for an arm without a lift, where a run's robot stood with
    its lift lowered: ``RobotDescription.root_and_lift``)."""
    p = base_world.p.tolist()
    p[2] = max(p[2], ROBOTS[robot].lowest_base_height)
    return [*p, *base_world.q.tolist()]


def deploy_run(
    run_dir: str | os.PathLike,
    *,
    robot_base: tuple[float, ...] | list[float] | None = None,
    robot: str = "panda",
    obstacles: str | os.PathLike | list[ObstacleBox] | None = None,
    top: int = DEFAULT_TOP,
    min_fitness: float = DEFAULT_MIN_FITNESS,
    limit: int | None = None,
    out: str | os.PathLike | None = None,
    verify: bool = True,
    penetration_tolerance: float = DEFAULT_PENETRATION_TOLERANCE,
    check_moving_part: bool = True,
    progress: bool = False,
    accept_version_change: bool = False,
) -> DeployReport:
    """Runs the deployment query on a run folder (see the module docstring).

    Args:
        run_dir: a finished ``qdtraj run`` folder.
        robot_base: the base pose in the object frame, ``(x, y, z, qw, qx, qy, qz)``; ``None``:
            the run task's own base.
        robot: the arm, one of :data:`DEPLOY_ROBOTS`.
        obstacles: an obstacle YAML (:mod:`~qdtraj_maniskill.uses.deploy.obstacles`) or boxes.
        top: how many trajectories to pick, >= 1.
        min_fitness: pick among the feasible elites with at least this fitness first, the
            others only when fewer than ``top`` reach it (``0``: no preference).
        limit: check only the ``limit`` best successful elites (a quicker query).
        out: the output folder, absent or empty (default ``RUN_DIR/deploy``).
        verify: replay the selected trajectories and report their success rate.
        penetration_tolerance: metres of interpenetration not counted as a collision.
        check_moving_part: reject paths where the arm outside the gripper interpenetrates the
            moving part (:class:`~qdtraj_maniskill.uses.deploy.collision.CollisionWorld`); ``False``
            only checks the gripper's side of the object, whose replays then often fail.
        progress: a tqdm bar on stderr.
        accept_version_change: deploy a run made with other package versions (``runs.layout.load_run``).

    Raises:
        DeployError: a bad argument, run folder or output folder (before anything is written).
        FingerprintMismatchError, CorruptFileError: the run's task or archive is not the one it
            was made with (``runs.layout.load_run``).
        RunFolderError: the output folder's parent is not writable.
        NothingFeasibleError: no successful elite is feasible; the message and ``counts`` give
            the causes.
        ObstacleFileError: a malformed obstacle file.
    """
    started = time.perf_counter()
    if robot not in DEPLOY_ROBOTS:
        raise DeployError(f"cannot deploy to robot {robot!r}: one of {list(DEPLOY_ROBOTS)}")
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        raise DeployError(f"top must be a positive integer, got {top!r}")
    if isinstance(min_fitness, bool) or not isinstance(min_fitness, (int, float)) or not 0.0 <= min_fitness <= 1.0:
        raise DeployError(f"min_fitness must be a number in [0, 1], got {min_fitness!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise DeployError(f"limit must be a positive integer or None, got {limit!r}")
    if not penetration_tolerance >= 0:
        raise DeployError(f"penetration_tolerance must be >= 0 metres, got {penetration_tolerance!r}")
    boxes = load_obstacles(obstacles) if isinstance(obstacles, (str, os.PathLike)) else list(obstacles or [])
    try:
        run = load_run(run_dir, accept_version_change=accept_version_change, action="deploy")
    except (FileNotFoundError, ReplayInputError) as error:
        raise DeployError(str(error)) from None
    base_pose = _check_base_pose(default_base_pose(run.task) if robot_base is None else robot_base)
    out_dir = check_out_dir(Path(run_dir) / DEFAULT_OUT_NAME if out is None else Path(out))
    make_output_parent(out_dir)
    try:
        elites = successful_recordings(run, limit, purpose="deploy")
    except ReplayInputError as error:
        raise DeployError(str(error)) from None

    base_in_object = sapien.Pose(base_pose[:3], base_pose[3:])
    object_pose = sapien.Pose(run.task.object_pose[:3], run.task.object_pose[3:])
    base_world = object_pose * base_in_object
    task = {**run.task.to_dict(), "robot": robot, "robot_pose": target_base(base_world, robot)}
    # The replays read only the env's evaluation: no observations or rewards to compute each step.
    env = gym.make(
        ENV_ID,
        task=task,
        robot_uids=robot,
        interaction="replay",
        control_mode="pd_joint_pos",
        obs_mode="none",
        reward_mode="none",
        sim_backend="physx_cpu",
        render_backend="none",
    )
    try:
        base_env = env.unwrapped
        steps = base_env.schedule.total_steps
        if elites.trajectory.shape[1] != steps + 1:
            raise DeployError(
                f"{run.path}: its trajectories have {elites.trajectory.shape[1] - 1} control steps, the env's schedule "
                f"{steps}"
            )
        env.reset(seed=run.config.seed, options={"genotypes": elites.genotype[:1].numpy()})
        world_boxes = [(box, _box_world_pose(box, object_pose, base_world)) for box in boxes]
        checker = PathChecker(
            base_env,
            CollisionWorld(
                base_env, world_boxes, penetration_tolerance=penetration_tolerance, check_moving_part=check_moving_part
            ),
        )

        # The arm's root stands at the base times its mount (a robot turned to face the object).
        mount = base_env.robot_description.base_mount
        tcp_in_base = _to_base_frame(elites.trajectory, base_in_object * sapien.Pose(mount[:3], mount[3:]))
        same_arm = run.config.robot == robot
        fingers = len(base_env.robot_description.gripper_joints)
        same_arm_and_base = same_arm and np.allclose(base_pose, default_base_pose(run.task), atol=1e-6)
        check_started = time.perf_counter()
        verdicts = []
        for i in tqdm(range(len(elites)), disable=not progress, desc="deploy check", unit="elite"):
            verdicts.append(
                checker.check(
                    tcp_in_base[i],
                    # The recording's own finger joints (listed last) where the arm is the same; open otherwise.
                    finger_path=elites.qpos[i, :, -fingers:].numpy() if same_arm else None,
                    joint_positions=None if elites.joint_pos is None else elites.joint_pos[i].double().numpy(),
                    start_hint=elites.qpos[i, 0].numpy() if same_arm else None,
                    recorded_joint_path=elites.qpos[i].numpy() if same_arm_and_base else None,
                )
            )
        check_seconds = time.perf_counter() - check_started
        feasible = [i for i, verdict in enumerate(verdicts) if verdict.feasible]
        causes = dict(Counter(verdict.cause for verdict in verdicts if not verdict.feasible).most_common())
        if not feasible:
            listed = ", ".join(f"{cause}: {count}" for cause, count in causes.items())
            example = next(v.detail for v in verdicts if not v.feasible)
            raise NothingFeasibleError(
                f"none of the {len(elites)} successful trajectories of {run.path} can be followed by the {robot} from "
                "base "
                f"{[round(v, 4) for v in base_pose]} (object frame): {listed} (e.g. {example})",
                causes,
            )
        chosen = farthest_point_selection(
            elites.genotype[feasible, :3].numpy(), elites.fitness[feasible].numpy(), top, min_fitness=float(min_fitness)
        )
        selected = [feasible[j] for j in chosen.tolist()]
        joint_paths = np.stack([verdicts[i].joint_path for i in selected]).astype(np.float32)
        outcomes = None
        if verify:
            recordings = Recordings(
                genotype=elites.genotype[selected],
                fitness=elites.fitness[selected],
                cell_index=elites.cell_index[selected],
                trajectory=elites.trajectory[selected],
                qpos=torch.from_numpy(joint_paths),
            )
            outcomes = [replay_episode(env, recordings, j, seed=run.config.seed) for j in range(len(selected))]
        geometry = [
            _transform_points(shape, base_in_object.inv()) for shape in base_env.moving_part_geometry(run.task.s_init)
        ]
    finally:
        env.close()

    replay_successes = None if outcomes is None else sum(o.success for o in outcomes)
    report = DeployReport(
        out_dir=str(out_dir),
        robot=robot,
        base_pose=base_pose,
        successful_elites=len(elites),
        feasible=len(feasible),
        infeasible_causes=causes,
        selected=len(selected),
        replay_successes=replay_successes,
        replay_success_rate=None if outcomes is None else replay_successes / len(selected),
        seconds=0.0,
        check_seconds=check_seconds,
        extra=dict(
            run_dir=str(run.path.resolve()),
            min_fitness=float(min_fitness),
            source_robot=run.config.robot,
            task=run.config.task,
            control_freq=float(base_env.control_freq),
        ),
    )
    write_outputs(
        out_dir,
        report=report,
        elites=elites,
        selected=selected,
        verdicts=verdicts,
        tcp_in_base=tcp_in_base,
        joint_paths=joint_paths,
        joint_names=checker.joint_names,
        peak_speed=[checker.peak_speed_ratio(path) for path in joint_paths],
        outcomes=outcomes,
        boxes=[(box, base_world.inv() * pose) for box, pose in world_boxes],
        moving_part=geometry,
        started=started,
    )
    return DeployReport(**{**report.__dict__, "seconds": time.perf_counter() - started})


def _check_base_pose(pose) -> tuple[float, ...]:
    values = np.asarray(pose, dtype=np.float64) if not isinstance(pose, str) else np.array([])
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        raise DeployError(
            f"the robot base pose must be 7 finite numbers x y z qw qx qy qz (object frame), got {excerpt(pose)}"
        )
    norm = float(np.linalg.norm(values[3:]))
    if norm < 1e-6:
        raise DeployError(f"the robot base pose's quaternion is zero: {values[3:].tolist()}")
    if abs(norm - 1.0) > 1e-3:
        raise DeployError(f"the robot base pose's quaternion must be unit (norm {norm:.4f}): {values[3:].tolist()}")
    values[3:] /= norm
    return tuple(float(v) for v in values)


def _box_world_pose(box: ObstacleBox, object_pose: sapien.Pose, base_world: sapien.Pose) -> sapien.Pose:
    frame = object_pose if box.frame == "object" else base_world
    return frame * sapien.Pose(box.pose[:3], box.pose[3:])


def _to_base_frame(trajectory: torch.Tensor, base_in_object: sapien.Pose) -> np.ndarray:
    """``[n, T + 1, 7]`` object-frame poses -> the same in the base frame (float64)."""
    n, steps, _ = trajectory.shape
    base = Pose.create_from_pq(
        p=torch.tensor(base_in_object.p, dtype=torch.float64)[None],
        q=torch.tensor(base_in_object.q, dtype=torch.float64)[None],
    )
    poses = Pose.create(trajectory.reshape(-1, 7).double())
    out = (base.inv() * poses).raw_pose.reshape(n, steps, 7).numpy()
    # One hemisphere per path: q and -q are the same rotation, and a sign flip mid-path would
    # look like a jump to whoever interpolates the poses.
    flip = np.sum(out[:, 1:, 3:] * out[:, :-1, 3:], axis=-1) < 0
    signs = np.cumprod(np.where(flip, -1.0, 1.0), axis=1)
    out[:, 1:, 3:] *= signs[..., None]
    return out


def _transform_points(points: np.ndarray, pose: sapien.Pose) -> np.ndarray:
    matrix = pose.to_transformation_matrix()
    return points @ matrix[:3, :3].T + matrix[:3, 3]
