"""How an episode moves the robot and the object: one small class per interaction.

``adaptive`` is QDTraj's object-guided evaluation: the object's stiff drive moves the task joint
along the schedule and the compliant robot follows what it holds. ``where2act`` and ``vatmart``
are the paper's robot-driven baselines (``baseline_motions.py``): the stiff robot's TCP follows a
path by IK every control step while the task joint is passive. ``press`` is robot-driven too:
the gripper starts closed, a pusher, and its TCP moves straight along the task joint's axis, in
the direction that takes the part from s_init to s_target, through the start gap, the stroke
and a small overshoot (a push button that stands too little proud to pinch); its contact check
replaces the grasp (``evaluation_state.apply_rules``). ``replay`` makes the env an
ordinary ManiSkill task: ``step(action)`` drives the stiff robot in its control mode and the task
joint is passive; a QD search does not use it (there is no action to evaluate a genotype with).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose

from qdtraj_maniskill.core.interactions import SEARCH_INTERACTIONS

from . import baseline_motions
from .placement import ArmIKSolver

if TYPE_CHECKING:
    from mani_skill.envs.sapien_env import BaseEnv  # the activation env (envs/articulation_activation.py)

REPLAY_INTERACTION = "replay"
ALL_INTERACTIONS = (*SEARCH_INTERACTIONS, REPLAY_INTERACTION)
"""Every value the env's ``interaction`` kwarg takes."""
COMPLIANT_DRIVE = (0.0, 0.1, 100.0)
"""(stiffness, damping, force limit) of the robot's arm / floating-root joints in the adaptive evaluation."""
OBJECT_DRIVE = (1e5, 1e3, 1e5)
"""(stiffness, damping, force limit) of the object joints: the task joint's drive and the holds."""


class Interaction:
    """What moves during an episode (class attributes) and the hooks that move it.

    Args:
        passive_damping, passive_friction: the task joint's drive damping and friction where it
            is passive (``None`` keeps the object's friction).
    """

    name: ClassVar[str]
    follows_schedule: ClassVar[bool] = False
    """The object's drive moves the task joint along the schedule; otherwise the joint is passive."""
    takes_actions: ClassVar[bool] = False
    """``step(action)`` drives the robot in its control mode; otherwise the action is ignored,
    the env closes the gripper and ``run_evaluation`` runs the schedule."""
    draws_from_episode_seed: ClassVar[bool] = False
    """An episode's motion depends on the reset's seed (a robot-driven baseline's random path)."""
    presses: ClassVar[bool] = False
    """The gripper starts closed and pushes the part: the evaluation checks a press's contact,
    not a grasp (``EvaluationState.press_window``), and start poses face the part
    (``link_surface.press_candidates``)."""

    def __init__(self, passive_damping: float = 1.0, passive_friction: float | None = None):
        self.passive_damping = float(passive_damping)
        self.passive_friction = None if passive_friction is None else float(passive_friction)

    def configure_drives(self, env: BaseEnv) -> None:
        """Drive gains after a scene is built: object joints held stiffly, the task joint passive
        (the robot keeps its controllers' stiff gains) unless the interaction follows the schedule."""
        for joint in env.object.get_active_joints():
            joint.set_drive_properties(*OBJECT_DRIVE)
        env.task_joint.set_drive_properties(0.0, self.passive_damping, OBJECT_DRIVE[2])
        if self.passive_friction is not None:
            env.task_joint.set_friction(self.passive_friction)

    def start_episode(
        self, env: BaseEnv, env_idx: torch.Tensor, genotypes: torch.Tensor, start_world: Pose, options: dict
    ) -> None:
        """Called at reset once the start poses of sub-scenes ``env_idx`` are known."""

    def before_control_step(self, env: BaseEnv) -> None:
        """Called before every control step."""

    @property
    def ik_seconds(self) -> float:
        """Wall time of the interaction's own IK solves."""
        return 0.0


class AdaptiveInteraction(Interaction):
    """QDTraj: the stiff object drive follows the schedule, the robot is compliant."""

    name = "adaptive"
    follows_schedule = True

    def configure_drives(self, env: BaseEnv) -> None:
        for joint in env.object.get_active_joints():
            joint.set_drive_properties(*OBJECT_DRIVE)
        for joint in env.robot_setup.drive_joints(env.agent):
            joint.set_drive_properties(*COMPLIANT_DRIVE)


class RobotDrivenInteraction(Interaction):
    """A baseline: after the close phase the stiff robot's TCP follows a per-genotype path.

    ``path_targets`` gives, per sub-scene, ``move_steps`` world TCP targets; every control step
    of the move phase one IK solve (warm-started at the current joints) turns the step's target
    into the drive joints' targets. The targets are turned into the robot's base frame once per
    episode, at its first move step (the base does not move within an episode).
    """

    draws_from_episode_seed = True

    def __init__(self, passive_damping: float = 1.0, passive_friction: float | None = None):
        super().__init__(passive_damping, passive_friction)
        self.tracker: ArmIKSolver | None = None
        self.paths: torch.Tensor | None = None
        """``[num_envs, move_steps, 7]`` world TCP targets of the current episodes."""
        self.base_paths: torch.Tensor | None = None
        """``paths`` in each sub-scene's robot base frame, valid where ``in_base_frame``."""
        self.in_base_frame: torch.Tensor | None = None
        """``[num_envs]`` bool: ``base_paths`` holds the current episode's targets."""

    def path_targets(
        self, genotypes: torch.Tensor, start_world: torch.Tensor, seed: int, steps: int, options: dict
    ) -> torch.Tensor:
        raise NotImplementedError

    def configure_drives(self, env: BaseEnv) -> None:
        super().configure_drives(env)
        if self.tracker is None:
            # The solver only holds the kinematic chain: it survives reconfigurations.
            names = [joint.name for joint in env.robot_setup.drive_joints(env.agent)]
            rest = env.robot_setup.rest_qpos.astype(np.float32)
            self.tracker = ArmIKSolver(env.agent.robot, env.tcp_link, names, rest, num_starts=1, max_iterations=100)
        self.paths = torch.zeros(env.num_envs, env.schedule.move_steps, 7, device=env.device)
        self.base_paths = torch.zeros_like(self.paths)
        self.in_base_frame = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)

    def start_episode(self, env, env_idx, genotypes, start_world, options) -> None:
        seed = int(env._episode_seed[0]) if env._episode_seed is not None else 0
        self.paths[env_idx] = self.path_targets(genotypes, start_world.raw_pose, seed, env.schedule.move_steps, options)
        self.in_base_frame[env_idx] = False

    def before_control_step(self, env: BaseEnv) -> None:
        """Joint targets that put the TCP on this control step's path target."""
        k = env.evaluation.steps - env.schedule.close_steps
        moving = (k >= 0) & ~env.evaluation.done
        if not moving.any():
            return
        rows = torch.from_numpy(moving.nonzero()[0]).to(env.device)
        step = torch.from_numpy(np.minimum(k[moving], env.schedule.move_steps - 1)).to(env.device)
        robot = env.agent.robot
        fresh = rows[~self.in_base_frame[rows]]
        if len(fresh):  # the episode's first move step: its whole path into the base frame
            steps = self.paths.shape[1]
            base = Pose.create(robot.pose.raw_pose[fresh].repeat_interleave(steps, dim=0))
            path = Pose.create(self.paths[fresh].reshape(-1, 7))
            self.base_paths[fresh] = (base.inv() * path).raw_pose.reshape(len(fresh), steps, 7)
            self.in_base_frame[fresh] = True
        qpos = robot.get_qpos()[rows]
        solved = self.tracker.track(Pose.create(self.base_paths[rows, step]), qpos)
        commands = robot.get_qpos().clone()
        commands[rows] = solved
        env.drive_targets.write(commands[:, env.drive_qpos_index])

    @property
    def ik_seconds(self) -> float:
        return 0.0 if self.tracker is None else self.tracker.solve_seconds


class Where2ActInteraction(RobotDrivenInteraction):
    """Where2Act-AS: one of six straight primitives of ``primitive_length`` metres per genotype;
    ``reset(options={"where2act_primitives": [B]})`` overrides the drawn ones."""

    name = "where2act"

    def __init__(
        self, passive_damping: float = 1.0, passive_friction: float | None = None, primitive_length: float = 0.3
    ):
        super().__init__(passive_damping, passive_friction)
        self.primitive_length = float(primitive_length)

    def path_targets(self, genotypes, start_world, seed, steps, options) -> torch.Tensor:
        primitives = options.get("where2act_primitives")
        if primitives is None:
            primitives = baseline_motions.where2act_primitives(genotypes, seed)
        primitives = torch.as_tensor(primitives, dtype=torch.long, device=genotypes.device).reshape(-1)
        if primitives.shape[0] != genotypes.shape[0] or bool(((primitives < 0) | (primitives > 5)).any()):
            raise ValueError(
                f'reset options["where2act_primitives"] must be {genotypes.shape[0]} indices in 0..5, got '
                f"{primitives.tolist()}"
            )
        return baseline_motions.where2act_paths(start_world, primitives, self.primitive_length, steps)


class VatMartInteraction(RobotDrivenInteraction):
    """VAT-Mart-AS: ``num_waypoints`` random residual waypoints per genotype."""

    name = "vatmart"

    def __init__(
        self,
        passive_damping: float = 1.0,
        passive_friction: float | None = None,
        num_waypoints: int = 5,
        position_step: float = 0.06,
        rotation_step_deg: float = 15.0,
    ):
        super().__init__(passive_damping, passive_friction)
        self.options = dict(
            num_waypoints=int(num_waypoints),
            position_step=float(position_step),
            rotation_step_deg=float(rotation_step_deg),
        )

    def path_targets(self, genotypes, start_world, seed, steps, options) -> torch.Tensor:
        generators = baseline_motions.individual_generators(genotypes, seed)
        return baseline_motions.vatmart_paths(start_world, generators, steps=steps, **self.options)


PRESS_APPROACH = 0.01
"""Metres of a press's path before the stroke: the start gap it may cross (press candidates start
``link_surface.PRESS_GAP`` in front of the part)."""
PRESS_OVERSHOOT = 0.003
"""Metres a press's path goes past the stroke, so that the part reaches s_target although the stiff
arm lags its targets a little."""
PRESS_RETURN_SPRING = 500.0
"""N/m: the stiffness with which a pressed part's drive holds it at s_init, a push button's return
spring. Passive, a part whose axis leans a little downwards (a control panel tilted back) slides
to its stop under its own weight before anything touches it; held by this spring it gives way
to a push of about 1 N over a 2 mm stroke and sags by a tenth of a millimetre under 20 g."""


class PressInteraction(RobotDrivenInteraction):
    """The closed gripper pushes the part: the TCP moves ``PRESS_APPROACH`` + the stroke +
    ``PRESS_OVERSHOOT`` metres along the env's ``push_direction()``, orientation kept, the same
    path for every seed; the task joint has no drive but its ``PRESS_RETURN_SPRING`` towards s_init."""

    name = "press"
    presses = True
    draws_from_episode_seed = False

    def configure_drives(self, env: BaseEnv) -> None:
        super().configure_drives(env)
        env.task_joint.set_drive_properties(PRESS_RETURN_SPRING, self.passive_damping, OBJECT_DRIVE[2])
        self._direction_world = env.object_pose.to_transformation_matrix()[0, :3, :3].float() @ torch.as_tensor(
            env.push_direction(), dtype=torch.float32, device=env.device
        )
        self._length = PRESS_APPROACH + abs(float(env.task.travel)) + PRESS_OVERSHOOT

    def path_targets(self, genotypes, start_world, seed, steps, options) -> torch.Tensor:
        direction = self._direction_world.to(start_world.device).expand(start_world.shape[0], -1)
        return baseline_motions.straight_paths(start_world, direction, self._length, steps)


class ReplayInteraction(Interaction):
    """An ordinary ManiSkill task: the caller's actions drive the stiff robot; the replay of a
    press (the env's ``judges_press``) keeps the part's ``PRESS_RETURN_SPRING``."""

    name = REPLAY_INTERACTION
    takes_actions = True

    def configure_drives(self, env: BaseEnv) -> None:
        Interaction.configure_drives(self, env)
        if getattr(env, "judges_press", False):
            env.task_joint.set_drive_properties(PRESS_RETURN_SPRING, self.passive_damping, OBJECT_DRIVE[2])


@dataclass(frozen=True)
class InteractionOptions:
    """The env kwargs that configure the interactions (``gym.make(..., primitive_length=0.2)``), with their defaults.

    Attributes:
        passive_damping, passive_friction: the task joint's drive damping and friction where it
            is passive (``None`` keeps the object's friction).
        primitive_length: where2act, metres along the primitive's direction.
        vatmart_waypoints, vatmart_position_step, vatmart_rotation_step_deg: VAT-Mart's random
            residual waypoints: how many, and each one's largest step (metres, degrees).
    """

    passive_damping: float = 1.0
    passive_friction: float | None = None
    primitive_length: float = 0.3
    vatmart_waypoints: int = 5
    vatmart_position_step: float = 0.06
    vatmart_rotation_step_deg: float = 15.0


INTERACTION_OPTIONS = tuple(f.name for f in fields(InteractionOptions))
"""The names of :class:`InteractionOptions`' fields: the env passes these kwargs to :func:`make_interaction`."""


def make_interaction(name: str, **options: Any) -> Interaction:
    """The interaction called ``name`` (one of ``ALL_INTERACTIONS``) with ``options``
    (:class:`InteractionOptions`' fields)."""
    if name not in ALL_INTERACTIONS:
        raise ValueError(f"ArticulationActivation-v0: interaction must be one of {ALL_INTERACTIONS}, got {name!r}")
    o = InteractionOptions(**options)
    passive_damping, passive_friction = o.passive_damping, o.passive_friction
    if not passive_damping >= 0:
        raise ValueError(f"ArticulationActivation-v0: passive_damping must be >= 0, got {passive_damping!r}")
    if passive_friction is not None and not passive_friction >= 0:
        raise ValueError(f"ArticulationActivation-v0: passive_friction must be >= 0 or None, got {passive_friction!r}")
    if o.vatmart_waypoints < 1:
        raise ValueError(f"ArticulationActivation-v0: vatmart_waypoints must be >= 1, got {o.vatmart_waypoints}")
    passive = dict(passive_damping=passive_damping, passive_friction=passive_friction)
    if name == "adaptive":
        return AdaptiveInteraction(**passive)
    if name == "where2act":
        return Where2ActInteraction(**passive, primitive_length=o.primitive_length)
    if name == "press":
        return PressInteraction(**passive)
    if name == "vatmart":
        return VatMartInteraction(
            **passive,
            num_waypoints=o.vatmart_waypoints,
            position_step=o.vatmart_position_step,
            rotation_step_deg=o.vatmart_rotation_step_deg,
        )
    return ReplayInteraction(**passive)
