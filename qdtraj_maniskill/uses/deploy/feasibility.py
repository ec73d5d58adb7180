"""Can the arm follow a recorded TCP path from its base? IK along the path, limits, continuity, collisions.

:class:`PathChecker` answers it for one path at a time: it finds start configurations for the
path's first pose (the recording's own first configuration when the arm and base are the
recording's; the same arm at another base: the IK solution nearest it first; then the env's
multi-start IK, :class:`~qdtraj_maniskill.envs.placement.ArmIKSolver`),
then tracks the path pose by pose with damped least-squares IK warm-started at the previous
configuration (SAPIEN's pinocchio model), so the joint path is the continuous one a controller
following the poses would take. A path is feasible from a start when every pose is reached
within the tolerances, every arm joint stays within its limits, no joint moves faster than its
so far between two control steps that the TCP leaves the path in between, and no configuration collides
(:class:`~qdtraj_maniskill.uses.deploy.collision.CollisionWorld`; the arm outside the gripper against
the moving part too, except along the recording's own joint path, whose contacts with the part
are the ones the recording's simulation had). A start configuration that collides is rejected
before the path is tracked, and the next one is tried. The first failure names the cause.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import sapien

from qdtraj_maniskill.envs.articulation_activation import ArticulationActivationEnv
from qdtraj_maniskill.envs.placement import ArmIKSolver, IKSolutions

from .collision import MOVING_PART_COLLISION, CollisionWorld

OUT_OF_REACH = "out_of_reach"
JOINT_LIMITS = "joint_limits"
DISCONTINUITY = "discontinuity"
SMALL_JOINT_STEP = 0.1
"""Radians: joint steps up to this are continuous without further test."""
DEFAULT_MAX_MIDPOINT_DEVIATION = 0.01
"""Metres the TCP may leave the path halfway between two control steps' configurations.
Joint speed itself is not a failure: the recordings exceed the panda's velocity limits where
the object drags the arm, so each selected path reports its peak speed against the URDF limits."""
MAX_START_CANDIDATES = 4
"""Distinct start configurations tried per path (the env tries as many per start pose)."""
_LIMIT_SLACK = 1e-4
LIMIT_MARGIN = 0.3
"""Radians from a joint limit within which the tracker's warm start is nudged away from it."""
LIMIT_NUDGE = 0.05
"""Radians of that nudge at the limit itself (less farther away)."""


@dataclass(frozen=True)
class PathCheck:
    """The verdict on one path.

    Attributes:
        feasible: the arm can follow the whole path.
        cause: ``None`` when feasible, else the failure from the first start configuration
            (the recording's own, or the first IK solution, which the env would also pick):
            ``out_of_reach``, ``joint_limits``, ``discontinuity`` or a collision kind.
        step: the control step (0 = the start pose) of that failure, else ``None``.
        detail: a short explanation (the joint, the colliding pair).
        joint_path: ``[T + 1, dof]`` float64 arm-and-finger joint path when feasible, else ``None``.
    """

    feasible: bool
    cause: str | None
    step: int | None
    detail: str
    joint_path: np.ndarray | None


class PathChecker:
    """Checks TCP paths (in the arm's base frame) against one arm at one base.

    Args:
        env: the unwrapped replay env with the panda at the deployment base.
        collisions: the matching :class:`CollisionWorld`.
        position_tolerance: metres; rotation_tolerance: radians (default: the robot description's,
            which the env's placement uses).
        max_iterations: IK iterations per tracked pose.
    """

    def __init__(
        self,
        env: ArticulationActivationEnv,
        collisions: CollisionWorld,
        *,
        position_tolerance: float | None = None,
        rotation_tolerance: float | None = None,
        max_iterations: int = 100,
        max_midpoint_deviation: float = DEFAULT_MAX_MIDPOINT_DEVIATION,
    ):
        agent = env.agent
        robot = agent.robot
        description = env.robot_description
        self._collisions = collisions
        self._model = robot._objs[0].create_pinocchio_model()
        links = robot._objs[0].get_links()
        self._tcp_index = [link.name for link in links].index(env.tcp_link._objs[0].name)
        names = [joint.name for joint in robot.get_active_joints()]
        self.joint_names = names
        self._arm = np.array([name in description.drive_joints for name in names])
        self._fingers = np.array([names.index(name) for name in description.gripper_joints])
        self._open_fingers = np.asarray(description.gripper_open, dtype=np.float64)
        self._position_first = description.ik.position_first
        self.reach_radius = description.reach.radius if description.reach is not None else None
        """Metres: the farthest horizontal distance of the arm's reach map (an out-of-reach verdict names it)."""
        if position_tolerance is None:
            position_tolerance = description.ik.position_tolerance
        if rotation_tolerance is None:
            rotation_tolerance = description.ik.rotation_tolerance
        limits = np.concatenate([joint.limit for joint in robot._objs[0].get_active_joints()], axis=0)
        self._lower, self._upper = limits[:, 0], limits[:, 1]
        self.velocity_limits = _velocity_limits(str(agent.urdf_path), names)
        """``[dof]`` the URDF's joint velocity limits."""
        self._control_freq = float(env.control_freq)
        self.max_midpoint_deviation = float(max_midpoint_deviation)
        rest = env.robot_setup.rest_qpos.astype(np.float64).copy()
        self._rest = rest
        self._starts = ArmIKSolver(
            robot,
            env.tcp_link,
            list(description.drive_joints),
            rest,
            position_tolerance=position_tolerance,
            rotation_tolerance=rotation_tolerance,
            position_first=description.ik.position_first,
        )
        self._position_tolerance = position_tolerance
        self._rotation_tolerance = rotation_tolerance
        self._max_iterations = max_iterations

    def peak_speed_ratio(self, joint_path: np.ndarray) -> float:
        """The largest arm joint speed along ``joint_path`` (``[T + 1, dof]``, at the control
        rate) over that joint's velocity limit: above 1, a real arm needs the path slowed down."""
        speeds = np.abs(np.diff(joint_path, axis=0))[:, self._arm] * self._control_freq
        return float((speeds / self.velocity_limits[self._arm]).max()) if len(speeds) else 0.0

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def check(
        self,
        tcp_path: np.ndarray,
        *,
        finger_path: np.ndarray | None = None,
        joint_positions: np.ndarray | None = None,
        start_hint: np.ndarray | None = None,
        recorded_joint_path: np.ndarray | None = None,
    ) -> PathCheck:
        """Checks one path.

        Args:
            tcp_path: ``[T + 1, 7]`` TCP poses (x, y, z, qw, qx, qy, qz) in the base frame.
            finger_path: ``[T + 1, 2]`` finger joint positions along the path (default: open).
            joint_positions: ``[T + 1]`` the task joint along the path, which moves the object's
                moving part in the collision checks (default: it stays at ``s_init``).
            start_hint: ``[dof]`` a first configuration to try before the IK starts (the
                recording's own, when it was made by this arm): used as it is when it reaches
                the start pose (this arm at the recording's base), else as the warm start of a
                first IK solve.
            recorded_joint_path: ``[T + 1, dof]`` the recording's own joint path, when it was
                made by this arm at this base: checked as it is (every pose reached, limits,
                continuity, collisions but those of the arm with the moving part) before
                any IK, since it is the path the env replays.
        """
        steps = len(tcp_path)
        targets = [sapien.Pose(p[:3], p[3:]) for p in np.asarray(tcp_path, dtype=np.float64)]
        fingers = (
            np.tile(self._open_fingers, (steps, 1))
            if finger_path is None
            else np.asarray(finger_path, dtype=np.float64)
        )
        if recorded_joint_path is not None:
            verdict = self._follow_recorded(np.asarray(recorded_joint_path, dtype=np.float64), targets, joint_positions)
            if verdict is not None:
                return verdict
        starts = self._start_configurations(targets[0], start_hint)
        if not starts:
            cause, detail = self._why_unreachable(targets[0])
            return PathCheck(False, cause, 0, detail, None)
        first: PathCheck | None = None
        for start in starts:
            verdict = self._follow(start, targets, fingers, joint_positions)
            if verdict.feasible:
                return verdict
            first = first or verdict
        return first

    def _start_configurations(self, target: sapien.Pose, hint: np.ndarray | None) -> list[np.ndarray]:
        starts = []
        if hint is not None:
            hint = np.asarray(hint, dtype=np.float64)
            if self._within_limits(hint) and self._starts.reaches(hint, target):
                starts.append(hint)
            else:
                # The same arm at another base: the solution nearest the recording's own start
                # (the configuration the env chose clear of the object) before the IK starts.
                qpos, _, _ = self._solve(target, hint)
                if self._within_limits(qpos) and self._reaches(qpos, target):
                    starts.append(np.clip(qpos, self._lower, self._upper))
        solutions = IKSolutions(self._starts, target, MAX_START_CANDIDATES)
        for r in range(MAX_START_CANDIDATES):
            solution = solutions[r]
            if solution is None:
                break
            if not any(np.abs(solution - other)[self._arm].max() < 1e-2 for other in starts):
                starts.append(solution)
        return starts[:MAX_START_CANDIDATES]

    def _why_unreachable(self, target: sapien.Pose) -> tuple[str, str]:
        """No start solution: out of reach, or only solutions outside the joint limits (IK
        ignores the limits, so a converged solve outside them tells which)."""
        for index in range(self._starts.num_starts):
            qpos, converged, _ = self._solve(target, self._start_guess(index))
            if converged and self._reaches(qpos, target):
                joint = self._first_outside_limits(qpos)
                return JOINT_LIMITS, f"the start pose is reached only with {joint} outside its limits"
        distance = float(np.linalg.norm(target.p))
        horizontal = float(np.hypot(target.p[0], target.p[1]))
        reach = "" if self.reach_radius is None else f"; the arm reaches {self.reach_radius:.2f} m across the floor"
        return OUT_OF_REACH, (
            f"no IK solution for the start pose ({distance:.3f} m from the base, {horizontal:.3f} m across the "
            f"floor{reach})"
        )

    def _start_guess(self, index: int) -> np.ndarray:
        """The rest configuration, then arm configurations drawn within the limits."""
        rng = np.random.default_rng(index)
        guess = self._rest.copy()
        if index > 0:
            low = np.where(np.isfinite(self._lower), self._lower, -np.pi)[self._arm]  # a continuous joint: one turn
            high = np.where(np.isfinite(self._upper), self._upper, np.pi)[self._arm]
            guess[self._arm] = rng.uniform(low, high)
        return guess

    def _follow_recorded(
        self, path: np.ndarray, targets: list[sapien.Pose], joint_positions: np.ndarray | None
    ) -> PathCheck | None:
        """The verdict on a recorded joint path, or None when it does not put the TCP on the
        poses (then IK decides)."""
        for t in range(len(targets)):
            if not self._reaches(path[t], targets[t]):
                return None
        for t in range(len(targets)):
            joint = self._first_outside_limits(path[t])
            if joint is not None:
                return PathCheck(False, JOINT_LIMITS, t, f"{joint} leaves its limits at control step {t}", None)
            if t > 0:
                broken = self._discontinuity(path[t - 1], path[t], targets[t - 1], targets[t])
                if broken is not None:
                    return PathCheck(False, DISCONTINUITY, t, f"{broken} between control steps {t - 1} and {t}", None)
        # The recording's contacts of the arm with the moving part happened in the simulation
        # that moved the part (and the grasp held): only new configurations are checked for them.
        return self._check_collisions(path, joint_positions, moving_part=False)

    def _follow(
        self, start: np.ndarray, targets: list[sapien.Pose], fingers: np.ndarray, joint_positions: np.ndarray | None
    ) -> PathCheck:
        path = np.empty((len(targets), self.num_joints))
        path[0] = start
        path[0, self._fingers] = fingers[0]
        # A start inside the object (e.g. the elbow through an open door) is rejected before the
        # path is tracked, so the next start is tried: the env's replay would begin with the
        # solver pushing the arm and the part apart.
        collided = self._collision_at(path[0], None if joint_positions is None else float(joint_positions[0]), 0)
        if collided is not None:
            return collided
        for t in range(1, len(targets)):
            previous = path[t - 1]
            if np.array_equal(targets[t].p, targets[t - 1].p) and np.array_equal(targets[t].q, targets[t - 1].q):
                qpos = previous.copy()  # a recording frozen after contact loss: hold still
            else:
                qpos, limited = self._solve_within_limits(targets[t], previous)
                if not self._reaches(qpos, targets[t]):
                    if limited is not None:
                        return PathCheck(
                            False,
                            JOINT_LIMITS,
                            t,
                            f"the pose at control step {t} needs {limited} beyond its limits",
                            None,
                        )
                    return PathCheck(
                        False, OUT_OF_REACH, t, f"IK along the path loses the pose at control step {t}", None
                    )
            qpos[self._fingers] = fingers[t]
            broken = self._discontinuity(previous, qpos, targets[t - 1], targets[t])
            if broken is not None:
                return PathCheck(False, DISCONTINUITY, t, f"{broken} between control steps {t - 1} and {t}", None)
            path[t] = qpos
        return self._check_collisions(path, joint_positions, first=1)  # the start was checked above

    def _check_collisions(
        self, path: np.ndarray, joint_positions: np.ndarray | None, *, moving_part: bool = True, first: int = 0
    ) -> PathCheck:
        for t in range(first, len(path)):
            if (
                t > 0
                and np.array_equal(path[t], path[t - 1])
                and (joint_positions is None or joint_positions[t] == joint_positions[t - 1])
            ):
                continue  # the same configuration as the step before: already checked
            collided = self._collision_at(
                path[t], None if joint_positions is None else float(joint_positions[t]), t, moving_part=moving_part
            )
            if collided is not None:
                return collided
        return PathCheck(True, None, None, "", path)

    def _collision_at(
        self, qpos: np.ndarray, joint_position: float | None, t: int, *, moving_part: bool = True
    ) -> PathCheck | None:
        """The verdict on the deepest collision of configuration ``qpos`` at control step ``t``,
        or None (``moving_part=False``: the arm touching the moving part is not counted)."""
        found = self._collisions.collisions(qpos, joint_position)
        if not moving_part:
            found = [c for c in found if c.cause != MOVING_PART_COLLISION]
        if not found:
            return None
        worst = max(found, key=lambda c: c.depth)
        return PathCheck(
            False,
            worst.cause,
            t,
            f"{worst.first} / {worst.second} interpenetrate by {1000 * worst.depth:.1f} mm at control step {t}",
            None,
        )

    # ------------------------------------------------------------------ kinematics
    def _solve_within_limits(self, target: sapien.Pose, initial: np.ndarray) -> tuple[np.ndarray, str | None]:
        """A solve warm-started at ``initial``; joints it pushes past their limits are clipped
        and locked, and the rest solve again (the arm is redundant: a path recorded along a
        limit usually has a solution on it). Returns the solution, within the limits, and the
        first joint that had to be locked (``None`` if none)."""
        mask = self._arm.copy()
        qpos, _, _ = self._solve(target, self._away_from_limits(initial), mask)
        first_locked = None
        for _ in range(3):
            outside = mask & ((qpos < self._lower - _LIMIT_SLACK) | (qpos > self._upper + _LIMIT_SLACK))
            if not outside.any():
                break
            first_locked = first_locked or self.joint_names[int(np.flatnonzero(outside)[0])]
            mask &= ~outside
            qpos, _, _ = self._solve(target, np.clip(qpos, self._lower, self._upper), mask)
        qpos[self._arm] = np.clip(qpos, self._lower, self._upper)[self._arm]
        return qpos, first_locked

    def _discontinuity(
        self, before: np.ndarray, after: np.ndarray, target_before: sapien.Pose, target_after: sapien.Pose
    ) -> str | None:
        """Why moving the joints linearly from ``before`` to ``after`` leaves the TCP path, or None.

        A joint step is fine when the configuration halfway puts the TCP within
        ``max_midpoint_deviation`` of the midpoint of the two poses: an IK branch switch (the
        elbow or wrist flipping) sweeps the TCP far off the path, while a fast but smooth
        motion (the recordings reach ~8 rad/s where the object drags the arm through a near
        singularity) stays on it.
        """
        jump = np.abs(after - before)[self._arm]
        if jump.max() <= SMALL_JOINT_STEP:
            return None
        self._model.compute_forward_kinematics((before + after) / 2)
        halfway = self._model.get_link_pose(self._tcp_index).p
        deviation = float(np.linalg.norm(halfway - (target_before.p + target_after.p) / 2))
        if deviation <= self.max_midpoint_deviation:
            return None
        name = np.array(self.joint_names)[self._arm][int(jump.argmax())]
        return f"{name} jumps {jump.max():.2f} rad and the TCP halfway leaves the path by {100 * deviation:.1f} cm"

    def _away_from_limits(self, qpos: np.ndarray) -> np.ndarray:
        """``qpos`` with the arm joints near a limit nudged toward the middle of their range.

        Damped least squares converges to the solution nearest its start, so the nudge moves
        the redundant arm along its null space away from the limit before the path drives a
        joint into it (a recording along a limit otherwise stays pinned there and fails later).
        """
        margin = np.minimum(qpos - self._lower, self._upper - qpos)
        near = self._arm & (margin < LIMIT_MARGIN)
        if not near.any():
            return qpos
        nudged = qpos.copy()
        centre = (self._lower + self._upper) / 2
        nudged[near] += np.sign(centre[near] - qpos[near]) * LIMIT_NUDGE * (1 - margin[near] / LIMIT_MARGIN)
        return nudged

    def _solve(
        self, target: sapien.Pose, initial: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, bool, np.ndarray]:
        mask = self._arm if mask is None else mask
        qpos, converged, error = self._model.compute_inverse_kinematics(
            self._tcp_index,
            target,
            initial_qpos=initial,
            active_qmask=mask.astype(np.int32),
            max_iterations=self._max_iterations,
        )
        qpos = np.asarray(qpos, dtype=np.float64)
        if not converged and self._position_first and mask is self._arm:
            # A 5-DOF arm: the position exactly, the orientation as close as it allows (IKSettings).
            qpos, converged = self._starts.refine_position_first(qpos, target)
            converged = converged and self._reaches(qpos, target)
        return qpos, bool(converged), error

    def _reaches(self, qpos: np.ndarray, target: sapien.Pose) -> bool:
        self._model.compute_forward_kinematics(qpos)
        reached = self._model.get_link_pose(self._tcp_index)
        position_error = np.linalg.norm(reached.p - target.p)
        rotation_error = 2 * np.arccos(min(1.0, abs(float(np.dot(reached.q, target.q)))))
        return position_error <= self._position_tolerance and rotation_error <= self._rotation_tolerance

    def _within_limits(self, qpos: np.ndarray) -> bool:
        return self._first_outside_limits(qpos) is None

    def _first_outside_limits(self, qpos: np.ndarray) -> str | None:
        outside = self._arm & ((qpos < self._lower - _LIMIT_SLACK) | (qpos > self._upper + _LIMIT_SLACK))
        return self.joint_names[int(np.flatnonzero(outside)[0])] if outside.any() else None


def _velocity_limits(urdf_path: str, names: list[str]) -> np.ndarray:
    """``[dof]`` joint velocity limits (rad/s or m/s) from the URDF's ``<limit velocity>``; inf where absent."""
    limits = {}
    for joint in ET.parse(urdf_path).getroot().iter("joint"):
        limit = joint.find("limit")
        if limit is not None and "velocity" in limit.attrib:
            limits[joint.attrib["name"]] = float(limit.attrib["velocity"])
    return np.array([limits.get(name, np.inf) for name in names])
