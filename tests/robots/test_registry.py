"""The robot registry: one description per robot, and the refusals of robots it cannot use."""

from __future__ import annotations

import numpy as np
import pytest

from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.robots import ARM_NAMES, ROBOT_NAMES, ROBOTS, RobotUnavailableError, robot_description
from qdtraj_maniskill.robots.description import frame_quaternion, yaw_pose

ORTHONORMAL_TOLERANCE = 1e-6  # the quaternions are stored rounded to 7 digits


def test_every_described_robot_is_found_by_its_maniskill_uid():
    from mani_skill.agents.registration import REGISTERED_AGENTS

    for name in ROBOT_NAMES:
        assert robot_description(name) is ROBOTS[name]
        assert name in REGISTERED_AGENTS
    assert {"panda", "fetch", "so100", "koch-v1.1"} <= set(ARM_NAMES)
    assert "floating_panda_gripper" not in ARM_NAMES


def test_an_unknown_robot_lists_the_known_ones():
    with pytest.raises(RobotUnavailableError) as caught:
        robot_description("ur5e_not_a_robot")
    message = str(caught.value)
    assert "unknown robot" in message and all(name in message for name in ROBOT_NAMES), message
    assert isinstance(caught.value, QDInputError)


def test_a_robot_without_a_gripper_is_refused_with_that_reason():
    with pytest.raises(RobotUnavailableError, match="has no gripper"):
        robot_description("anymal_c")


def test_a_robot_whose_assets_need_a_download_is_refused_without_downloading(tmp_path, monkeypatch):
    from qdtraj_maniskill import robots

    monkeypatch.setattr(robots, "missing_assets", lambda name: str(tmp_path / "absent.urdf"))
    with pytest.raises(RobotUnavailableError, match="download"):
        robot_description("so100")
    assert not any(tmp_path.iterdir())
    assert robot_description("so100", check_assets=False).name == "so100"


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_each_description_is_consistent(name):
    robot = ROBOTS[name]
    assert len(robot.gripper_open) == len(robot.gripper_joints)
    assert not set(robot.drive_joints) & set(robot.held_joints)
    assert not set(robot.drive_joints) & set(robot.gripper_joints)
    if robot.is_arm:
        table = np.asarray(robot.reach.table)
        assert table.shape == (len(robot.reach.azimuths), robot.reach.heights[2], robot.reach.distances[2])
        assert ((table >= 0) & (table <= 1)).all()
    if robot.tcp_frame is not None:
        assert abs(np.linalg.norm(robot.tcp_frame.quaternion) - 1) < ORTHONORMAL_TOLERANCE


def test_frame_quaternion_puts_the_approach_on_z_and_the_closing_axis_on_y():
    for approach, closing in [((1, 0, 0), (0, 1, 0)), ((0, -1, 0), (1, 0, 0)), ((0, 0, -1), (1, 0, 0))]:
        w, x, y, z = frame_quaternion(approach, closing)
        rotation = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        assert np.allclose(rotation[:, 2], approach, atol=ORTHONORMAL_TOLERANCE)
        assert np.allclose(rotation[:, 1], closing, atol=ORTHONORMAL_TOLERANCE)
    with pytest.raises(ValueError, match="orthogonal"):
        frame_quaternion((1, 0, 0), (1, 1, 0))
    assert np.allclose(yaw_pose(90.0)[3:], (2**-0.5, 0, 0, 2**-0.5), atol=ORTHONORMAL_TOLERANCE)


def test_a_lift_lowers_the_arm_below_its_rest_and_keeps_the_base_on_the_ground():
    import dataclasses

    fetch = ROBOTS["fetch"]
    assert fetch.lift_joint in fetch.held_joints and fetch.lowest_base_height == -fetch.lift_travel < 0
    assert fetch.root_and_lift(-0.2) == (0.0, -0.2)  # the base on the ground, the torso 20 cm down
    assert fetch.root_and_lift(0.3) == (0.3, 0.0)  # a pedestal: the torso at rest
    assert fetch.standing_pose((-0.8, 0.1, -0.2, 1, 0, 0, 0)) == (-0.8, 0.1, 0.0, 1, 0, 0, 0)
    panda = ROBOTS["panda"]
    assert panda.lift_joint is None and panda.lowest_base_height == 0 and panda.root_and_lift(-0.2) == (-0.2, 0.0)
    with pytest.raises(ValueError, match="held joint"):
        dataclasses.replace(fetch, held_joints=tuple(j for j in fetch.held_joints if j != fetch.lift_joint))
    with pytest.raises(ValueError, match="travel"):
        dataclasses.replace(fetch, lift_travel=0.0)
