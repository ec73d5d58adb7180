"""How each kind of robot starts an episode: an arm by IK from its base, a floating gripper by
putting its root at the start pose. The env asks only this interface; what differs between
robots of a kind is their description (``qdtraj_maniskill.robots``)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from mani_skill.utils.structs import ArticulationJoint, Link
from mani_skill.utils.structs.pose import Pose

from qdtraj_maniskill.robots import RobotDescription

from . import pose_arrays
from .placement import ArmIKSolver, FloatingRootPlacer, IKSolutions


def rest_configuration(agent, robot: RobotDescription, lift: float = 0.0) -> np.ndarray:
    """``[dof]`` float64: the robot's rest (``robot.rest_qpos``, else ManiSkill's ``rest``
    keyframe, else zeros) with the gripper joints open and the lift joint ``lift`` metres from
    its rest position (``RobotDescription.root_and_lift``)."""
    articulation = agent.robot
    active = articulation.get_active_joints()
    if robot.rest_qpos is not None:
        rest = np.asarray(robot.rest_qpos, dtype=np.float64)
    elif robot.is_arm:
        rest = agent.keyframes["rest"].qpos.copy()
    else:
        rest = np.zeros(articulation.max_dof)
    rest = np.asarray(rest, dtype=np.float64)
    for name, value in zip(robot.gripper_joints, robot.gripper_open):
        rest[active.index(articulation.joints_map[name])] = value
    if lift:
        rest[active.index(articulation.joints_map[robot.lift_joint])] += lift
    return rest


def _chain_to_root(link: Link) -> list[str]:
    """The names of ``link`` and its ancestors, from ``link`` up to the articulation's root."""
    names = [link.name]
    while link.joint is not None and link.joint.parent_link is not None:
        link = link.joint.parent_link
        names.append(link.name)
    return names


def arm_links(links: list[Link], fingers: list[Link]) -> list[Link]:
    """The links of ``links`` outside the gripper: the gripper is the hand that carries the
    ``fingers`` (their nearest common ancestor, which may be a finger itself, as the Koch's fixed
    jaw) and every link below it. For an arm the rest is its links, body and base; a floating
    gripper's only links outside its hand are its root's, which have no collision shapes.

    The evaluation counts a control step as held only while no such link pushes on the part
    (``evaluation_state.apply_rules``): a part that pushes the robot's arm along is not carried
    by its grasp, and a stiff robot replaying the path would block it there."""
    first, second = (_chain_to_root(finger) for finger in fingers)
    hand = next(name for name in first if name in second)
    return [link for link in links if hand not in _chain_to_root(link)]


class RobotSetup(ABC):
    """The start configuration of one robot.

    Attributes:
        rest_qpos: ``[dof]`` float64, the configuration of a start with no solution (gripper open).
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
    """An arm at its nominal base pose, placed by multi-start IK (``ArmIKSolver``)."""

    def __init__(self, agent, robot: RobotDescription, tcp: Link, base_pose: Pose, num_starts: int, lift: float = 0.0):
        self.drive_joint_names = list(robot.drive_joints)
        self.rest_qpos = rest_configuration(agent, robot, lift)
        self.base_pose = base_pose
        self._base_from_world = pose_arrays.inverse(base_pose.raw_pose.cpu().numpy())
        ik = robot.ik
        self.ik_solver = ArmIKSolver(
            agent.robot,
            tcp,
            self.drive_joint_names,
            self.rest_qpos,
            num_starts=num_starts,
            position_tolerance=ik.position_tolerance,
            rotation_tolerance=ik.rotation_tolerance,
            position_first=ik.position_first,
        )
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

    def __init__(self, agent, robot: RobotDescription, tcp: Link):
        self.drive_joint_names = list(robot.drive_joints)
        self.rest_qpos = rest_configuration(agent, robot)
        self.root_placer = FloatingRootPlacer(agent.robot, tcp)

    def after_reconfigure(self, agent) -> None:
        agent.robot.set_qpos(np.asarray(self.rest_qpos, dtype=np.float32)[None])

    def place(self, targets_world: Pose, max_candidates: int) -> tuple[Pose, list[IKSolutions]]:
        rest = [np.asarray(self.rest_qpos, dtype=np.float32)]
        return self.root_placer.root_poses(targets_world), [
            IKSolutions.given(rest) for _ in range(targets_world.raw_pose.shape[0])
        ]


def make_robot_setup(
    agent, robot: RobotDescription, tcp: Link, base_pose: Pose, ik_starts: int, lift: float = 0.0
) -> RobotSetup:
    """The setup of ``robot`` (its description's ``kind``); ``lift``: the arm's lift offset (an arm's)."""
    if robot.is_arm:
        return ArmSetup(agent, robot, tcp, base_pose, ik_starts, lift)
    return FloatingGripperSetup(agent, robot, tcp)
