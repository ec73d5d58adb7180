"""What the env reads from and writes to the simulator, behind one interface per backend.

The env's task code (reset, the schedule, the grasp and detachment bookkeeping) calls only
:class:`SimulationIO`; ``cpu_io.py`` implements it for one CPU sub-scene with direct PhysX reads
into numpy, ``gpu_io.py`` for batched GPU sub-scenes, where every write must be applied and
every read fetched. Readings are numpy arrays on the host for both: the bookkeeping runs there
once per control step, which for a single CPU scene avoids torch's per-op cost on ``[1]``-shaped
tensors (it exceeded the physics step) and for a GPU scene costs one small copy per control step.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs import Articulation, ArticulationJoint, Link
from mani_skill.utils.structs.pose import Pose


class ContactForces:
    """Contact force magnitudes (N) of the last simulation step, ``[N, R]`` float32: one column
    per pair of link groups the I/O reads after a control step (its first ``read_pairs``).

    This class holds them as an array; an I/O may return a subclass that sums a pair's contacts
    only when it is asked for (``one_scene_fast_path.CpuContactForces``).
    """

    def __init__(self, values: np.ndarray):
        self._values = values

    def all(self) -> np.ndarray:
        """``[N, R]`` float32 magnitudes."""
        return self._values

    def column(self, pair: int) -> np.ndarray:
        """``[N]`` float32 magnitudes of one pair."""
        return self._values[:, pair]


@dataclass
class StepReadings:
    """The state the evaluation reads after a control step, one row per sub-scene.

    Attributes:
        state: ``[N, 7 + D + 1]`` float32: the world TCP pose (x, y, z, qw, qx, qy, qz), the
            robot's ``D`` joint positions and the task joint's position, side by side so that
            one call checks them all for non-finite values.
        max_speed: ``[N]`` float32 largest absolute joint velocity of the robot and the object.
        contacts: the contact force magnitudes of the last simulation step.
    """

    state: np.ndarray
    max_speed: np.ndarray
    contacts: ContactForces

    @property
    def contact_forces(self) -> np.ndarray:
        """``[N, R]`` float32 contact force magnitudes (:meth:`ContactForces.all`)."""
        return self.contacts.all()

    def contact_force(self, pair: int) -> np.ndarray:
        """``[N]`` float32 contact force magnitudes of one pair (:meth:`ContactForces.column`)."""
        return self.contacts.column(pair)

    @property
    def tcp_pose(self) -> np.ndarray:
        """``[N, 7]`` world TCP poses."""
        return self.state[:, :7]

    @property
    def robot_qpos(self) -> np.ndarray:
        """``[N, D]`` robot joint positions."""
        return self.state[:, 7:-1]

    @property
    def joint_pos(self) -> np.ndarray:
        """``[N]`` task joint positions."""
        return self.state[:, -1]


class JointTargets(ABC):
    """Drive targets of a few joints of one articulation, written in every sub-scene."""

    @abstractmethod
    def write(self, positions, velocities=None, env_idx=None) -> None:
        """``positions`` (and ``velocities``): ``[B, len(joints)]`` or broadcastable (a float is
        used for every joint), for sub-scenes ``env_idx`` (all if None)."""


class ScheduledTargets(ABC):
    """Per-simulation-step drive targets of one joint from precomputed tables."""

    @abstractmethod
    def start_control_step(self, rows: np.ndarray | Sequence[int]) -> None:
        """``rows``: ``[N]`` ints (an array or a list), each sub-scene's table row for the
        control step's first simulation step."""

    @abstractmethod
    def write(self, substep: int) -> None:
        """Writes table row ``rows[i] + substep`` in sub-scene ``i``."""


class SimulationIO(ABC):
    """The env's reads and writes of simulator state.

    Args:
        scene: the ManiSkill scene.
        robot: the robot articulation; ``tcp``: its TCP link.
        articulated_object: the task object; ``task_joint_index``: the task joint among its active joints.
        contact_pairs: ``(group_a, group_b)`` pairs of link lists whose contact force
            magnitudes :meth:`contact_forces` reports: for each pair, the largest over the link
            pairs of the two groups of the norm of the summed contact impulse over the time step.
        read_pairs: :meth:`read` reports the first this many pairs (``None``: all); the others
            are only read through :meth:`contact_forces` (the reset's collision probe).
    """

    def __init__(
        self,
        scene: ManiSkillScene,
        robot: Articulation,
        tcp: Link,
        articulated_object: Articulation,
        task_joint_index: int,
        contact_pairs: Sequence[tuple[Sequence[Link], Sequence[Link]]],
        read_pairs: int | None = None,
    ):
        self.scene = scene
        self.robot = robot
        self.tcp = tcp
        self.object = articulated_object
        self.task_joint_index = task_joint_index
        self.num_pairs = len(contact_pairs)
        self.read_pairs = self.num_pairs if read_pairs is None else int(read_pairs)

    @abstractmethod
    def joint_targets(self, articulation: Articulation, joints: Sequence[ArticulationJoint]) -> JointTargets:
        """A writer of the drive targets of ``joints``."""

    @abstractmethod
    def scheduled_targets(
        self, joint: ArticulationJoint, positions: np.ndarray, velocities: np.ndarray
    ) -> ScheduledTargets:
        """A writer of ``joint``'s position and velocity targets from ``[K]`` float64 tables."""

    @abstractmethod
    def hold_object(self, root_pose: Pose, qpos: torch.Tensor, env_idx: torch.Tensor) -> None:
        """Puts the object of sub-scenes ``env_idx`` at rest: root at ``root_pose`` (batch 1),
        joints at ``qpos`` (``[dof]``), zero velocities, every drive aiming at ``qpos`` with zero
        velocity target."""

    @abstractmethod
    def step(self) -> None:
        """One physics step inside a control step (written targets are already applied)."""

    def control_step(self, substeps: int, scheduled: ScheduledTargets | None) -> float:
        """``substeps`` physics steps of one control step, each after writing its row of
        ``scheduled`` (if given; its ``start_control_step`` already called). Returns the wall
        seconds spent inside the physics steps."""
        clock = time.perf_counter
        physics = 0.0
        for substep in range(substeps):
            if scheduled is not None:
                scheduled.write(substep)
            started = clock()
            self.step()
            physics += clock() - started
        return physics

    @abstractmethod
    def step_and_sync(self) -> None:
        """One physics step after state writes, with the state read back (the reset's probe)."""

    @abstractmethod
    def sync_kinematics(self) -> None:
        """Makes link poses follow the joint positions and root poses just written."""

    @abstractmethod
    def tcp_poses(self) -> np.ndarray:
        """``[N, 7]`` float32 world TCP poses of the current state."""

    @abstractmethod
    def contact_forces(self, pairs: int | None = None) -> np.ndarray:
        """``[N, pairs]`` float32 contact force magnitudes of the last simulation step, of the
        first ``pairs`` contact pairs (``None``: all ``P``)."""

    @abstractmethod
    def read(self) -> StepReadings:
        """The state after a control step."""


def contact_body_pairs(contact_pairs) -> tuple[list, list[int]]:
    """``(body_pairs, pair_of_entry)``: one entry per (pair, link_a, link_b, sub-scene) with the
    PhysX bodies of that link pair in that sub-scene, link pair major, sub-scene minor."""
    body_pairs, pair_of_entry = [], []
    for pair_index, (group_a, group_b) in enumerate(contact_pairs):
        for link_a in group_a:
            for link_b in group_b:
                for body_a, body_b in zip(link_a._bodies, link_b._bodies):
                    body_pairs.append((body_a, body_b))
                    pair_of_entry.append(pair_index)
    return body_pairs, pair_of_entry
