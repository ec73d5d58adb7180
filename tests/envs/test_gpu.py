"""The GPU backend (``physx_cuda``, one env with many sub-scenes), through the public API only.

Marked ``gpu`` and skipped with a reason without a CUDA device. Run them in a process of their
own (``python -m pytest -m gpu tests/envs/test_gpu.py``, as ``scripts/gpu_check.sh`` does): SAPIEN
enables GPU PhysX only before any CPU PhysX code has run in the process, so after the CPU
tests they skip with that reason. CPU references are computed in a spawned worker process
(``Evaluator(num_workers=1)``), and the GPU run is replayed and exported by ``qdtraj`` in
subprocesses, for the same reason.

Tolerances (GPU and CPU PhysX are different solvers; nothing promises equal bits):

* CPU vs GPU, on the handle genotypes: same IK / start-collision / grasp / success flags, fitness
  within :data:`HANDLE_FITNESS_TOLERANCE`; on :data:`NUM_RANDOM` random genotypes around each
  handle: flags agree on at least :data:`MIN_FLAG_AGREEMENT` of them, mean absolute fitness
  difference at most :data:`MEAN_FITNESS_TOLERANCE`.
* History (and neighbour) independence on the GPU: flags equal, fitness and trajectories within
  :data:`HISTORY_TOLERANCE`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from qdtraj_maniskill.assets.box_handles import genotypes_around_handle, handle_genotype
from qdtraj_maniskill.evaluation.evaluator import Evaluator

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(
        not torch.cuda.is_available(),
        reason="needs a CUDA device for physx_cuda (run scripts/gpu_check.sh on a GPU machine)",
    ),
]

NUM_ENVS = 1024
ROBOTS = ("panda", "floating_panda_gripper")
TASKS = ("hinge_close", "hinge_open", "slider_open", "slider_close")
BASELINES = ("where2act", "vatmart")
FLAGS = ("ik_success", "start_collision", "grasp_success", "success")
HANDLE_FITNESS_TOLERANCE = 0.05
NUM_RANDOM = 64
MIN_FLAG_AGREEMENT = 0.9
MEAN_FITNESS_TOLERANCE = 0.05
HISTORY_TOLERANCE = 1e-5

_current: dict = {}


@pytest.fixture(scope="module", autouse=True)
def gpu_physx():
    import sapien

    try:
        if not sapien.physx.is_gpu_enabled():
            sapien.physx.enable_gpu()
    except RuntimeError as error:
        pytest.skip(
            f"GPU PhysX cannot be enabled in this process ({error}): run `python -m pytest -m gpu "
            "tests/envs/test_gpu.py` on its own"
        )
    yield
    _close_current()


def _close_current() -> None:
    if _current:
        _current.pop("evaluator").close()
        _current.clear()


def gpu_evaluator(task: str, robot: str, interaction: str = "adaptive") -> Evaluator:
    """One GPU evaluator at a time (the previous one is closed), reused by consecutive tests."""
    key = (task, robot, interaction)
    if _current.get("key") != key:
        _close_current()
        evaluator = Evaluator(
            f"experimental_box:{task}",
            robot=robot,
            interaction=interaction,
            sim_backend="physx_cuda",
            num_envs=NUM_ENVS,
        )
        _current.update(key=key, evaluator=evaluator)
    return _current["evaluator"]


def cpu_results(task: str, robot: str, genotypes: torch.Tensor, interaction: str = "adaptive"):
    with Evaluator(f"experimental_box:{task}", robot=robot, interaction=interaction, num_workers=1) as cpu:
        return cpu.evaluate(genotypes)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", TASKS)
def test_handle_genotypes_succeed_in_every_sub_scene(task, robot):
    result = gpu_evaluator(task, robot).evaluate(handle_genotype(task).expand(NUM_ENVS, -1))
    assert len(result) == NUM_ENVS
    assert result.ik_success.all() and not result.start_collision.any() and not result.physics_unstable.any()
    assert result.grasp_success.all() and result.success.all(), (
        f"{int(result.success.sum())}/{NUM_ENVS} sub-scenes succeed"
    )


@pytest.mark.parametrize("interaction", BASELINES)
@pytest.mark.parametrize("robot", ROBOTS)
def test_baseline_interactions_on_the_handle_match_the_cpu(robot, interaction):
    """The baselines do not succeed from every handle pose (on the CPU either): each of the
    1,024 sub-scenes must reproduce the CPU's grasp, and the CPU's fitness within tolerance."""
    task = "slider_open"
    genotype = handle_genotype(task)
    expected = cpu_results(task, robot, genotype, interaction)
    result = gpu_evaluator(task, robot, interaction).evaluate(genotype.expand(NUM_ENVS, -1)).to("cpu")
    assert not result.physics_unstable.any()
    assert (result.grasp_success == expected.grasp_success).all()
    assert (result.fitness - expected.fitness).abs().max() <= HANDLE_FITNESS_TOLERANCE


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", ("hinge_close", "slider_open"))
def test_gpu_equals_cpu_within_tolerance(task, robot):
    genotypes = torch.cat([handle_genotype(task), genotypes_around_handle(task, NUM_RANDOM, seed=7)])
    expected = cpu_results(task, robot, genotypes)
    result = gpu_evaluator(task, robot).evaluate(genotypes).to("cpu")
    for flag in FLAGS:
        assert getattr(result, flag)[0] == getattr(expected, flag)[0], f"handle genotype: {flag}"
        agreement = (getattr(result, flag)[1:] == getattr(expected, flag)[1:]).float().mean().item()
        assert agreement >= MIN_FLAG_AGREEMENT, f"{flag}: GPU and CPU agree on {agreement:.0%} of the random genotypes"
    assert abs(result.fitness[0] - expected.fitness[0]) <= HANDLE_FITNESS_TOLERANCE
    assert (result.fitness[1:] - expected.fitness[1:]).abs().mean() <= MEAN_FITNESS_TOLERANCE


@pytest.mark.parametrize("robot", ROBOTS)
def test_history_and_neighbour_independence_on_gpu(robot):
    """A genotype's result does not depend on the batches before it nor on its sub-scene."""
    task = "hinge_open"
    evaluator = gpu_evaluator(task, robot)
    probe = torch.cat([handle_genotype(task), genotypes_around_handle(task, 15, seed=3)])
    others = genotypes_around_handle(task, NUM_ENVS, seed=11)
    reference = evaluator.evaluate(probe).to("cpu")
    evaluator.evaluate(others)  # a full batch of other genotypes in between
    again = evaluator.evaluate(probe).to("cpu")
    shifted = evaluator.evaluate(torch.cat([others[:100], probe])).index(slice(100, None)).to("cpu")
    for result in (again, shifted):
        for flag in FLAGS:
            assert torch.equal(getattr(result, flag), getattr(reference, flag)), flag
        assert torch.allclose(result.fitness, reference.fitness, atol=HISTORY_TOLERANCE, rtol=0)
        assert torch.allclose(result.trajectory, reference.trajectory, atol=HISTORY_TOLERANCE, rtol=0)


def _qdtraj(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "qdtraj_maniskill.cli", *args]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=timeout, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )
    assert done.returncode == 0, f"{' '.join(args)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


def test_gpu_run_replays_and_exports(tmp_path):
    _close_current()  # the run's subprocess gets the GPU to itself
    run_dir = tmp_path / "gpu_run"
    _qdtraj(
        "run", "--task", "experimental_box:slider_open", "--sim-backend", "physx_cuda", "--generations", "4",
        "--batch-size", str(NUM_ENVS), "--checkpoint-every", "2", "--out", str(run_dir), "--no-progress",
    )  # fmt: skip
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["config"]["sim_backend"] == "physx_cuda"
    assert summary["evaluations"] == 4 * NUM_ENVS and summary["final"]["num_successes"] > 0
    _qdtraj("replay", str(run_dir), "--limit", "8", "--no-progress")
    replay = json.loads((run_dir / "summary.json").read_text())["replay"]["joint"]
    expected = min(8, summary["final"]["num_successes"])
    assert replay["replayed"] == expected
    dataset = tmp_path / "dataset"
    _qdtraj("export", str(run_dir), "--out", str(dataset), "--limit", "8", "--no-progress")
    assert (dataset / "trajectory.h5").stat().st_size > 0 and (dataset / "trajectory.json").exists()
    episodes = json.loads((dataset / "trajectory.json").read_text())["episodes"]
    assert len(episodes) == expected
