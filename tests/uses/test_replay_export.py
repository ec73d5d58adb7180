"""Replay mode, ``qdtraj replay`` and ``qdtraj export`` on a tiny hand-built run (box drawer, floating gripper).

The dataset checks go through ManiSkill's own readers (``ManiSkillTrajectoryDataset``,
``trajectory.utils``, ``io_utils.load_json``) and its replay tool in a subprocess, not only
through what this package expects.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest
import torch
from mani_skill.trajectory import utils as trajectory_utils
from mani_skill.trajectory.dataset import ManiSkillTrajectoryDataset
from mani_skill.utils.io_utils import load_json

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.envs.articulation_activation import MAX_DENSE_REWARD
from qdtraj_maniskill.envs.rendering import available_render_backend
from qdtraj_maniskill.experiments.run import RunConfig
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.uses.export import export_run
from qdtraj_maniskill.uses.replay import GYM_ENV_ID, ReplayInputError, replay_run
from support.paths import REPO
from support.tiny_runs import archive_holding, write_run_record

TASK = "experimental_box:slider_open"
ROBOT = "floating_panda_gripper"
REPLAY_TOOL = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory"]


def write_run(folder: Path, archive: GridArchive) -> Path:
    folder.mkdir(parents=True)
    archive.save(folder / "archive.pt")
    write_run_record(folder, RunConfig(task=TASK, robot=ROBOT, out=str(folder)))
    return folder


@pytest.fixture(scope="module")
def evaluated() -> tuple[EvaluationResult, tuple[torch.Tensor, torch.Tensor]]:
    """The handle genotype, two nearby ones (all reach fitness 1.0) and one 4.5 cm in front of the handle (no grasp)."""
    env = gym.make("ArticulationActivation-v0", task=TASK, robot_uids=ROBOT, render_backend="none").unwrapped
    genotypes = handle_genotype("slider_open").repeat(4, 1)
    genotypes[1, 2] += 0.02
    genotypes[2, 1] += 0.03
    genotypes[3, 0] -= 0.045
    result = EvaluationResult.concatenate([env.evaluate_genotypes(genotypes[i : i + 1]) for i in range(4)])
    region = env.search_region()
    env.close()
    assert result.success.tolist() == [True, True, True, False]
    return result, region


def archive_of(evaluated, rows: slice = slice(None), *, frozen: int | None = None) -> GridArchive:
    """An archive of the ``rows`` of ``evaluated``; the recorded paths of row ``frozen`` stay at
    their first pose, so that elite keeps its archive fitness but its replay goes nowhere."""
    result, (low, high) = evaluated
    result = result.index(rows)
    if frozen is not None:
        for name in ("trajectory", "qpos"):
            path = getattr(result, name)
            path[frozen] = path[frozen, :1].clone()
    return archive_holding(result, low, high)


@pytest.fixture(scope="module")
def tiny_run(evaluated, tmp_path_factory) -> Path:
    """Three successful elites (one does not grasp); the replay of the third one fails."""
    return write_run(tmp_path_factory.mktemp("runs") / "tiny", archive_of(evaluated, frozen=2))


def test_replay_env_is_an_ordinary_task(evaluated):
    result, _ = evaluated
    env = gym.make(
        "ArticulationActivation-v0",
        task=TASK,
        robot_uids=ROBOT,
        interaction="replay",
        control_mode="pd_joint_pos",
        passive_friction=0.3,
        render_backend="none",
    )
    u = env.unwrapped
    joint = u.task_joint._objs[0]
    assert (
        joint.stiffness == 0.0
        and joint.damping == pytest.approx(u.interaction.passive_damping)
        and joint.friction == pytest.approx(0.3)
    )
    assert u._default_human_render_camera_configs.uid == "render_camera", (
        "replays can be filmed where a render device exists"
    )
    # No start_qpos: placed like any other reset; holding still with the gripper open moves nothing.
    env.reset(seed=0, options={"genotypes": result.genotypes[:1]})
    root = u.agent.controller.controllers["root"]
    hold = u.agent.controller.from_action_dict(
        {"root": u.agent.robot.get_qpos()[:, root.active_joint_indices], "gripper": torch.ones(1, 1)}
    )
    _, reward, terminated, _, info = env.step(hold)
    assert {"success", "fail", "progress", "grasping"} <= set(info)
    assert not bool(info["success"]) and not bool(terminated) and float(info["progress"]) < 0.01
    assert 0.0 < float(reward) <= 1.0, "normalised dense reward"
    assert float(u.compute_dense_reward(None, None, info)) == pytest.approx(MAX_DENSE_REWARD * float(reward))

    # evaluate() reads the physical state: a state with the drawer 20 cm out is a success.
    state = u.get_state_dict()
    assert torch.equal(state["genotype"], result.genotypes[:1])
    state["articulations"]["object"][0, 13 + u.task_joint_index] = u.task.s_target
    state["genotype"] = result.genotypes[1]
    u.set_state_dict(state)
    assert torch.equal(u.genotypes, result.genotypes[1:2])
    info = u.get_info()
    assert bool(info["success"]) and float(info["progress"]) == pytest.approx(1.0)
    assert float(u.compute_normalized_dense_reward(None, None, info)) == 1.0
    with pytest.raises(RuntimeError, match="step\\(action\\)"):
        u.run_evaluation()
    env.close()


def test_start_qpos_needs_replay_mode(evaluated):
    result, _ = evaluated
    env = gym.make("ArticulationActivation-v0", task=TASK, robot_uids=ROBOT, render_backend="none").unwrapped
    with pytest.raises(ValueError, match="replay"):
        env.reset(options={"genotypes": result.genotypes[:1], "start_qpos": result.qpos[:1, 0]})
    env.close()


@pytest.mark.parametrize("variant", ["joint", "ee"])
def test_replay_success_rate_goes_into_the_summary(tiny_run, variant):
    report = replay_run(tiny_run, variant=variant, video=variant == "joint")
    assert report.replayed == report.successful_elites == 3
    assert report.replay_successes == 2 and report.replay_success_rate == pytest.approx(2 / 3)
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert summary["replay"][variant]["replay_success_rate"] == pytest.approx(2 / 3)
    assert summary["replay"][variant]["control_mode"] == {"joint": "pd_joint_pos", "ee": "pd_ee_delta_pose"}[variant]
    if variant == "joint":
        if available_render_backend() == "none":
            assert Path(report.shown) == tiny_run / "replay_joint.png" and Path(report.shown).stat().st_size > 10_000
        else:
            assert any(Path(report.shown).glob("*.mp4"))
    limited = replay_run(tiny_run, variant=variant, limit=1)
    assert limited.replayed == 1 and limited.successful_elites == 3


@pytest.mark.slow  # CI: tests/test_examples.py::test_export_and_replay runs export + ManiSkill's replay tool
def test_export_is_a_maniskill_dataset_its_replay_tool_replays(tiny_run, tmp_path):
    out = tmp_path / "dataset"
    report = export_run(tiny_run, out)
    assert report.exported == 3 and report.replay_successes == 2, "every successful elite, its replay failed or not"
    h5_path = out / "trajectory.h5"
    assert sorted(p.name for p in out.iterdir()) == ["trajectory.h5", "trajectory.json"]

    data = load_json(str(out / "trajectory.json"))
    assert data["env_info"]["env_id"] == GYM_ENV_ID and data["env_info"]["max_episode_steps"] == 48
    assert data["env_info"]["env_kwargs"]["interaction"] == "replay"
    assert data["source_type"] == "qdtraj" and "replayed robot-driven" in data["source_desc"]
    assert [e["success"] for e in data["episodes"]] == [e["qdtraj"]["replay_success"] for e in data["episodes"]]
    assert sum(e["success"] for e in data["episodes"]) == 2
    dataset = ManiSkillTrajectoryDataset(str(h5_path), success_only=True)
    assert len(dataset) == 2 * 48
    assert dataset.actions.shape == (2 * 48, 7) and bool(dataset.success[47])
    with h5py.File(h5_path, "r") as f:
        for episode in data["episodes"]:
            traj = f[f"traj_{episode['episode_id']}"]
            states = trajectory_utils.dict_to_list_of_dicts(traj["env_states"])
            assert len(states) == episode["elapsed_steps"] + 1 == 49
            # The genotype travels in the env state and in the reset kwargs.
            genotype = np.asarray(episode["qdtraj"]["genotype"], dtype=np.float32)
            assert np.array_equal(states[0]["genotype"], genotype)
            assert np.array_equal(
                np.asarray(episode["reset_kwargs"]["options"]["genotypes"][0], dtype=np.float32), genotype
            )
            assert episode["success"] == bool(traj["success"][-1]) and traj["rewards"].shape == (48,)

    # From its env states and from its reset kwargs and actions alike, every episode replays to
    # the outcome it records: the two successes succeed, the failed replay fails.
    for flags in (["--use-env-states"], []):
        completed = subprocess.run(
            [*REPLAY_TOOL, "--traj-path", str(h5_path), "-b", "physx_cpu", *flags],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert completed.returncode == 0, completed.stderr[-3000:]
        assert re.search(r"Replayed 3 episodes, 2/3=66\.67% demos saved", completed.stdout), completed.stdout[-2000:]


def test_ee_export_with_state_observations(tiny_run, tmp_path):
    out = tmp_path / "ee"
    assert main([
        "export", str(tiny_run), "--out", str(out), "--control-mode", "pd_ee_delta_pose", "--obs-mode", "state",
        "--only-replay-successes", "--no-progress",
    ]) == 0  # fmt: skip
    data = load_json(str(out / "trajectory.json"))
    assert [e["control_mode"] for e in data["episodes"]] == ["pd_ee_delta_pose"] * 2, "the failed replay is left out"
    assert all(e["success"] and e["qdtraj"]["replay_success"] for e in data["episodes"])
    assert data["qdtraj"]["replayed"] == 3 and data["qdtraj"]["exported"] == 2
    with h5py.File(out / "trajectory.h5", "r") as f:
        actions = f["traj_0/actions"][:]
        assert actions.shape == (48, 7) and np.abs(actions).max() <= 1.0 + 1e-6
        assert f["traj_0/obs"].shape[0] == 49, "flat state observations"


@pytest.mark.skipif(
    not all(importlib.util.find_spec(m) for m in ("cv2", "pyarrow")),
    reason="ManiSkill's convert_to_lerobot needs opencv and pyarrow",
)
def test_convert_to_lerobot_accepts_the_export(tiny_run, tmp_path):
    export_run(tiny_run, tmp_path / "dataset", limit=1)
    command = [
        sys.executable, "-m", "mani_skill.trajectory.convert_to_lerobot",
        "--traj-path", str(tmp_path / "dataset" / "trajectory.h5"),
        "--output-dir", str(tmp_path / "lerobot"), "--fps", "20", "--robot-type", ROBOT,
    ]  # fmt: skip
    completed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr[-3000:]
    info = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and info["features"]["observation.state"]["shape"] == [8]


def test_bad_inputs_raise_and_leave_nothing(evaluated, tiny_run, tmp_path, capsys):
    out = tmp_path / "out"
    (tmp_path / "no_archive").mkdir()
    with pytest.raises(FileNotFoundError, match="archive.pt"):
        export_run(tmp_path / "no_archive", out)
    empty = write_run(tmp_path / "empty", GridArchive(low=[0, 0, 0], high=[1, 1, 1]))
    with pytest.raises(ReplayInputError, match="empty"):
        export_run(empty, out)
    failures = write_run(tmp_path / "failures", archive_of(evaluated, slice(3, 4)))
    with pytest.raises(ReplayInputError, match="no successful trajectory"):
        replay_run(failures)
    with pytest.raises(ReplayInputError, match="unknown control mode 'pd_joint_vel'"):
        export_run(tiny_run, out, control_mode="pd_joint_vel")
    with pytest.raises(ReplayInputError, match="unknown observation mode"):
        export_run(tiny_run, out, obs_mode="rgbd")
    with pytest.raises(ReplayInputError, match="unknown replay variant"):
        replay_run(tiny_run, variant="cartesian")
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("x")
    with pytest.raises(FileExistsError, match="not an empty folder"):
        export_run(tiny_run, tmp_path / "taken")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "failures", "no_archive", "taken"], (
        "no staging folder left"
    )

    assert main(["export", str(empty), "--out", str(out)]) == 2
    assert main(["replay", str(tmp_path / "no_archive")]) == 2
    assert "archive.pt" in capsys.readouterr().err
    assert not out.exists()


KILLED_REPLAY = """
import os, signal, sys
import qdtraj_maniskill.uses.replay as replay
real, calls = replay.replay_episode, []
def dies_at_the_second(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return real(*args, **kwargs)
replay.replay_episode = dies_at_the_second
replay.replay_run(sys.argv[1], variant="joint")
"""


def test_replay_resumes_after_a_kill_with_the_uninterrupted_result(tiny_run, tmp_path, monkeypatch):
    import qdtraj_maniskill.uses.replay as replay_module

    killed, straight = tmp_path / "killed", tmp_path / "straight"
    for folder in (killed, straight):
        # The run as it was before any replay: no replay log, no replay entry in its summary.
        shutil.copytree(tiny_run, folder, ignore=shutil.ignore_patterns("replay_*"))
        summary = json.loads((folder / "summary.json").read_text())
        summary.pop("replay", None)
        (folder / "summary.json").write_text(json.dumps(summary))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.run(
        [sys.executable, "-c", KILLED_REPLAY, str(killed)], env=env, capture_output=True, text=True, timeout=600
    )
    assert process.returncode == -signal.SIGKILL, process.stderr[-2000:]
    lines = (killed / "replay_joint.jsonl").read_text().splitlines()
    assert len(lines) == 2, "the header and the one replay finished before the kill"
    assert "replay" not in json.loads((killed / "summary.json").read_text()), "no summary entry before the end"

    calls = []
    real = replay_module.replay_episode
    monkeypatch.setattr(replay_module, "replay_episode", lambda *a, **k: calls.append(1) or real(*a, **k))
    resumed = replay_run(killed, variant="joint")
    assert len(calls) == 2, "only the two replays the killed process did not finish"
    monkeypatch.setattr(replay_module, "replay_episode", real)
    uninterrupted = replay_run(straight, variant="joint")
    assert resumed.to_dict() == uninterrupted.to_dict()
    assert (killed / "replay_joint.jsonl").read_text() == (straight / "replay_joint.jsonl").read_text()
