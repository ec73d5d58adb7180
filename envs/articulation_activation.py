"""ArticulationActivation-v0: one batched QDTraj evaluation per episode."""

from __future__ import annotations

import contextlib
import logging
import time
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.agents.robots import FloatingPandaGripper, Panda
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.logging_utils import logger as maniskill_logger
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation, Link
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SceneConfig, SimConfig

from qdtraj_maniskill.evaluation.result import SUCCESS_THRESHOLD, EvaluationResult
from qdtraj_maniskill.genotypes import GenotypeError, as_genotype_tensor, validate_genotypes
from qdtraj_maniskill.rendering import resolve_render_backend
from qdtraj_maniskill.tasks import DEFAULT_TASK, ActivationTask, load_task

from . import baseline_motions
from .contacts import PairwiseContactQuery
from .fresh_physx import can_move_to_fresh_physx_system, move_to_fresh_physx_system
from .joint_targets import JointTargetWriter
from .object_loading import _shape_points, load_task_object, moving_link_bounds, object_hold_qpos
from .placement import ArmIKSolver, FloatingRootPlacer, IKSolutions
from .schedule import EvaluationSchedule

DEFAULT_SCHEDULE = EvaluationSchedule()


class _DropRepeatedMimicWarning(logging.Filter):
    """ManiSkill warns about the floating gripper's mimic config each time its controllers are
    built, once per env (and per reset where the scene is rebuilt), so keep only the first."""

    MESSAGE = "Mimic targets dictionary is missing"

    def __init__(self):
        super().__init__()
        self.seen = False

    def filter(self, record: logging.LogRecord) -> bool:
        if self.MESSAGE not in record.getMessage():
            return True
        first, self.seen = not self.seen, True
        return first


maniskill_logger.addFilter(_DropRepeatedMimicWarning())

FINGER_CONTACT_FORCE = 0.5
"""Newtons: a finger touches the part when their pairwise contact force reaches this."""
START_COLLISION_FORCE = 1.0
"""Newtons: a robot link pushing on the object this hard before the gripper closes is a start collision."""
UNSTABLE_SPEED = 50.0
"""rad/s or m/s: a robot or object joint faster than this means the simulation blew up."""
GRIPPER_OPEN = 0.04
GRIPPER_CLOSED_TARGET = -0.01
"""ManiSkill's own closed target for the panda fingers: below zero so thin parts are still squeezed (about 19 N)."""
COMPLIANT_DRIVE = (0.0, 0.1, 100.0)
"""(stiffness, damping, force limit) of the robot's arm / floating-root joints during the evaluation."""
OBJECT_DRIVE = (1e5, 1e3, 1e5)
"""(stiffness, damping, force limit) of the object joints: the task joint's drive and the holds."""
SUPPORTED_INTERACTIONS = ("adaptive", "where2act", "vatmart")
"""The interactions a QD search evaluates genotypes with. ``adaptive``: QDTraj's object-guided
evaluation. The others are the paper's robot-driven baselines (``baseline_motions.py``): the
robot is stiff and moves its end effector while the object joint is passive."""
ROBOT_DRIVEN_INTERACTIONS = ("where2act", "vatmart")
REPLAY_INTERACTION = "replay"
"""The env as an ordinary ManiSkill task: ``step(action)`` drives the stiff robot in its control
mode, the object joint is passive. Replays of archive elites and policies run in it; a QD search
does not (there is no action to evaluate a genotype with), so it is not in ``SUPPORTED_INTERACTIONS``."""
ENV_INTERACTIONS = (*SUPPORTED_INTERACTIONS, REPLAY_INTERACTION)
"""Every value the env's ``interaction`` kwarg takes."""
MAX_DENSE_REWARD = 5.0
"""``interaction="replay"``: the dense reward of a successful state; the normalised reward divides by it."""
RENDER_CAMERA_EYE = (-1.4, -1.0, 1.3)
RENDER_CAMERA_TARGET = (0.0, 0.0, 0.45)
"""Replay mode's human render camera, object frame (metres): in front of the object (its front
faces -x), to one side and above, looking at the box's handle height."""


@register_env("ArticulationActivation-v0", max_episode_steps=DEFAULT_SCHEDULE.total_steps)
class ArticulationActivationEnv(BaseEnv):
    """
    **Task Description:**
    Activate one joint of an articulated object: move it from ``s_init`` to ``s_target`` (an
    ``ActivationTask``, e.g. close the experimental box's door from 90 deg to 0 deg) while the
    robot holds the part it grasped. This is QDTraj's adaptive evaluation: every episode
    evaluates one start pose (genotype) per sub-scene. Reset puts the robot's TCP at the
    genotype (panda: multi-start IK with joint limits; floating gripper: its root at the pose),
    gripper open, object joint at ``s_init``. The episode then runs one fixed schedule
    (``EvaluationSchedule``) for all sub-scenes: close the gripper; judge the grasp (both fingers
    touch the task's moving link); the robot is compliant (stiffness 0, damping 0.1) from the
    start while a stiff drive moves the object joint from ``s_init`` to ``s_target`` through
    linear intermediate targets; contact is lost after ``detach_patience`` control steps in a
    row without any finger on the moving link. The TCP pose in the object frame and the robot's
    qpos are recorded after reset and after every control step. An evaluation depends only on
    its genotype and seed: on the CPU backend every reset moves the scene's bodies into a new
    PhysX system (``fresh_physx.py``); GPU scenes and scenes with rendering are rebuilt.

    ``interaction="where2act"`` or ``"vatmart"`` swaps in the paper's robot-driven baselines
    after the same reach, close and grasp check: the robot keeps its controllers' stiff gains and
    its TCP follows a path (one of Where2Act's six straight primitives of ``primitive_length``
    metres, or ``vatmart_waypoints`` random residual waypoints; ``baseline_motions.py``) by IK
    every control step, while the task joint is passive (no stiffness, ``passive_damping``).
    The fitness is the same joint-travel fraction, clipped to [0, 1].

    ``step(action)`` advances the schedule by one control step. In the modes above the action
    is ignored: the object (or the baseline's path) guides the robot, so there is nothing for a
    policy to command; the action space is the robot controller's so ManiSkill wrappers and
    scripts work unchanged. ``run_evaluation()`` runs the rest of the schedule without building
    observations and returns the ``EvaluationResult``; ``evaluate_genotypes(g)`` is reset plus that.

    ``interaction="replay"`` makes it an ordinary ManiSkill task for policies and replays: the
    same reset (robot at the genotype, gripper open), then ``step(action)`` applies the action in
    the env's ``control_mode`` (``pd_joint_pos``, ``pd_ee_delta_pose``, ...) to the robot with its
    controllers' stiff gains, gripper included; nothing else moves the robot or the object. The
    task joint is passive (no stiffness, ``passive_damping``, the object's joint friction unless
    ``passive_friction`` is given); other joints are held as in every mode. ``evaluate()`` and the
    rewards depend on the physical state only, so ``set_state_dict`` (ManiSkill's replay tool)
    reproduces them. ``result()`` still reports the QDTraj fitness of an episode started by a
    reset (grasp at the end of the close phase, joint travel at the last contact), which is the
    replay fitness of ``qdtraj_maniskill.replay``. A human render camera exists only in this mode.

    **Randomizations:**
    - ``reset(options={"genotypes": g})`` uses the given start poses: ``g`` is ``[num_envs, 7]``
      (or ``[len(env_idx), 7]`` with ``options["env_idx"]``), rows (x, y, z, qw, qx, qy, qz) in
      the object frame; a tensor or numpy array, and in replay mode also nested lists, which is
      what ManiSkill's replay tool passes back from a recorded episode's JSON ``reset_kwargs``.
    - Without genotypes, each reset sub-scene draws a start pose from the env's seeded episode
      RNG: position uniform in ``search_region()`` (the moving link's bounding box at s_init,
      plus a 5 cm margin), orientation uniform on SO(3). ``self.genotypes`` holds the poses in use.

    In every mode ``get_state_dict()`` adds ``"genotype"`` (``[num_envs, 7]``) to ManiSkill's
    state and ``set_state_dict`` restores it, so a recorded episode names its start pose even
    where ``RecordEpisode`` writes no reset kwargs (``num_envs > 1``).

    **Success Conditions:**
    - ``interaction="replay"``: the task joint has travelled at least 0.65 of the way from
      ``s_init`` to ``s_target`` (``progress``, from the current joint position); ``fail`` is a
      non-finite or exploding state. The dense reward (at most ``MAX_DENSE_REWARD``) is
      ``1 - tanh(5 d)`` for the distance ``d`` from the TCP to the grasp point (the genotype's
      position, moving with the part), plus 1 while both fingers touch the moving link, plus
      ``3 * progress``; a success scores ``MAX_DENSE_REWARD``.
    - Other modes: the schedule has finished (or contact was lost) and the fitness, the fraction of the
      joint travel from ``s_init`` to ``s_target`` done while a finger still touched the moving
      link, is at least 0.65. ``fail`` is the evaluation finished below that.
    - Start poses the arm cannot reach (``ik_success`` False) or that touch the object before
      the gripper closes (``start_collision``) score 0 and finish at once, as do sub-scenes
      whose simulation blew up (``physics_unstable``).
    """

    SUPPORTED_ROBOTS = ["panda", "floating_panda_gripper"]
    SUPPORTED_REWARD_MODES = ["normalized_dense", "dense", "sparse", "none"]
    agent: Panda | FloatingPandaGripper

    def __init__(
        self,
        *args,
        task: str | dict | None = None,
        robot_uids: str | None = None,
        interaction: str = "adaptive",
        schedule: dict | None = None,
        region_margin: float = 0.05,
        ik_starts: int = 20,
        passive_damping: float = 1.0,
        passive_friction: float | None = None,
        primitive_length: float = 0.3,
        vatmart_waypoints: int = 5,
        vatmart_position_step: float = 0.06,
        vatmart_rotation_step_deg: float = 15.0,
        render_backend: str | None = None,
        **kwargs,
    ):
        self.task: ActivationTask = load_task(task if task is not None else DEFAULT_TASK)
        if robot_uids is None:
            robot_uids = self.task.robot
        if robot_uids not in self.SUPPORTED_ROBOTS:
            raise ValueError(f"ArticulationActivation-v0: robot_uids must be one of {self.SUPPORTED_ROBOTS}, got {robot_uids!r}")
        if interaction not in ENV_INTERACTIONS:
            raise ValueError(f"ArticulationActivation-v0: interaction must be one of {ENV_INTERACTIONS}, got {interaction!r}")
        if not region_margin >= 0:
            raise ValueError(f"ArticulationActivation-v0: region_margin must be >= 0 metres, got {region_margin!r}")
        if ik_starts < 1:
            raise ValueError(f"ArticulationActivation-v0: ik_starts must be >= 1, got {ik_starts}")
        self.interaction = interaction
        self.robot_driven = interaction in ROBOT_DRIVEN_INTERACTIONS
        """The env moves the stiff robot along a baseline path (where2act, vatmart)."""
        self.replay = interaction == REPLAY_INTERACTION
        """The caller's actions move the stiff robot."""
        self.object_passive = self.robot_driven or self.replay
        if not passive_damping >= 0:
            raise ValueError(f"ArticulationActivation-v0: passive_damping must be >= 0, got {passive_damping!r}")
        if passive_friction is not None and not passive_friction >= 0:
            raise ValueError(f"ArticulationActivation-v0: passive_friction must be >= 0 or None, got {passive_friction!r}")
        if vatmart_waypoints < 1:
            raise ValueError(f"ArticulationActivation-v0: vatmart_waypoints must be >= 1, got {vatmart_waypoints}")
        self.passive_damping = float(passive_damping)
        self.passive_friction = None if passive_friction is None else float(passive_friction)
        self.primitive_length = float(primitive_length)
        self.vatmart_options = dict(
            num_waypoints=int(vatmart_waypoints),
            position_step=float(vatmart_position_step),
            rotation_step_deg=float(vatmart_rotation_step_deg),
        )
        self.physics_seconds = 0.0
        """Wall time spent inside PhysX steps since the env was made (benchmarks read it)."""
        self._ik = self._tracker = None
        self.schedule = EvaluationSchedule(**(schedule or {}))
        self.region_margin = float(region_margin)
        self._ik_starts = int(ik_starts)
        # Every evaluation must depend only on its genotype, and a PhysX scene remembers what it
        # simulated (fresh_physx.py): the first scene is built with ManiSkill's reconfiguration
        # at every reset, then a CPU scene without rendering moves its bodies into a new PhysX
        # system at each reset instead (~0.1 ms, bit-identical results) unless the caller chose
        # a reconfiguration_freq. GPU and rendering scenes are rebuilt at every reset.
        requested_freq = kwargs.pop("reconfiguration_freq", None)
        super().__init__(
            *args,
            robot_uids=robot_uids,
            render_backend=resolve_render_backend(render_backend),
            reconfiguration_freq=1 if requested_freq is None else requested_freq,
            **kwargs,
        )
        self._fresh_physx_each_reset = can_move_to_fresh_physx_system(self.scene)
        """Each reset moves the scene's bodies into a new PhysX system (CPU, no rendering)."""
        if requested_freq is None and self._fresh_physx_each_reset:
            self.reconfiguration_freq = 0

    def _clear_sim_state(self):
        if getattr(self, "_fresh_physx_each_reset", False):  # unset during __init__'s first reset
            self._set_scene_config()
            move_to_fresh_physx_system(self.scene)
        super()._clear_sim_state()

    def _clear(self):
        # BaseEnv._clear ends with gc.collect() to release GPU memory: 117 of the 140 ms a CPU
        # reconfigure costs (rendering CPU scenes reconfigure at every reset). A CPU scene is
        # freed by reference counting, so skip it there.
        if self._sim_device.is_cuda():
            return super()._clear()
        self._close_viewer()
        self.agent = None
        self._sensors = dict()
        self._human_render_cameras = dict()
        self.scene = None
        self._hidden_objects = []

    @property
    def _default_sim_config(self):
        # 200 Hz: the prototype found 100 Hz unreliable for finger contacts and 500 Hz no better.
        # A 5 mm contact offset (ManiSkill: 2 cm) cut a full evaluation from ~123 to ~75-90 ms with
        # the same handle outcomes and random-search grasp/success rates (README); fewer solver
        # iterations did change outcomes, so ManiSkill's 15 stay.
        return SimConfig(
            sim_freq=200,
            control_freq=20,
            spacing=5,
            scene_config=SceneConfig(solver_position_iterations=15, solver_velocity_iterations=1, contact_offset=0.005),
        )

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=self.task.robot_pose[:3], q=self.task.robot_pose[3:]))

    def _load_scene(self, options: dict):
        self.object: Articulation = load_task_object(self.scene, self.task)
        self.task_joint = self.object.joints_map[self.task.joint]
        self.moving_link: Link = self.object.links_map[self.task.moving_link]
        self._ground = _build_ground(self.scene)

    def _after_reconfigure(self, options: dict):
        robot = self.agent.robot
        active = robot.get_active_joints()
        self._gripper_joints = [robot.joints_map[n] for n in self.agent.gripper_joint_names]
        drive_names = self.agent.arm_joint_names if isinstance(self.agent, Panda) else self.agent.root_joint_names
        self._compliant_joints = [robot.joints_map[n] for n in drive_names]
        self._gripper_qpos_index = [active.index(j) for j in self._gripper_joints]
        self._tcp = self.agent.tcp
        self._fingers = [self.agent.finger1_link, self.agent.finger2_link]
        robot_links = [l for l in robot.get_links() if len(l._bodies[0].get_collision_shapes()) > 0]
        object_links = [l for l in self.object.get_links() if len(l._bodies[0].get_collision_shapes()) > 0]
        self._contacts = PairwiseContactQuery(
            self.scene,
            [([self._fingers[0]], [self.moving_link]), ([self._fingers[1]], [self.moving_link]), (robot_links, object_links)],
        )

        obj_active = self.object.get_active_joints()
        self._task_joint_index = obj_active.index(self.task_joint)
        self._object_start_qpos = object_hold_qpos(self.task, self.object).to(self.device)
        for joint in obj_active:
            joint.set_drive_properties(*OBJECT_DRIVE)
        if self.object_passive:
            # The task joint is passive: no stiffness, only damping (and its friction). The
            # robot keeps its controllers' stiff gains.
            self.task_joint.set_drive_properties(0.0, self.passive_damping, OBJECT_DRIVE[2])
            if self.passive_friction is not None:
                self.task_joint.set_friction(self.passive_friction)
        else:
            for joint in self._compliant_joints:
                joint.set_drive_properties(*COMPLIANT_DRIVE)
        for joint in self._gripper_joints:
            joint.set_drive_properties(self.agent.gripper_stiffness, self.agent.gripper_damping, self.agent.gripper_force_limit)

        self._object_pose = _batched_pose(self.task.object_pose, self.device)
        self._robot_base_pose = _batched_pose(self.task.robot_pose, self.device)
        self._set_object_state(torch.arange(self.num_envs, device=self.device))
        if self.gpu_sim_enabled:
            self.scene._gpu_apply_all()
            self.scene.px.gpu_update_articulation_kinematics()
            self.scene._gpu_fetch_all()
        low, high = moving_link_bounds(self.moving_link, self._object_pose)
        self._region = (low - self.region_margin, high + self.region_margin)
        self._moving_link_start = self._object_pose.inv() * self.moving_link.pose

        targets, velocities = self.schedule.joint_targets(
            self.task.s_init, self.task.s_target, self._sim_steps_per_control, self.sim_timestep
        )
        self._target_table = targets.to(self.device, torch.float32)
        self._velocity_table = velocities.to(self.device, torch.float32)
        self._target_list = targets.tolist()
        self._velocity_list = velocities.tolist()
        self._joint_writer = JointTargetWriter(self.scene, self.object, self.task_joint)
        self._gripper_writer = JointTargetWriter(self.scene, robot, *self._gripper_joints)
        self._drive_writer = JointTargetWriter(self.scene, robot, *self._compliant_joints)
        self._drive_qpos_index = [active.index(j) for j in self._compliant_joints]

        if isinstance(self.agent, Panda):
            rest = self.agent.keyframes["rest"].qpos.copy()
            rest[self._gripper_qpos_index] = GRIPPER_OPEN
            self._rest_qpos = torch.tensor(rest, device=self.device, dtype=torch.float32)
            if self._ik is None:
                # The solver only holds the kinematic chain: it survives reconfigurations.
                self._ik = ArmIKSolver(robot, self._tcp, self.agent.arm_joint_names, rest, num_starts=self._ik_starts)
            self._root_placer = None
        else:
            zero = torch.zeros(robot.max_dof, device=self.device)
            zero[self._gripper_qpos_index] = GRIPPER_OPEN
            self._rest_qpos = zero
            robot.set_qpos(zero)
            self._root_placer = FloatingRootPlacer(robot, self._tcp)
            self._ik = None
        if self.robot_driven and self._tracker is None:
            self._tracker = ArmIKSolver(
                robot, self._tcp, [j.name for j in self._compliant_joints], self._rest_qpos.cpu().numpy(), num_starts=1, max_iterations=100
            )
        self._allocate_buffers()

    def _allocate_buffers(self):
        n, t = self.num_envs, self.schedule.total_steps
        zeros_bool = lambda: torch.zeros(n, dtype=torch.bool, device=self.device)  # noqa: E731
        self.genotypes = torch.zeros(n, 7, device=self.device)
        self.genotypes[:, 3] = 1
        self.ik_success = zeros_bool()
        self.start_collision = zeros_bool()
        self.grasp_success = zeros_bool()
        self.physics_unstable = zeros_bool()
        self.done = zeros_bool()
        self.fitness = torch.zeros(n, device=self.device)
        self.detach_step = torch.zeros(n, dtype=torch.long, device=self.device)
        self._last_contact_step = torch.zeros(n, dtype=torch.long, device=self.device)
        # World-frame TCP poses; converted to the object frame once, when results are read.
        self._tcp_world_path = torch.zeros(n, t + 1, 7, device=self.device)
        self._qpos_path = torch.zeros(n, t + 1, self.agent.robot.max_dof, device=self.device)
        self._joint_path = torch.zeros(n, t + 1, device=self.device)
        self._ee_paths = torch.zeros(n, self.schedule.move_steps, 7, device=self.device)
        self._touching = torch.zeros(n, 2, dtype=torch.bool, device=self.device)

    # ------------------------------------------------------------------ episode
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        # The device mode intercepts every torch call (~3 us each, ~2 ms per reset); on the CPU
        # backend the default device already is the env's.
        with torch.device(self.device) if self.gpu_sim_enabled else contextlib.nullcontext():
            genotypes = self._episode_genotypes(env_idx, options)
            start_qpos = self._episode_start_qpos(env_idx, options)
            b = len(env_idx)
            targets_world = self._object_pose * Pose.create_from_pq(p=genotypes[:, :3], q=genotypes[:, 3:])
            robot = self.agent.robot
            can_step = not self.gpu_sim_enabled or b == self.num_envs
            self._set_object_state(env_idx)
            if self._ik is not None:
                # Always the nominal base pose: a fixed root read back from PhysX drifts by ~1e-8
                # per step, and carrying that drift over made evaluations depend on history.
                base_pose = self._robot_base_pose
                robot.set_root_pose(base_pose)
            else:
                robot.set_root_pose(self._root_placer.root_poses(targets_world))
            if start_qpos is not None:
                qpos = start_qpos
                ik_ok = torch.ones(b, dtype=torch.bool)
                collided = torch.zeros(b, dtype=torch.bool)
            else:
                if self._ik is not None:
                    candidates = self._ik.candidates(base_pose.inv() * targets_world, self.MAX_IK_CANDIDATES)
                    ik_ok = torch.tensor([bool(c) for c in candidates], dtype=torch.bool)
                else:
                    candidates = [IKSolutions.given([self._rest_qpos.cpu().numpy()]) for _ in range(b)]
                    ik_ok = torch.ones(b, dtype=torch.bool)
                qpos, collided = self._choose_collision_free(env_idx, candidates, probe=can_step)
            self._set_object_state(env_idx)
            robot.set_qpos(qpos)
            robot.set_qvel(torch.zeros_like(qpos))
            # ManiSkill's controller reset only records targets; a fresh scene's drives aim at 0,
            # which a stiff (robot-driven) arm would chase while the gripper closes.
            self._drive_writer.write(qpos[:, self._drive_qpos_index], env_idx)
            self._gripper_writer.write(torch.tensor([[GRIPPER_OPEN]]), env_idx)

            self.genotypes[env_idx] = genotypes
            self.ik_success[env_idx] = ik_ok
            self.start_collision[env_idx] = collided & ik_ok
            self.grasp_success[env_idx] = False
            self.physics_unstable[env_idx] = False
            self.done[env_idx] = ~ik_ok | collided
            self.fitness[env_idx] = 0.0
            self.detach_step[env_idx] = 0
            self._last_contact_step[env_idx] = 0
            self._touching[env_idx] = False
            self._joint_path[env_idx] = self.task.s_init
            if self.robot_driven:
                self._ee_paths[env_idx] = self._baseline_paths(genotypes, targets_world.raw_pose, options)
            if self.gpu_sim_enabled:
                # Link poses on the GPU follow set_qpos only after a kinematics update and a fetch.
                self.scene._gpu_apply_all()
                self.scene.px.gpu_update_articulation_kinematics()
                self.scene._gpu_fetch_all()
            self._tcp_world_path[env_idx] = self._tcp_raw_pose()[env_idx].unsqueeze(1)
            self._qpos_path[env_idx] = qpos.unsqueeze(1)

    MAX_IK_CANDIDATES = 4
    """Distinct IK solutions tried per start pose before declaring a start collision."""

    def _episode_start_qpos(self, env_idx: torch.Tensor, options: dict) -> torch.Tensor | None:
        """Replay mode's ``options["start_qpos"]``: ``[len(env_idx), dof]`` robot joint positions
        to start from instead of IK and the collision probe, or ``None``.

        A replay starts from its recording's first configuration: placing the robot afresh may
        pick another IK solution (the probe's contact forces differ between a compliant and a
        stiff arm), and the first action would then swing the arm across.
        """
        start_qpos = options.get("start_qpos")
        if start_qpos is None:
            return None
        if not self.replay:
            raise ValueError('ArticulationActivation-v0: reset options["start_qpos"] needs interaction="replay"')
        if not isinstance(start_qpos, torch.Tensor):
            start_qpos = torch.from_numpy(np.asarray(start_qpos, dtype=np.float32))
        values = start_qpos.to(device=self.device, dtype=torch.float32)
        shape = (len(env_idx), self.agent.robot.max_dof)
        if tuple(values.shape) != shape or not bool(torch.isfinite(values).all()):
            raise ValueError(f'ArticulationActivation-v0: reset options["start_qpos"] must be finite with shape {list(shape)}, got {list(values.shape)}')
        return values

    def _choose_collision_free(self, env_idx: torch.Tensor, candidates: list[IKSolutions], probe: bool):
        """Per sub-scene, the first candidate qpos whose robot does not touch the object.

        Each probe round sets every undecided sub-scene to its next candidate and simulates one
        step with the object held at s_init; a robot link pressing on any object link with at
        least ``START_COLLISION_FORCE`` rejects the candidate. Sub-scenes with no candidate get
        the rest pose. Returns ``(qpos [B, dof], collided [B])``; ``collided`` is True when every
        candidate touched the object (the first one is kept).
        """
        robot = self.agent.robot
        b = len(env_idx)
        qpos = self._rest_qpos.expand(b, -1).clone()
        for i, cands in enumerate(candidates):
            if cands[0] is not None:
                qpos[i] = torch.as_tensor(cands[0], dtype=torch.float32)
        collided = torch.zeros(b, dtype=torch.bool)
        if not probe:
            return qpos, collided
        undecided = torch.tensor([c[0] is not None for c in candidates], dtype=torch.bool)
        chosen = qpos.clone()
        for r in range(self.MAX_IK_CANDIDATES):
            trial = chosen.clone()
            has = torch.zeros(b, dtype=torch.bool)
            # Only undecided rows ask for their next candidate: IKSolutions solves on demand.
            for i in undecided.nonzero().flatten().tolist():
                candidate = candidates[i][r]
                if candidate is not None:
                    has[i] = True
                    trial[i] = torch.as_tensor(candidate, dtype=torch.float32)
            if not bool(has.any()):
                break
            trial[:, self._gripper_qpos_index] = GRIPPER_OPEN
            robot.set_qpos(trial)
            robot.set_qvel(torch.zeros_like(trial))
            if self.replay:
                # The stiff arm would chase the fresh scene's zero targets during the probe step.
                # (The baselines keep the behaviour their published numbers were measured with.)
                self._drive_writer.write(trial[:, self._drive_qpos_index], env_idx)
            # The previous episode left the fingers' targets closed; a probe must not squeeze.
            self._gripper_writer.write(torch.tensor([[GRIPPER_OPEN]]), env_idx)
            self._set_object_state(env_idx)
            self._physics_step_in_reset()
            touching = self._contacts.forces()[env_idx, 2] >= START_COLLISION_FORCE
            free = has & ~touching
            chosen[free] = trial[free]
            undecided &= ~free
        collided = undecided
        return chosen, collided

    def _physics_step_in_reset(self):
        started = time.perf_counter()
        if self.gpu_sim_enabled:
            self.scene._gpu_apply_all()
            self.scene.px.step()
            self.scene._gpu_fetch_all()
        else:
            self.scene.px.step()
        self.physics_seconds += time.perf_counter() - started

    def _episode_genotypes(self, env_idx: torch.Tensor, options: dict) -> torch.Tensor:
        if "genotypes" not in options or options["genotypes"] is None:
            low, high = (x.cpu().numpy() for x in self._region)
            rng = self._batched_episode_rng[env_idx.cpu().numpy()]
            pos = rng.uniform(low=0.0, high=1.0, size=(3,)) * (high - low) + low
            quat = rng.normal(size=(4,))
            quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
            return torch.as_tensor(np.concatenate([pos, quat], axis=-1), dtype=torch.float32, device=self.device)
        name = 'reset options["genotypes"]'
        try:
            # Lists in replay only: ManiSkill's replay tool resets with the episode's JSON reset kwargs.
            genotypes = as_genotype_tensor(options["genotypes"], name=name, sequences=self.replay)
            return validate_genotypes(genotypes, batch_size=len(env_idx), device=self.device, name=name)
        except GenotypeError as error:
            raise GenotypeError(f"ArticulationActivation-v0: {error}") from None

    def _set_object_state(self, env_idx: torch.Tensor):
        b = len(env_idx)
        self.object.set_root_pose(self._object_pose)
        start = self._object_start_qpos.expand(b, -1)
        self.object.set_qpos(start)
        self.object.set_qvel(torch.zeros_like(start))
        joints = self.object.get_active_joints()
        indices = torch.arange(len(joints), device=self.device)
        self.object.set_joint_drive_targets(start, joints=joints, joint_indices=indices)
        self.object.set_joint_drive_velocity_targets(torch.zeros_like(start), joints=joints, joint_indices=indices)

    # ------------------------------------------------------------------ stepping
    def step(self, action: Any):
        return super().step(action if self.replay else None)

    def _baseline_paths(self, genotypes: torch.Tensor, start_world: torch.Tensor, options: dict) -> torch.Tensor:
        """Per-individual TCP targets of the move phase; ``options["where2act_primitives"]``
        (``[B]`` indices into ``WHERE2ACT_PRIMITIVES``) overrides the drawn primitives."""
        seed = int(self._episode_seed[0]) if self._episode_seed is not None else 0
        steps = self.schedule.move_steps
        if self.interaction == "where2act":
            primitives = options.get("where2act_primitives")
            if primitives is None:
                primitives = baseline_motions.where2act_primitives(genotypes, seed)
            primitives = torch.as_tensor(primitives, dtype=torch.long, device=self.device).reshape(-1)
            if primitives.shape[0] != genotypes.shape[0] or bool(((primitives < 0) | (primitives > 5)).any()):
                raise ValueError(f'reset options["where2act_primitives"] must be {genotypes.shape[0]} indices in 0..5, got {primitives.tolist()}')
            return baseline_motions.where2act_paths(start_world, primitives, self.primitive_length, steps)
        generators = baseline_motions.individual_generators(genotypes, seed)
        return baseline_motions.vatmart_paths(start_world, generators, steps=steps, **self.vatmart_options)

    def _command_robot_path(self):
        """Robot-driven modes: joint targets that put the TCP on this control step's path target."""
        k = self._elapsed_steps.long() - self.schedule.close_steps
        moving = (k >= 0) & ~self.done
        if not bool(moving.any()):
            return
        rows = moving.nonzero().squeeze(1)
        step = k[rows].clamp(max=self.schedule.move_steps - 1)
        targets = Pose.create(self._ee_paths[rows, step])
        robot = self.agent.robot
        base = Pose.create(robot.pose.raw_pose[rows])
        qpos = robot.get_qpos()[rows]
        solved = self._tracker.track(base.inv() * targets, qpos)
        commands = robot.get_qpos().clone()
        commands[rows] = solved
        self._drive_writer.write(commands[:, self._drive_qpos_index])

    def _before_control_step(self):
        self._substep = 0
        if self.robot_driven:
            self._command_robot_path()
        if not self.gpu_sim_enabled:
            self._cpu_table_offset = min(int(self._elapsed_steps[0]), self.schedule.total_steps - 1) * self._sim_steps_per_control

    def _before_simulation_step(self):
        if not self.replay:
            self._write_simulation_targets()
        self._sim_step_started = time.perf_counter()

    def _write_simulation_targets(self):
        if not self.gpu_sim_enabled:
            # One sub-scene: plain floats straight to PhysX, as tensor indexing here cost more
            # than the physics step itself.
            i = self._cpu_table_offset + self._substep
            if not self.robot_driven:
                self._joint_writer.write_scalar(self._target_list[i], self._velocity_list[i])
            if self._substep == 0:
                self._gripper_writer.write_scalar(GRIPPER_CLOSED_TARGET)
            return
        k = self._elapsed_steps.long().clamp(max=self.schedule.total_steps - 1)
        index = k * self._sim_steps_per_control + self._substep
        if not self.robot_driven:
            self._joint_writer.write(self._target_table[index][:, None], velocities=self._velocity_table[index][:, None])
        if self._substep == 0:
            self._gripper_writer.write(torch.tensor([[GRIPPER_CLOSED_TARGET]]))

    def _after_simulation_step(self):
        self.physics_seconds += time.perf_counter() - self._sim_step_started
        self._substep += 1

    def _after_control_step(self):
        if self.gpu_sim_enabled:
            # BaseEnv fetches GPU buffers only after this hook; the poses read below must be this step's.
            self.scene._gpu_fetch_all()
        k = self._elapsed_steps.long() + 1  # the control step that just ended, 1-based
        s = self.schedule
        active = ~self.done
        forces = self._contacts.forces()
        touching = forces[:, :2] >= FINGER_CONTACT_FORCE
        self._touching = touching
        tcp = self._tcp_raw_pose()
        qpos = self.agent.robot.get_qpos()
        joint_pos, progress, blown_up = self._physical_state(tcp, qpos)
        unstable = active & blown_up
        self.physics_unstable |= unstable

        at_close_end = k == s.close_steps
        grasped_now = touching.all(dim=1)
        self.grasp_success = torch.where(active & at_close_end, grasped_now, self.grasp_success)
        self._last_contact_step = torch.where(active & at_close_end & grasped_now, k, self._last_contact_step)
        no_grasp = active & at_close_end & ~grasped_now

        moving = active & (k > s.close_steps) & self.grasp_success
        in_contact = moving & touching.any(dim=1)
        self._last_contact_step = torch.where(in_contact, k, self._last_contact_step)
        self.fitness = torch.where(in_contact, progress, self.fitness)
        detached = moving & (k - self._last_contact_step >= s.detach_patience)
        finished = active & (k >= s.total_steps)

        rows = active.nonzero().squeeze(1)
        steps = k.clamp(max=s.total_steps)[rows]
        self._tcp_world_path[rows, steps] = tcp[rows]
        self._qpos_path[rows, steps] = qpos[rows]
        self._joint_path[rows, steps] = joint_pos[rows]

        ended = no_grasp | detached | finished | unstable
        self.detach_step = torch.where(ended, torch.where(self.grasp_success & ~unstable, self._last_contact_step, torch.zeros_like(k)), self.detach_step)
        self.fitness = torch.where(unstable | no_grasp, torch.zeros_like(self.fitness), self.fitness)
        self.done |= ended

    @property
    def object_pose(self) -> Pose:
        """The object's root pose in the world (``task.object_pose``), batch size 1."""
        return self._object_pose

    def _tcp_raw_pose(self) -> torch.Tensor:
        """``[num_envs, 7]`` world TCP poses (x, y, z, qw, qx, qy, qz), the values of ``self._tcp.pose``.

        On the CPU backend they are read from the PhysX link itself: ManiSkill's batched Pose
        costs ~25 us per read there, and the evaluation reads it every control step.
        """
        if self.gpu_sim_enabled:
            return self._tcp.pose.raw_pose
        pose = self._tcp._objs[0].entity_pose
        return torch.from_numpy(np.concatenate([pose.p, pose.q]))[None]

    def _tcp_pose_in_object(self) -> torch.Tensor:
        return (self._object_pose.inv() * self._tcp.pose).raw_pose

    def _to_object_frame(self, world_poses: torch.Tensor) -> torch.Tensor:
        flat = Pose.create(world_poses.reshape(-1, 7))
        return (self._object_pose.inv() * flat).raw_pose.reshape(world_poses.shape)

    # ------------------------------------------------------------------ results
    def evaluate(self) -> dict:
        evaluation = dict(
            fitness=self.fitness.clone(),
            ik_success=self.ik_success.clone(),
            start_collision=self.start_collision.clone(),
            grasp_success=self.grasp_success.clone(),
            physics_unstable=self.physics_unstable.clone(),
            detach_step=self.detach_step.clone(),
        )
        if self.replay:
            _, progress, unstable = self._physical_state()
            success = (progress >= SUCCESS_THRESHOLD) & ~unstable
            return dict(success=success, fail=unstable, progress=progress, grasping=self._touching.all(dim=1), **evaluation)
        success = self.done & (self.fitness >= SUCCESS_THRESHOLD)
        return dict(success=success, fail=self.done & ~success, **evaluation)

    def _physical_state(self, tcp: torch.Tensor | None = None, qpos: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(joint_pos, progress, unstable)``, ``[num_envs]`` each, from the current state alone:
        the task joint's position, its travel fraction clipped to [0, 1], and a blown-up state
        (a non-finite TCP pose, robot qpos or joint position, or a joint faster than ``UNSTABLE_SPEED``).
        ``tcp`` (``[num_envs, 7]`` raw TCP poses) and ``qpos`` (the robot's) are read if not given."""
        tcp = self._tcp_raw_pose() if tcp is None else tcp
        qpos = self.agent.robot.get_qpos() if qpos is None else qpos
        joint_pos = self.object.get_qpos()[:, self._task_joint_index]
        progress = ((joint_pos - self.task.s_init) / self.task.travel).clamp(0.0, 1.0)
        speeds = torch.cat([self.agent.robot.get_qvel(), self.object.get_qvel()], dim=1).abs().amax(dim=1)
        finite = torch.isfinite(torch.cat([tcp, qpos, joint_pos[:, None]], dim=1)).all(dim=1)
        return joint_pos, progress, ~finite | (speeds > UNSTABLE_SPEED)

    def _get_obs_extra(self, info: dict):
        return dict(
            tcp_pose_in_object=self._tcp_pose_in_object(),
            joint_pos=self.object.get_qpos()[:, self._task_joint_index : self._task_joint_index + 1],
            joint_target=torch.full((self.num_envs, 1), self.task.s_target, device=self.device),
        )

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        if not self.replay:
            return self.fitness.clone()
        # The grasp point is the genotype's position, carried along by the moving link.
        start = Pose.create_from_pq(p=self.genotypes[:, :3], q=self.genotypes[:, 3:])
        grasp_in_link = (self._moving_link_start.inv() * start).p
        grasp_world = (self.moving_link.pose * Pose.create_from_pq(p=grasp_in_link)).p
        reach = 1 - torch.tanh(5 * torch.linalg.norm(self._tcp.pose.p - grasp_world, dim=1))
        reward = reach + self._touching.all(dim=1).float() + 3 * info["progress"]
        return torch.where(info["success"], torch.full_like(reward, MAX_DENSE_REWARD), reward)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        if not self.replay:
            return self.fitness.clone()
        return self.compute_dense_reward(obs=obs, action=action, info=info) / MAX_DENSE_REWARD

    def get_state_dict(self) -> dict:
        """ManiSkill's state plus ``"genotype"``: the ``[num_envs, 7]`` start poses of the episodes."""
        state = super().get_state_dict()
        state["genotype"] = self.genotypes.clone()
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None):
        """Sets ManiSkill's state; a ``"genotype"`` entry (``[7]`` or ``[B, 7]``, as recorded by
        :meth:`get_state_dict`) becomes the start pose of those sub-scenes."""
        state = dict(state)
        genotype = state.pop("genotype", None)
        super().set_state_dict(state, env_idx)
        if genotype is not None:
            rows = slice(None) if env_idx is None else env_idx
            self.genotypes[rows] = torch.as_tensor(genotype, dtype=torch.float32, device=self.device).reshape(-1, 7)

    @property
    def _default_human_render_camera_configs(self):
        # Only replays are filmed: a camera in the search modes would be rebuilt at every
        # reset (reconfiguration) on machines that can render, for nothing.
        if not self.replay:
            return []
        to_world = sapien.Pose(p=self.task.object_pose[:3], q=self.task.object_pose[3:])
        eye = (to_world * sapien.Pose(p=RENDER_CAMERA_EYE)).p
        target = (to_world * sapien.Pose(p=RENDER_CAMERA_TARGET)).p
        return CameraConfig("render_camera", sapien_utils.look_at(eye, target), 512, 512, 1.0, 0.01, 100)

    def moving_part_geometry(self, joint_position: float) -> list[np.ndarray]:
        """The moving link's collision shapes with the task joint at ``joint_position``.

        The other object joints are at their held values. Read from the first sub-scene; the
        object stays in that configuration until the next reset.

        Returns:
            One ``[K, 3]`` float64 array per collision shape: points in the object frame whose
            convex hull is the shape (box corners, mesh vertices).
        """
        qpos = self._object_start_qpos.clone()
        qpos[self._task_joint_index] = joint_position
        self.object.set_qpos(qpos.expand(self.num_envs, -1))
        if self.gpu_sim_enabled:
            self.scene._gpu_apply_all()
            self.scene.px.gpu_update_articulation_kinematics()
            self.scene._gpu_fetch_all()
        link_pose = self._object_pose.sp.inv() * self.moving_link.pose.sp
        shapes = []
        for shape in self.moving_link._bodies[0].get_collision_shapes():
            to_object = (link_pose * shape.local_pose).to_transformation_matrix()
            shapes.append(_shape_points(shape) @ to_object[:3, :3].T + to_object[:3, 3])
        return shapes

    @property
    def ik_seconds(self) -> float:
        """Wall time spent in the arm's IK solves (start poses, baseline path tracking) since the env was made."""
        return sum(solver.solve_seconds for solver in (self._ik, self._tracker) if solver is not None)

    @property
    def trajectories(self) -> torch.Tensor:
        """``[num_envs, T + 1, 7]`` TCP poses in the object frame; entries after ``detach_step`` repeat the pose there."""
        return self._to_object_frame(self._freeze_after_detach(self._tcp_world_path))

    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)``, ``[3]`` each: the moving link's bounding box at s_init in the object frame, plus the margin."""
        return self._region[0].clone(), self._region[1].clone()

    def result(self) -> EvaluationResult:
        """The evaluation of the current episode, one row per sub-scene."""
        return EvaluationResult(
            genotypes=self.genotypes.clone(),
            ik_success=self.ik_success.clone(),
            start_collision=self.start_collision.clone(),
            grasp_success=self.grasp_success.clone(),
            fitness=self.fitness.clone(),
            success=self.done & (self.fitness >= SUCCESS_THRESHOLD),
            detach_step=self.detach_step.clone(),
            physics_unstable=self.physics_unstable.clone(),
            trajectory=self._to_object_frame(self._freeze_after_detach(self._tcp_world_path)),
            qpos=self._freeze_after_detach(self._qpos_path),
            joint_pos=self._freeze_after_detach(self._joint_path),
        )

    def run_evaluation(self) -> EvaluationResult:
        """Runs the rest of the schedule (no observations, rewards or infos) and returns the result.

        Stops early once every sub-scene is done; the evaluation outcome is the same as stepping.

        Raises:
            RuntimeError: in replay mode, whose episodes are driven by ``step(action)``.
        """
        if self.replay:
            raise RuntimeError(
                "ArticulationActivation-v0: interaction='replay' is driven by step(action); "
                "qdtraj_maniskill.replay replays recorded elites"
            )
        while not bool(self.done.all()) and int(self._elapsed_steps.max()) < self.schedule.total_steps:
            self._step_action(None)
            self._elapsed_steps += 1
        return self.result()

    def evaluate_genotypes(self, genotypes: torch.Tensor, seed: int | None = None) -> EvaluationResult:
        """``reset(options={"genotypes": genotypes})`` then ``run_evaluation()``."""
        self.reset(seed=seed, options={"genotypes": genotypes})
        return self.run_evaluation()

    def _freeze_after_detach(self, path: torch.Tensor) -> torch.Tensor:
        t = torch.arange(path.shape[1], device=self.device)
        last = torch.where(self.done, self.detach_step, self._elapsed_steps.long()).clamp(max=path.shape[1] - 1)
        last = torch.where(self.done & ~self.grasp_success, torch.zeros_like(last), last)
        index = torch.minimum(t[None, :], last[:, None])
        gather_index = index.view(*index.shape, *([1] * (path.ndim - 2))).expand(-1, -1, *path.shape[2:])
        return torch.gather(path, 1, gather_index)


def _batched_pose(pose: tuple[float, ...], device: torch.device) -> Pose:
    """A ManiSkill Pose of batch size 1 from (x, y, z, qw, qx, qy, qz)."""
    values = torch.tensor(pose, device=device, dtype=torch.float32)
    return Pose.create_from_pq(p=values[:3], q=values[3:])


def _build_ground(scene):
    """A collision-only ground plane (ManiSkill's ground builder needs a render material)."""
    builder = scene.create_actor_builder()
    builder.add_plane_collision(sapien.Pose(q=[0.7071068, 0, -0.7071068, 0]))
    builder.initial_pose = sapien.Pose()
    return builder.build_static(name="ground")
