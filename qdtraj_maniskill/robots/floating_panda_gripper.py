"""The panda's hand alone (ManiSkill ``floating_panda_gripper``): x/y/z slides and XYZ hinges at
its root, put at each start pose, so no reach limits it."""

from __future__ import annotations

from .description import RobotDescription

FLOATING_PANDA_GRIPPER = RobotDescription(
    urdf="robots/panda/panda_v2_gripper.urdf",
    name="floating_panda_gripper",
    kind="floating",
    summary="the panda hand alone, its root at the start pose (no arm, no reach limit)",
    drive_joints=(
        "root_x_axis_joint",
        "root_y_axis_joint",
        "root_z_axis_joint",
        "root_x_rot_joint",
        "root_y_rot_joint",
        "root_z_rot_joint",
    ),
    gripper_joints=("panda_finger_joint1", "panda_finger_joint2"),
    gripper_open=(0.04, 0.04),
    gripper_closed=-0.01,
    contact_links=("panda_leftfinger", "panda_rightfinger"),
    tcp_link="panda_hand_tcp",
    opening=0.08,
)
