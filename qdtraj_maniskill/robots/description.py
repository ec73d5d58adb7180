"""What the env, the placement, the export and the deploy need to know about one robot.

A :class:`RobotDescription` is plain data: ManiSkill's agent class builds the robot, the
description says which of its joints carry the TCP, which close the gripper and how far, which
two links are the grasp's contact surfaces, where the TCP is, how IK places it, where the base
stands and how far the arm reaches. One module per robot holds its description
(``qdtraj_maniskill/robots/<name>.py``) and the registry (``robots/__init__.py``) lists them.

The TCP follows the genotype's convention (``core/genotypes.py``): its z axis is the approach
direction, the fingers or jaws close along its y axis, and it lies between the open contact
surfaces. A robot whose own links have no such frame gets one: :class:`TCPFrame` names the link
that carries it and its pose there, and the env adds it to the robot as a fixed link
(:data:`ADDED_TCP_LINK`) when it loads the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

ADDED_TCP_LINK = "qdtraj_tcp"
"""The name of the fixed link the env adds where a description gives a :class:`TCPFrame`."""
IDENTITY_POSE = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def frame_quaternion(approach: tuple[float, float, float], closing: tuple[float, float, float]) -> tuple[float, ...]:
    """The unit quaternion (w, x, y, z) of the frame whose z axis is ``approach`` and y axis is
    ``closing`` (both in the carrying link's frame, orthogonal), x = y cross z."""
    z = np.asarray(approach, dtype=np.float64)
    y = np.asarray(closing, dtype=np.float64)
    z, y = z / np.linalg.norm(z), y / np.linalg.norm(y)
    if abs(float(z @ y)) > 1e-9:
        raise ValueError(f"approach {approach} and closing {closing} must be orthogonal")
    rotation = np.stack([np.cross(y, z), y, z], axis=1)
    w = math.sqrt(max(0.0, 1.0 + np.trace(rotation))) / 2
    if w > 1e-6:
        q = (
            w,
            (rotation[2, 1] - rotation[1, 2]) / (4 * w),
            (rotation[0, 2] - rotation[2, 0]) / (4 * w),
            (rotation[1, 0] - rotation[0, 1]) / (4 * w),
        )
    else:  # a half turn: the axis from the largest diagonal entry
        i = int(np.argmax(np.diag(rotation)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(0.0, 1.0 + rotation[i, i] - rotation[j, j] - rotation[k, k])) * 2
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (rotation[j, i] + rotation[i, j]) / s
        v[k] = (rotation[k, i] + rotation[i, k]) / s
        q = ((rotation[k, j] - rotation[j, k]) / s, *v)
    return tuple(round(float(c), 7) for c in q)


def yaw_pose(degrees: float) -> tuple[float, ...]:
    """A pose at the origin turned by ``degrees`` about the vertical axis."""
    half = math.radians(degrees) / 2
    return (0.0, 0.0, 0.0, round(math.cos(half), 7), 0.0, 0.0, round(math.sin(half), 7))


@dataclass(frozen=True)
class TCPFrame:
    """A TCP the robot's URDF lacks: ``link`` carries it at ``position`` / ``quaternion``
    (w, x, y, z) in that link's frame."""

    link: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]


@dataclass(frozen=True)
class IKSettings:
    """How start poses are solved (``envs/placement.py``, ``ArmIKSolver``).

    Attributes:
        position_tolerance: metres; rotation_tolerance: radians. A solution whose TCP misses the
            genotype's pose by more is not a solution.
        position_first: for an arm with fewer than six joints, which reaches a 6-D pose only on
            a 5-D subset: after the 6-D solve, a refinement puts the TCP exactly at the
            position while the orientation comes as close as the arm allows (the rotation error
            minimised in the null space of the position task); ``rotation_tolerance`` then says
            how far the orientation may be off. The evaluation starts from the pose IK really
            reached: the recorded trajectory's first pose is the TCP's, not the genotype's.
    """

    position_tolerance: float = 2e-3
    rotation_tolerance: float = 2e-2
    position_first: bool = False


@dataclass(frozen=True)
class ReachMap:
    """The share of grasp orientations an arm's IK reaches around its base, for ``robot_pose: auto``.

    ``table[azimuth][height][distance]`` on the axes ``azimuths`` (degrees from the base's
    heading; beyond the first and last the share is 0), ``distances`` and ``heights`` (metres:
    ``(first, last, count)`` of the horizontal distance from the base's vertical axis and of
    the height above the base). ``benchmarks/reach_map.py --robot NAME`` measures it.
    """

    azimuths: tuple[float, ...]
    distances: tuple[float, float, int]
    heights: tuple[float, float, int]
    table: tuple[tuple[tuple[float, ...], ...], ...]
    shoulder_height: float
    """Metres: the shoulder (the joint that first lifts the arm) above the base."""
    shoulder_reach: float | None = None
    """Metres: how far the TCP gets from the shoulder (the diagnosis picture's circle); None: :attr:`radius`."""

    def __post_init__(self):
        shape = np.asarray(self.table).shape
        expected = (len(self.azimuths), self.heights[2], self.distances[2])
        if shape != expected:
            raise ValueError(f"reach map table has shape {shape}, its axes say {expected}")

    @property
    def radius(self) -> float:
        """Metres: the farthest horizontal distance with any reach."""
        table = np.asarray(self.table)
        distances = np.linspace(*self.distances)
        reached = np.flatnonzero(table.max(axis=(0, 1)) > 0)
        return float(distances[reached[-1]]) if len(reached) else 0.0


@dataclass(frozen=True)
class RobotDescription:
    """One robot, as the env and the tools use it (module docstring).

    Attributes:
        name: the ManiSkill agent uid (``robot_uids``, ``--robot``, a task's ``robot:``).
        kind: ``"arm"`` (a fixed or held base, placed by IK) or ``"floating"`` (a gripper whose
            root is put at the start pose).
        drive_joints: the joints that carry the TCP, compliant in the adaptive evaluation (an
            arm's joints, a floating gripper's root joints).
        gripper_joints: the joints that open and close the gripper.
        gripper_open: per gripper joint, its open position.
        gripper_closed: the closing target written to every gripper joint (beyond the closed
            limit, so a thin part is still squeezed).
        gripper_drive: (stiffness, damping, force limit) of the gripper joints; ``None``: the
            agent's own ``gripper_stiffness`` / ``gripper_damping`` / ``gripper_force_limit``.
        contact_links: the two links whose contacts with the moving part make a grasp (both
            touching after the close phase) and hold it (either touching).
        tcp_link: the link placed at the genotype pose.
        tcp_frame: the TCP to add (:data:`ADDED_TCP_LINK`), or ``None`` when ``tcp_link`` is the robot's own.
        opening: metres between the open contact surfaces.
        finger_depth: metres from the TCP back along the open fingers or jaws to where the hand
            (a palm, a jaw's pivot) would touch a part between them: the grasp candidates keep
            the part's edge within it (``envs/link_surface.py``, ``gripper_probes``).
        rest_qpos: the configuration of every active joint at rest (gripper open), in ManiSkill's
            active-joint order; ``None``: ManiSkill's ``rest`` keyframe with the gripper open
            (the floating gripper: zeros, gripper open).
        held_joints: joints neither IK nor the evaluation moves (a mobile base's, a torso's, a
            head's), held stiffly at their rest positions.
        lift_joint: a held vertical prismatic joint that carries the whole arm (a torso lift),
            raised at rest; ``None``: none. A base height below the ground (a task's
            ``robot_pose`` z, down to ``-lift_travel``) lowers the arm on it by that much and
            leaves the base on the ground (:meth:`root_and_lift`): ``robot_pose: auto`` chooses
            it as it chooses a pedestal.
        lift_travel: metres the lift lowers the arm from its rest position at most.
        base_mount: the robot root's pose in the frame of the task's ``robot_pose`` (whose x axis
            faces the object): a robot whose arm points along its base's y axis is turned.
        ik: :class:`IKSettings`.
        reach: the arm's :class:`ReachMap`; ``None``: a floating gripper (no reach to keep).
        summary: one line for docs and ``--help``.
        urdf: the agent's URDF under ManiSkill's asset folder (the viewer reads it without
            importing ManiSkill); ``None``: the viewer draws the TCP alone.
    """

    name: str
    kind: str
    drive_joints: tuple[str, ...]
    gripper_joints: tuple[str, ...]
    gripper_open: tuple[float, ...]
    gripper_closed: float
    contact_links: tuple[str, str]
    tcp_link: str
    opening: float
    summary: str
    gripper_drive: tuple[float, float, float] | None = None
    finger_depth: float = 0.04
    tcp_frame: TCPFrame | None = None
    rest_qpos: tuple[float, ...] | None = None
    held_joints: tuple[str, ...] = ()
    lift_joint: str | None = None
    lift_travel: float = 0.0
    base_mount: tuple[float, ...] = IDENTITY_POSE
    ik: IKSettings = field(default_factory=IKSettings)
    reach: ReachMap | None = None
    urdf: str | None = None

    def __post_init__(self):
        if self.kind not in ("arm", "floating"):
            raise ValueError(f"robot {self.name}: kind must be 'arm' or 'floating', got {self.kind!r}")
        if len(self.gripper_open) != len(self.gripper_joints):
            raise ValueError(f"robot {self.name}: one open value per gripper joint")
        if len(self.contact_links) != 2:
            raise ValueError(f"robot {self.name}: the grasp rule needs exactly two contact links")
        if self.tcp_frame is not None and self.tcp_link != ADDED_TCP_LINK:
            raise ValueError(f"robot {self.name}: a TCP frame is added as the link {ADDED_TCP_LINK}")
        if self.kind == "arm" and self.reach is None:
            raise ValueError(f"robot {self.name}: an arm needs its reach map")
        if (self.lift_joint is None) != (self.lift_travel == 0.0) or self.lift_travel < 0:
            raise ValueError(f"robot {self.name}: a lift joint needs its travel (> 0 m), and only it")
        if self.lift_joint is not None and self.lift_joint not in self.held_joints:
            raise ValueError(f"robot {self.name}: the lift joint {self.lift_joint} must be a held joint")

    @property
    def lowest_base_height(self) -> float:
        """Metres: the lowest base height a task may give (``-lift_travel``; 0 without a lift)."""
        return -self.lift_travel

    def root_and_lift(self, height: float) -> tuple[float, float]:
        """``(root height, lift offset)`` of a base at ``height``: below the ground the lift lowers
        the arm by ``-height`` from its rest position (offset ``height``) and the root stays on
        the ground; otherwise the root stands at ``height`` (on a pedestal) and the lift at rest."""
        if self.lift_joint is None or height >= 0.0:
            return float(height), 0.0
        return 0.0, float(height)

    def standing_pose(self, robot_pose) -> tuple[float, ...]:
        """A task's ``robot_pose`` (seven numbers) with the height the base itself stands at
        (:meth:`root_and_lift`: on the ground where the height lowers the lift)."""
        x, y, z, *quaternion = robot_pose
        return (x, y, self.root_and_lift(z)[0], *quaternion)

    @property
    def is_arm(self) -> bool:
        return self.kind == "arm"

    @property
    def gripper_open_value(self) -> float | tuple[float, ...]:
        """The open target as the env writes it: one float when every gripper joint shares it."""
        if len(set(self.gripper_open)) == 1:
            return float(self.gripper_open[0])
        return self.gripper_open
