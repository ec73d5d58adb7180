"""The fast path of one CPU sub-scene: its readings and the evaluation's rules on scalars.

Why it exists: after each PhysX step numpy's calls run cold, and on the ``[1]``-shaped arrays
of one CPU sub-scene their per-call cost, not the arithmetic, is all of the bookkeeping's
time. A control step makes dozens of them (the readings, the contact sums, the rules), enough
to slow a full evaluation far beyond the 5 % this project allows for simpler code
(``docs/results/one_scene_fast_path.md``). Here the same values are handled as Python scalars.

What it is, and what holds it to the one definition (``tests/envs/test_one_scene_fast_path.py``):

* :class:`OneSceneEvaluationState` runs :func:`evaluation_state.apply_rules`, the rules' only
  definition, on one sub-scene's Python copies with :data:`SCALAR_OPS` (the operations the
  rules take, on scalars); a test runs random readings through it and through
  ``EvaluationState`` and compares every field bit for bit.
* :class:`CpuStepReadings` keeps a control step's readings as the floats PhysX returns and
  builds the ``StepReadings`` arrays only when asked; the blown-up check sums the floats
  (finite exactly when every float32 value is).
* :class:`CpuContactForces` sums a pair's contacts when first asked, as ManiSkill's
  ``sapien_utils.compute_total_impulse`` does: a contact's point impulses in float32 (numpy
  float32 scalars), the contacts of a body pair in float64, the squared norm in the order
  ``np.einsum`` adds three terms; a test compares it with that numpy code.

Nothing else in the package may depend on this module's internals: the env builds
:class:`OneSceneEvaluationState` for the CPU backend and ``cpu_io`` builds the readings.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .evaluation_state import EvaluationState, apply_rules
from .schedule import EvaluationSchedule
from .sim_io import ContactForces, StepReadings

SCALAR_OPS = SimpleNamespace(
    where=lambda condition, a, b: a if condition else b,
    any=bool,
    logical_not=lambda value: not value,
    # A sum of float32 values in float64 cannot overflow: it is finite exactly when each value is.
    all_finite=lambda values: math.isfinite(sum(values)),
)
"""The operations :func:`evaluation_state.apply_rules` takes (``ARRAY_OPS``'s), on one sub-scene's scalars."""


class CpuContactForces(ContactForces):
    """The contact force magnitudes of a CPU sub-scene's last simulation step, summed per pair
    when first asked for.

    The rules read no pair while the gripper closes and, while it holds on, the second finger
    only when the first is off the part: the contacts' points, whose wrappers cost most of a
    contact read, are read for those pairs only. Ask before the next simulation step: SAPIEN's
    contact objects point into PhysX's contact buffers, which a step rewrites (the rules keep
    none past their update).

    Args:
        contacts: the scene's ``get_contacts()`` after the step.
        body_pair_of: ``{(body_a, body_b): (index, sign)}`` of the body pairs that count.
        body_pairs_of_group: the body pair indices of each contact pair.
        timestep: the simulation step (s), turning impulses into forces.
    """

    def __init__(self, contacts: list, body_pair_of: dict, body_pairs_of_group: list[list[int]], timestep: float):
        self._contacts = contacts
        self._body_pair_of = body_pair_of
        self._body_pairs_of_group = body_pairs_of_group
        self._timestep = timestep
        self._hits: list | None = None
        self._values: dict[int, float] = {}
        self._forces: dict[int, float] = {}  # a body pair may be in several pairs

    def all(self) -> np.ndarray:
        return np.array([[self.value(pair) for pair in range(len(self._body_pairs_of_group))]], dtype=np.float32)

    def column(self, pair: int) -> np.ndarray:
        return np.array([self.value(pair)], dtype=np.float32)

    def value(self, pair: int) -> float:
        """The sub-scene's magnitude for ``pair``: a float32 value as a Python float."""
        value = self._values.get(pair)
        if value is None:
            if self._hits is None:
                self._hits = self._counted_contacts()
            value = 0.0
            for index in self._body_pairs_of_group[pair]:
                force = self._force(index)
                if force > value or force != force:  # NaN wins, as in np.maximum
                    value = force
            value = self._values[pair] = float(np.float32(value))
        return value

    def _counted_contacts(self) -> list:
        """``[(index, sign, contact)]`` of the contacts between a counted body pair, in order."""
        body_pair_of, hits = self._body_pair_of, []
        for contact in self._contacts:
            body_a, body_b = contact.bodies  # each .bodies access builds new wrappers
            hit = body_pair_of.get((body_a, body_b))
            if hit is not None:
                hits.append((hit[0], hit[1], contact))
        return hits

    def _force(self, body_pair: int) -> float:
        """The float64 force magnitude of one body pair (0 where no contact point joins them)."""
        force = self._forces.get(body_pair)
        if force is None:
            x = y = z = 0.0
            for index, sign, contact in self._hits:
                if index == body_pair and contact.points:
                    a, b, c = summed_impulse(contact.points)
                    x, y, z = x + sign * a, y + sign * b, z + sign * c
            force = self._forces[body_pair] = math.sqrt((x * x + z * z) + y * y) / self._timestep
        return force


def summed_impulse(points: list) -> tuple[float, float, float]:
    """The contact points' impulses summed in float32 from zero, in order, as
    ``np.sum(impulses, axis=0)`` adds them; as Python floats."""
    x = y = z = np.float32(0)
    for point in points:
        a, b, c = point.impulse.tolist()
        x, y, z = x + a, y + b, z + c
    return float(x), float(y), float(z)


class CpuStepReadings(StepReadings):
    """:class:`StepReadings` of one CPU sub-scene, kept as the floats read (float32 values):
    ``state`` is the TCP pose, the robot's qpos and the task joint's position, ``fastest`` the
    largest absolute joint speed. The arrays are built only when asked for."""

    def __init__(self, values: list[float], fastest: float, contacts: CpuContactForces):
        self.values = values
        self.fastest = fastest
        self.contacts = contacts

    @classmethod
    def read(cls, px_tcp, px_robot, px_object, task_joint_index: int, contacts: CpuContactForces) -> CpuStepReadings:
        """The readings of the PhysX objects as they are now: a pose's pickled state is its
        seven floats (p, q) in one call, where ``.p`` and ``.q`` build an array each."""
        values = [*px_tcp.entity_pose.__getstate__(), *px_robot.qpos.tolist()]
        values.append(px_object.qpos.tolist()[task_joint_index])
        fastest = 0.0
        for speed in px_robot.qvel.tolist() + px_object.qvel.tolist():
            speed = abs(speed)
            if speed > fastest or speed != speed:  # NaN wins, as in np.maximum
                fastest = speed
        return cls(values, fastest, contacts)

    @property
    def state(self) -> np.ndarray:
        return np.array([self.values], dtype=np.float32)

    @property
    def max_speed(self) -> np.ndarray:
        return np.array([self.fastest], dtype=np.float32)


class _Reading:
    """What the rules read of one sub-scene's step, as scalars (``StepReadings``' names)."""

    __slots__ = ("state", "max_speed", "joint_pos", "contact_force")

    def __init__(self, readings: CpuStepReadings):
        self.state = readings.values
        self.max_speed = readings.fastest
        self.joint_pos = np.float32(readings.values[-1])
        self.contact_force = readings.contacts.value


class _Values:
    """One sub-scene's values that the rules read and write, as Python scalars."""

    def __init__(self, state: EvaluationState):
        self.schedule, self.s_init, self.travel = state.schedule, state.s_init, state.travel
        self.press_window = state.press_window
        self.load(state)

    def load(self, state: EvaluationState) -> None:
        self.steps, self.done = int(state.steps[0]), bool(state.done[0])
        self.grasp_success, self.physics_unstable = bool(state.grasp_success[0]), bool(state.physics_unstable[0])
        self.last_contact_step, self.detach_step = int(state.last_contact_step[0]), int(state.detach_step[0])
        self.fitness = state.fitness[0]

    def store(self, state: EvaluationState) -> None:
        state.done[0], state.grasp_success[0] = self.done, self.grasp_success
        state.physics_unstable[0], state.fitness[0] = self.physics_unstable, self.fitness
        state.last_contact_step[0], state.detach_step[0] = self.last_contact_step, self.detach_step


class OneSceneEvaluationState(EvaluationState):
    """:class:`EvaluationState` of one CPU sub-scene: the same rules, on Python copies of its
    values (the arrays are written alongside, so every reader sees the same state)."""

    def __init__(
        self, schedule: EvaluationSchedule, robot_dof: int, s_init: float, travel: float, press_window: int = 0
    ):
        super().__init__(1, schedule, robot_dof, s_init, travel, press_window)
        self._values = _Values(self)

    @property
    def running(self) -> bool:
        return not self._values.done and self._values.steps < self.schedule.total_steps

    def schedule_rows(self, substeps: int) -> list[int]:
        return [min(self._values.steps, self.schedule.total_steps - 1) * substeps]

    def start(self, env_idx: np.ndarray, ik_success: np.ndarray, collided: np.ndarray) -> None:
        super().start(env_idx, ik_success, collided)
        self._values.load(self)

    def update(self, readings: CpuStepReadings) -> None:
        values = self._values
        active = apply_rules(values, _Reading(readings), SCALAR_OPS)
        self.steps[0] = values.steps
        if active:
            values.store(self)
            self.state_path[0, min(values.steps, self.schedule.total_steps)] = readings.values
