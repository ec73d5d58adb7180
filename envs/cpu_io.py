"""The simulation I/O of one CPU sub-scene: PhysX objects read and written directly.

ManiSkill's batched getters and setters build tensors and loop in Python on every call; the
evaluation reads and writes a few values every control (or simulation) step, where that cost
exceeded the physics itself. Values are the same bits as ManiSkill's (float32 PhysX buffers).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from mani_skill.utils.structs import Articulation, ArticulationJoint

from .sim_io import JointTargets, ScheduledTargets, SimulationIO, StepReadings, contact_body_pairs


class CpuJointTargets(JointTargets):
    def __init__(self, joints: Sequence[ArticulationJoint]):
        self._px_joints = [joint._objs[0] for joint in joints]

    def write(self, positions, velocities=None, env_idx=None) -> None:
        # env_idx can only name the one sub-scene.
        for joint, value in zip(self._px_joints, self._values(positions)):
            joint.set_drive_target(value)
        if velocities is not None:
            for joint, value in zip(self._px_joints, self._values(velocities)):
                joint.set_drive_velocity_target(value)

    def _values(self, values) -> list[float]:
        """The one sub-scene's values as float32-rounded floats, one per joint (a single value is used for all)."""
        values = np.asarray(values, dtype=np.float32)
        flat = values.reshape(-1, values.shape[-1])[0].tolist() if values.ndim else [float(values)]
        return flat * len(self._px_joints) if len(flat) == 1 else flat


class CpuScheduledTargets(ScheduledTargets):
    def __init__(self, joint: ArticulationJoint, positions: np.ndarray, velocities: np.ndarray):
        self._px_joint = joint._objs[0]
        self._positions = np.asarray(positions, dtype=np.float64).tolist()
        self._velocities = np.asarray(velocities, dtype=np.float64).tolist()

    def write(self, rows: np.ndarray) -> None:
        row = int(rows[0])
        self._px_joint.set_drive_target(self._positions[row])
        self._px_joint.set_drive_velocity_target(self._velocities[row])


class CpuSimulationIO(SimulationIO):
    """:class:`SimulationIO` of a one-sub-scene CPU scene; every array has one row."""

    def __init__(self, scene, robot, tcp, articulated_object, task_joint_index, contact_pairs):
        super().__init__(scene, robot, tcp, articulated_object, task_joint_index, contact_pairs)
        self._px_tcp = tcp._objs[0]
        self._px_robot = robot._objs[0]
        self._px_object = articulated_object._objs[0]
        body_pairs, pair_of_entry = contact_body_pairs(contact_pairs)
        # Contacts come with either body order: map both orders of a body pair to its index
        # among the distinct unordered pairs, with the impulse's sign for that order. A pair
        # of bodies may belong to several groups (a finger is also a robot link).
        self._body_pair_of: dict = {}
        self._groups_of_body_pair: list[list[int]] = []
        for (body_a, body_b), group in zip(body_pairs, pair_of_entry):
            known = self._body_pair_of.get((body_a, body_b))
            if known is None:
                index = len(self._groups_of_body_pair)
                self._body_pair_of[(body_a, body_b)] = (index, 1.0)
                self._body_pair_of[(body_b, body_a)] = (index, -1.0)
                self._groups_of_body_pair.append([group])
            elif group not in self._groups_of_body_pair[known[0]]:
                self._groups_of_body_pair[known[0]].append(group)

    def joint_targets(self, articulation: Articulation, joints) -> CpuJointTargets:
        return CpuJointTargets(joints)

    def scheduled_targets(self, joint, positions, velocities) -> CpuScheduledTargets:
        return CpuScheduledTargets(joint, positions, velocities)

    def step(self) -> None:
        self.scene.px.step()

    def step_and_sync(self) -> None:
        self.scene.px.step()

    def sync_kinematics(self) -> None:
        """Nothing to do: PhysX CPU links follow joint writes at once."""

    def tcp_poses(self) -> np.ndarray:
        pose = self._px_tcp.entity_pose
        return np.concatenate([pose.p, pose.q])[None]

    def contact_forces(self) -> np.ndarray:
        # Summed in the order (and float32 / float64 precision) ManiSkill's pairwise query uses:
        # points in float32, contacts into a float64 vector per body pair.
        summed: dict[int, np.ndarray] = {}
        body_pair_of = self._body_pair_of
        for contact in self.scene.px.get_contacts():
            body_a, body_b = contact.bodies  # each .bodies access builds new wrappers
            hit = body_pair_of.get((body_a, body_b))
            if hit is None:
                continue
            impulse = sum(point.impulse for point in contact.points)
            index, sign = hit
            total = summed.get(index)
            if total is None:
                total = summed[index] = np.zeros(3)
            total += sign * impulse
        out = np.zeros(self.num_pairs)
        if summed:
            indices = list(summed)
            impulses = np.stack([summed[i] for i in indices])
            magnitudes = np.sqrt(np.einsum("ij,ij->i", impulses, impulses)) / self.scene.px.timestep
            for index, magnitude in zip(indices, magnitudes.tolist()):
                for group in self._groups_of_body_pair[index]:
                    out[group] = np.maximum(out[group], magnitude)
        return out.astype(np.float32)[None]

    def read(self) -> StepReadings:
        robot, obj = self._px_robot, self._px_object
        speed = np.maximum(np.abs(robot.qvel).max(), np.abs(obj.qvel).max())
        return StepReadings(
            tcp_pose=self.tcp_poses(),
            robot_qpos=robot.qpos[None],
            joint_pos=obj.qpos[None, self.task_joint_index],
            max_speed=speed[None],
            contact_forces=self.contact_forces(),
        )
