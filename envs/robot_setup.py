"""How each robot type starts an episode: the panda arm by IK from a fixed base, the floating
gripper by putting its root at the start pose. The env asks only this interface."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from mani_skill.agents.robots import FloatingPandaGripper, Panda
from mani_skill.utils.structs import ArticulationJoint
from mani_skill.utils.structs.pose import Pose

from . import pose_arrays
from .placement import ArmIKSolver, FloatingRootPlacer, IKSolutions

GRIPPER_OPEN = 0.04


class RobotSetup(ABC):
    """The start configuration of one robot type.

    Attributes:
        rest_qpos: ``[dof]`` float64, the configuration of a start with no solution (fingers open).
    """

    rest_qpos: np.ndarray
    drive_joint_names: list[str]
    """The joints that carry the TCP (arm joints, or the floating root's), compliant in the adaptive evaluation."""

    def drive_joints(self, agent) -> list[ArticulationJoint]:
        return [agent.robot.joints_map[name] for name in self.drive_joint_names]

    def after_reconfigure(self, agent) -> None:
        """Called with each newly built robot."""

    @abstractmethod
    def place(self, targets_world: Pose, max_candidates: int) -> tuple[Pose, list[IKSolutions]]:
        """``(root_poses, candidates)`` for ``[B]`` world TCP targets: the robot's root pose
        (batch 1 or ``B``) and per target its joint-position candidates, solved on demand."""

    @property
    def ik_seconds(self) -> float:
        """Wall time of the start-pose IK solves since construction."""
        return 0.0


class ArmSetup(RobotSetup):
    """A fixed-base arm at its nominal base pose, placed by multi-start IK (``ArmIKSolver``)."""

    def __init__(self, agent: Panda, base_pose: Pose, num_starts: int):
        self.drive_joint_names = list(agent.arm_joint_names)
        robot = agent.robot
        active = robot.get_active_joints()
        rest = agent.keyframes["rest"].qpos.copy()
        rest[[active.index(robot.joints_map[n]) for n in agent.gripper_joint_names]] = GRIPPER_OPEN
        self.rest_qpos = np.asarray(rest, dtype=np.float64)
        self.base_pose = base_pose
        self._base_from_world = pose_arrays.inverse(base_pose.raw_pose.cpu().numpy())
        self.ik_solver = ArmIKSolver(robot, agent.tcp, self.drive_joint_names, self.rest_qpos, num_starts=num_starts)
        """The start-pose solver; it only holds the kinematic chain, so it survives reconfigurations."""

    def place(self, targets_world: Pose, max_candidates: int) -> tuple[Pose, list[IKSolutions]]:
        # Always the nominal base pose: a fixed root read back from PhysX drifts by ~1e-8 per
        # step, and carrying that drift over would make evaluations depend on history.
        targets_in_base = pose_arrays.multiply(self._base_from_world, targets_world.raw_pose.cpu().numpy())
        return self.base_pose, self.ik_solver.candidates(targets_in_base, max_candidates)

    @property
    def ik_seconds(self) -> float:
        return self.ik_solver.solve_seconds


class FloatingGripperSetup(RobotSetup):
    """A floating gripper: root at the pose that puts the TCP on the target, root joints at zero."""

    def __init__(self, agent: FloatingPandaGripper):
        self.drive_joint_names = list(agent.root_joint_names)
        robot = agent.robot
        active = robot.get_active_joints()
        rest = np.zeros(robot.max_dof)
        rest[[active.index(robot.joints_map[n]) for n in agent.gripper_joint_names]] = GRIPPER_OPEN
        self.rest_qpos = rest
        self.root_placer = FloatingRootPlacer(robot, agent.tcp)

    def after_reconfigure(self, agent) -> None:
        agent.robot.set_qpos(np.asarray(self.rest_qpos, dtype=np.float32)[None])

    def place(self, targets_world: Pose, max_candidates: int) -> tuple[Pose, list[IKSolutions]]:
        rest = [np.asarray(self.rest_qpos, dtype=np.float32)]
        return self.root_placer.root_poses(targets_world), [
            IKSolutions.given(rest) for _ in range(targets_world.raw_pose.shape[0])
        ]


def make_robot_setup(agent, base_pose: Pose, ik_starts: int) -> RobotSetup:
    """The setup of ``agent``'s robot type."""
    if isinstance(agent, Panda):
        return ArmSetup(agent, base_pose, ik_starts)
    return FloatingGripperSetup(agent)
