"""Where the robot (``robot_pose: auto``) and a placed object stand for a task, from the task's geometry.

A fixed base (x = -0.80 m, on the ground) suits a cabinet door at waist height, but a tall
refrigerator's door, a part at the far side of a wide object or a lid on a tall body can then lie
outside the panda's comfortable workspace. :func:`auto_robot_pose` places the base from the moving
link's collision box (read from the URDF, no simulator):

* facing the part: the base looks along +x (objects stand front towards -x) and sits at the
  part's mean lateral centre (y) over its motion from ``s_init`` to ``s_target``;
* at a distance: :data:`REACH_DISTANCE` behind the part's front face (its -x side) averaged
  over the motion, and at least :data:`SWEEP_CLEARANCE` behind the nearest point the part sweeps
  through (a door opening towards the robot), whichever is farther; opening and closing the same
  range thus place the robot alike;
* at a height: the base stands on a pedestal so that the part's centre is
  :data:`GRASP_HEIGHT_ABOVE_BASE` above it (never below the ground); a task may set the pedestal
  height itself (``robot_base_height``).

:func:`ground_lift` raises a placed object whose parts would pass through the ground on
their way from ``s_init`` to ``s_target``.

The numbers are the panda's: its best-conditioned horizontal approaches are 0.4-0.6 m from the
base at 0.2-0.5 m above it (reach 0.855 m from the shoulder, 0.333 m up).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from qdtraj_maniskill.partnet import ObjectDescription

REACH_DISTANCE = 0.50
"""Metres from the base to the moving part's front face (its -x side), averaged over the motion."""
SWEEP_CLEARANCE = 0.25
"""Metres: the base stays at least this far behind every point the part sweeps through."""
GRASP_HEIGHT_ABOVE_BASE = 0.40
"""Metres: the part's centre at s_init is this far above the base (when the ground allows)."""
GROUND_CLEARANCE = 0.01
"""Metres: :func:`ground_lift` keeps every object link this far above the ground over the motion."""
SWEEP_SAMPLES = 9
"""Joint positions from s_init to s_target at which the part's box is read."""


def _world(points: np.ndarray, object_pose: tuple[float, ...]) -> np.ndarray:
    w, x, y, z = object_pose[3:]
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return points @ rotation.T + np.asarray(object_pose[:3])


def _box_corners(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return np.array([[a, b, c] for a in (low[0], high[0]) for b in (low[1], high[1]) for c in (low[2], high[2])])


@dataclass(frozen=True)
class ObjectMotion:
    """A placed object whose task joint moves from ``s_init`` to ``s_target``: what both placements read.

    Attributes:
        description: the object.
        scale: its scale.
        object_pose: its root pose in the world.
        joint: the task joint; its child is the moving part.
        s_init, s_target: the task's joint values (rad or world metres).
        hold: the other joints' values.
    """

    description: ObjectDescription
    scale: float
    object_pose: tuple[float, ...]
    joint: str
    s_init: float
    s_target: float
    hold: Mapping[str, float]

    def swept_boxes(self, links: list[str] | None = None) -> list[np.ndarray]:
        """The world corners (``[8, 3]``) of the collision box of ``links`` (all if None) at each
        of :data:`SWEEP_SAMPLES` positions of the joint from ``s_init`` to ``s_target``."""
        qpos = dict(self.hold)
        boxes = []
        for value in np.linspace(self.s_init, self.s_target, SWEEP_SAMPLES):
            qpos[self.joint] = float(value)
            low, high = self.description.bounds(qpos, self.scale, links=links)
            boxes.append(_world(_box_corners(low, high), self.object_pose))
        return boxes


def auto_robot_pose(motion: ObjectMotion, base_height: float | None = None) -> tuple[float, ...]:
    """The robot base pose for a task (module docstring).

    Args:
        motion: the object and its task joint's motion.
        base_height: metres, the pedestal under the robot; None: from the part's height.

    Returns:
        ``(x, y, z, qw, qx, qy, qz)``, the base facing +x.
    """
    swept = motion.swept_boxes(links=[motion.description.joints[motion.joint].child])
    fronts = np.array([points[:, 0].min() for points in swept])
    centres = np.array([(points.min(axis=0) + points.max(axis=0)) / 2 for points in swept])
    x = min(float(fronts.mean()) - REACH_DISTANCE, float(fronts.min()) - SWEEP_CLEARANCE)
    y = float(centres[:, 1].mean())
    if base_height is None:
        base_height = max(0.0, float(centres[0, 2]) - GRASP_HEIGHT_ABOVE_BASE)
    return (x, y, float(base_height), 1.0, 0.0, 0.0, 0.0)


def ground_lift(motion: ObjectMotion) -> float:
    """Metres to raise a placed object so that no link goes below the ground during the task.

    A part hinged at its bottom edge (a flap door low on a cabinet, an oven door) can sweep
    through the floor: the drive then stops at the ground contact, or the part starts inside the
    ground. Every link's collision box is read at :data:`SWEEP_SAMPLES` joint positions from
    ``s_init`` to ``s_target`` (the other joints held).

    Returns:
        ``max(0, GROUND_CLEARANCE - lowest z)``: 0 when the object already clears the ground.
    """
    lowest = min([np.inf] + [float(corners[:, 2].min()) for corners in motion.swept_boxes()])
    return max(0.0, GROUND_CLEARANCE - lowest) if lowest < 0.0 else 0.0
