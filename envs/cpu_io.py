"""The simulation I/O of one CPU sub-scene: PhysX objects read and written directly.

ManiSkill's batched getters and setters build tensors and loop in Python on every call; the
evaluation reads and writes a few values every control (or simulation) step, where that cost
exceeded the physics itself. Values are the same bits as ManiSkill's (float32 PhysX buffers).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from mani_skill.utils.structs import Articulation, ArticulationJoint

from .float32_scalars import to_float32s
from .sim_io import ContactForces, JointTargets, ScheduledTargets, SimulationIO, StepReadings, contact_body_pairs


class CpuJointTargets(JointTargets):
    def __init__(self, joints: Sequence[ArticulationJoint]):
        self._px_joints = [joint._objs[0] for joint in joints]
        self._constant: tuple[float, list[float]] | None = None
        """The last single float written and its per-joint float32 values (the gripper's target, every control step)."""

    def write(self, positions, velocities=None, env_idx=None) -> None:
        # env_idx can only name the one sub-scene.
        for joint, value in zip(self._px_joints, self._values(positions)):
            joint.set_drive_target(value)
        if velocities is not None:
            for joint, value in zip(self._px_joints, self._values(velocities)):
                joint.set_drive_velocity_target(value)

    def _values(self, values) -> list[float]:
        """The one sub-scene's values as float32-rounded floats, one per joint (a single value is used for all)."""
        if isinstance(values, float):
            if self._constant is None or self._constant[0] != values:
                self._constant = (values, [float(np.float32(values))] * len(self._px_joints))
            return self._constant[1]
        values = np.asarray(values, dtype=np.float32)
        flat = values.reshape(-1, values.shape[-1])[0].tolist() if values.ndim else [float(values)]
        return flat * len(self._px_joints) if len(flat) == 1 else flat


class CpuScheduledTargets(ScheduledTargets):
    def __init__(self, joint: ArticulationJoint, positions: np.ndarray, velocities: np.ndarray):
        self.px_joint = joint._objs[0]
        """The PhysX joint written (``CpuSimulationIO.control_step`` writes it directly)."""
        self._positions = np.asarray(positions, dtype=np.float64).tolist()
        self._velocities = np.asarray(velocities, dtype=np.float64).tolist()

    def start_control_step(self, rows: np.ndarray | Sequence[int]) -> None:
        self._first_row = int(rows[0])

    def write(self, substep: int) -> None:
        row = self._first_row + substep
        self.px_joint.set_drive_target(self._positions[row])
        self.px_joint.set_drive_velocity_target(self._velocities[row])

    def control_step_rows(self, substeps: int) -> zip:
        """``(position, velocity)`` of the control step's first ``substeps`` rows, as :meth:`write` writes them."""
        first = self._first_row
        return zip(self._positions[first : first + substeps], self._velocities[first : first + substeps])


class CpuContactForces(ContactForces):
    """The contact force magnitudes of a CPU sub-scene's last simulation step, summed per pair
    when first asked for.

    A control step's bookkeeping needs no pair while the gripper closes and, while it holds
    on, a second finger only when the first is off the part (``EvaluationState``): the
    contacts' points, whose wrappers cost most of a contact read, are read for those pairs only.
    Ask before the next simulation step: SAPIEN's contact objects point into PhysX's contact
    buffers, which a step rewrites (``EvaluationState`` keeps none past its update).

    The sums are the ones ManiSkill-style batched code computed before, bit for bit: a
    contact's points in float32 (in order), then the contacts of a body pair in float64 (in
    the order PhysX lists them), and the squared norm as (x^2 + z^2) + y^2, the order numpy's
    einsum adds three terms in; a pair's magnitude is the largest of its body pairs' (NaN wins,
    as in np.maximum), rounded to float32.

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
        self._pair_values: dict[int, float] = {}
        self._magnitudes: dict[int, float | None] = {}  # a body pair may be in several pairs

    def all(self) -> np.ndarray:
        return np.array([[self.first_scene(pair) for pair in range(len(self._body_pairs_of_group))]], dtype=np.float32)

    def first_scene(self, pair: int) -> float:
        value = self._pair_values.get(pair)
        if value is None:
            if self._hits is None:
                self._hits = self._counted_contacts()
            value = 0.0
            for index in self._body_pairs_of_group[pair]:
                magnitude = self._magnitude(index)
                if magnitude is not None and (magnitude > value or magnitude != magnitude):
                    value = magnitude
            value = self._pair_values[pair] = float(np.float32(value))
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

    def _magnitude(self, body_pair: int) -> float | None:
        """The float64 force magnitude of one body pair; None if no contact point joins them."""
        if body_pair not in self._magnitudes:
            self._magnitudes[body_pair] = self._summed_magnitude(body_pair)
        return self._magnitudes[body_pair]

    def _summed_magnitude(self, body_pair: int) -> float | None:
        total = None
        for index, sign, contact in self._hits:
            if index != body_pair:
                continue
            points = contact.points
            if not points:
                continue
            x, y, z = summed_impulse(points)
            if total is None:
                total = [sign * x, sign * y, sign * z]
            else:
                total[0] += sign * x
                total[1] += sign * y
                total[2] += sign * z
        if total is None:
            return None
        x, y, z = total
        return math.sqrt((x * x + z * z) + y * y) / self._timestep


def summed_impulse(points: list) -> tuple[float, float, float]:
    """The contact points' impulses summed in float32, in order, as numpy adds them, on Python
    floats (``float32_scalars``): after a PhysX step a few numpy adds on 3-vectors cost more
    than the whole sum on floats."""
    x, y, z = points[0].impulse.tolist()
    for point in points[1:]:
        a, b, c = point.impulse.tolist()
        x, y, z = to_float32s(x + a, y + b, z + c)
    return x, y, z


class CpuSimulationIO(SimulationIO):
    """:class:`SimulationIO` of a one-sub-scene CPU scene; every array has one row."""

    def __init__(self, scene, robot, tcp, articulated_object, task_joint_index, contact_pairs, read_pairs=None):
        super().__init__(scene, robot, tcp, articulated_object, task_joint_index, contact_pairs, read_pairs)
        self._px_tcp = tcp._objs[0]
        self._px_robot = robot._objs[0]
        self._px_object = articulated_object._objs[0]
        self._px_object_root = articulated_object.root._objs[0]
        self._px_object_joints = [joint._objs[0] for joint in articulated_object.get_active_joints()]
        body_pairs, pair_of_entry = contact_body_pairs(contact_pairs)
        self._body_pairs = list(zip(body_pairs, pair_of_entry))
        self._lookups: dict[int, tuple[dict, list[list[int]]]] = {}

    def _lookup(self, pairs: int) -> tuple[dict, list[list[int]]]:
        """For the first ``pairs`` contact pairs: ``{(body_a, body_b): (index, sign)}`` over their
        distinct body pairs, and the body pairs (indices) each contact pair holds (a finger is
        also a robot link, so a body pair may be in several). Contacts come with either body
        order: both orders map to the body pair's index, with the impulse's sign for that order."""
        lookup = self._lookups.get(pairs)
        if lookup is None:
            body_pair_of: dict = {}
            body_pairs_of_group: list[list[int]] = [[] for _ in range(pairs)]
            count = 0
            for (body_a, body_b), group in self._body_pairs:
                if group >= pairs:
                    continue
                known = body_pair_of.get((body_a, body_b))
                if known is None:
                    known = (count, 1.0)
                    body_pair_of[(body_a, body_b)] = known
                    body_pair_of[(body_b, body_a)] = (count, -1.0)
                    count += 1
                if known[0] not in body_pairs_of_group[group]:
                    body_pairs_of_group[group].append(known[0])
            lookup = self._lookups[pairs] = (body_pair_of, body_pairs_of_group)
        return lookup

    def joint_targets(self, articulation: Articulation, joints) -> CpuJointTargets:
        return CpuJointTargets(joints)

    def scheduled_targets(self, joint, positions, velocities) -> CpuScheduledTargets:
        return CpuScheduledTargets(joint, positions, velocities)

    def hold_object(self, root_pose, qpos, env_idx) -> None:
        # The values ManiSkill's setters would write: the pose's float32 raw values as a SAPIEN
        # pose on the root link, float32 joint values.
        self._px_object_root.pose = root_pose.sp
        values = np.asarray(qpos, dtype=np.float32)
        self._px_object.qpos = values
        self._px_object.qvel = np.zeros_like(values)
        for joint, value in zip(self._px_object_joints, values.tolist()):
            joint.set_drive_target(value)
            joint.set_drive_velocity_target(0.0)

    def step(self) -> None:
        self.scene.px.step()

    def control_step(self, substeps, scheduled) -> float:
        # SimulationIO.control_step with the lookups and calls between PhysX steps cut to the
        # two drive-target writes: they are part of every control step's cost.
        step, clock = self.scene.px.step, time.perf_counter
        physics = 0.0
        if scheduled is None:
            for _ in range(substeps):
                started = clock()
                step()
                physics += clock() - started
            return physics
        joint = scheduled.px_joint
        set_target, set_velocity = joint.set_drive_target, joint.set_drive_velocity_target
        # The velocity target is constant along a phase: within the control step it is written
        # only when it changes. Nothing else writes this joint between the control step's
        # physics steps, and the position write of every step wakes the object as the velocity
        # write would (PhysX's setDrive* wake the articulation).
        written_velocity = None
        for position, velocity in scheduled.control_step_rows(substeps):
            set_target(position)
            if velocity != written_velocity:
                set_velocity(velocity)
                written_velocity = velocity
            started = clock()
            step()
            physics += clock() - started
        return physics

    def step_and_sync(self) -> None:
        self.scene.px.step()

    def sync_kinematics(self) -> None:
        """Nothing to do: PhysX CPU links follow joint writes at once."""

    def tcp_poses(self) -> np.ndarray:
        pose = self._px_tcp.entity_pose
        return np.concatenate([pose.p, pose.q])[None]

    def contact_forces(self, pairs: int | None = None) -> np.ndarray:
        return self._contacts(self.num_pairs if pairs is None else pairs).all()

    def _contacts(self, pairs: int) -> CpuContactForces:
        body_pair_of, body_pairs_of_group = self._lookup(pairs)
        return CpuContactForces(self.scene.px.get_contacts(), body_pair_of, body_pairs_of_group, self.scene.px.timestep)

    def read(self) -> CpuStepReadings:
        # Python floats throughout: after a PhysX step each numpy call runs cold (~20-40 us),
        # far more than the dozen values it handles. A pose's pickled state is its seven floats
        # (p, q) in one call, where .p and .q build an array each.
        robot, obj = self._px_robot, self._px_object
        values = [*self._px_tcp.entity_pose.__getstate__(), *robot.qpos.tolist(), obj.qpos.tolist()[self.task_joint_index]]
        fastest = 0.0
        for speed in robot.qvel.tolist() + obj.qvel.tolist():
            speed = abs(speed)
            if speed > fastest or speed != speed:  # NaN wins, as in np.maximum
                fastest = speed
        return CpuStepReadings(values, fastest, self._contacts(self.read_pairs))


class CpuStepReadings(StepReadings):
    """:class:`StepReadings` of one CPU sub-scene, kept as the Python floats read (float32
    values); the arrays are built only when asked for, the bookkeeping takes the floats."""

    def __init__(self, values: list[float], fastest: float, contacts: CpuContactForces):
        self._values = values
        self._fastest = fastest
        self.contacts = contacts

    @property
    def state(self) -> np.ndarray:
        return np.array([self._values], dtype=np.float32)

    @property
    def max_speed(self) -> np.ndarray:
        return np.array([self._fastest], dtype=np.float32)

    def first_scene(self) -> tuple[list[float], float]:
        return self._values, self._fastest
