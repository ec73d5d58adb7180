"""SO-100 (ManiSkill ``so100``, LeRobot's low-cost arm): a 5-DOF arm and a jaw gripper, one jaw
fixed to the wrist, the other turned by the ``gripper`` joint (-1.1 rad: shut).

Five joints reach a 6-D pose only on a 5-D subset, so IK is position first (``IKSettings``):
the TCP at the genotype's position, the orientation within 35 degrees of it. The TCP
(:data:`ADDED_TCP_LINK`, carried by the fixed jaw) lies midway between the fixed jaw's tip and
the open moving jaw's, its y axis across the jaws. ManiSkill's rest keyframe turns the base a
quarter turn so the arm faces +x: :attr:`~RobotDescription.base_mount`. The gripper's drive is
the servo's scale (about 2 N m), not ManiSkill's position-control gains.
"""

from __future__ import annotations

from .description import ADDED_TCP_LINK, IKSettings, ReachMap, RobotDescription, TCPFrame, frame_quaternion, yaw_pose

SO100_REACH_MAP = (
    (  # azimuth -90 deg; rows: heights -0.10 to +0.40 m
        (0.12, 0.00, 0.19, 0.31, 0.38, 0.38, 0.19, 0.00, 0.00),
        (0.06, 0.06, 0.12, 0.31, 0.38, 0.38, 0.38, 0.25, 0.00),
        (0.12, 0.06, 0.12, 0.31, 0.38, 0.38, 0.38, 0.19, 0.06),
        (0.25, 0.06, 0.19, 0.31, 0.38, 0.38, 0.38, 0.19, 0.06),
        (0.19, 0.06, 0.19, 0.31, 0.38, 0.38, 0.31, 0.19, 0.06),
        (0.19, 0.06, 0.00, 0.25, 0.31, 0.25, 0.19, 0.12, 0.06),
        (0.19, 0.06, 0.00, 0.06, 0.06, 0.06, 0.06, 0.12, 0.06),
        (0.00, 0.00, 0.00, 0.06, 0.12, 0.12, 0.12, 0.12, 0.06),
        (0.00, 0.00, 0.00, 0.12, 0.12, 0.12, 0.12, 0.12, 0.00),
        (0.19, 0.00, 0.00, 0.12, 0.12, 0.12, 0.12, 0.12, 0.00),
        (0.19, 0.06, 0.06, 0.12, 0.12, 0.12, 0.12, 0.00, 0.00),
    ),
    (  # azimuth -45 deg; rows: heights -0.10 to +0.40 m
        (0.12, 0.25, 0.31, 0.31, 0.31, 0.31, 0.25, 0.06, 0.00),
        (0.06, 0.12, 0.25, 0.31, 0.31, 0.31, 0.38, 0.25, 0.06),
        (0.12, 0.06, 0.25, 0.25, 0.31, 0.31, 0.38, 0.25, 0.06),
        (0.25, 0.12, 0.38, 0.38, 0.31, 0.38, 0.31, 0.25, 0.06),
        (0.19, 0.00, 0.12, 0.31, 0.31, 0.31, 0.19, 0.25, 0.06),
        (0.19, 0.06, 0.00, 0.12, 0.25, 0.19, 0.25, 0.06, 0.00),
        (0.19, 0.06, 0.00, 0.06, 0.12, 0.12, 0.06, 0.00, 0.06),
        (0.00, 0.00, 0.06, 0.06, 0.12, 0.06, 0.06, 0.06, 0.06),
        (0.00, 0.00, 0.12, 0.12, 0.12, 0.12, 0.06, 0.06, 0.00),
        (0.19, 0.06, 0.06, 0.12, 0.12, 0.06, 0.12, 0.06, 0.00),
        (0.19, 0.06, 0.12, 0.12, 0.12, 0.12, 0.06, 0.00, 0.00),
    ),
    (  # azimuth +0 deg; rows: heights -0.10 to +0.40 m
        (0.12, 0.06, 0.38, 0.38, 0.50, 0.38, 0.38, 0.19, 0.00),
        (0.06, 0.12, 0.44, 0.38, 0.44, 0.50, 0.56, 0.50, 0.44),
        (0.12, 0.00, 0.25, 0.25, 0.25, 0.50, 0.50, 0.50, 0.44),
        (0.25, 0.00, 0.25, 0.38, 0.44, 0.50, 0.44, 0.50, 0.44),
        (0.19, 0.00, 0.00, 0.31, 0.38, 0.50, 0.38, 0.44, 0.38),
        (0.19, 0.00, 0.00, 0.12, 0.38, 0.31, 0.31, 0.44, 0.31),
        (0.19, 0.00, 0.00, 0.12, 0.31, 0.25, 0.25, 0.38, 0.31),
        (0.00, 0.00, 0.00, 0.25, 0.25, 0.31, 0.25, 0.31, 0.31),
        (0.00, 0.06, 0.19, 0.25, 0.31, 0.31, 0.38, 0.31, 0.25),
        (0.19, 0.06, 0.25, 0.19, 0.44, 0.44, 0.31, 0.25, 0.12),
        (0.19, 0.12, 0.38, 0.31, 0.31, 0.38, 0.19, 0.19, 0.00),
    ),
    (  # azimuth +45 deg; rows: heights -0.10 to +0.40 m
        (0.12, 0.12, 0.31, 0.31, 0.31, 0.31, 0.12, 0.06, 0.00),
        (0.06, 0.00, 0.25, 0.31, 0.31, 0.31, 0.31, 0.19, 0.06),
        (0.12, 0.00, 0.31, 0.25, 0.31, 0.38, 0.38, 0.25, 0.12),
        (0.25, 0.00, 0.38, 0.38, 0.31, 0.38, 0.19, 0.25, 0.12),
        (0.19, 0.00, 0.12, 0.31, 0.31, 0.38, 0.12, 0.19, 0.06),
        (0.19, 0.00, 0.00, 0.25, 0.25, 0.19, 0.19, 0.19, 0.00),
        (0.19, 0.06, 0.00, 0.06, 0.12, 0.12, 0.06, 0.06, 0.00),
        (0.00, 0.00, 0.06, 0.06, 0.06, 0.12, 0.12, 0.06, 0.00),
        (0.00, 0.00, 0.12, 0.12, 0.12, 0.12, 0.12, 0.06, 0.00),
        (0.19, 0.06, 0.12, 0.12, 0.19, 0.19, 0.12, 0.06, 0.00),
        (0.19, 0.06, 0.12, 0.12, 0.25, 0.06, 0.06, 0.00, 0.00),
    ),
    (  # azimuth +90 deg; rows: heights -0.10 to +0.40 m
        (0.12, 0.00, 0.12, 0.25, 0.38, 0.12, 0.12, 0.00, 0.00),
        (0.06, 0.12, 0.00, 0.25, 0.31, 0.31, 0.31, 0.12, 0.00),
        (0.12, 0.06, 0.00, 0.12, 0.38, 0.31, 0.25, 0.19, 0.06),
        (0.25, 0.19, 0.19, 0.25, 0.19, 0.38, 0.25, 0.12, 0.06),
        (0.19, 0.12, 0.12, 0.25, 0.31, 0.38, 0.25, 0.12, 0.06),
        (0.19, 0.12, 0.12, 0.25, 0.25, 0.12, 0.12, 0.06, 0.06),
        (0.19, 0.00, 0.00, 0.12, 0.19, 0.12, 0.12, 0.06, 0.06),
        (0.00, 0.00, 0.00, 0.06, 0.06, 0.12, 0.12, 0.06, 0.06),
        (0.00, 0.00, 0.06, 0.12, 0.12, 0.12, 0.12, 0.06, 0.00),
        (0.19, 0.12, 0.06, 0.12, 0.12, 0.12, 0.12, 0.06, 0.00),
        (0.19, 0.12, 0.06, 0.12, 0.12, 0.12, 0.12, 0.00, 0.00),
    ),
)
"""The so100's reach in the frame of a task's ``robot_pose``: the share of the orientations its
position-first IK reaches at each position (azimuth, height, distance), measured by
``benchmarks/reach_map.py --robot so100 --orientations 16 --ik-starts 8`` (16
grasp-candidate orientations of the box's tasks per cell)."""

SO100_REACH = ReachMap(
    azimuths=(-90.0, -45.0, 0.0, 45.0, 90.0),
    distances=(0.0, 0.4, 9),
    heights=(-0.1, 0.4, 11),
    table=SO100_REACH_MAP,
    shoulder_height=0.1,
)

SO100 = RobotDescription(
    urdf="robots/so100/so100.urdf",
    name="so100",
    kind="arm",
    summary="SO-100 (LeRobot): 5-DOF arm on a fixed base, one moving jaw (6 cm open)",
    drive_joints=("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"),
    gripper_joints=("gripper",),
    gripper_open=(-0.3,),
    gripper_closed=-1.2,
    gripper_drive=(4.0, 0.4, 2.0),
    contact_links=("Fixed_Jaw", "Moving_Jaw"),
    tcp_link=ADDED_TCP_LINK,
    tcp_frame=TCPFrame("Fixed_Jaw", (-0.02, -0.09, 0.0), frame_quaternion(approach=(0, -1, 0), closing=(1, 0, 0))),
    opening=0.06,
    base_mount=yaw_pose(90.0),
    ik=IKSettings(position_tolerance=2e-3, rotation_tolerance=0.6, position_first=True),
    reach=SO100_REACH,
)
