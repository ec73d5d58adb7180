"""The dataset's files, written from its episode parts (:mod:`.episodes`).

* ManiSkill (``maniskill/``): ``<task>.h5`` + ``<task>.json`` per task (``layout="per-task"``), or
  ``trajectory.h5`` + ``trajectory.json`` for all (``layout="single"``), as ``qdtraj export``
  writes them: ManiSkill's ``replay_trajectory`` and ``ManiSkillTrajectoryDataset`` read them.
  ``replay_trajectory`` builds one env per file from its ``env_info``, so it replays a
  per-task file; in a single file over several tasks, ``env_info`` is the first task's and
  each episode's ``qdtraj.env_kwargs`` names its own env.
* LeRobot v3.0 (``lerobot/``): ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``,
  ``meta/episodes/chunk-000/file-000.parquet`` (one row per episode, with the ``qdtraj/...``
  columns of :data:`EPISODE_COLUMNS`) and ``data/chunk-000/file-000.parquet`` (one row per
  control step: ``observation.state``, ``action``, ``timestamp``, ``frame_index``,
  ``episode_index``, ``index``, ``task_index``), the layout ``LeRobotDataset`` reads. Frame
  ``t`` pairs the observation before step ``t`` with its action, so an episode has as many
  frames as its replay has steps. ``observation.state`` is the env's state observation
  flattened in its own order (robot ``qpos``, ``qvel``, the TCP pose in the object frame, the
  task joint's position and target): what the env returns with ``obs_mode="state"``.

Every file is written under a temporary name and renamed into place, and the same parts give
the same bytes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from qdtraj_maniskill.uses.export import TRAJECTORY_NAME
from qdtraj_maniskill.uses.replay import GYM_ENV_ID

MANISKILL_DIR = "maniskill"
LEROBOT_DIR = "lerobot"
LEROBOT_CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
EPISODE_COLUMNS = (
    "qdtraj/task_name",
    "qdtraj/object_id",
    "qdtraj/robot",
    "qdtraj/control_mode",
    "qdtraj/archive_fitness",
    "qdtraj/replay_fitness",
    "qdtraj/replay_success",
    "qdtraj/source_run",
    "qdtraj/cell_index",
    "qdtraj/genotype",
)
"""Per-episode columns of the LeRobot episodes table beyond LeRobot's own."""


@dataclass(frozen=True)
class DatasetEpisode:
    """One episode of the dataset, in the order it is written.

    Attributes:
        part: its part folder.
        task_name: the task's name; ``task_text``: what it asks, in words.
        object_id: the object's name (the PartNet id).
        robot: the robot uid; ``control_mode``: the actions'.
        source_run: the run folder it was replayed from.
        outcome: the part's ``outcome.json`` (genotype, cell, fitness, replay result).
        env_kwargs: ``gym.make`` kwargs of its replay env.
    """

    part: Path
    task_name: str
    task_text: str
    object_id: str
    robot: str
    control_mode: str
    source_run: str
    outcome: dict
    env_kwargs: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        """The ``qdtraj`` entry of its episode in the ManiSkill json."""
        return {
            "task_name": self.task_name,
            "task_text": self.task_text,
            "object_id": self.object_id,
            "robot": self.robot,
            "source_run": self.source_run,
            "genotype": self.outcome["genotype"],
            "cell_index": self.outcome["cell_index"],
            "archive_fitness": self.outcome["archive_fitness"],
            "replay_fitness": self.outcome["replay_fitness"],
            "replay_success": self.outcome["replay_success"],
        }


def _replace_into(tmp: Path, final: Path) -> None:
    os.replace(tmp, final)


def write_maniskill(episodes: Sequence[DatasetEpisode], out: Path, *, layout: str, source_desc: str) -> list[Path]:
    """Writes the ManiSkill files of ``episodes`` into ``out/maniskill``; returns the ``.h5`` paths."""
    folder = out / MANISKILL_DIR
    folder.mkdir(exist_ok=True)
    groups: dict[str, list[DatasetEpisode]] = {}
    for episode in episodes:
        groups.setdefault(TRAJECTORY_NAME if layout == "single" else episode.task_name, []).append(episode)
    written = []
    for name, members in groups.items():
        h5_path, json_path = folder / f"{name}.h5", folder / f"{name}.json"
        tmp_h5, tmp_json = h5_path.with_name(f".{h5_path.name}.tmp"), json_path.with_name(f".{json_path.name}.tmp")
        first = json.loads((members[0].part / f"{TRAJECTORY_NAME}.json").read_text(encoding="utf-8"))
        data = {
            "env_info": {**first["env_info"], "env_id": GYM_ENV_ID},
            "commit_info": first.get("commit_info"),
            "source_type": first.get("source_type"),
            "source_desc": source_desc,
            "episodes": [],
        }
        with h5py.File(tmp_h5, "w", track_order=True) as target:
            for i, episode in enumerate(members):
                with h5py.File(episode.part / f"{TRAJECTORY_NAME}.h5", "r") as source:
                    source.copy(source["traj_0"], target, name=f"traj_{i}")
                part_json = json.loads((episode.part / f"{TRAJECTORY_NAME}.json").read_text(encoding="utf-8"))
                entry = {**part_json["episodes"][0], "episode_id": i}
                entry["qdtraj"] = {**episode.metadata(), "env_kwargs": part_json["env_info"]["env_kwargs"]}
                data["episodes"].append(entry)
        data["qdtraj"] = {
            "tasks": sorted({e.task_name for e in members}),
            "robots": sorted({e.robot for e in members}),
            "episodes": len(members),
        }
        tmp_json.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        _replace_into(tmp_h5, h5_path)
        _replace_into(tmp_json, json_path)
        written.append(h5_path)
    return written


def read_h5_tree(group: h5py.Group) -> dict:
    """An h5 group as nested dicts of arrays, in the group's order."""
    return {key: read_h5_tree(value) if isinstance(value, h5py.Group) else value[()] for key, value in group.items()}


def flatten_observations(obs: dict | np.ndarray, prefix: str = "") -> tuple[np.ndarray, list[str]]:
    """``[T, D]`` float32 state from a (nested) observation, in its order, and the names of its ``D`` columns."""
    if not isinstance(obs, dict):
        array = np.asarray(obs, dtype=np.float32)
        array = array.reshape(len(array), -1)
        name = prefix or "state"
        return array, [f"{name}.{j}" for j in range(array.shape[1])] if array.shape[1] > 1 else [name]
    columns, names = [], []
    for key, value in obs.items():
        array, keys = flatten_observations(value, f"{prefix}.{key}" if prefix else key)
        columns.append(array)
        names += keys
    return np.concatenate(columns, axis=1), names


def episode_arrays(part: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(state [T, D], actions [T, A], state names)`` of one part: the observation before each step."""
    with h5py.File(part / f"{TRAJECTORY_NAME}.h5", "r") as source:
        trajectory = source["traj_0"]
        actions = np.asarray(trajectory["actions"][()], dtype=np.float32)
        obs = read_h5_tree(trajectory["obs"]) if isinstance(trajectory["obs"], h5py.Group) else trajectory["obs"][()]
    state, names = flatten_observations(obs)
    return state[: len(actions)], actions, names


def _stats(values: np.ndarray) -> dict:
    """LeRobot's per-feature statistics of ``[N, D]`` values."""
    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    stats = {
        "min": values.min(0),
        "max": values.max(0),
        "mean": values.mean(0),
        "std": values.std(0),
        "count": np.array([len(values)]),
    }
    for q in (1, 10, 50, 90, 99):
        stats[f"q{q:02d}"] = np.quantile(values, q / 100, axis=0)
    return {k: v.tolist() for k, v in stats.items()}


def write_lerobot(episodes: Sequence[DatasetEpisode], out: Path, *, robot_type: str) -> Path:
    """Writes the LeRobot v3.0 dataset of ``episodes`` into ``out/lerobot``; returns that folder.

    The caller has checked that every episode has the same robot and control mode."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = out / LEROBOT_DIR
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    fps = int(episodes[0].outcome["control_freq"])
    tasks: dict[str, int] = {}
    states, actions, frame_cols, episode_rows = [], [], {k: [] for k in ("timestamp", "frame_index", "episode_index",
                                                                            "index", "task_index")}, []  # fmt: skip
    names: list[str] = []
    start = 0
    for i, episode in enumerate(episodes):
        state, action, names = episode_arrays(episode.part)
        steps = len(action)
        task_index = tasks.setdefault(episode.task_text, len(tasks))
        states.append(state)
        actions.append(action)
        columns = {
            "timestamp": np.arange(steps, dtype=np.float32) / fps,
            "frame_index": np.arange(steps, dtype=np.int64),
            "episode_index": np.full(steps, i, dtype=np.int64),
            "index": np.arange(start, start + steps, dtype=np.int64),
            "task_index": np.full(steps, task_index, dtype=np.int64),
        }
        for key, value in columns.items():
            frame_cols[key].append(value)
        row = {
            "episode_index": i,
            "tasks": [episode.task_text],
            "length": steps,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + steps,
        }
        for key, value in (("observation.state", state), ("action", action), *columns.items()):
            row.update({f"stats/{key}/{stat}": v for stat, v in _stats(value).items()})
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        metadata = episode.metadata()
        row.update({
            "qdtraj/task_name": episode.task_name,
            "qdtraj/object_id": episode.object_id,
            "qdtraj/robot": episode.robot,
            "qdtraj/control_mode": episode.control_mode,
            "qdtraj/archive_fitness": metadata["archive_fitness"],
            "qdtraj/replay_fitness": metadata["replay_fitness"],
            "qdtraj/replay_success": metadata["replay_success"],
            "qdtraj/source_run": episode.source_run,
            "qdtraj/cell_index": list(metadata["cell_index"]),
            "qdtraj/genotype": list(metadata["genotype"]),
        })  # fmt: skip
        episode_rows.append(row)
        start += steps
    state_all, action_all = np.concatenate(states), np.concatenate(actions)
    frames = {key: np.concatenate(value) for key, value in frame_cols.items()}

    def fixed_list(values: np.ndarray) -> pa.FixedSizeListArray:
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), type=pa.float32()), values.shape[1])

    table = pa.table({
        "observation.state": fixed_list(state_all),
        "action": fixed_list(action_all),
        "timestamp": pa.array(frames["timestamp"], type=pa.float32()),
        **{key: pa.array(frames[key], type=pa.int64()) for key in ("frame_index", "episode_index", "index",
                                                                   "task_index")},
    })  # fmt: skip
    _write_parquet(pq, table, root / "data" / "chunk-000" / "file-000.parquet")
    _write_parquet(
        pq, pa.Table.from_pylist(episode_rows), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    )
    tasks_frame = pd.DataFrame({"task_index": list(tasks.values())}, index=list(tasks))
    _write_parquet(pq, pa.Table.from_pandas(tasks_frame, preserve_index=True), root / "meta" / "tasks.parquet")

    scalar = {"dtype": None, "shape": [1], "names": None}
    features = {
        "observation.state": {"dtype": "float32", "shape": [state_all.shape[1]], "names": names},
        "action": {"dtype": "float32", "shape": [action_all.shape[1]], "names": None},
        "timestamp": {**scalar, "dtype": "float32"},
        **{key: {**scalar, "dtype": "int64"} for key in ("frame_index", "episode_index", "index", "task_index")},
    }
    info = {
        "codebase_version": LEROBOT_CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(episodes),
        "total_frames": int(len(state_all)),
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": features,
    }
    stats = {"observation.state": _stats(state_all), "action": _stats(action_all)}
    stats.update({key: _stats(value) for key, value in frames.items()})
    _write_text(root / "meta" / "stats.json", json.dumps(stats, indent=4) + "\n")
    _write_text(root / "meta" / "info.json", json.dumps(info, indent=4) + "\n")
    return root


def _write_parquet(pq, table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    _replace_into(tmp, path)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    _replace_into(tmp, path)
