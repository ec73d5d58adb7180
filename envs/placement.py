"""Putting the robot's TCP at a genotype pose: multi-start IK for the arm, root placement for the floating gripper."""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.structs import Articulation, Link
from mani_skill.utils.structs.pose import Pose


class ArmIKSolver:
    """Multi-start damped least-squares IK (SAPIEN's pinocchio model) with joint-limit checks.

    Starts are tried in a fixed order: the robot's rest configuration first, then
    ``num_starts - 1`` configurations drawn once, uniformly within the joint limits, from a
    generator seeded with ``seed``. Solutions that converge inside the joint limits are
    returned in start order, so they depend only on the target pose, never on what was solved
    before; the environment keeps the first one that does not touch the object.

    Args:
        robot: the arm articulation (its first sub-scene's kinematic chain is used).
        tcp_link: the link to place.
        arm_joint_names: the joints IK may move (the fingers stay where they are).
        rest_qpos: ``[dof]`` first start.
        num_starts: starts tried per target (the prototype: 54 % success with 1, 94 % with 20).
        seed: seed of the random starts.
        position_tolerance: metres; rotation_tolerance: radians. A converged solution whose
            forward kinematics misses the target by more is rejected.
    """

    def __init__(
        self,
        robot: Articulation,
        tcp_link: Link,
        arm_joint_names: list[str],
        rest_qpos: np.ndarray,
        *,
        num_starts: int = 20,
        seed: int = 0,
        max_iterations: int = 200,
        position_tolerance: float = 2e-3,
        rotation_tolerance: float = 2e-2,
    ):
        # ManiSkill refuses create_pinocchio_model() under GPU simulation, but the model only needs
        # the kinematic chain, which SAPIEN builds from the articulation's structure.
        self._model = robot._objs[0].create_pinocchio_model()
        links = robot._objs[0].get_links()
        self._tcp_index = [l.name for l in links].index(tcp_link._objs[0].name)  # both PhysX names
        joints = robot._objs[0].get_active_joints()
        # ManiSkill's joint names (PhysX names carry a per-scene prefix), in the same order.
        names = [j.name for j in robot.get_active_joints()]
        self._arm_mask = np.array([1 if n in arm_joint_names else 0 for n in names], dtype=np.int32)
        limits = np.concatenate([j.limit for j in joints], axis=0)  # [dof, 2]
        self._lower = limits[:, 0]
        self._upper = limits[:, 1]
        rng = np.random.default_rng(seed)
        # A path tracker (num_starts=1) may have unbounded joints, e.g. a floating root's slides.
        random_starts = rng.uniform(self._lower, self._upper, size=(num_starts - 1, len(names))) if num_starts > 1 else np.empty((0, len(names)))
        rest = np.asarray(rest_qpos, dtype=np.float64)
        random_starts[:, self._arm_mask == 0] = rest[self._arm_mask == 0]
        self._starts = np.concatenate([rest[None], random_starts], axis=0)
        self._max_iterations = max_iterations
        self._position_tolerance = position_tolerance
        self._rotation_tolerance = rotation_tolerance

    def candidates(self, targets_in_base: Pose, max_candidates: int) -> list[list[np.ndarray]]:
        """Distinct IK solutions for a batch of TCP poses expressed in the robot base frame.

        Args:
            targets_in_base: batched ManiSkill Pose, ``[B]``.
            max_candidates: stop after this many solutions per target.

        Returns:
            For each target, up to ``max_candidates`` ``[dof]`` float64 solutions inside the
            joint limits, in the order of the starts that produced them; empty when unreachable.
        """
        p = targets_in_base.p.detach().cpu().numpy().astype(np.float64)
        q = targets_in_base.q.detach().cpu().numpy().astype(np.float64)
        out: list[list[np.ndarray]] = []
        for i in range(len(p)):
            target = sapien.Pose(p[i], q[i])
            found: list[np.ndarray] = []
            for start in self._starts:
                qpos, converged, _ = self._model.compute_inverse_kinematics(
                    self._tcp_index, target, initial_qpos=start, active_qmask=self._arm_mask,
                    max_iterations=self._max_iterations,
                )
                if not converged:
                    continue
                if np.any(qpos < self._lower - 1e-4) or np.any(qpos > self._upper + 1e-4):
                    continue
                if not self._reaches(qpos, target):
                    continue
                if any(np.abs(qpos - other).max() < 1e-2 for other in found):
                    continue
                found.append(np.clip(qpos, self._lower, self._upper))
                if len(found) >= max_candidates:
                    break
            out.append(found)
        return out

    def track(self, targets_in_base: Pose, current_qpos: torch.Tensor) -> torch.Tensor:
        """One IK solve per row, warm-started at the current joints, for following a path.

        Returns:
            ``[B, dof]`` float32 joint targets within the limits; a row whose solve does not
            converge keeps the best iterate, so the robot lags rather than jumps.
        """
        p = targets_in_base.p.detach().cpu().numpy().astype(np.float64)
        q = targets_in_base.q.detach().cpu().numpy().astype(np.float64)
        start = current_qpos.detach().cpu().numpy().astype(np.float64)
        out = np.empty_like(start)
        for i in range(len(p)):
            qpos, _, _ = self._model.compute_inverse_kinematics(
                self._tcp_index, sapien.Pose(p[i], q[i]), initial_qpos=start[i], active_qmask=self._arm_mask,
                max_iterations=self._max_iterations,
            )
            out[i] = np.clip(qpos, self._lower, self._upper)
        return torch.from_numpy(out).float().to(current_qpos.device)

    def _reaches(self, qpos: np.ndarray, target: sapien.Pose) -> bool:
        self._model.compute_forward_kinematics(qpos)
        reached = self._model.get_link_pose(self._tcp_index)
        position_error = np.linalg.norm(reached.p - target.p)
        rotation_error = 2 * np.arccos(min(1.0, abs(float(np.dot(reached.q, target.q)))))
        return position_error <= self._position_tolerance and rotation_error <= self._rotation_tolerance


class FloatingRootPlacer:
    """Places a floating gripper so that its TCP is at the target with its root joints at zero.

    The floating gripper's root is x/y/z slides then XYZ Euler hinges; putting the root frame
    itself at the start pose keeps those hinges near zero, away from the gimbal lock a front
    approach hits with the root at the world origin (``FEASIBILITY.md``).
    """

    def __init__(self, robot: Articulation, tcp_link: Link):
        # The TCP pose in the root frame with every joint at zero, from the kinematic chain alone
        # (PhysX link poses are not readable on the GPU backend before a fetch).
        model = robot._objs[0].create_pinocchio_model()
        links = robot._objs[0].get_links()
        model.compute_forward_kinematics(np.zeros(robot._objs[0].dof))
        tcp_in_root = model.get_link_pose([l.name for l in links].index(tcp_link._objs[0].name))
        self._root_from_tcp = tcp_in_root.inv()  # tcp -> root transform

    def root_poses(self, tcp_targets_world: Pose) -> Pose:
        """Root poses (world) that put the TCP at ``tcp_targets_world`` with zero root joints."""
        offset = Pose.create_from_pq(
            p=torch.tensor(self._root_from_tcp.p, dtype=torch.float32, device=tcp_targets_world.device),
            q=torch.tensor(self._root_from_tcp.q, dtype=torch.float32, device=tcp_targets_world.device),
        )
        return tcp_targets_world * offset
