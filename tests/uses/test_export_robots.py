"""Exports of Fetch, SO-100 and Koch runs: the actions and states are the robot's own joints, so
ManiSkill's replay_trajectory replays them and its LeRobot converter reads them.

Each run folder is tiny: one elite, the TCP pose of the robot's rest configuration evaluated by
the env, marked successful (the export replays any elite's recorded path; what it checks here
is that the dataset has the robot's shape and replays, not that the grasp holds)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
import torch
from mani_skill.utils.io_utils import load_json

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.envs import pose_arrays
from qdtraj_maniskill.experiments.run import RunConfig
from qdtraj_maniskill.uses.export import export_run
from support.tiny_runs import archive_holding, write_run_record

CASES = {
    "fetch": "experimental_box:hinge_close",
    "so100": "experimental_box_small:hinge_close",
    "koch-v1.1": "experimental_box_koch:hinge_close",
}
REPLAY_TOOL = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory"]


def _rest_genotype(env) -> torch.Tensor:
    setup = env.robot_setup
    model = setup.ik_solver._model
    model.compute_forward_kinematics(setup.rest_qpos)
    tcp = model.get_link_pose(setup.ik_solver._tcp_index)
    world = pose_arrays.multiply(
        setup.base_pose.raw_pose.numpy(), np.concatenate([tcp.p, tcp.q]).astype(np.float32)[None]
    )
    return torch.from_numpy(pose_arrays.multiply(env._object_from_world, world))


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    folders = {}
    for robot, task in CASES.items():
        env = gym.make(
            "ArticulationActivation-v0", task=task, robot_uids=robot, render_backend="none", ik_starts=4
        ).unwrapped
        result = env.evaluate_genotypes(_rest_genotype(env))
        low, high = env.search_region()
        position = result.genotypes[0, :3]
        low, high = torch.minimum(low, position - 0.01), torch.maximum(high, position + 0.01)  # the archive holds it
        dof = env.agent.robot.max_dof
        env.close()
        assert bool(result.ik_success[0])
        result.fitness[:] = 1.0
        result.success[:] = True
        result.grasp_success[:] = True
        folder = tmp_path_factory.mktemp(robot.replace(".", "_")) / "run"
        folder.mkdir()
        archive_holding(result, low, high).save(folder / "archive.pt")
        write_run_record(folder, RunConfig(task=task, robot=robot, out=str(folder)))
        folders[robot] = (folder, dof)
    return folders


@pytest.mark.parametrize("robot", list(CASES))
def test_the_export_holds_the_robots_own_joints(runs, robot, tmp_path):
    folder, dof = runs[robot]
    report = export_run(folder, tmp_path / "dataset", limit=1)
    assert report.exported == 1
    data = load_json(str(tmp_path / "dataset" / "trajectory.json"))
    assert data["env_info"]["env_kwargs"]["robot_uids"] == robot
    with h5py.File(tmp_path / "dataset" / "trajectory.h5", "r") as f:
        qpos = f["traj_0/obs/agent/qpos"][:]
        assert qpos.shape[1] == dof
        assert f["traj_0/actions"].shape[0] == qpos.shape[0] - 1


@pytest.mark.slow
@pytest.mark.parametrize("robot", list(CASES))
def test_maniskill_replays_and_lerobot_converts_the_export(runs, robot, tmp_path):
    folder, dof = runs[robot]
    export_run(folder, tmp_path / "dataset", limit=1)
    h5_path = tmp_path / "dataset" / "trajectory.h5"
    completed = subprocess.run(
        [*REPLAY_TOOL, "--traj-path", str(h5_path), "-b", "physx_cpu", "--use-env-states"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    assert "Replayed 1 episodes" in completed.stdout, completed.stdout[-2000:]
    if not all(importlib.util.find_spec(m) for m in ("cv2", "pyarrow")):
        pytest.skip("ManiSkill's convert_to_lerobot needs opencv and pyarrow")
    command = [
        sys.executable, "-m", "mani_skill.trajectory.convert_to_lerobot",
        "--traj-path", str(h5_path), "--output-dir", str(tmp_path / "lerobot"), "--fps", "20", "--robot-type", robot,
    ]  # fmt: skip
    completed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr[-3000:]
    info = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and info["features"]["observation.state"]["shape"] == [dof]
