"""Putting the robot's TCP at a genotype pose: multi-start IK for the arm, root placement for the floating gripper."""

from __future__ import annotations

import time

import numpy as np
import sapien
import torch
from mani_skill.utils.structs import Articulation, Link
from mani_skill.utils.structs.pose import Pose

from qdtraj_maniskill.core.rotations import quaternion_matrix

from . import pose_arrays

MAX_REFINE_STEP = 0.2
"""Radians: the largest joint step of one position-first refinement iteration."""
POSITION_ITERATIONS = 20
"""Iterations the position-first refinement gives the position alone before it gives a start up."""
MIN_REFINE_STEP = 2e-3
"""Radians: the position-first refinement stops once the position is reached and no joint moves more."""
ROTATION_PROGRESS = 1e-4
"""Radians: the position-first refinement stops once a rotation step lowers the rotation error by less."""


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
        position_first: an arm with fewer joints than the pose has dimensions (a 5-DOF arm): a
            6-D solve that does not converge is refined by :meth:`refine_position_first` (the
            TCP exactly at the target's position, the orientation as close as the arm allows),
            and the result is kept when it is within the tolerances.

    Random starts of a joint without limits (a continuous roll joint) are drawn within one turn.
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
        position_first: bool = False,
    ):
        # ManiSkill refuses create_pinocchio_model() under GPU simulation, but the model only needs
        # the kinematic chain, which SAPIEN builds from the articulation's structure.
        self._model = robot._objs[0].create_pinocchio_model()
        links = robot._objs[0].get_links()
        self._tcp_index = [link.name for link in links].index(tcp_link._objs[0].name)  # both PhysX names
        joints = robot._objs[0].get_active_joints()
        # ManiSkill's joint names (PhysX names carry a per-scene prefix), in the same order.
        names = [j.name for j in robot.get_active_joints()]
        self._arm_mask = np.array([1 if n in arm_joint_names else 0 for n in names], dtype=np.int32)
        limits = np.concatenate([j.limit for j in joints], axis=0)  # [dof, 2]
        self._lower = limits[:, 0]
        self._upper = limits[:, 1]
        rng = np.random.default_rng(seed)
        # A path tracker (num_starts=1) may have unbounded joints, e.g. a floating root's slides.
        draw_low = np.where(np.isfinite(self._lower), self._lower, -np.pi)
        draw_high = np.where(np.isfinite(self._upper), self._upper, np.pi)
        random_starts = (
            rng.uniform(draw_low, draw_high, size=(num_starts - 1, len(names)))
            if num_starts > 1
            else np.empty((0, len(names)))
        )
        rest = np.asarray(rest_qpos, dtype=np.float64)
        random_starts[:, self._arm_mask == 0] = rest[self._arm_mask == 0]
        self._starts = np.concatenate([rest[None], random_starts], axis=0)
        self._max_iterations = max_iterations
        self.solve_seconds = 0.0
        """Wall time spent in IK solves (start poses and path tracking) since construction."""
        self._position_tolerance = position_tolerance
        self._rotation_tolerance = rotation_tolerance
        self._position_first = position_first

    def candidates(self, targets_in_base: np.ndarray, max_candidates: int) -> list[IKSolutions]:
        """Distinct IK solutions for a batch of TCP poses expressed in the robot base frame.

        Args:
            targets_in_base: ``[B, 7]`` raw poses (x, y, z, qw, qx, qy, qz).
            max_candidates: at most this many solutions per target.

        Returns:
            For each target, its :class:`IKSolutions`: up to ``max_candidates`` ``[dof]``
            float64 solutions inside the joint limits, in the order of the starts that produced
            them, solved only as far as they are asked for.
        """
        targets = np.asarray(targets_in_base, dtype=np.float64)
        return [IKSolutions(self, sapien.Pose(target[:3], target[3:]), max_candidates) for target in targets]

    @property
    def num_starts(self) -> int:
        """Starts tried per target, the rest configuration first."""
        return len(self._starts)

    def solve_start(self, index: int, target: sapien.Pose) -> np.ndarray | None:
        """The solution from start ``index`` (``[dof]`` float64, not yet clipped), or None: no
        convergence, more than 1e-4 outside the limits, or missing the target by more than the
        tolerances."""
        started = time.perf_counter()
        qpos, converged, _ = self._model.compute_inverse_kinematics(
            self._tcp_index,
            target,
            initial_qpos=self._starts[index],
            active_qmask=self._arm_mask,
            max_iterations=self._max_iterations,
        )
        if not converged and self._position_first:
            qpos, converged = self.refine_position_first(np.asarray(qpos, dtype=np.float64), target)
        self.solve_seconds += time.perf_counter() - started
        if not converged:
            return None
        if np.any(qpos < self._lower - 1e-4) or np.any(qpos > self._upper + 1e-4):
            return None
        if not self.reaches(qpos, target):
            return None
        return qpos

    def refine_position_first(
        self, qpos: np.ndarray, target: sapien.Pose, iterations: int = 60
    ) -> tuple[np.ndarray, bool]:
        """Damped least squares on the position alone until it is reached, then steps that reduce
        the rotation error in the null space of the position task (a prioritised IK), each followed
        by position steps back onto the target until it is reached again. Returns ``(qpos,
        converged)``: of the configurations that reached the position (under a tenth of the
        tolerance), the one with the smallest rotation error, converged; it stops once a rotation
        step no longer lowers that error or becomes small.

        Rotating and restoring the position in turn keeps every kept configuration on the
        target's position: a rotation step taken while the position is still off (the null space
        of a 5-DOF arm's position task holds two joint directions, which the step's length
        leaves) drifts the TCP away, and the next rotation step would start from there."""
        arm = self._arm_mask.astype(bool)
        lower, upper = self._lower[arm], self._upper[arm]
        qpos = qpos.copy()
        goal = np.asarray(target.p, dtype=np.float64)
        target_rotation = quaternion_matrix(target.q)
        damping = 1e-4 * np.eye(3)
        reached_squared = (self._position_tolerance / 10) ** 2
        best, best_error = None, np.inf
        position_steps = 0
        for _ in range(iterations):
            self._model.compute_forward_kinematics(qpos)
            reached = self._model.get_link_pose(self._tcp_index)
            position_error = goal - reached.p
            rotation = quaternion_matrix(reached.q)
            local = np.asarray(self._model.compute_single_link_local_jacobian(qpos, self._tcp_index))[:, arm]
            linear = rotation @ local[:3]
            linear_inverse = linear.T @ np.linalg.solve(linear @ linear.T + damping, np.eye(3))
            if float(position_error @ position_error) < reached_squared:
                rotation_error = _rotation_vector(target_rotation @ rotation.T)
                error = float(np.linalg.norm(rotation_error))
                if error >= best_error - ROTATION_PROGRESS:
                    return best, True
                best, best_error = qpos.copy(), error
                angular = rotation @ local[3:]
                null_space = np.eye(arm.sum()) - linear_inverse @ linear
                step = 0.5 * null_space @ np.linalg.lstsq(angular @ null_space, rotation_error, rcond=1e-2)[0]
                if np.abs(step).max() < MIN_REFINE_STEP:
                    return best, True
            else:
                position_steps += 1
                if best is None and position_steps > POSITION_ITERATIONS:
                    return qpos, False  # the position alone does not converge from this start
                step = linear_inverse @ position_error
            largest = np.abs(step).max()
            if largest > MAX_REFINE_STEP:  # a long step leaves the region where the Jacobian holds
                step = step * (MAX_REFINE_STEP / largest)
            qpos[arm] = np.clip(qpos[arm] + step, lower, upper)
        if best is not None:
            return best, True
        self._model.compute_forward_kinematics(qpos)
        reached = self._model.get_link_pose(self._tcp_index)
        return qpos, bool(np.linalg.norm(goal - reached.p) < self._position_tolerance)

    def clip(self, qpos: np.ndarray) -> np.ndarray:
        """``qpos`` clipped to the joint limits."""
        return np.clip(qpos, self._lower, self._upper)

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
        started = time.perf_counter()
        for i in range(len(p)):
            qpos, _, _ = self._model.compute_inverse_kinematics(
                self._tcp_index,
                sapien.Pose(p[i], q[i]),
                initial_qpos=start[i],
                active_qmask=self._arm_mask,
                max_iterations=self._max_iterations,
            )
            out[i] = np.clip(qpos, self._lower, self._upper)
        self.solve_seconds += time.perf_counter() - started
        return torch.from_numpy(out).float().to(current_qpos.device)

    def reaches(self, qpos: np.ndarray, target: sapien.Pose) -> bool:
        """True when the TCP at ``qpos`` is within the position and rotation tolerances of ``target``."""
        self._model.compute_forward_kinematics(qpos)
        reached = self._model.get_link_pose(self._tcp_index)
        position_error = np.linalg.norm(reached.p - target.p)
        rotation_error = 2 * np.arccos(min(1.0, abs(float(np.dot(reached.q, target.q)))))
        return position_error <= self._position_tolerance and rotation_error <= self._rotation_tolerance


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """The axis times the angle of ``rotation`` (a small-angle-safe log map)."""
    cosine = np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cosine)
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    if angle < 1e-6:
        return axis / 2
    return axis * angle / (2 * np.sin(angle)) if np.sin(angle) > 1e-6 else axis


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
        tcp_in_root = model.get_link_pose([link.name for link in links].index(tcp_link._objs[0].name))
        self._root_from_tcp = tcp_in_root.inv()  # tcp -> root transform

    def root_poses(self, tcp_targets_world: Pose) -> Pose:
        """Root poses (world) that put the TCP at ``tcp_targets_world`` with zero root joints."""
        offset = np.concatenate([self._root_from_tcp.p, self._root_from_tcp.q]).astype(np.float32)[None]
        roots = pose_arrays.multiply(tcp_targets_world.raw_pose.cpu().numpy(), offset)
        return Pose.create(torch.from_numpy(roots).to(tcp_targets_world.device))


class IKSolutions:
    """The distinct IK solutions of one target, in start order, solved on demand.

    ``solutions[r]`` is the ``r``-th distinct solution (``[dof]`` float64, clipped to the joint
    limits) or ``None`` when the target has fewer. Starts are solved only until the asked-for
    solution is found: a reset usually keeps the first solution, and solving every start up
    front spent most of the IK time on candidates nobody looked at. The sequence is the one
    solving all starts at once gives (a solution within 1e-2 rad of an earlier one is skipped),
    so the chosen start pose is unchanged.
    """

    def __init__(self, solver: ArmIKSolver | None, target: sapien.Pose | None, max_candidates: int):
        self._solver = solver
        self._target = target
        self._max = max_candidates
        self._raw: list[np.ndarray] = []  # unclipped, for the distinctness test
        self._found: list[np.ndarray] = []
        self._next_start = 0

    @classmethod
    def given(cls, solutions: list[np.ndarray]) -> IKSolutions:
        """A fixed list of candidates (the floating gripper's single configuration)."""
        out = cls(None, None, len(solutions))
        out._raw = out._found = [np.asarray(x, dtype=np.float64) for x in solutions]
        return out

    def __getitem__(self, r: int) -> np.ndarray | None:
        solver = self._solver
        if solver is not None:
            while len(self._found) <= r < self._max and self._next_start < solver.num_starts:
                qpos = solver.solve_start(self._next_start, self._target)
                self._next_start += 1
                if qpos is not None and not any(np.abs(qpos - other).max() < 1e-2 for other in self._raw):
                    self._raw.append(qpos)
                    self._found.append(solver.clip(qpos))
        return self._found[r] if 0 <= r < len(self._found) else None

    def __bool__(self) -> bool:
        """True when the target has at least one solution."""
        return self[0] is not None
