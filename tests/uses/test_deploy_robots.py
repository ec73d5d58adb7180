"""qdtraj deploy to the other arms: a panda archive of the box deployed to Fetch and to the
small arms, with the same feasibility checks; a path beyond the arm's reach says so with the
distance."""

from __future__ import annotations

from pathlib import Path

import pytest

from qdtraj_maniskill.uses.deploy import DEPLOY_ROBOTS, DeployError, deploy_run
from qdtraj_maniskill.uses.deploy.query import NothingFeasibleError
from support.tiny_runs import make_run

CAUSES = {
    "out_of_reach",
    "joint_limits",
    "discontinuity",
    "self_collision",
    "object_collision",
    "moving_part_collision",
    "obstacle_collision",
}


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("runs") / "panda", "hinge_close", "panda", [(2, 0.0)])


def test_every_arm_is_a_deploy_target():
    assert {"panda", "fetch", "so100", "koch-v1.1"} <= set(DEPLOY_ROBOTS)
    assert "floating_panda_gripper" not in DEPLOY_ROBOTS


def test_a_panda_archive_deploys_to_fetch_or_says_why(panda_run, tmp_path):
    try:
        report = deploy_run(panda_run, robot="fetch", out=tmp_path / "out", verify=False)
    except NothingFeasibleError as error:
        assert sum(error.counts.values()) == 1 and set(error.counts) <= CAUSES, error.counts
    else:
        assert report.robot == "fetch" and report.extra["source_robot"] == "panda" and report.selected == 1


@pytest.mark.parametrize("robot", ["so100", "koch-v1.1"])
def test_a_path_beyond_a_small_arms_reach_says_so_with_the_distance(panda_run, tmp_path, robot):
    out = tmp_path / "out"
    with pytest.raises(NothingFeasibleError, match="out_of_reach") as caught:
        deploy_run(panda_run, robot=robot, robot_base=(-1.5, 0, 0, 1, 0, 0, 0), out=out, verify=False)
    assert " m from the base" in str(caught.value) and "the arm reaches" in str(caught.value)
    assert not out.exists()


def test_an_unknown_deploy_robot_is_refused(panda_run, tmp_path):
    with pytest.raises(DeployError, match="cannot deploy to robot"):
        deploy_run(panda_run, robot="anymal_c", out=tmp_path / "out")


def test_a_base_with_a_lowered_lift_deploys_on_the_ground_for_an_arm_without_one():
    import sapien

    from qdtraj_maniskill.robots import ROBOTS
    from qdtraj_maniskill.uses.deploy.query import target_base

    lowered = sapien.Pose([-0.8, 0.1, -0.3], [1, 0, 0, 0])  # where a Fetch stood, its torso 30 cm down
    assert target_base(lowered, "fetch")[:3] == pytest.approx([-0.8, 0.1, -0.3])
    assert target_base(lowered, "panda")[:3] == pytest.approx([-0.8, 0.1, 0.0])
    deepest = sapien.Pose([-0.8, 0.1, -1.0], [1, 0, 0, 0])
    assert target_base(deepest, "fetch")[2] == pytest.approx(ROBOTS["fetch"].lowest_base_height)
