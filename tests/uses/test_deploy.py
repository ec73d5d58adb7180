"""The deployment query (``qdtraj deploy``) on a tiny hand-built panda run of the box door (Gamma_1)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import sapien

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.uses.deploy import (
    DeployError,
    NothingFeasibleError,
    ObstacleBox,
    ObstacleFileError,
    default_base_pose,
    deploy_run,
    farthest_point_selection,
    load_obstacles,
)
from support.tiny_runs import make_run

TASK = "experimental_box:hinge_close"


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory) -> Path:
    """Two successful panda elites of the door, 2 cm apart."""
    return make_run(tmp_path_factory.mktemp("runs") / "panda", "hinge_close", "panda", [(2, 0.0), (2, 0.02)])


@pytest.fixture(scope="module")
def deployed(panda_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("deploy") / "out"
    return deploy_run(panda_run, top=5, out=out), out


def test_farthest_point_selection_starts_with_the_fittest_and_spreads():
    positions = np.array([[0, 0, 0], [0.01, 0, 0], [1, 0, 0], [0.5, 0, 0], [0.02, 0, 0]], dtype=float)
    fitness = np.array([0.7, 0.9, 0.8, 0.75, 0.95])
    order = farthest_point_selection(positions, fitness, 3)
    assert order.tolist() == [4, 2, 3], "fittest first, then the farthest, then the farthest from both"
    assert sorted(farthest_point_selection(positions, fitness, 10).tolist()) == [0, 1, 2, 3, 4]
    same = farthest_point_selection(np.zeros((3, 3)), np.array([0.7, 0.9, 0.8]), 2)
    assert same.tolist() == [1, 2], "equal distances: the fitter first"
    with pytest.raises(ValueError):
        farthest_point_selection(positions, fitness[:2], 2)
    floor = farthest_point_selection(positions, fitness, 4, min_fitness=0.8)
    assert floor.tolist() == [4, 2, 1, 3], (
        "the rows at or above the floor first (however close), then the others, farthest first"
    )


def test_obstacle_file_is_validated(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(
        "frame: base\nboxes:\n  - {name: wall, center: [0.5, 0, 0.3], half_size: [0.01, 0.5, 0.3], quat: [2, 0, 0, "
        "0]}\n  - {center: [0, 0, -0.1], half_size: [1, 1, 0.1]}\n"
    )
    boxes = load_obstacles(good)
    assert (
        [b.name for b in boxes] == ["wall", "box1"]
        and boxes[0].frame == "base"
        and boxes[0].pose[3:] == (1.0, 0.0, 0.0, 0.0)
    )
    for text, match in [
        ("boxes:\n  - {center: [0, 0], half_size: [1, 1, 1]}\n", "center must be 3"),
        ("boxes:\n  - {center: [0, 0, 0], half_size: [1, 0, 1]}\n", "half_size must be > 0"),
        ("boxes:\n  - {center: [0, 0, 0], half_size: [1, 1, 1], size: 3}\n", "expected keys"),
        ("frame: world\nboxes: []\n", "frame must be one of"),
        ("boxes: [\n", r"bad\.yaml: invalid YAML at line 2, column 1: "),
    ]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ObstacleFileError, match=match):
            load_obstacles(bad)
    assert (
        issubclass(ObstacleFileError, QDTrajError)
        and issubclass(NothingFeasibleError, DeployError)
        and issubclass(DeployError, QDTrajError)
    )


def test_deploy_at_the_runs_own_base(deployed):
    report, out = deployed
    assert (
        report.successful_elites == 2
        and report.feasible == 2
        and report.selected == 2
        and report.infeasible_causes == {}
    )
    assert report.replay_successes == 2 and report.replay_success_rate == 1.0
    assert report.base_pose == pytest.approx(default_base_pose(load_task(TASK)))
    assert {p.name for p in out.iterdir()} == {"trajectories.json", "trajectories.npz", "deployment.png"}

    arrays = np.load(out / "trajectories.npz")
    k, steps = 2, 49
    assert arrays["tcp_poses_base"].shape == (k, steps, 7) and arrays["joint_paths"].shape == (k, steps, 9)
    assert arrays["timestamps"].shape == (steps,) and arrays["timestamps"][1] == pytest.approx(0.05)
    assert arrays["genotypes"].shape == (k, 7) and arrays["cells"].shape == (k, 3) and arrays["replay_success"].all()
    document = json.loads((out / "trajectories.json").read_text())
    assert document["schema"] == "qdtraj_maniskill.uses.deploy/1" and document["report"]["feasible"] == 2
    assert len(document["joint_names"]) == 9 and len(document["trajectories"]) == 2
    first = document["trajectories"][0]
    assert first["fitness"] == pytest.approx(float(arrays["fitness"][0])) and first["selection_order"] == 0
    np.testing.assert_allclose(first["tcp_poses_base"], arrays["tcp_poses_base"][0])

    # The base-frame poses are the recorded object-frame path moved by the base pose, and the
    # joint path puts the TCP on them (forward kinematics of the panda at its base).
    base = sapien.Pose(report.base_pose[:3], report.base_pose[3:])
    genotype = arrays["genotypes"][0]
    start = base.inv() * sapien.Pose(genotype[:3], genotype[3:])
    np.testing.assert_allclose(arrays["tcp_poses_base"][0, 0, :3], start.p, atol=5e-3)
    env = gym.make("ArticulationActivation-v0", task=TASK, robot_uids="panda", render_backend="none").unwrapped
    env.reset(seed=0)
    model = env.agent.robot._objs[0].create_pinocchio_model()
    tcp_index = [link.name for link in env.agent.robot._objs[0].get_links()].index(env.agent.tcp._objs[0].name)
    env.close()
    for t in (0, 20, 48):
        model.compute_forward_kinematics(arrays["joint_paths"][0, t].astype(np.float64))
        np.testing.assert_allclose(model.get_link_pose(tcp_index).p, arrays["tcp_poses_base"][0, t, :3], atol=3e-3)


def test_a_moved_base_replays_like_the_runs_own(panda_run, tmp_path):
    """Away from the run's own base the arm follows the paths by IK; what the check passes must
    replay as well as at the run's base, and an arm through the open door must not pass."""
    default = default_base_pose(load_task(TASK))
    # 2 cm back: the same elbow configuration (seeded by the recording's start) stays clear of
    # the door, and both paths replay.
    back = deploy_run(panda_run, robot_base=(default[0] - 0.02, *default[1:]), top=5, out=tmp_path / "back")
    assert back.feasible == 2 and back.replay_successes == 2, back
    # 2 cm sideways the start configurations put panda_link4 ~2 cm into the open door; their
    # replays lose the grasp when PhysX pushes the two apart, so the check rejects them.
    with pytest.raises(NothingFeasibleError, match="moving_part_collision: 2") as caught:
        deploy_run(
            panda_run, robot_base=(default[0], default[1] - 0.02, *default[2:]), out=tmp_path / "side", verify=False
        )
    assert "moving:" in str(caught.value) and "at control step 0" in str(caught.value)


def test_the_gripper_may_touch_the_moving_part():
    """The collision copy of the scene knows which arm links are the gripper's (the env's link
    names carry a scene prefix, the URDF's do not)."""
    from qdtraj_maniskill.uses.deploy.collision import CollisionWorld

    env = gym.make(
        "ArticulationActivation-v0", task=TASK, robot_uids="panda", interaction="replay", render_backend="none"
    ).unwrapped
    try:
        env.reset(seed=0)
        world = CollisionWorld(env, [])
    finally:
        env.close()
    gripper = {name.split(":", 1)[1] for name in world.gripper_links}
    assert {"panda_hand", "panda_leftfinger", "panda_rightfinger"} <= gripper and "panda_link7" not in gripper


def test_nothing_feasible_names_the_causes_and_writes_nothing(panda_run, tmp_path):
    out = tmp_path / "far"
    with pytest.raises(NothingFeasibleError, match="out_of_reach: 2") as caught:
        deploy_run(panda_run, robot_base=(-3.0, 0, 0, 1, 0, 0, 0), out=out, verify=False)
    assert caught.value.counts == {"out_of_reach": 2}
    assert not out.exists()

    # A box around the door's handle, where every path starts: each one collides with it.
    handle = handle_genotype("hinge_close").flatten()[:3].tolist()
    wall = ObstacleBox(name="wall", pose=(*handle, 1.0, 0.0, 0.0, 0.0), half_size=(0.1, 0.1, 0.1))
    with pytest.raises(NothingFeasibleError, match="obstacle_collision: 2") as caught:
        deploy_run(panda_run, obstacles=[wall], out=tmp_path / "wall", verify=False)
    assert "robot:panda_" in str(caught.value) and "obstacle:wall" in str(caught.value)


def test_base_sweep_tells_from_where_the_paths_are_feasible(panda_run, capsys):
    from benchmarks import deploy_bases

    deploy_bases.main([str(panda_run), "--limit", "1", "--dx", "0,-2.2", "--dy", "0"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| -")]
    assert len(rows) == 2 and "| 1/1 | - |" in rows[0] and "| 0/1 | out_of_reach 1 |" in rows[1]


def test_bad_input_is_refused_before_anything_is_written(panda_run, tmp_path, capsys):
    for kwargs, match in [
        (dict(robot_base=(0, 0, 0, 0, 0, 0, 0)), "quaternion is zero"),
        (dict(robot_base=(0, 0, 0, 1, 0)), "7 finite numbers"),
        (dict(robot_base=(0, 0, float("nan"), 1, 0, 0, 0)), "7 finite numbers"),
        (dict(robot="floating_panda_gripper"), "cannot deploy to robot"),
        (dict(top=0), "top must be a positive integer"),
        (dict(min_fitness=1.5), "min_fitness must be a number in"),
        (dict(limit=0), "limit must be a positive integer"),
    ]:
        with pytest.raises(DeployError, match=match):
            deploy_run(panda_run, out=tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("keep")
    with pytest.raises(DeployError, match="not an empty folder"):
        deploy_run(panda_run, out=tmp_path / "full")
    assert (tmp_path / "full" / "mine.txt").read_text() == "keep"
    with pytest.raises(DeployError, match="no such run folder"):
        deploy_run(tmp_path / "missing")
    assert main(["deploy", str(panda_run), "--robot-base", "0", "0", "0", "0", "0", "0", "0", "--no-progress"]) == 2
    assert "qdtraj deploy: error: the robot base pose's quaternion is zero" in capsys.readouterr().err


def test_floating_gripper_archive_deploys_to_the_panda_or_says_why(tmp_path):
    """A floating-gripper archive has no arm joints: the panda's IK follows its TCP paths."""
    run = make_run(tmp_path / "floating", "hinge_close", "floating_panda_gripper", [(2, 0.0)])
    try:
        report = deploy_run(run, robot_base=(-0.8, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0), out=tmp_path / "out")
    except NothingFeasibleError as error:
        assert sum(error.counts.values()) == 1 and set(error.counts) <= {
            "out_of_reach",
            "joint_limits",
            "discontinuity",
            "self_collision",
            "object_collision",
            "moving_part_collision",
            "obstacle_collision",
        }
    else:
        assert report.extra["source_robot"] == "floating_panda_gripper" and report.selected == 1
        assert np.load(tmp_path / "out" / "trajectories.npz")["joint_paths"].shape == (1, 49, 9)
