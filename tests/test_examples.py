"""The scripts in examples/ run as a newcomer runs them (a subprocess each, small budgets)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.qd.archive import GridArchive
from support.paths import EXAMPLES
from support.tiny_runs import make_run


def run_example(name: str, *args: str, cwd: Path) -> str:
    completed = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )
    assert completed.returncode == 0, f"{name} failed:\n{completed.stdout[-3000:]}\n{completed.stderr[-3000:]}"
    return completed.stdout


@pytest.fixture(scope="module")
def door_run(tmp_path_factory) -> Path:
    """Three panda elites of the box door (Gamma_1), two of them successful."""
    return make_run(tmp_path_factory.mktemp("runs") / "door", "hinge_close", "panda", [(2, 0.0), (2, 0.02), (2, -0.02)])


def test_every_example_is_tested():
    tested = {
        "evaluate_genotypes.py",
        "map_elites_own_urdf.py",
        "pick_trajectories.py",
        "deploy_query.py",
        "export_and_replay.py",
        "train_bc.py",
        "train_multitask_bc.py",
    }
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_evaluate_genotypes(tmp_path):
    out = run_example("evaluate_genotypes.py", cwd=tmp_path)
    lines = [line for line in out.splitlines() if line.startswith("genotype")]
    assert len(lines) == 4 and "success True" in lines[0], "the handle genotype closes the door"


def test_map_elites_on_own_urdf(tmp_path):
    out = run_example(
        "map_elites_own_urdf.py",
        "--generations",
        "2",
        "--batch-size",
        "8",
        "--out",
        str(tmp_path / "lid"),
        cwd=tmp_path,
    )
    assert out.count("generation ") == 2 and (tmp_path / "lid" / "archive.pt").is_file()


def test_pick_trajectories(door_run, tmp_path):
    out = run_example("pick_trajectories.py", str(door_run), cwd=tmp_path)
    # The figures come from the archive the simulator filled here: compare with it, not with literals.
    frame = GridArchive.load(door_run / "archive.pt").as_dataframe()
    grasping, successful = int(frame["grasp"].sum()), int((frame["fitness"] >= SUCCESS_THRESHOLD).sum())
    assert f"{len(frame)} elites, {grasping} grasping, {successful} successful" in out
    assert successful >= 1
    best = GridArchive.load(door_run / "archive.pt").best(3).fitness.tolist()
    assert f"best 3: fitness {best}" in out


def test_deploy_query(door_run, tmp_path):
    out = run_example("deploy_query.py", str(door_run), str(tmp_path / "deploy"), cwd=tmp_path)
    assert "feasible" in out
    if "nothing feasible" not in out:
        assert (tmp_path / "deploy" / "trajectories.npz").is_file()


def test_export_and_replay(door_run, tmp_path):
    out = run_example("export_and_replay.py", str(door_run), str(tmp_path / "dataset"), "--limit", "2", cwd=tmp_path)
    assert "2 episodes" in out and (tmp_path / "dataset" / "trajectory.h5").is_file()


def test_train_bc_reduced_budget(door_run, tmp_path):
    out = run_example(
        "train_bc.py", str(door_run), "--out", str(tmp_path / "bc"), "--steps", "30", "--held-out", "0.34", cwd=tmp_path
    )
    results = json.loads((tmp_path / "bc" / "bc_results.json").read_text())
    assert results["held_out"] >= 1 and results["train_episodes"] >= 1 and "diverse:" in out and "narrow:" in out
    for name in ("diverse", "narrow"):
        assert 0.0 <= results[name]["success_rate"] <= 1.0


def test_train_multitask_bc_reduced_budget(tmp_path):
    from qdtraj_maniskill.uses.dataset import build_dataset

    offsets = [(2, 0.0), (2, 0.02), (1, 0.03), (2, -0.02)]
    runs = [
        make_run(tmp_path / "runs" / t, t, "floating_panda_gripper", offsets) for t in ("slider_open", "hinge_close")
    ]
    build_dataset(runs, tmp_path / "dataset", formats=("maniskill",), per_task=3, jobs=1)
    out = run_example(
        "train_multitask_bc.py", str(tmp_path / "dataset"), "--out", str(tmp_path / "bc"), "--steps", "20",
        "--held-out", "0.34", cwd=tmp_path,
    )  # fmt: skip
    results = json.loads((tmp_path / "bc" / "multitask_bc_results.json").read_text())
    assert set(results["tasks"]) == {"slider_open", "hinge_close"} and "mean held-out success multi-task" in out
    for task in results["tasks"].values():
        assert task["held_out"] == 1 and task["train_episodes"] == 2
        assert 0.0 <= task["multi_task_success"] <= 1.0 and 0.0 <= task["single_task_success"] <= 1.0
