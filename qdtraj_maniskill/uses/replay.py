"""Replaying archive elites robot-driven, with the object passive (``qdtraj replay``).

QDTraj records each trajectory with the object guiding a compliant robot. A replay turns it into
a robot-driven motion: ``ArticulationActivation-v0`` with ``interaction="replay"`` puts the robot
at the elite's recorded first configuration, with its controllers' stiff gains, and the task joint
passive (no stiffness, damping, friction); :class:`PathFollower` then commands the recorded path
step by step through ManiSkill's controller:

* ``joint`` variant, ``pd_joint_pos``: the recorded robot joint positions;
* ``ee`` variant, ``pd_ee_delta_pose``: the recorded TCP poses, through ManiSkill's end-effector
  controller (its IK).

The gripper is commanded closed all along, as in the recording (a ``press`` run's gripper starts
closed too: its first recorded configuration). The replay fitness is QDTraj's own (the env's
``result()``): the joint-travel fraction at the last finger contact, the grasp judged at the end
of the close phase (a press's contact check for a run evaluated with the ``press`` interaction).
The replay success rate of a run is the share of its successful elites (fitness >= 0.65) whose
replay also reaches fitness >= 0.65; ``qdtraj replay`` prints it and writes it into the run's
``summary.json`` under ``"replay"``, one entry per variant.

With ``video=True`` it also films the first replays through ManiSkill's ``RecordEpisode`` when a
render device exists, or else draws them (recorded and replayed TCP paths with the moving part's
collision geometry at ``s_init`` and ``s_target``) in a matplotlib figure.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from mani_skill.agents.controllers import PDEEPoseController, PDJointPosController
from mani_skill.agents.controllers.base_controller import CombinedController
from mani_skill.utils.geometry.rotation_conversions import (
    matrix_to_euler_angles,
    quaternion_invert,
    quaternion_multiply,
    quaternion_to_matrix,
)
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.wrappers import RecordEpisode
from matplotlib import colormaps
from tqdm import tqdm

from qdtraj_maniskill.core.atomic import atomic_write_bytes, atomic_write_text, refuse_link
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.interactions import PRESS_INTERACTION
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.envs.articulation_activation import REPLAY_INTERACTION, ArticulationActivationEnv
from qdtraj_maniskill.envs.rendering import available_render_backend
from qdtraj_maniskill.registration import ENV_ID
from qdtraj_maniskill.runs.fingerprint import evaluated_interaction
from qdtraj_maniskill.runs.layout import ARCHIVE_FILE, SUMMARY_FILE, RunFolder, load_run  # noqa: F401  (load_run: re-exported for the uses)
from qdtraj_maniskill.runs.lock import RunFolderLock
from qdtraj_maniskill.runs.replay_log import ReplayLog
from qdtraj_maniskill.uses.figures import draw_shapes, figure_3d, frame_3d, png_bytes
from qdtraj_maniskill.uses.settings import DEFAULT_SHOWN_EPISODES, REPLAY_VARIANTS, SUPPORTED_CONTROL_MODES

GYM_ENV_ID = f"qdtraj_maniskill:{ENV_ID}"
"""The id under which ``gym.make`` finds the env without the caller importing this package first
(gymnasium imports the module before the ``:``): what exported datasets name."""
SUMMARY_KEY = "replay"
VIDEO_DIR = "replay_videos"


class ReplayInputError(QDTrajError, ValueError):
    """A run folder, archive or option that cannot be replayed or exported (the message says why)."""


@dataclass(frozen=True)
class Recordings:
    """Successful elites of an archive with what a replay needs, best first (``archive.best`` order).

    Attributes:
        genotype: ``[n, 7]`` start poses (object frame).
        fitness: ``[n]`` archive fitness.
        cell_index: ``[n, 3]`` archive cells.
        trajectory: ``[n, T + 1, 7]`` recorded TCP poses, object frame.
        qpos: ``[n, T + 1, D]`` recorded robot joint positions.
        joint_pos: ``[n, T + 1]`` the task joint's recorded positions, where the archive stores them.
    """

    genotype: torch.Tensor
    fitness: torch.Tensor
    cell_index: torch.Tensor
    trajectory: torch.Tensor
    qpos: torch.Tensor
    joint_pos: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.genotype.shape[0]


@dataclass(frozen=True)
class EpisodeOutcome:
    """One replayed elite.

    Attributes:
        fitness: the replay's QDTraj fitness (joint travel at the last contact).
        final_success: the env's ``success`` after the last step (joint travel from the state).
        trajectory: ``[T + 1, 7]`` replayed TCP poses, object frame (frozen after contact loss).
    """

    fitness: float
    final_success: bool
    trajectory: torch.Tensor

    @property
    def success(self) -> bool:
        """The replay reached ``SUCCESS_THRESHOLD``: what the replay success rate counts."""
        return self.fitness >= SUCCESS_THRESHOLD


@dataclass(frozen=True)
class ReplayReport:
    """The replay success rate of one run and variant (the ``summary.json`` entry).

    Attributes:
        task: the task reference.
        robot: the robot uid.
        variant: ``joint`` or ``ee``.
        control_mode: the control mode of the replayed actions.
        successful_elites: successful elites in the archive.
        replayed: how many were replayed (``limit`` best ones, or all).
        replay_successes: replays with fitness >= ``SUCCESS_THRESHOLD``.
        replay_success_rate: ``replay_successes / replayed``.
        mean_replay_fitness: over the replays.
        shown: the video folder or figure written by ``video=True``, else ``None``.
    """

    task: str
    robot: str
    variant: str
    control_mode: str
    successful_elites: int
    replayed: int
    replay_successes: int
    replay_success_rate: float
    mean_replay_fitness: float
    shown: str | None

    def to_dict(self) -> dict:
        return asdict(self)


def successful_recordings(run: RunFolder, limit: int | None = None, *, purpose: str = "replay") -> Recordings:
    """The run's successful elites, best first, at most ``limit`` of them.

    Args:
        purpose: what they are loaded for, in the error messages (``"deploy"`` for ``qdtraj deploy``).

    Raises:
        ReplayInputError: ``limit < 1``, the archive is empty or holds no successful elite, or it
            stores no trajectories or robot joint paths (``qpos``).
    """
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ReplayInputError(f"limit must be a positive integer or None, got {limit!r}")
    archive = run.archive
    if archive.num_elites == 0:
        raise ReplayInputError(f"{run.path}: the archive is empty: nothing to {purpose}")
    elites = archive.best(archive.num_elites)
    if elites.trajectory is None or "qpos" not in elites.extra:
        raise ReplayInputError(
            f"{run.path}: the archive stores no trajectories and robot joint paths (qpos) to {purpose}"
        )
    rows = elites.success.nonzero().flatten()
    if rows.numel() == 0:
        raise ReplayInputError(
            f"{run.path}: the archive holds no successful trajectory (fitness >= {SUCCESS_THRESHOLD}): nothing to "
            f"{purpose}"
        )
    rows = rows[:limit]
    joint_pos = elites.extra.get("joint_pos")
    return Recordings(
        genotype=elites.genotype[rows].cpu(),
        fitness=elites.fitness[rows].cpu(),
        cell_index=elites.cell_index[rows].cpu(),
        trajectory=elites.trajectory[rows].cpu(),
        qpos=elites.extra["qpos"][rows].cpu(),
        joint_pos=None if joint_pos is None else joint_pos[rows].cpu(),
    )


def check_control_mode(control_mode: str) -> str:
    """``control_mode`` if replays can be expressed in it.

    Raises:
        ReplayInputError: any other mode.
    """
    if control_mode not in SUPPORTED_CONTROL_MODES:
        raise ReplayInputError(
            f"unknown control mode {control_mode!r}: replays run in one of {list(SUPPORTED_CONTROL_MODES)}"
        )
    return control_mode


def replay_env_kwargs(run: RunFolder, control_mode: str, obs_mode: str = "state") -> dict:
    """``gym.make`` kwargs of the replay env for ``run``: JSON-serialisable, CPU, one sub-scene.

    The task of a run evaluated with the ``press`` interaction names it, so that the replay
    checks a press's contact as the run did, not a grasp."""
    task = run.task_kwarg
    if evaluated_interaction(run.task, run.config.interaction) == PRESS_INTERACTION and (
        run.task.interaction != PRESS_INTERACTION
    ):
        task = {**run.task.to_dict(), "interaction": PRESS_INTERACTION}
    return dict(
        task=task,
        robot_uids=run.config.robot,
        interaction=REPLAY_INTERACTION,
        control_mode=check_control_mode(control_mode),
        obs_mode=obs_mode,
        sim_backend="physx_cpu",
    )


class PathFollower:
    """Actions that make the replay env's robot follow one recorded path, in the env's control mode.

    ``pd_joint_pos``: step ``t``'s arm (or floating root) targets are the recorded joint
    positions at ``t + 1``. ``pd_ee_delta_pose``: the delta from the current TCP pose to the
    recorded one at ``t + 1`` in the controller's frame (root translation, root-aligned rotation),
    scaled into the normalised action space and clipped to it; it is computed from the current
    state at every step, so tracking errors do not add up. The gripper action is its controller's
    lowest, fully closed, as the recording's gripper target was.

    Args:
        env: the unwrapped replay env, reset at the path's start.
        trajectory: ``[T + 1, 7]`` recorded TCP poses, object frame.
        qpos: ``[T + 1, D]`` recorded robot joint positions.

    Raises:
        ReplayInputError: the env's controller is not one this class can drive.
    """

    def __init__(self, env: ArticulationActivationEnv, trajectory: torch.Tensor, qpos: torch.Tensor):
        controller = env.agent.controller
        device = env.device
        self._mode = env.control_mode
        self._qpos = qpos.to(device, torch.float32)
        description = env.robot_description
        if not isinstance(controller, CombinedController):
            # One controller over every joint (SO-100's, Koch's): the gripper joints' targets are
            # the recording's closing target, the others the recorded path.
            self._single = controller
            if self._mode != "pd_joint_pos" or type(controller) is not PDJointPosController:
                raise ReplayInputError(
                    f"cannot follow a path with {description.name}'s controller {controller!r} in {self._mode}: its "
                    "replays run in pd_joint_pos"
                )
            self._check_absolute(controller)
            joints = controller.active_joint_indices.cpu()
            names = [joint.name for joint in env.agent.robot.get_active_joints()]
            gripper = torch.tensor([names[int(j)] in description.gripper_joints for j in joints], device=device)
            targets = self._qpos[:, joints]
            self._joint_targets = torch.where(gripper, torch.full_like(targets, description.gripper_closed), targets)
            return
        self._single = None
        gripper_keys = [key for key in controller.controllers if key == "gripper"]
        carrying = set(description.drive_joints)
        arm_keys = [
            key
            for key, part in controller.controllers.items()
            if key != "gripper" and carrying & {joint.name for joint in part.joints}
        ]
        if len(arm_keys) != 1 or not gripper_keys:
            raise ReplayInputError(
                f"cannot follow a path with controller {controller!r}: expected one arm (or root) and one gripper "
                "controller"
            )
        self._controller = controller
        self._arm_key = arm_keys[0]
        self._arm = controller.controllers[self._arm_key]
        gripper = controller.controllers["gripper"]
        self._gripper_closed = torch.as_tensor(gripper.single_action_space.low, dtype=torch.float32, device=device)[
            None
        ]
        # Any other controller (a mobile base's, a torso's) holds its joints where they were recorded.
        self._held = {
            key: part for key, part in controller.controllers.items() if key not in (self._arm_key, "gripper")
        }
        if self._mode == "pd_joint_pos":
            if type(self._arm) is not PDJointPosController:
                raise ReplayInputError(
                    f"pd_joint_pos replays need absolute, unnormalised joint targets, got {self._arm!r}"
                )
            self._check_absolute(self._arm)
            self._joint_targets = qpos[:, self._arm.active_joint_indices.cpu()].to(device, torch.float32)
        elif self._mode == "pd_ee_delta_pose":
            config = self._arm.config
            if (
                not isinstance(self._arm, PDEEPoseController)
                or not config.use_delta
                or config.use_target
                or not config.normalize_action
                or config.frame != "root_translation:root_aligned_body_rotation"
            ):
                raise ReplayInputError(
                    f"pd_ee_delta_pose replays need ManiSkill's default delta EE pose controller, got {self._arm!r}"
                )
            low, high = (_vector3(bound, device) for bound in (config.pos_lower, config.pos_upper))
            self._pos_mid, self._pos_half = (high + low) / 2, (high - low) / 2
            # The controller turns a rotation action a (norm clipped to 1) into Euler XYZ angles a * rot_lower.
            self._rot_scale = _vector3(config.rot_lower, device)
            self._tcp_targets = (env.object_pose * Pose.create(trajectory.to(device, torch.float32))).raw_pose
        else:
            raise ReplayInputError(
                f"cannot follow a path in control mode {self._mode!r}: one of {list(SUPPORTED_CONTROL_MODES)}"
            )

    @staticmethod
    def _check_absolute(controller) -> None:
        if controller.config.use_delta or controller.config.normalize_action:
            raise ReplayInputError(
                f"pd_joint_pos replays need absolute, unnormalised joint targets, got {controller!r}"
            )

    def _held_action(self, part, t: int) -> torch.Tensor:
        """A held controller's action: the recorded positions of its joints where it takes
        absolute targets, else zeros (a delta or velocity controller keeps them still)."""
        size = part.single_action_space.shape[0]
        if isinstance(part, PDJointPosController) and not part.config.use_delta and not part.config.normalize_action:
            return self._qpos[t + 1, part.active_joint_indices.cpu()][None]
        return torch.zeros(1, size, device=self._qpos.device)

    def action(self, t: int) -> torch.Tensor:
        """``[1, A]`` action of control step ``t`` (0-based), toward the recorded state at ``t + 1``."""
        if self._single is not None:
            return self._joint_targets[t + 1][None]
        if self._mode == "pd_joint_pos":
            arm = self._joint_targets[t + 1][None]
        else:
            current = self._arm.ee_pose_at_base
            target = self._arm.root_link.pose.inv() * Pose.create(self._tcp_targets[t + 1][None])
            position = ((target.p - current.p - self._pos_mid) / self._pos_half).clamp(-1.0, 1.0)
            turn = quaternion_multiply(target.q, quaternion_invert(current.q))
            rotation = matrix_to_euler_angles(quaternion_to_matrix(turn), "XYZ") / self._rot_scale
            rotation = rotation / rotation.norm(dim=1, keepdim=True).clamp(min=1.0)
            arm = torch.cat([position, rotation], dim=1)
        held = {key: self._held_action(part, t) for key, part in self._held.items()}
        return self._controller.from_action_dict({self._arm_key: arm, "gripper": self._gripper_closed, **held})


def _vector3(bound: float | Sequence[float], device: torch.device) -> torch.Tensor:
    """A controller bound (one number or three) as a ``[3]`` float32 tensor."""
    return torch.tensor(np.broadcast_to(np.asarray(bound, dtype=np.float32), 3).copy(), device=device)


def replay_episode(env: gym.Env, recordings: Recordings, index: int, *, seed: int) -> EpisodeOutcome:
    """Resets ``env`` (a replay env, possibly wrapped) at elite ``index`` and replays its path.

    The reset options hold the genotype and the recorded first configuration as numpy arrays,
    so a ``RecordEpisode`` wrapper stores them in its JSON ``reset_kwargs``.

    Raises:
        ReplayInputError: the recordings' length differs from the env's schedule.
    """
    base: ArticulationActivationEnv = env.unwrapped
    steps = base.schedule.total_steps
    if recordings.trajectory.shape[1] != steps + 1:
        raise ReplayInputError(
            f"recorded trajectories have {recordings.trajectory.shape[1] - 1} control steps, the env's schedule "
            f"{steps}: "
            "replay with the schedule the run used"
        )
    options = {
        "genotypes": recordings.genotype[index : index + 1].numpy(),
        "start_qpos": recordings.qpos[index, :1].numpy(),
    }
    env.reset(seed=seed, options=options)
    follower = PathFollower(base, recordings.trajectory[index], recordings.qpos[index])
    info: dict = {}
    for t in range(steps):
        _, _, _, _, info = env.step(follower.action(t))
    result = base.result()
    return EpisodeOutcome(
        fitness=float(result.fitness[0]), final_success=bool(info["success"][0]), trajectory=result.trajectory[0].cpu()
    )


def replay_run(
    run_dir: str | os.PathLike,
    *,
    variant: str = "joint",
    limit: int | None = None,
    video: bool = False,
    progress: bool = False,
    accept_version_change: bool = False,
) -> ReplayReport:
    """Replays a run's successful elites and writes the replay success rate into its ``summary.json``.

    Each replay is appended to ``run_dir/replay_<variant>.jsonl`` as it finishes
    (:mod:`qdtraj_maniskill.runs.replay_log`): a replay that was interrupted continues where it
    stopped when run again. The run folder's lock is held throughout (one writer per folder).

    Args:
        run_dir: a ``qdtraj run`` output folder.
        variant: ``joint`` (recorded joint positions, ``pd_joint_pos``) or ``ee`` (recorded TCP
            poses through ManiSkill's ``pd_ee_delta_pose``).
        limit: replay only the ``limit`` best successful elites.
        video: also film (render device) or draw (matplotlib) the first
            ``DEFAULT_SHOWN_EPISODES`` replays, into ``run_dir/replay_videos/`` or
            ``run_dir/replay_<variant>.png``.
        progress: a tqdm bar on stderr.
        accept_version_change: replay a run made with other package versions (:func:`load_run`).

    Returns:
        The :class:`ReplayReport`, also stored as ``summary["replay"][variant]``.

    Raises:
        FileNotFoundError, FingerprintMismatchError, CorruptFileError: see :func:`load_run`.
        ReplayInputError: an unknown variant, a bad ``limit``, nothing to replay.
        RunLockedError: another process writes the run folder.
        RunFolderError: the run folder is not writable (raised before any replay).
    """
    if variant not in REPLAY_VARIANTS:
        raise ReplayInputError(f"unknown replay variant {variant!r}: one of {list(REPLAY_VARIANTS)}")
    run = load_run(run_dir, accept_version_change=accept_version_change)
    recordings = successful_recordings(run, limit)
    control_mode = REPLAY_VARIANTS[variant]
    with RunFolderLock(run.path, purpose="qdtraj replay"):
        log = ReplayLog(run.path, archive_path=run.path / ARCHIVE_FILE, variant=variant, seed=run.config.seed)
        env = gym.make(ENV_ID, **replay_env_kwargs(run, control_mode), render_backend="none")
        try:
            outcomes = []
            for i in tqdm(range(len(recordings)), disable=not progress, desc=f"replay {variant}", unit="elite"):
                row = log.matching(i, recordings.genotype[i])
                if row is not None:
                    outcome = EpisodeOutcome(
                        fitness=row["fitness"],
                        final_success=row["final_success"],
                        trajectory=torch.tensor(row["trajectory"], dtype=torch.float32),
                    )
                else:
                    outcome = replay_episode(env, recordings, i, seed=run.config.seed)
                    log.append(
                        i,
                        recordings.genotype[i],
                        fitness=outcome.fitness,
                        final_success=outcome.final_success,
                        trajectory=outcome.trajectory,
                    )
                outcomes.append(outcome)
            shown = None
            if video:
                shown_count = min(DEFAULT_SHOWN_EPISODES, len(recordings))
                if available_render_backend() != "none":
                    shown = _film_replays(run, recordings, shown_count, control_mode)
                else:
                    shown = _draw_replays(env.unwrapped, run, recordings, outcomes[:shown_count], variant)
        finally:
            env.close()
        report = _report(run, variant, control_mode, outcomes, shown)
        _write_summary(run.path, report)
    return report


def _report(
    run: RunFolder, variant: str, control_mode: str, outcomes: list[EpisodeOutcome], shown: Path | None
) -> ReplayReport:
    successes = sum(outcome.success for outcome in outcomes)
    return ReplayReport(
        task=run.config.task,
        robot=run.config.robot,
        variant=variant,
        control_mode=control_mode,
        successful_elites=int(run.archive.stats().num_successes),
        replayed=len(outcomes),
        replay_successes=int(successes),
        replay_success_rate=successes / len(outcomes),
        mean_replay_fitness=float(np.mean([outcome.fitness for outcome in outcomes])),
        shown=None if shown is None else str(shown),
    )


def _write_summary(run_dir: Path, report: ReplayReport) -> None:
    path = run_dir / SUMMARY_FILE
    try:
        summary = (
            json.loads(path.read_text(encoding="utf-8"))
            if path.is_file()
            else {"task": report.task, "robot": report.robot}
        )
    except (UnicodeDecodeError, ValueError):
        raise CorruptFileError(
            f"{path}: not valid JSON; the replay results are in {run_dir}/replay_{report.variant}.jsonl"
        ) from None
    summary.setdefault(SUMMARY_KEY, {})[report.variant] = report.to_dict()
    atomic_write_text(path, json.dumps(summary, indent=2, default=str) + "\n")


def _film_replays(run: RunFolder, recordings: Recordings, count: int, control_mode: str) -> Path:
    """Replays the first ``count`` elites again in a rendering env, one ManiSkill video each."""
    out = run.path / VIDEO_DIR
    refuse_link(out, "video folder")  # ManiSkill's recorder writes into it as it finds it
    env = gym.make(
        ENV_ID,
        **replay_env_kwargs(run, control_mode),
        render_backend=available_render_backend(),
        render_mode="rgb_array",
    )
    recorder = RecordEpisode(
        env, str(out), save_trajectory=False, save_video=True, save_on_reset=False, video_fps=env.unwrapped.control_freq
    )
    try:
        for i in range(count):
            replay_episode(recorder, recordings, i, seed=run.config.seed)
            recorder.flush_video(name=f"{control_mode}_elite{i:03d}")
    finally:
        recorder.close()
    return out


def _draw_replays(
    env: ArticulationActivationEnv, run: RunFolder, recordings: Recordings, outcomes: list[EpisodeOutcome], variant: str
) -> Path:
    """A 3-D figure of the recorded (dashed) and replayed (solid) TCP paths of ``outcomes`` over
    the moving part's collision shapes at ``s_init`` (grey) and ``s_target`` (blue)."""
    figure, axes = figure_3d((7.5, 6.5))
    points = []
    for joint_position, colour in ((run.task.s_init, "0.55"), (run.task.s_target, "tab:blue")):
        shapes = env.moving_part_geometry(joint_position)
        points.extend(shapes)
        draw_shapes(axes, shapes, colour=colour, alpha=0.25)
    cycle = colormaps["tab10"]
    for i, outcome in enumerate(outcomes):
        recorded = recordings.trajectory[i, :, :3].numpy()
        replayed = outcome.trajectory[:, :3].numpy()
        points.extend([recorded, replayed])
        colour = cycle(i % 10)
        axes.plot(*recorded.T, color=colour, linestyle="--", linewidth=1.2)
        axes.plot(
            *replayed.T,
            color=colour,
            linewidth=1.6,
            label=f"elite {i}: fitness {float(recordings.fitness[i]):.2f} -> replay {outcome.fitness:.2f}",
        )
    frame_3d(axes, np.concatenate(points, axis=0), frame="", legend_size=7)
    axes.set_title(
        f"{run.config.task} ({run.config.robot}), {variant} replay\nTCP recorded (dashed), replayed (solid); "
        "moving part at s_init (grey), s_target (blue)",
        fontsize=9,
    )
    return atomic_write_bytes(run.path / f"replay_{variant}.png", png_bytes(figure))
