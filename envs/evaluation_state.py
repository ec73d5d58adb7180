"""Per-sub-scene bookkeeping of an evaluation: the grasp, contact, detachment and recorded paths.

Host numpy arrays for every backend (``sim_io.py``); torch tensors are built once, in
:meth:`EvaluationState.result_arrays`. The arithmetic that feeds a stored value (the joint's
travel fraction) is float32 in the order torch evaluated it before, so results are unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from .float32_scalars import to_float32
from .schedule import EvaluationSchedule
from .sim_io import StepReadings

FINGER_CONTACT_FORCE = 0.5
"""Newtons: a finger touches the part when their pairwise contact force reaches this."""
UNSTABLE_SPEED = 50.0
"""rad/s or m/s: a robot or object joint faster than this means the simulation blew up."""


class EvaluationState:
    """The outcome so far of ``num_envs`` evaluations running one schedule.

    Control step ``k`` (1-based) of a sub-scene: at ``k == close_steps`` the grasp is judged
    (both fingers touching the moving link); after it, every step with a finger on the link
    records ``k`` as the last contact and the joint's travel fraction as the fitness; contact
    is lost ``detach_patience`` steps after the last one. A sub-scene is done when it did not
    grasp, lost contact, blew up (non-finite state or a joint faster than ``UNSTABLE_SPEED``)
    or finished the schedule.

    Attributes (``[N]`` unless noted): ``ik_success``, ``start_collision``, ``grasp_success``,
    ``physics_unstable``, ``done`` (bool); ``fitness`` (float32); ``detach_step``,
    ``last_contact_step``, ``steps`` (int64, control steps since reset); ``tcp_path``
    (``[N, T + 1, 7]`` float32 world TCP poses), ``qpos_path`` (``[N, T + 1, D]``),
    ``joint_path`` (``[N, T + 1]``).
    """

    def __init__(self, num_envs: int, schedule: EvaluationSchedule, robot_dof: int, s_init: float, travel: float):
        n, t = num_envs, schedule.total_steps
        self.schedule = schedule
        self._s_init = np.float32(s_init)
        self._travel = np.float32(travel)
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
        # One sub-scene (the CPU backend) takes the same rules on Python scalars: about forty
        # numpy calls on [1]-shaped arrays per control step cost a fifth of its PhysX time. Its
        # rules read Python copies of steps, done, grasp_success and last_contact_step (the
        # arrays are written alongside: start() and update() are their only writers).
        self._single = n == 1
        self._single_steps = 0
        self._single_done = False
        self._single_grasped = False
        self._single_last_contact = 0

    @property
    def running(self) -> bool:
        """Some sub-scene is not done and the schedule has steps left."""
        if self._single:
            return not self._single_done and self._single_steps < self.schedule.total_steps
        return not self.done.all() and int(self.steps.max()) < self.schedule.total_steps

    def schedule_rows(self, substeps: int) -> np.ndarray | list[int]:
        """Each sub-scene's schedule-table row for the coming control step's first simulation
        step (``substeps`` rows per control step; the last step repeats once the schedule ends):
        ``[N]`` int64, a list of one int for one sub-scene."""
        last = self.schedule.total_steps - 1
        if self._single:
            return [min(self._single_steps, last) * substeps]
        return np.minimum(self.steps, last) * substeps

    def start(self, env_idx: np.ndarray, ik_success: np.ndarray, collided: np.ndarray) -> None:
        """A new episode in sub-scenes ``env_idx``; unplaceable or colliding starts are done at once."""
        self.ik_success[env_idx] = ik_success
        self.start_collision[env_idx] = collided & ik_success
        self.done[env_idx] = ~ik_success | collided
        for flags in (self.grasp_success, self.physics_unstable):
            flags[env_idx] = False
        for values in (self.fitness, self.detach_step, self.last_contact_step, self.steps):
            values[env_idx] = 0
        self.joint_path[env_idx] = self._s_init
        if self._single:
            self._single_steps, self._single_done = int(self.steps[0]), bool(self.done[0])
            self._single_grasped, self._single_last_contact = bool(self.grasp_success[0]), int(self.last_contact_step[0])

    def record_start(self, env_idx: np.ndarray, tcp_pose: np.ndarray, qpos: np.ndarray) -> None:
        """Entry 0 of the paths, which later entries of a done sub-scene repeat."""
        self.tcp_path[env_idx] = tcp_pose[:, None]
        self.qpos_path[env_idx] = qpos[:, None]

    def progress(self, joint_pos: np.ndarray) -> np.ndarray:
        """``[N]`` float32 fraction of the travel from s_init to s_target, clipped to [0, 1]."""
        fraction = (joint_pos - self._s_init) / self._travel
        # Clipped as torch's clamp does (NaN and -0.0 kept); np.clip costs ~10x more per call.
        return np.where(fraction < 0, np.float32(0), np.where(fraction > 1, np.float32(1), fraction))

    @staticmethod
    def blown_up(readings: StepReadings) -> np.ndarray:
        """``[N]`` a non-finite TCP pose, robot qpos or joint position, or a joint faster than ``UNSTABLE_SPEED``."""
        # logical_and.reduce, not .all(axis=1): the same result at a quarter of the call's cost.
        return ~np.logical_and.reduce(np.isfinite(readings.state), axis=1) | (readings.max_speed > UNSTABLE_SPEED)

    @staticmethod
    def fingers_touching(readings: StepReadings) -> np.ndarray:
        """``[N, 2]`` each finger's contact force on the moving part at least ``FINGER_CONTACT_FORCE``."""
        return readings.contact_forces[:, :2] >= FINGER_CONTACT_FORCE

    def update(self, readings: StepReadings) -> None:
        """Bookkeeping after one control step of every sub-scene."""
        if self._single:
            return self._update_single(readings)
        s = self.schedule
        k = self.steps + 1  # the control step that just ended, 1-based
        self.steps = k
        active = ~self.done
        if not active.any():
            return
        touching = self.fingers_touching(readings)
        unstable = active & self.blown_up(readings)
        ended = unstable
        # Each phase's rules only where some sub-scene is in that phase (one sub-scene on the
        # CPU backend: numpy's per-call cost on tiny arrays is most of this method's time).
        judged = active & (k == s.close_steps)
        if judged.any():
            grasped_now = touching[:, 0] & touching[:, 1]
            self.grasp_success = np.where(judged, grasped_now, self.grasp_success)
            self.last_contact_step = np.where(judged & grasped_now, k, self.last_contact_step)
            no_grasp = judged & ~grasped_now
            ended = ended | no_grasp
        else:
            no_grasp = None
        moving = active & self.grasp_success & (k > s.close_steps)
        if moving.any():
            in_contact = moving & (touching[:, 0] | touching[:, 1])
            if in_contact.any():
                self.last_contact_step = np.where(in_contact, k, self.last_contact_step)
                self.fitness = np.where(in_contact, self.progress(readings.joint_pos), self.fitness)
            ended = ended | (moving & (k - self.last_contact_step >= s.detach_patience))
        ended = ended | (active & (k >= s.total_steps))

        rows = active.nonzero()[0]
        self.state_path[rows, np.minimum(k[rows], s.total_steps)] = readings.state[rows]

        if ended.any():
            if unstable.any():
                self.physics_unstable |= unstable
            kept = self.grasp_success & ~unstable
            self.detach_step = np.where(ended, np.where(kept, self.last_contact_step, 0), self.detach_step)
            lost = unstable if no_grasp is None else unstable | no_grasp
            self.fitness = np.where(lost, np.float32(0), self.fitness)
            self.done |= ended

    def _update_single(self, readings: StepReadings) -> None:
        """:meth:`update` for one sub-scene, written in place; the same values bit for bit
        (``tests/test_interactions.py`` runs both on random readings)."""
        s = self.schedule
        k = self._single_steps = self._single_steps + 1
        self.steps[0] = k
        if self._single_done:
            return
        # A finger's contacts are summed only when a rule asks: none while the gripper closes,
        # the second finger only when the first is off the part (CpuContactForces).
        contacts = readings.contacts
        state, fastest = readings.first_scene()
        # A sum of float32 values in float64 cannot overflow: it is finite exactly when each value is.
        unstable = not math.isfinite(sum(state)) or fastest > UNSTABLE_SPEED
        no_grasp = False
        ended = unstable
        grasped = self._single_grasped
        last_contact = self._single_last_contact
        if k == s.close_steps:
            grasped = self._single_grasped = contacts.first_scene(0) >= FINGER_CONTACT_FORCE and contacts.first_scene(1) >= FINGER_CONTACT_FORCE
            self.grasp_success[0] = grasped
            if grasped:
                last_contact = k
            else:
                no_grasp = ended = True
        if grasped and k > s.close_steps:
            if contacts.first_scene(0) >= FINGER_CONTACT_FORCE or contacts.first_scene(1) >= FINGER_CONTACT_FORCE:
                last_contact = k
                self.fitness[0] = self._progress_single(state[-1])
            ended = ended or k - last_contact >= s.detach_patience
        ended = ended or k >= s.total_steps
        if last_contact != self._single_last_contact:
            self._single_last_contact = self.last_contact_step[0] = last_contact

        self.state_path[0, min(k, s.total_steps)] = state

        if ended:
            if unstable:
                self.physics_unstable[0] = True
            self.detach_step[0] = last_contact if grasped and not unstable else 0
            if unstable or no_grasp:
                self.fitness[0] = 0
            self._single_done = self.done[0] = True

    def _progress_single(self, joint_pos: float) -> float:
        """:meth:`progress` of one float32 value, on Python floats (``float32_scalars``)."""
        if not self._travel:
            return float(self.progress(np.float32(joint_pos)))
        fraction = to_float32(to_float32(joint_pos - float(self._s_init)) / float(self._travel))
        return 0.0 if fraction < 0 else 1.0 if fraction > 1 else fraction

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
