"""Per-sub-scene bookkeeping of an evaluation: the grasp, contact, detachment and recorded paths.

:func:`apply_rules` is the one definition of the evaluation's rules. :class:`EvaluationState`
runs it on host numpy arrays, one row per sub-scene, for every backend (``sim_io.py``);
``one_scene_fast_path.py`` runs the same function on the Python scalars of one CPU sub-scene.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .schedule import EvaluationSchedule
from .sim_io import StepReadings

FINGER_CONTACT_FORCE = 0.5
"""Newtons: a finger touches the part when their pairwise contact force reaches this."""
UNSTABLE_SPEED = 50.0
"""rad/s or m/s: a robot or object joint faster than this means the simulation blew up."""
FINGER_PAIRS = (0, 1)
"""The contact pairs (``SimulationIO``'s columns) of the two fingers with the moving link."""
ARM_PAIR = 2
"""The contact pair of the robot's links outside its gripper (``robot_setup.arm_links``) with the moving link."""
ROBOT_OBJECT_PAIR = 3
"""The contact pair of every robot link with every object link (the reset's start-collision probe)."""
ARM_CONTACT_FORCE = FINGER_CONTACT_FORCE
"""Newtons: an arm link pushes on the part when their contact force reaches this."""
PRESS_CONTACT_FORCE = 1e-3
"""Newtons: a finger touches the part in a press when their contact force reaches this. A closed
gripper that pushes a passive part meets only its damping and friction (millinewtons at a press's
speed), far below a squeeze's ``FINGER_CONTACT_FORCE``; a force read from contact impulses is
above zero only where the shapes do touch."""
PRESS_CONTACT_SHARE = 0.5
"""A press (``press_window``): the closed gripper must touch the moving link within this share
of the move phase's control steps, the part of its path that crosses the start gap."""

ARRAY_OPS = SimpleNamespace(
    where=np.where,
    any=np.ndarray.any,
    logical_not=np.logical_not,
    # logical_and.reduce, not .all(axis=1): the same result for less of numpy's per-call overhead.
    all_finite=lambda state: np.logical_and.reduce(np.isfinite(state), axis=1),
)
"""The operations :func:`apply_rules` takes, on ``[N]`` arrays (one row per sub-scene)."""


def apply_rules(values, readings, ops) -> object:
    """The evaluation's rules for one control step, in place on ``values``.

    Control step ``k`` (1-based) of a sub-scene: at ``k == close_steps`` the grasp is judged
    (both fingers touching the moving link); after it, every step with a finger on the link and
    none of the arm's links (``ARM_PAIR``, from ``ARM_CONTACT_FORCE``) records ``k`` as the last
    contact and the joint's travel fraction as the fitness; contact is lost ``detach_patience``
    steps after the last one. So the travel counted is the part carried by the grasp: a part
    that pushes the compliant arm's body along (a door closing into the arm) stops counting, as
    a stiff robot replaying the path would block it there. A sub-scene is done when it did not
    grasp, lost contact, blew up (non-finite state or a joint faster than ``UNSTABLE_SPEED``)
    or finished the schedule; its detach step is then its last contact (0 if it did not grasp
    or blew up), and a sub-scene that did not grasp or blew up scores 0.

    A press (``values.press_window > 0``: the ``press`` interaction's closed gripper pushes the
    part) has no grasp to judge at the end of the close phase: its contact check passes at the
    first move step ``k <= close_steps + press_window`` with a finger on the moving link, and a
    sub-scene that has not touched it by then did not grasp; a finger counts as on the link from
    ``PRESS_CONTACT_FORCE``; the rest is the same.

    Args:
        values: the sub-scenes' ``steps``, ``done``, ``grasp_success``, ``physics_unstable``,
            ``fitness``, ``detach_step`` and ``last_contact_step`` (read and replaced), with
            their ``schedule``, ``s_init``, ``travel`` and ``press_window`` (0: a grasp).
        readings: the step's ``state``, ``max_speed``, ``joint_pos`` and ``contact_force(pair)``.
        ops: ``where``, ``any``, ``logical_not`` and ``all_finite`` (per sub-scene) on these values:
            ``ARRAY_OPS`` for arrays, ``one_scene_fast_path.SCALAR_OPS`` for one sub-scene's scalars.

    Returns:
        Which sub-scenes were still running before this step (``not done``).
    """
    s = values.schedule
    k = values.steps = values.steps + 1  # the control step that just ended, 1-based
    active = ops.logical_not(values.done)
    if not ops.any(active):
        return active
    unstable = active & (ops.logical_not(ops.all_finite(readings.state)) | (readings.max_speed > UNSTABLE_SPEED))
    ended = unstable | (active & (k >= s.total_steps))
    scores_zero = unstable
    # Contacts are read in the phases that judge them only: no finger while the gripper closes.
    if values.press_window:
        seeking = active & ops.logical_not(values.grasp_success) & (k > s.close_steps)
        if ops.any(seeking):
            touched = seeking & _a_finger_touches(readings, seeking, ops, PRESS_CONTACT_FORCE)
            values.grasp_success = values.grasp_success | touched
            missed = seeking & ops.logical_not(touched) & (k >= s.close_steps + values.press_window)
            ended = ended | missed
            scores_zero = scores_zero | missed
    else:
        judged = active & (k == s.close_steps)
        if ops.any(judged):
            grasped_now = _both_fingers_touch(readings, judged, ops)
            values.grasp_success = ops.where(judged, grasped_now, values.grasp_success)
            values.last_contact_step = ops.where(judged & grasped_now, k, values.last_contact_step)
            no_grasp = judged & ops.logical_not(grasped_now)
            ended = ended | no_grasp
            scores_zero = scores_zero | no_grasp
    moving = active & values.grasp_success & (k > s.close_steps)
    if ops.any(moving):
        force = PRESS_CONTACT_FORCE if values.press_window else FINGER_CONTACT_FORCE
        in_contact = moving & _a_finger_touches(readings, moving, ops, force)
        if ops.any(in_contact):
            in_contact = in_contact & ops.logical_not(readings.contact_force(ARM_PAIR) >= ARM_CONTACT_FORCE)
        if ops.any(in_contact):
            values.last_contact_step = ops.where(in_contact, k, values.last_contact_step)
            fraction = progress(readings.joint_pos, values.s_init, values.travel, ops)
            values.fitness = ops.where(in_contact, fraction, values.fitness)
        ended = ended | (moving & (k - values.last_contact_step >= s.detach_patience))
    if ops.any(ended):
        values.physics_unstable = values.physics_unstable | unstable
        kept = values.grasp_success & ops.logical_not(unstable)
        values.detach_step = ops.where(ended, ops.where(kept, values.last_contact_step, 0), values.detach_step)
        values.fitness = ops.where(scores_zero, np.float32(0), values.fitness)
        values.done = values.done | ended
    return active


def progress(joint_pos, s_init: np.float32, travel: np.float32, ops=ARRAY_OPS):
    """float32 fraction of the travel from s_init to s_target, clipped to [0, 1] as torch's
    clamp does (NaN and -0.0 kept)."""
    fraction = (joint_pos - s_init) / travel
    return ops.where(fraction < 0, np.float32(0), ops.where(fraction > 1, np.float32(1), fraction))


# A finger's contacts are read only where they can change the answer: the CPU I/O sums a pair's
# contact points when first asked, and reading the points is most of a contact read's cost.


def _finger_touches(readings, finger: int, force: float = FINGER_CONTACT_FORCE):
    return readings.contact_force(FINGER_PAIRS[finger]) >= force


def _both_fingers_touch(readings, rows, ops):
    """Both fingers touch the moving part (exact in ``rows``); the second finger is read only
    if the first touches in one of them."""
    touching = _finger_touches(readings, 0)
    if ops.any(touching & rows):
        touching = touching & _finger_touches(readings, 1)
    return touching


def _a_finger_touches(readings, rows, ops, force: float = FINGER_CONTACT_FORCE):
    """Some finger touches the moving part with ``force`` (exact in ``rows``); the second finger is
    read only if the first is off the part in one of them."""
    touching = _finger_touches(readings, 0, force)
    if ops.any(rows & ops.logical_not(touching)):
        touching = touching | _finger_touches(readings, 1, force)
    return touching


class EvaluationState:
    """The outcome so far of ``num_envs`` evaluations running one schedule: :func:`apply_rules`
    on host arrays, one row per sub-scene.

    Attributes (``[N]`` unless noted): ``ik_success``, ``start_collision``, ``grasp_success``
    (the grasp, or a press's contact check),
    ``physics_unstable``, ``done`` (bool); ``fitness`` (float32); ``detach_step``,
    ``last_contact_step``, ``steps`` (int64, control steps since reset); ``tcp_path``
    (``[N, T + 1, 7]`` float32 world TCP poses), ``qpos_path`` (``[N, T + 1, D]``),
    ``joint_path`` (``[N, T + 1]``).
    """

    def __init__(
        self,
        num_envs: int,
        schedule: EvaluationSchedule,
        robot_dof: int,
        s_init: float,
        travel: float,
        press_window: int = 0,
    ):
        n, t = num_envs, schedule.total_steps
        self.schedule = schedule
        self.press_window = int(press_window)
        """Control steps after the close phase within which a press must touch the part; 0: a grasp."""
        self.s_init = np.float32(s_init)
        self.travel = np.float32(travel)
        self.ik_success = np.zeros(n, dtype=bool)
        self.start_collision = np.zeros(n, dtype=bool)
        self.grasp_success = np.zeros(n, dtype=bool)
        self.physics_unstable = np.zeros(n, dtype=bool)
        self.done = np.zeros(n, dtype=bool)
        self.fitness = np.zeros(n, dtype=np.float32)
        self.detach_step = np.zeros(n, dtype=np.int64)
        self.last_contact_step = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.state_path = np.zeros((n, t + 1, 7 + robot_dof + 1), dtype=np.float32)
        """``[N, T + 1, 7 + D + 1]`` the readings' states side by side (one write per step);
        ``tcp_path``, ``qpos_path`` and ``joint_path`` are views of it."""
        self.tcp_path = self.state_path[..., :7]
        self.qpos_path = self.state_path[..., 7:-1]
        self.joint_path = self.state_path[..., -1]

    @property
    def running(self) -> bool:
        """Some sub-scene is not done and the schedule has steps left."""
        return not self.done.all() and int(self.steps.max()) < self.schedule.total_steps

    def schedule_rows(self, substeps: int) -> np.ndarray:
        """``[N]`` int64: each sub-scene's schedule-table row for the coming control step's first
        simulation step (``substeps`` rows per control step; the last step repeats once the
        schedule ends)."""
        return np.minimum(self.steps, self.schedule.total_steps - 1) * substeps

    def start(self, env_idx: np.ndarray, ik_success: np.ndarray, collided: np.ndarray) -> None:
        """A new episode in sub-scenes ``env_idx``; unplaceable or colliding starts are done at once."""
        self.ik_success[env_idx] = ik_success
        self.start_collision[env_idx] = collided & ik_success
        self.done[env_idx] = ~ik_success | collided
        for flags in (self.grasp_success, self.physics_unstable):
            flags[env_idx] = False
        for values in (self.fitness, self.detach_step, self.last_contact_step, self.steps):
            values[env_idx] = 0
        self.joint_path[env_idx] = self.s_init

    def record_start(self, env_idx: np.ndarray, tcp_pose: np.ndarray, qpos: np.ndarray) -> None:
        """Entry 0 of the paths, which later entries of a done sub-scene repeat."""
        self.tcp_path[env_idx] = tcp_pose[:, None]
        self.qpos_path[env_idx] = qpos[:, None]

    def progress(self, joint_pos: np.ndarray) -> np.ndarray:
        """``[N]`` float32 fraction of the travel from s_init to s_target, clipped to [0, 1]."""
        return progress(joint_pos, self.s_init, self.travel)

    @staticmethod
    def blown_up(readings: StepReadings) -> np.ndarray:
        """``[N]`` a non-finite TCP pose, robot qpos or joint position, or a joint faster than ``UNSTABLE_SPEED``."""
        return np.logical_not(ARRAY_OPS.all_finite(readings.state)) | (readings.max_speed > UNSTABLE_SPEED)

    @staticmethod
    def press_window_of(schedule: EvaluationSchedule) -> int:
        """The ``press_window`` of a press evaluated with ``schedule``: ``PRESS_CONTACT_SHARE`` of its move steps."""
        return max(1, int(np.ceil(PRESS_CONTACT_SHARE * schedule.move_steps)))

    @staticmethod
    def fingers_touching(readings: StepReadings) -> np.ndarray:
        """``[N, 2]`` each finger's contact force on the moving part at least ``FINGER_CONTACT_FORCE``."""
        return readings.contact_forces[:, list(FINGER_PAIRS)] >= FINGER_CONTACT_FORCE

    def update(self, readings: StepReadings) -> None:
        """The rules (:func:`apply_rules`) after one control step of every sub-scene, and the
        step's state recorded in the paths of those still running."""
        rows = apply_rules(self, readings, ARRAY_OPS).nonzero()[0]
        self.state_path[rows, np.minimum(self.steps[rows], self.schedule.total_steps)] = readings.state[rows]

    @property
    def success(self) -> np.ndarray:
        """``[N]`` done with a fitness of at least ``SUCCESS_THRESHOLD``."""
        from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD

        return self.done & (self.fitness >= SUCCESS_THRESHOLD)

    def frozen(self, path: np.ndarray) -> np.ndarray:
        """``path`` with every entry after the last recorded one repeating it: after
        ``detach_step`` for a done sub-scene, entry 0 for one that never grasped."""
        last = np.where(self.done, self.detach_step, self.steps).clip(max=path.shape[1] - 1)
        last = np.where(self.done & ~self.grasp_success, 0, last)
        index = np.minimum(np.arange(path.shape[1])[None, :], last[:, None])
        return np.take_along_axis(path, index.reshape(*index.shape, *([1] * (path.ndim - 2))), axis=1)
