"""The simulation I/O of one CPU sub-scene: PhysX objects read and written directly.

ManiSkill's batched getters and setters build tensors and loop in Python on every call; the
evaluation reads and writes a few values every control (or simulation) step, where that cost
exceeded the physics itself. Values are the same bits as ManiSkill's (float32 PhysX buffers).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from mani_skill.utils.structs import Articulation, ArticulationJoint

from .one_scene_fast_path import CpuContactForces, CpuStepReadings
from .sim_io import JointTargets, ScheduledTargets, SimulationIO, contact_body_pairs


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
        contacts = self._contacts(self.read_pairs)
        return CpuStepReadings.read(self._px_tcp, self._px_robot, self._px_object, self.task_joint_index, contacts)
