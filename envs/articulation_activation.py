"""ArticulationActivation-v0: one batched QDTraj evaluation per episode.

ManiSkill wants a task's loading, reset, step hooks, evaluation, rewards and state dict on one
``BaseEnv`` subclass, and this is that class. What varies is elsewhere: the interactions
(``interactions.py``), the backend I/O (``sim_io.py``), the evaluation's rules
(``evaluation_state.py``; one CPU sub-scene: ``one_scene_fast_path.py``), the robot placement
(``robot_setup.py``) and the object (``object_loading.py``).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.logging_utils import logger as maniskill_logger
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation, Link
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SceneConfig, SimConfig

from qdtraj_maniskill.core.errors import ClosedError, excerpt
from qdtraj_maniskill.core.genotypes import GenotypeError, as_genotype_tensor, unit_quaternions, validate_genotypes
from qdtraj_maniskill.core.interactions import PRESS_INTERACTION
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD, EvaluationResult
from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.envs.rendering import resolve_render_backend
from qdtraj_maniskill.robots import ROBOT_NAMES, RobotDescription, robot_description
from qdtraj_maniskill.tasks import DEFAULT_TASK, ActivationTask, load_task

from . import pose_arrays
from .candidate_cache import cached_candidates
from .cpu_io import CpuSimulationIO
from .evaluation_state import ROBOT_OBJECT_PAIR, EvaluationState
from .fresh_physx import can_move_to_fresh_physx_system, move_to_fresh_physx_system
from .gpu_io import GpuSimulationIO
from .interactions import (
    ALL_INTERACTIONS,
    INTERACTION_OPTIONS,
    REPLAY_INTERACTION,
    SEARCH_INTERACTIONS,
    make_interaction,
)
from .link_geometry import carried_links, link_bounds, link_shape_points
from .link_surface import ConvexSet, covered_face_share, grasp_candidates, press_start_candidates, surface_shape_points
from .object_loading import load_task_object, object_hold_qpos
from .one_scene_fast_path import OneSceneEvaluationState
from .placement import IKSolutions
from .robot_loading import robot_loader_hooks
from .robot_setup import arm_links, make_robot_setup
from .schedule import EvaluationSchedule

DEFAULT_SCHEDULE = EvaluationSchedule()
START_COLLISION_FORCE = 1.0
"""Newtons: a robot link pushing on the object this hard before the gripper closes is a start collision."""
HELD_DRIVE = (1e5, 1e3, 1e5)
"""(stiffness, damping, force limit) of a robot's held joints (a mobile base's, a torso's): stiff at their rest."""
MAX_IK_CANDIDATES = 4
"""Distinct IK solutions tried per start pose before declaring a start collision."""
PUSHER_GRID = 0.015
"""Metres between the points a press candidate's collision test samples inside the hand's shapes."""
MAX_DENSE_REWARD = 5.0
"""``interaction="replay"``: the dense reward of a successful state; the normalised reward divides by it."""
RENDER_CAMERA_EYE = (-1.4, -1.0, 1.3)
RENDER_CAMERA_TARGET = (0.0, 0.0, 0.45)
"""Replay mode's human render camera, object frame (metres): in front of the object (its front
faces -x), to one side and above, looking at the box's handle height."""

__all__ = [
    "ArticulationActivationEnv",
    "ALL_INTERACTIONS",
    "REPLAY_INTERACTION",
    "SEARCH_INTERACTIONS",
    "MAX_DENSE_REWARD",
]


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


class _DropNoGitWarning(logging.Filter):
    """ManiSkill's ``RecordEpisode`` asks for ManiSkill's own git commit, which a pip install has
    not got: it warns on every recording (export, dataset workers) and stores ``commit_info: null``,
    which tells a user nothing they can act on."""

    MESSAGE = "mani_skill is not installed with git"

    def filter(self, record: logging.LogRecord) -> bool:
        return self.MESSAGE not in record.getMessage()


maniskill_logger.addFilter(_DropRepeatedMimicWarning())
maniskill_logger.addFilter(_DropNoGitWarning())


@register_env("ArticulationActivation-v0", max_episode_steps=DEFAULT_SCHEDULE.total_steps)
class ArticulationActivationEnv(BaseEnv):
    """
    **Task Description:**
    Activate one joint of an articulated object (an ``ActivationTask``: move it from ``s_init``
    to ``s_target``, e.g. close the experimental box's door from 90 deg to 0 deg) while the
    robot holds the part it grasped. Each episode evaluates one start pose (genotype) per
    sub-scene: reset puts the robot's TCP there (an arm: multi-start IK; a floating gripper: its
    root at the pose; ``qdtraj_maniskill.robots`` describes each robot), then a fixed
    ``EvaluationSchedule`` closes the gripper, judges the grasp and moves the joint.
    ``interaction`` picks what moves it (``interactions.py``): ``adaptive``
    (QDTraj: the object's drive, the robot compliant), ``where2act`` / ``vatmart`` (the stiff
    robot along a baseline path), or ``replay`` (``step(action)`` drives the robot, as in any
    ManiSkill task). Outside replay the action is ignored; ``run_evaluation()`` runs the
    schedule without observations and returns the ``EvaluationResult``.

    **Randomizations:**
    - ``reset(options={"genotypes": g})``: ``g`` is ``[num_envs, 7]`` (or ``[len(env_idx), 7]``)
      start poses (x, y, z, qw, qx, qy, qz) in the object frame, checked and their quaternions
      normalised (``validate_genotypes``); with ``"checked": True`` they are that function's
      output already and only their quaternions are normalised (``unit_quaternions``).
    - Without genotypes, positions are uniform in ``search_region()`` and orientations uniform
      on SO(3), from the seeded episode RNG.

    **Success Conditions:**
    - The fitness (fraction of the joint travel done while a finger still touched the moving
      link and no arm link pushed on it) reaches 0.65 when the evaluation ends; unreachable,
      colliding and blown-up starts score 0. In replay: the joint itself has travelled 0.65 of
      the way.
    """

    SUPPORTED_ROBOTS = list(ROBOT_NAMES)
    interaction_of_press = PRESS_INTERACTION
    SUPPORTED_REWARD_MODES = ["normalized_dense", "dense", "sparse", "none"]

    def __init__(
        self,
        *args,
        task: str | dict | None = None,
        robot_uids: str | None = None,
        interaction: str | None = None,
        schedule: dict | None = None,
        region_margin: float = 0.05,
        ik_starts: int = 20,
        render_backend: str | None = None,
        **kwargs,
    ):
        """``interaction``: None evaluates with the task's (``ActivationTask.evaluated_with``:
        ``press`` for a part too shallow to pinch, else ``adaptive``). ``kwargs`` also take the
        interaction's options (``InteractionOptions``: ``passive_damping``, ``passive_friction``,
        ``primitive_length``, ``vatmart_waypoints``, ``vatmart_position_step``,
        ``vatmart_rotation_step_deg``); the rest go to ManiSkill's ``BaseEnv``."""
        _check_backend_arguments(kwargs.get("num_envs", 1), kwargs.get("sim_backend", "auto"))
        if robot_uids is not None:
            try:
                robot_description(robot_uids)
            except QDInputError as error:
                raise QDInputError(f"ArticulationActivation-v0: robot_uids: {error}") from None
        self.task: ActivationTask = load_task(task if task is not None else DEFAULT_TASK, robot=robot_uids)
        if robot_uids is None:
            robot_uids = self.task.robot
        try:
            self.robot_description: RobotDescription = robot_description(robot_uids)
            """The robot's description (``qdtraj_maniskill.robots``): joints, gripper, contact links, TCP, IK."""
        except QDInputError as error:
            raise QDInputError(f"ArticulationActivation-v0: robot_uids: {error}") from None
        if not region_margin >= 0:
            raise ValueError(f"ArticulationActivation-v0: region_margin must be >= 0 metres, got {region_margin!r}")
        if ik_starts < 1:
            raise ValueError(f"ArticulationActivation-v0: ik_starts must be >= 1, got {ik_starts}")
        if interaction is None:
            interaction = self.task.evaluated_with("adaptive")
        self.interaction = make_interaction(
            interaction, **{name: kwargs.pop(name) for name in INTERACTION_OPTIONS if name in kwargs}
        )
        """The ``Interaction``; ``.name`` is the kwarg's value."""
        self.judges_press = self.interaction.presses or (
            self.interaction.takes_actions and self.task.interaction == self.interaction_of_press
        )
        """The evaluation checks a press's contact, not a grasp: the ``press`` interaction, or a
        replay of a task evaluated with it (``EvaluationState.press_window``)."""
        if self.judges_press and self.task.joint_type != "prismatic":
            raise QDInputError(
                f"ArticulationActivation-v0: interaction press pushes a prismatic part; task {self.task.ref}'s "
                f"joint '{self.task.joint}' is {self.task.joint_type}"
            )
        self.schedule = EvaluationSchedule(**(schedule or {}))
        self.region_margin = float(region_margin)
        self.physics_seconds = 0.0
        """Wall time spent inside PhysX steps since the env was made (benchmarks read it)."""
        self.robot_setup = None
        """The ``RobotSetup`` of the robot type, built with the first scene."""
        self._ik_starts = int(ik_starts)
        # Every evaluation must depend only on its genotype, and a PhysX scene remembers what it
        # simulated (fresh_physx.py): the first scene is built with ManiSkill's reconfiguration
        # at every reset, then a CPU scene without rendering moves its bodies into a new PhysX
        # system at each reset instead (far cheaper, bit-identical results) unless the caller chose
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

    # ------------------------------------------------------------------ public API
    def evaluate_genotypes(
        self,
        genotypes: torch.Tensor | None,
        seed: int | None = None,
        on_control_step: Callable[[], None] | None = None,
        *,
        checked: bool = False,
    ) -> EvaluationResult:
        """``reset(options={"genotypes": genotypes, "checked": checked})`` then
        ``run_evaluation(on_control_step)``.

        ``seed`` reaches the reset only where something draws from it: the robot-driven
        baselines' paths, or random genotypes for ``genotypes=None``. ManiSkill's seeded reset
        re-creates its RNGs and forks torch's, work that changes nothing in an adaptive
        evaluation of given genotypes.

        ``checked=True``: ``genotypes`` are ``validate_genotypes``' output with one row per
        sub-scene, on the env's device (the ``Evaluator`` validates each batch once, where it
        is handed in); the reset takes their unit quaternions without checking them again.
        """
        self._check_open()
        seeded = genotypes is None or self.interaction.draws_from_episode_seed
        self.reset(seed=seed if seeded else None, options={"genotypes": genotypes, "checked": checked})
        return self.run_evaluation(on_control_step)

    def run_evaluation(self, on_control_step: Callable[[], None] | None = None) -> EvaluationResult:
        """Runs the rest of the schedule (no observations, rewards or infos) and returns the result.

        Stops early once every sub-scene is done; the outcome is the same as stepping. Each
        control step runs the env's control-step hooks around the I/O's physics steps
        (``SimulationIO.control_step``, which writes the schedule as the simulation-step hooks
        do): with no action there is nothing for ManiSkill's controllers to do.

        Args:
            on_control_step: called after each control step's bookkeeping, to read the scene
                (``probes.grasp_release`` reads its contacts); it must not change it.

        Raises:
            RuntimeError: in replay mode, whose episodes are driven by ``step(action)``.
        """
        self._check_open()
        if self.interaction.takes_actions:
            raise RuntimeError(
                "ArticulationActivation-v0: interaction='replay' is driven by step(action); "
                "qdtraj_maniskill.uses.replay replays recorded elites"
            )
        evaluation, io, substeps = self.evaluation, self.sim_io, self._sim_steps_per_control
        steps_run = 0
        while evaluation.running:
            self._before_control_step()
            self.physics_seconds += io.control_step(substeps, self._object_targets if self._writes_schedule else None)
            self._after_control_step()
            if on_control_step is not None:
                on_control_step()
            steps_run += 1
        self._elapsed_steps += steps_run
        return self.result()

    def close(self) -> None:
        self._closed = True
        super().close()

    def _check_open(self) -> None:
        if getattr(self, "_closed", False):
            raise ClosedError("ArticulationActivation-v0: the env is closed (close() was called): make a new one")

    def result(self) -> EvaluationResult:
        """The evaluation of the current episode, one row per sub-scene."""
        state = self.evaluation
        tensor = lambda values: torch.from_numpy(np.array(values)).to(self.device)  # noqa: E731
        paths = state.frozen(state.state_path)  # the three paths at once: they are its columns
        return EvaluationResult(
            genotypes=self.genotypes.clone(),
            ik_success=tensor(state.ik_success),
            start_collision=tensor(state.start_collision),
            grasp_success=tensor(state.grasp_success),
            fitness=tensor(state.fitness),
            success=tensor(state.success),
            detach_step=tensor(state.detach_step),
            physics_unstable=tensor(state.physics_unstable),
            trajectory=tensor(self._to_object_frame(paths[..., :7])),
            qpos=tensor(paths[..., 7:-1]),
            joint_pos=tensor(paths[..., -1]),
        )

    @property
    def trajectories(self) -> torch.Tensor:
        """``[num_envs, T + 1, 7]`` TCP poses in the object frame; entries after ``detach_step`` repeat the
        pose there."""
        state = self.evaluation
        return torch.from_numpy(self._to_object_frame(state.frozen(state.tcp_path))).to(self.device)

    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)``, ``[3]`` each: the moving link's bounding box at s_init in the object frame, plus
        the margin."""
        return self._region[0].clone(), self._region[1].clone()

    def grasp_candidates(self) -> torch.Tensor:
        """Start poses that straddle the moving link at s_init (the other joints held), in the
        object frame: where the surface genotype sampler draws fresh genotypes.

        Computed once per env from the geometry read at its first reconfiguration
        (``link_surface.grasp_candidates``: the open gripper's fingers on both sides of a thin
        part of the link, no probe of the gripper inside the object); reads no simulation state.

        Returns:
            ``[G, 7]`` float32 CPU poses (x, y, z, qw, qx, qy, qz), ``G = GRASP_CANDIDATES``, or
            ``G = 0`` when the link has no part thin enough or free enough to straddle.
        """
        if self._grasp_candidates is None:
            shapes, links, obstacles = self._surface_geometry
            if self.interaction.presses:
                poses = cached_candidates(
                    press_start_candidates,
                    shapes=shapes,
                    obstacles=obstacles,
                    push=self.push_direction(),
                    gripper_points=self._pusher_points(),
                    others=self._press_obstacles,
                    stroke=self.task.travel,
                    links=links,
                )
            else:
                poses = cached_candidates(
                    grasp_candidates,
                    shapes=shapes,
                    obstacles=obstacles,
                    links=links,
                    opening=self.robot_description.opening,
                    finger_depth=self.robot_description.finger_depth,
                )
            self._grasp_candidates = torch.from_numpy(poses)
        return self._grasp_candidates.clone()

    def _pusher_points(self) -> np.ndarray:
        """``[P, 3]`` points, in the TCP frame, of the fingers as they stand (closed at a press's
        start) and of every link rigid with the TCP (the hand, a wrist flange): the vertices of
        their collision shapes and the points of a ``PUSHER_GRID`` grid inside each."""
        robot = self.agent.robot
        links, link = [], self.tcp_link
        while link is not None:  # up to the first link a joint moves: it moves with the TCP
            links.append(link)
            joint = link.joint
            link = joint.parent_link if "fixed" in joint.type else None
        links += [robot.links_map[name] for name in self.robot_description.contact_links]
        shapes = link_shape_points([x for x in links if x._bodies[0].get_collision_shapes()], self.tcp_link.pose)
        points = [np.concatenate(shapes)]
        for shape in shapes:
            low, high = shape.min(axis=0), shape.max(axis=0)
            axes = [np.arange(lo + PUSHER_GRID / 2, hi, PUSHER_GRID) for lo, hi in zip(low, high)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            points.append(grid[ConvexSet([shape]).inside(grid, 0.0)])
        return np.concatenate(points)

    def press_face_covered(self) -> float:
        """The share of the part's outer face the object's other collision shapes cover, so that no
        press reaches it (``link_surface.covered_face_share``); ``interaction="press"`` only."""
        shapes, links, _ = self._surface_geometry
        return covered_face_share(shapes, self._press_obstacles, self.push_direction(), links=links)

    def push_direction(self) -> np.ndarray:
        """``[3]`` float64 unit direction, in the object frame, in which the moving link slides from
        s_init to s_target (the other joints held): where the ``press`` interaction pushes.

        Read once per env from the link's poses at s_init and s_target; the object is left at s_init.
        """
        if getattr(self, "_push_direction", None) is None:
            ends = []
            for value in (self.task.s_init, self.task.s_target):
                qpos = self._object_start_qpos.clone()
                qpos[self.task_joint_index] = value
                self.object.set_qpos(qpos.expand(self.num_envs, -1))
                self.sim_io.sync_kinematics()
                ends.append((self._object_pose.inv() * self.moving_link.pose).p[0].double().cpu().numpy())
            self._set_object_state(torch.arange(self.num_envs, device=self.device))
            self.sim_io.sync_kinematics()
            shift = ends[1] - ends[0]
            self._push_direction = shift / np.linalg.norm(shift)
        return self._push_direction.copy()

    @property
    def object_pose(self) -> Pose:
        """The object's root pose in the world (``task.object_pose``), batch size 1."""
        return self._object_pose

    def moving_part_geometry(self, joint_position: float) -> list[np.ndarray]:
        """The moving part's collision shapes (``moving_part``: the moving link and the links it
        carries) with the task joint at ``joint_position``.

        The other object joints are at their held values. Read from the first sub-scene; the
        object stays in that configuration until the next reset.

        Returns:
            One ``[K, 3]`` float64 array per collision shape: points in the object frame whose
            convex hull is the shape (box corners, mesh vertices).
        """
        qpos = self._object_start_qpos.clone()
        qpos[self.task_joint_index] = joint_position
        self.object.set_qpos(qpos.expand(self.num_envs, -1))
        self.sim_io.sync_kinematics()
        return link_shape_points(self.moving_part, self._object_pose)

    @property
    def ik_seconds(self) -> float:
        """Wall time spent in the arm's IK solves (start poses, baseline path tracking) since the env was made."""
        placement = 0.0 if self.robot_setup is None else self.robot_setup.ik_seconds
        return placement + self.interaction.ik_seconds

    # The episode's state, as torch tensors on the env's device (views of the host arrays on CPU).
    ik_success = property(lambda self: self._state_tensor("ik_success"))
    start_collision = property(lambda self: self._state_tensor("start_collision"))
    grasp_success = property(lambda self: self._state_tensor("grasp_success"))
    physics_unstable = property(lambda self: self._state_tensor("physics_unstable"))
    done = property(lambda self: self._state_tensor("done"))
    fitness = property(lambda self: self._state_tensor("fitness"))
    detach_step = property(lambda self: self._state_tensor("detach_step"))

    def _state_tensor(self, name: str) -> torch.Tensor:
        return torch.from_numpy(getattr(self.evaluation, name)).to(self.device)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        # 200 Hz: 100 Hz is unreliable for finger contacts and 500 Hz no better. A 5 mm contact
        # offset (ManiSkill: 2 cm) makes a full evaluation far cheaper with the same handle
        # outcomes and random-search grasp/success rates; fewer solver iterations change
        # outcomes, so ManiSkill's 15 stay.
        return SimConfig(
            sim_freq=200,
            control_freq=20,
            spacing=5,
            scene_config=SceneConfig(solver_position_iterations=15, solver_velocity_iterations=1, contact_offset=0.005),
        )

    @property
    def _default_human_render_camera_configs(self):
        # Only replays are filmed: a camera in the search modes would be rebuilt at every
        # reset (reconfiguration) on machines that can render, for nothing.
        if not self.interaction.takes_actions:
            return []
        to_world = sapien.Pose(p=self.task.object_pose[:3], q=self.task.object_pose[3:])
        eye = (to_world * sapien.Pose(p=RENDER_CAMERA_EYE)).p
        target = (to_world * sapien.Pose(p=RENDER_CAMERA_TARGET)).p
        return CameraConfig("render_camera", sapien_utils.look_at(eye, target), 512, 512, 1.0, 0.01, 100)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        with robot_loader_hooks(self.scene, self.robot_description, keep_materials=self._render_device is not None):
            super()._load_agent(options, self._robot_base_pose())

    def _robot_base_pose(self) -> sapien.Pose:
        """The robot root's world pose: the task's ``robot_pose`` times the robot's ``base_mount``,
        on the ground where the pose's height lowers the arm's lift (``RobotDescription.root_and_lift``)."""
        mount = self.robot_description.base_mount
        standing = self.robot_description.standing_pose(self.task.robot_pose)
        return sapien.Pose(p=standing[:3], q=standing[3:]) * sapien.Pose(p=mount[:3], q=mount[3:])

    def _load_scene(self, options: dict):
        self.object: Articulation = load_task_object(self.scene, self.task)
        self.task_joint = self.object.joints_map[self.task.joint]
        self.moving_link: Link = self.object.links_map[self.task.moving_link]
        self.moving_part: list[Link] = carried_links(self.object, self.moving_link)
        """The moving link, then the links below it with collision geometry (handles, knobs,
        levers modelled as child links): a finger on any of them holds the part."""
        self._ground = _build_ground(self.scene)

    def _after_reconfigure(self, options: dict):
        robot = self.agent.robot
        active = robot.get_active_joints()
        self._object_pose = _batched_pose(self.task.object_pose, self.device)
        self._object_pose_raw = self._object_pose.raw_pose.cpu().numpy()
        """``[1, 7]`` float32, ``task.object_pose`` for the numpy pose products (``pose_arrays``)."""
        self._object_from_world = pose_arrays.inverse(self._object_pose_raw)
        description = self.robot_description
        self.tcp_link: Link = robot.links_map[description.tcp_link]
        """The link placed at the genotype pose (``RobotDescription.tcp_link``)."""
        if self.robot_setup is None:
            base = self._robot_base_pose()
            _, lift = description.root_and_lift(self.task.robot_pose[2])
            self.robot_setup = make_robot_setup(
                self.agent,
                description,
                self.tcp_link,
                _batched_pose((*base.p, *base.q), self.device),
                self._ik_starts,
                lift,
            )
        self.robot_setup.after_reconfigure(self.agent)
        self.task_joint_index = self.object.get_active_joints().index(self.task_joint)
        """The task joint's index among the object's active joints (its column of the object's qpos)."""
        self._object_start_qpos = object_hold_qpos(self.task, self.object).to(self.device)
        self._rest_qpos = torch.tensor(self.robot_setup.rest_qpos, device=self.device, dtype=torch.float32)
        gripper_joints = [robot.joints_map[n] for n in description.gripper_joints]
        self._gripper_qpos_index = [active.index(j) for j in gripper_joints]
        self._gripper_open = description.gripper_open_value
        self._gripper_open_qpos = torch.tensor(description.gripper_open, device=self.device, dtype=torch.float32)
        if self.interaction.presses:  # a pusher: the fingers closed from the start
            limits = robot.get_qlimits()[0, self._gripper_qpos_index].to(self.device)
            closed = torch.full_like(self._gripper_open_qpos, float(description.gripper_closed))
            self._gripper_start = description.gripper_closed
            self._gripper_start_qpos = torch.minimum(torch.maximum(closed, limits[:, 0]), limits[:, 1]).float()
        else:
            self._gripper_start, self._gripper_start_qpos = self._gripper_open, self._gripper_open_qpos
        held_joints = [robot.joints_map[n] for n in description.held_joints]
        self._held_qpos = self._rest_qpos[[active.index(j) for j in held_joints]]
        drive_joints = self.robot_setup.drive_joints(self.agent)
        self.drive_qpos_index = [active.index(j) for j in drive_joints]
        """Columns of the robot's qpos that ``drive_targets`` writes (arm or floating-root joints)."""

        fingers = [robot.links_map[name] for name in description.contact_links]
        robot_links = [link for link in robot.get_links() if len(link._bodies[0].get_collision_shapes()) > 0]
        object_links = [link for link in self.object.get_links() if len(link._bodies[0].get_collision_shapes()) > 0]
        self.arm_links: list[Link] = arm_links(robot_links, fingers)
        """The robot's links with collision shapes outside its hand (``robot_setup.arm_links``):
        the evaluation stops counting the travel while one of them pushes on the moving part."""
        simulation_io = GpuSimulationIO if self.scene.gpu_sim_enabled else CpuSimulationIO
        self.sim_io = simulation_io(
            self.scene,
            robot,
            self.tcp_link,
            self.object,
            self.task_joint_index,
            [
                ([fingers[0]], self.moving_part),
                ([fingers[1]], self.moving_part),
                (self.arm_links, self.moving_part),
                (robot_links, object_links),
            ],
            read_pairs=3,
        )
        """The backend's ``SimulationIO``; contact pairs (``evaluation_state``'s columns): finger 1 /
        finger 2 / the arm's links on the moving part (read after every control step), robot on
        object (the reset's collision probe)."""
        self.interaction.configure_drives(self)
        gripper_drive = description.gripper_drive or (
            self.agent.gripper_stiffness,
            self.agent.gripper_damping,
            self.agent.gripper_force_limit,
        )
        for joint in gripper_joints:
            joint.set_drive_properties(*gripper_drive)
        for joint in held_joints:
            joint.set_drive_properties(*HELD_DRIVE)
        self.drive_targets = self.sim_io.joint_targets(robot, drive_joints)
        self._gripper_targets = self.sim_io.joint_targets(robot, gripper_joints)
        self._held_targets = self.sim_io.joint_targets(robot, held_joints) if held_joints else None
        targets, velocities = self.schedule.joint_targets(
            self.task.s_init, self.task.s_target, self._sim_steps_per_control, self.sim_timestep
        )
        self._object_targets = self.sim_io.scheduled_targets(self.task_joint, targets.numpy(), velocities.numpy())

        self._set_object_state(torch.arange(self.num_envs, device=self.device))
        self.sim_io.sync_kinematics()
        low, high = link_bounds(self.moving_part, self._object_pose)
        self._region = (low - self.region_margin, high + self.region_margin)
        self._moving_link_start = self._object_pose.inv() * self.moving_link.pose
        if getattr(self, "_surface_geometry", None) is None:  # the object is the same at every reconfiguration
            shapes, links = [], []  # the moving part's shapes, and each link's indices among them
            for link in self.moving_part:
                points = link_shape_points(link, self._object_pose, points_of=surface_shape_points)
                links.append(list(range(len(shapes), len(shapes) + len(points))))
                shapes.extend(points)
            obstacles = link_shape_points(self.object.get_links(), self._object_pose, points_of=surface_shape_points)
            self._surface_geometry = (shapes, links, obstacles)
            if self.interaction.presses:  # what a press's fingertips must not meet on their way: the rest
                others = [link for link in self.object.get_links() if link not in self.moving_part]
                self._press_obstacles = link_shape_points(others, self._object_pose, points_of=surface_shape_points)
            self._grasp_candidates = None

        self.genotypes = torch.zeros(self.num_envs, 7, device=self.device)
        """``[num_envs, 7]`` the start poses of the current episodes, object frame."""
        self.genotypes[:, 3] = 1
        press_window = EvaluationState.press_window_of(self.schedule) if self.judges_press else 0
        rules = (self.schedule, robot.max_dof, self.task.s_init, self.task.travel, press_window)
        if self.gpu_sim_enabled:
            self.evaluation = EvaluationState(self.num_envs, *rules)
        else:  # one sub-scene, read by CpuSimulationIO
            self.evaluation = OneSceneEvaluationState(*rules)
        """The episode's ``EvaluationState`` (host numpy arrays)."""

    # ------------------------------------------------------------------ episode
    def _clear(self):
        # BaseEnv._clear ends with gc.collect() to release GPU memory: most of what a CPU
        # reconfigure costs (rendering CPU scenes reconfigure at every reset). A CPU scene is
        # freed by reference counting, so there the collection only needs to look at objects
        # made since the last one: gc.freeze() sets the older ones aside for that call.
        if self._sim_device.is_cuda():
            return super()._clear()
        gc.freeze()
        try:
            super()._clear()
        finally:
            gc.unfreeze()

    def _clear_sim_state(self):
        if getattr(self, "_fresh_physx_each_reset", False):  # unset during __init__'s first reset
            self._set_scene_config()
            move_to_fresh_physx_system(self.scene)
        super()._clear_sim_state()

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        # The device mode intercepts every torch call, a cost on each of a reset's many small
        # ones; on the CPU backend the default device already is the env's.
        with torch.device(self.device) if self.gpu_sim_enabled else contextlib.nullcontext():
            genotypes = self._episode_genotypes(env_idx, options)
            start_qpos = self._episode_start_qpos(env_idx, options)
            targets_world = Pose.create(
                torch.from_numpy(pose_arrays.multiply(self._object_pose_raw, genotypes.cpu().numpy())).to(self.device)
            )
            robot = self.agent.robot
            self._set_object_state(env_idx)
            root_poses, candidates = self.robot_setup.place(targets_world, MAX_IK_CANDIDATES)
            robot.set_root_pose(root_poses)
            if start_qpos is not None:
                qpos = start_qpos
                ik_ok = np.ones(len(env_idx), dtype=bool)
                collided = np.zeros(len(env_idx), dtype=bool)
            else:
                ik_ok = np.array([bool(c) for c in candidates], dtype=bool)
                can_probe = not self.gpu_sim_enabled or len(env_idx) == self.num_envs
                qpos, collided = self._choose_collision_free(env_idx, candidates, probe=can_probe)
                if self.interaction.presses:
                    qpos[:, self._gripper_qpos_index] = self._gripper_start_qpos
            self._set_object_state(env_idx)
            robot.set_qpos(qpos)
            robot.set_qvel(torch.zeros_like(qpos))
            # ManiSkill's controller reset only records targets; a fresh scene's drives aim at 0,
            # which a stiff (robot-driven) arm would chase while the gripper closes.
            self.drive_targets.write(qpos[:, self.drive_qpos_index], env_idx=env_idx)
            self._gripper_targets.write(self._gripper_start, env_idx=env_idx)
            if self._held_targets is not None:
                self._held_targets.write(self._held_qpos.expand(len(env_idx), -1), env_idx=env_idx)

            rows = env_idx.cpu().numpy()
            self.genotypes[env_idx] = genotypes
            self.evaluation.start(rows, ik_ok, collided)
            self.interaction.start_episode(self, env_idx, genotypes, targets_world, options)
            # Link poses on the GPU follow set_qpos only after a kinematics update and a fetch.
            self.sim_io.sync_kinematics()
            self.evaluation.record_start(rows, self.sim_io.tcp_poses()[rows], qpos.cpu().numpy())

    def _episode_genotypes(self, env_idx: torch.Tensor, options: dict) -> torch.Tensor:
        if "genotypes" not in options or options["genotypes"] is None:
            low, high = (x.cpu().numpy() for x in self._region)
            rng = self._batched_episode_rng[env_idx.cpu().numpy()]
            pos = rng.uniform(low=0.0, high=1.0, size=(3,)) * (high - low) + low
            quat = rng.normal(size=(4,))
            quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
            return torch.as_tensor(np.concatenate([pos, quat], axis=-1), dtype=torch.float32, device=self.device)
        if options.get("checked"):
            return unit_quaternions(options["genotypes"])
        name = 'reset options["genotypes"]'
        try:
            # Lists in replay only: ManiSkill's replay tool resets with the episode's JSON reset kwargs.
            genotypes = as_genotype_tensor(options["genotypes"], name=name, sequences=self.interaction.takes_actions)
            return validate_genotypes(genotypes, batch_size=len(env_idx), device=self.device, name=name)
        except GenotypeError as error:
            raise GenotypeError(f"ArticulationActivation-v0: {error}") from None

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
        if not self.interaction.takes_actions:
            raise ValueError('ArticulationActivation-v0: reset options["start_qpos"] needs interaction="replay"')
        if not isinstance(start_qpos, torch.Tensor):
            start_qpos = torch.from_numpy(np.asarray(start_qpos, dtype=np.float32))
        values = start_qpos.to(device=self.device, dtype=torch.float32)
        shape = (len(env_idx), self.agent.robot.max_dof)
        if tuple(values.shape) != shape or not bool(torch.isfinite(values).all()):
            raise ValueError(
                f'ArticulationActivation-v0: reset options["start_qpos"] must be finite with shape {list(shape)}, got '
                f"{list(values.shape)}"
            )
        return values

    def _choose_collision_free(self, env_idx: torch.Tensor, candidates: list[IKSolutions], probe: bool):
        """Per sub-scene, the first candidate qpos whose robot does not touch the object.

        Each probe round sets every undecided sub-scene to its next candidate and simulates one
        step with the object held at s_init; a robot link pressing on any object link with at
        least ``START_COLLISION_FORCE`` rejects the candidate. Sub-scenes with no candidate get
        the rest pose. Returns ``(qpos [B, dof] tensor, collided [B] numpy bool)``; ``collided``
        is True when every candidate touched the object (the first one is kept).
        """
        robot = self.agent.robot
        b = len(env_idx)
        qpos = self._rest_qpos.expand(b, -1).clone()
        for i, cands in enumerate(candidates):
            if cands[0] is not None:
                qpos[i] = torch.as_tensor(cands[0], dtype=torch.float32)
        if not probe:
            return qpos, np.zeros(b, dtype=bool)
        undecided = np.array([c[0] is not None for c in candidates], dtype=bool)
        chosen = qpos.clone()
        rows = env_idx.cpu().numpy()
        for r in range(MAX_IK_CANDIDATES):
            trial = chosen.clone()
            has = np.zeros(b, dtype=bool)
            # Only undecided rows ask for their next candidate: IKSolutions solves on demand.
            for i in undecided.nonzero()[0].tolist():
                candidate = candidates[i][r]
                if candidate is not None:
                    has[i] = True
                    trial[i] = torch.as_tensor(candidate, dtype=torch.float32)
            if not has.any():
                break
            trial[:, self._gripper_qpos_index] = self._gripper_start_qpos
            robot.set_qpos(trial)
            robot.set_qvel(torch.zeros_like(trial))
            if self.interaction.takes_actions or self.interaction.presses:
                # The stiff arm would chase the fresh scene's zero targets during the probe step.
                # (The paper's baselines keep the behaviour their published numbers were measured with.)
                self.drive_targets.write(trial[:, self.drive_qpos_index], env_idx=env_idx)
            # The previous episode left the fingers' targets closed; a probe must not squeeze.
            self._gripper_targets.write(self._gripper_start, env_idx=env_idx)
            self._set_object_state(env_idx)
            started = time.perf_counter()
            self.sim_io.step_and_sync()
            self.physics_seconds += time.perf_counter() - started
            touching = self.sim_io.contact_forces()[rows, ROBOT_OBJECT_PAIR] >= START_COLLISION_FORCE
            free = has & ~touching
            free_rows = torch.from_numpy(free.nonzero()[0])
            chosen[free_rows] = trial[free_rows]
            undecided &= ~free
        return chosen, undecided

    def _set_object_state(self, env_idx: torch.Tensor):
        self.sim_io.hold_object(self._object_pose, self._object_start_qpos, env_idx)

    # ------------------------------------------------------------------ stepping
    def step(self, action: Any):
        return super().step(action if self.interaction.takes_actions else None)

    def _before_control_step(self):
        self._substep = 0
        self.interaction.before_control_step(self)
        if not self.interaction.takes_actions:
            self._gripper_targets.write(self.robot_description.gripper_closed)
        self._writes_schedule = self.interaction.follows_schedule
        if self._writes_schedule:
            self._object_targets.start_control_step(self.evaluation.schedule_rows(self._sim_steps_per_control))

    def _before_simulation_step(self):
        if self._writes_schedule:
            self._object_targets.write(self._substep)
        self._sim_step_started = time.perf_counter()

    def _after_simulation_step(self):
        self.physics_seconds += time.perf_counter() - self._sim_step_started
        self._substep += 1

    def _after_control_step(self):
        self.evaluation.update(self.sim_io.read())

    # ------------------------------------------------------------------ ManiSkill task API
    def evaluate(self) -> dict:
        state = self.evaluation
        evaluation = dict(
            fitness=self.fitness.clone(),
            ik_success=self.ik_success.clone(),
            start_collision=self.start_collision.clone(),
            grasp_success=self.grasp_success.clone(),
            physics_unstable=self.physics_unstable.clone(),
            detach_step=self.detach_step.clone(),
        )
        if self.interaction.takes_actions:
            readings = self.sim_io.read()
            progress = torch.from_numpy(state.progress(readings.joint_pos)).to(self.device)
            unstable = torch.from_numpy(state.blown_up(readings)).to(self.device)
            success = (progress >= SUCCESS_THRESHOLD) & ~unstable
            touching = state.fingers_touching(readings)
            touching = touching.any(axis=1) if self.judges_press else touching.all(axis=1)
            grasping = torch.from_numpy(touching).to(self.device)
            return dict(success=success, fail=unstable, progress=progress, grasping=grasping, **evaluation)
        success = torch.from_numpy(state.success).to(self.device)
        return dict(success=success, fail=self.done & ~success, **evaluation)

    def _get_obs_extra(self, info: dict):
        return dict(
            tcp_pose_in_object=(self._object_pose.inv() * self.tcp_link.pose).raw_pose,
            joint_pos=self.object.get_qpos()[:, self.task_joint_index : self.task_joint_index + 1],
            joint_target=torch.full((self.num_envs, 1), self.task.s_target, device=self.device),
        )

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        if not self.interaction.takes_actions:
            return self.fitness.clone()
        # The grasp point is the genotype's position, carried along by the moving link.
        start = Pose.create_from_pq(p=self.genotypes[:, :3], q=self.genotypes[:, 3:])
        grasp_in_link = (self._moving_link_start.inv() * start).p
        grasp_world = (self.moving_link.pose * Pose.create_from_pq(p=grasp_in_link)).p
        reach = 1 - torch.tanh(5 * torch.linalg.norm(self.tcp_link.pose.p - grasp_world, dim=1))
        reward = reach + info["grasping"].float() + 3 * info["progress"]
        return torch.where(info["success"], torch.full_like(reward, MAX_DENSE_REWARD), reward)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        if not self.interaction.takes_actions:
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

    def _to_object_frame(self, world_poses: np.ndarray) -> np.ndarray:
        """``[..., 7]`` float32 world poses in the object frame."""
        return pose_arrays.multiply(self._object_from_world, world_poses)


def _check_backend_arguments(num_envs: object, sim_backend: object) -> None:
    """The env's ``num_envs`` and ``sim_backend`` as ManiSkill accepts them, checked before it
    meets them (it fails on others with an IndexError or a KeyError)."""
    from mani_skill.envs.utils.system.backend import sim_backend_name_mapping

    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise QDInputError(f"ArticulationActivation-v0: num_envs must be an int >= 1, got {excerpt(num_envs)}")
    names = ["auto", *sim_backend_name_mapping]
    if not isinstance(sim_backend, str) or sim_backend.split(":")[0] not in names:
        raise QDInputError(
            f"ArticulationActivation-v0: sim_backend must be one of {names} (cuda may name a device: cuda:1), "
            f"got {excerpt(sim_backend)}"
        )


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
