"""``qdtraj dataset`` on a tiny hand-built suite (two box tasks, floating gripper).

The files are read back through their own readers where they are installed: ManiSkill's
``ManiSkillTrajectoryDataset`` and ``replay_trajectory`` for the ManiSkill files, and
``LeRobotDataset`` (``lerobot``, or the ``lerobot-dataset`` repackaging of its dataset module)
for the LeRobot one; the LeRobot files are also checked against the v3.0 layout with pyarrow.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from mani_skill.trajectory.dataset import ManiSkillTrajectoryDataset

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.uses.dataset import build_dataset, task_text
from qdtraj_maniskill.uses.dataset.selection import candidate_order, kept_indices, next_round
from qdtraj_maniskill.uses.dataset.writers import EPISODE_COLUMNS, flatten_observations, read_h5_tree
from qdtraj_maniskill.uses.replay import GYM_ENV_ID, Recordings
from support.paths import REPO
from support.tiny_runs import make_run

ROBOT = "floating_panda_gripper"
TASKS = ("slider_open", "hinge_close")
OFFSETS = [(2, 0.0), (2, 0.02), (1, 0.03), (2, -0.02), (0, -0.045)]
PER_TASK = 2
REPLAY_TOOL = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory"]


def write_suite(folder: Path, tasks: tuple[str, ...], robot: str = ROBOT) -> Path:
    """A suite folder as ``qdtraj suite`` leaves it: one run folder per task and suite_results.csv
    (with a task that failed to build, which adds nothing)."""
    for task in tasks:
        make_run(folder / task, task, robot, OFFSETS)
    rows = [dict(task=t, robot=robot, status="ok", run_dir=t) for t in tasks]
    rows.append(dict(task="broken", robot=robot, status="build_error", run_dir=""))
    with open(folder / "suite_results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return folder


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    return write_suite(tmp_path_factory.mktemp("suite") / "box", TASKS)


@pytest.fixture(scope="module")
def dataset(suite, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("datasets") / "box"
    report = build_dataset([suite], out, per_task=PER_TASK, jobs=1, command="qdtraj dataset SUITE")
    assert report.tasks == 2 and report.episodes == 2 * PER_TASK and report.resumed_parts == 0
    return out


def fake_recordings(positions: list[list[float]], fitness: list[float]) -> Recordings:
    n = len(positions)
    genotype = torch.zeros(n, 7)
    genotype[:, :3] = torch.tensor(positions)
    return Recordings(
        genotype=genotype, fitness=torch.tensor(fitness), cell_index=torch.zeros(n, 3, dtype=torch.long),
        trajectory=torch.zeros(n, 2, 7), qpos=torch.zeros(n, 2, 2),
    )  # fmt: skip


def test_a_cap_keeps_spread_starts_and_failed_replays_are_replaced_in_order():
    # Best first; a cluster of three near the origin and one far away.
    recordings = fake_recordings([[0, 0, 0], [0.001, 0, 0], [0.002, 0, 0], [0.5, 0, 0]], [1.0, 0.99, 0.98, 0.7])
    order = candidate_order(recordings, min_fitness=None, per_task=2)
    assert order[:2] == [0, 3], "the best, then the farthest start, not the next best in the cluster"
    assert candidate_order(recordings, min_fitness=0.9, per_task=None) == [0, 1, 2]
    assert next_round(order, {}, per_task=2, keep_failures=False) == [0, 3]
    # The far one's replay failed: the next round takes one more of the order.
    outcomes = {0: True, 3: False}
    assert len(next_round(order, outcomes, per_task=2, keep_failures=False)) == 1
    outcomes[order[2]] = True
    assert next_round(order, outcomes, per_task=2, keep_failures=False) == []
    assert kept_indices(order, outcomes, per_task=2) == [0, order[2]]


def test_task_text_is_the_description_or_made_from_the_task(suite):
    from qdtraj_maniskill.runs.layout import load_run

    task = load_run(suite / "slider_open").task
    assert task_text(task) == task.description.strip()
    made = task_text(type(task)(**{**task.__dict__, "description": "", "category": "Microwave",
                                   "moving_link_label": "door"}))  # fmt: skip
    assert made == "open the microwave door"


def test_the_dataset_holds_every_task_in_both_formats_with_its_tags(dataset, suite):
    record = json.loads((dataset / "dataset.json").read_text())
    assert record["complete"] and record["settings"]["per_task"] == PER_TASK
    assert not (dataset / ".parts").exists(), "the parts are removed once the files are written"
    frames = 0
    for task in TASKS:
        h5_path = dataset / "maniskill" / f"{task}.h5"
        data = json.loads(h5_path.with_suffix(".json").read_text())
        assert data["env_info"]["env_id"] == GYM_ENV_ID and len(data["episodes"]) == PER_TASK
        steps = data["env_info"]["max_episode_steps"]
        loaded = ManiSkillTrajectoryDataset(str(h5_path))
        assert len(loaded) == PER_TASK * steps
        frames += len(loaded)
        for episode in data["episodes"]:
            tags = episode["qdtraj"]
            assert tags["task_name"] == task and tags["robot"] == ROBOT and tags["replay_success"]
            assert tags["source_run"] == str((suite / task).resolve()) and len(tags["cell_index"]) == 3
            assert tags["archive_fitness"] >= 0.65 and tags["task_text"]
            assert episode["success"] == bool(episode["qdtraj"]["replay_success"]) or episode["success"]

    root = dataset / "lerobot"
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 2 * PER_TASK
    assert info["total_frames"] == frames, "one frame per replay step"
    assert info["total_tasks"] == 2 and info["robot_type"] == ROBOT
    table = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    assert table.num_rows == frames
    assert table.schema.field("observation.state").type.list_size == info["features"]["observation.state"]["shape"][0]
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["qdtraj/task_name"] for e in episodes] == [t for t in TASKS for _ in range(PER_TASK)]
    assert all(set(EPISODE_COLUMNS) <= set(e) for e in episodes)
    assert episodes[-1]["dataset_to_index"] == frames
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pandas()
    assert sorted(tasks["task_index"]) == [0, 1]

    card = (dataset / "README.md").read_text()
    for needle in (*TASKS, "PartNet-Mobility", "non-commercial", "qdtraj dataset SUITE", "Camera images"):
        assert needle in card, needle


def test_the_lerobot_state_is_the_envs_state_observation(dataset):
    """Frame 0's observation.state is what the replay env returns with obs_mode="state" at the episode's start."""
    data = json.loads((dataset / "maniskill" / f"{TASKS[0]}.json").read_text())
    episode = data["episodes"][0]
    env = gym.make(GYM_ENV_ID, **{**data["env_info"]["env_kwargs"], "obs_mode": "state"})
    try:
        obs, _ = env.reset(**episode["reset_kwargs"])
    finally:
        env.close()
    with h5py.File(dataset / "maniskill" / f"{TASKS[0]}.h5", "r") as f:
        state, names = flatten_observations(read_h5_tree(f["traj_0/obs"]))
    assert names[0].startswith("agent.qpos") and len(names) == state.shape[1]
    table = pq.read_table(dataset / "lerobot" / "data" / "chunk-000" / "file-000.parquet")
    first = np.asarray(table.column("observation.state")[0].as_py(), dtype=np.float32)
    np.testing.assert_allclose(first, state[0], atol=1e-6)
    np.testing.assert_allclose(first, obs.reshape(-1).numpy(), atol=1e-5)


LEROBOT_READER = next((m for m in ("lerobot", "ledataset") if importlib.util.find_spec(m)), None)


@pytest.mark.skipif(
    LEROBOT_READER is None,
    reason="LeRobotDataset is not installed (lerobot 0.6 needs Python >= 3.12 and lerobot 0.4 torch < 2.11; "
    "lerobot-dataset 0.4.4 installs beside this torch, with a torchvision)",
)
def test_lerobot_dataset_reads_it_with_one_frame_per_step(dataset):
    module = f"{LEROBOT_READER}.datasets.lerobot_dataset"
    LeRobotDataset = importlib.import_module(module).LeRobotDataset
    loaded = LeRobotDataset("local/qdtraj", root=dataset / "lerobot")
    record = json.loads((dataset / "dataset.json").read_text())
    assert len(loaded) == record["report"]["frames"] and loaded.num_episodes == 2 * PER_TASK
    assert loaded[0]["task"] == record["report"]["per_task"][0]["task_text"]


@pytest.mark.slow
def test_replay_trajectory_replays_every_task_file(dataset, tmp_path):
    for task in TASKS:
        copy = tmp_path / f"{task}.h5"
        copy.write_bytes((dataset / "maniskill" / f"{task}.h5").read_bytes())
        copy.with_suffix(".json").write_bytes((dataset / "maniskill" / f"{task}.json").read_bytes())
        completed = subprocess.run(
            [*REPLAY_TOOL, "--traj-path", str(copy), "-b", "physx_cpu", "--use-env-states"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert completed.returncode == 0, completed.stderr[-3000:]
        assert re.search(rf"Replayed {PER_TASK} episodes, {PER_TASK}/{PER_TASK}=100\.00%", completed.stdout)


KILLED_BUILD = """
import os, signal, sys
import qdtraj_maniskill.uses.dataset.build as build
import qdtraj_maniskill.uses.dataset.episodes as episodes
real, calls = episodes.replay_episode, []
def dies_at_the_second(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return real(*args, **kwargs)
episodes.replay_episode = dies_at_the_second
build.build_dataset([sys.argv[1]], sys.argv[2], per_task=int(sys.argv[3]), jobs=1, command="qdtraj dataset SUITE")
"""


class Interrupted(BaseException):
    """What a kill amounts to in-process: nothing of the build's own runs after it."""


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_killed_and_restarted_it_ends_identical_to_an_uninterrupted_build(suite, dataset, tmp_path, monkeypatch):
    import qdtraj_maniskill.uses.dataset.build as build_module

    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.run(
        [sys.executable, "-c", KILLED_BUILD, str(suite), str(out), str(PER_TASK)],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert process.returncode == -signal.SIGKILL, process.stderr[-2000:]
    assert not json.loads((out / "dataset.json").read_text())["complete"]
    assert len(list((out / ".parts").glob("*/[0-9]*[0-9]"))) == 1, "the one replay finished before the kill"

    # Restarted, and interrupted again while writing the files (after the ManiSkill ones).
    def dies_writing(*args, **kwargs):
        raise Interrupted

    monkeypatch.setattr(build_module, "write_lerobot", dies_writing)
    with pytest.raises(Interrupted):
        build_dataset([suite], out, per_task=PER_TASK, jobs=1, command="qdtraj dataset SUITE")
    assert len(list((out / ".parts").glob("*/[0-9]*[0-9]"))) == 2 * PER_TASK
    monkeypatch.undo()

    report = build_dataset([suite], out, per_task=PER_TASK, jobs=1, command="qdtraj dataset SUITE")
    assert report.resumed_parts == 2 * PER_TASK, "nothing replayed twice"
    assert files_of(out) == files_of(dataset)
    again = build_dataset([suite], out, per_task=PER_TASK, jobs=1, command="qdtraj dataset SUITE")
    assert again.episodes == report.episodes and files_of(out) == files_of(dataset), "a finished build is left as is"


def test_bad_input_is_one_line_exit_2_and_nothing_written(suite, dataset, tmp_path, capsys):
    def refused(*argv: str) -> str:
        assert main(["dataset", *argv, "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        return err

    (tmp_path / "not_a_run").mkdir()
    out = tmp_path / "out"
    assert "neither a qdtraj run folder nor a suite folder" in refused(str(tmp_path / "not_a_run"), "--out", str(out))
    assert "no such folder" in refused(str(tmp_path / "missing"), "--out", str(out))
    assert not out.exists()

    # Another robot's run beside the suite's: refused for a LeRobot dataset, naming both robots.
    panda = make_run(tmp_path / "panda" / "hinge_open", "hinge_open", "panda", [(2, 0.0)])
    err = refused(str(suite), str(panda), "--out", str(out))
    assert "different robots" in err and "panda" in err and ROBOT in err
    assert not out.exists()

    # Nothing to write is found only after the replays: what the build wrote is taken back.
    assert "no episode to write" in refused(str(suite), "--out", str(out), "--min-fitness", "2", "--jobs", "1")
    assert not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no episode to write" in refused(str(suite), "--out", str(empty), "--min-fitness", "2", "--jobs", "1")
    assert files_of(empty) == {}

    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    assert "not a qdtraj dataset" in refused(str(suite), "--out", str(full))
    assert files_of(full) == {"notes.txt": b"mine"}

    before = files_of(dataset)
    err = refused(str(suite), "--out", str(dataset), "--per-task", "1")
    assert "other settings" in err and "per_task" in err
    assert files_of(dataset) == before


def test_one_maniskill_file_for_every_task(suite, tmp_path):
    out = tmp_path / "single"
    assert main([
        "dataset", str(suite), "--out", str(out), "--format", "maniskill", "--maniskill-layout", "single",
        "--per-task", "1", "--jobs", "1", "--no-progress",
    ]) == 0  # fmt: skip
    assert sorted(p.name for p in (out / "maniskill").iterdir()) == ["trajectory.h5", "trajectory.json"]
    assert not (out / "lerobot").exists()
    data = json.loads((out / "maniskill" / "trajectory.json").read_text())
    assert [e["qdtraj"]["task_name"] for e in data["episodes"]] == list(TASKS)
    assert [e["qdtraj"]["env_kwargs"]["task"] for e in data["episodes"]] == [f"experimental_box:{t}" for t in TASKS]
    assert len(ManiSkillTrajectoryDataset(str(out / "maniskill" / "trajectory.h5"))) == 2 * 48


@pytest.mark.slow
def test_worker_processes_write_the_same_dataset(suite, dataset, tmp_path):
    out = tmp_path / "parallel"
    report = build_dataset([suite], out, per_task=PER_TASK, jobs=2, command="qdtraj dataset SUITE")
    assert report.episodes == 2 * PER_TASK
    assert files_of(out) == files_of(dataset)
