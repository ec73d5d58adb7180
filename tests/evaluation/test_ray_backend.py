"""The Ray evaluation backend on a local Ray instance (``ray.init(num_cpus=2)``, one per module).

A short QDTraj run through ``qdtraj run --ray`` must leave the archive and history a local run
(worker processes) leaves, bit for bit; so must a run in which an actor process is killed while
it holds a shard (the shard is evaluated again on the other actor and the run says so).
"""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import pytest
import torch

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.evaluation.evaluator import Evaluator, EvaluatorSettingsError
from qdtraj_maniskill.experiments.batch import read_summary
from qdtraj_maniskill.experiments.run import ARCHIVE_FILE, HISTORY_FILE, RunConfig, make_evaluator, run_qd
from qdtraj_maniskill.qd.archive import GridArchive
from support.ray_start import with_retries

ray = pytest.importorskip("ray", reason="the Ray backend needs the [ray] extra")

RUN = dict(task="experimental_box:hinge_close", generations=3, batch_size=31, seed=3, num_workers=2, checkpoint_every=1)
KILL_IN_GENERATION = 2
KILL_AFTER_S = 0.02  # the shard of 16 genotypes takes far longer, so the actor dies holding it
# 31 rows: uneven shards (16 and 15) that must come back in batch order.


@pytest.fixture(scope="module")
def ray_session():
    with_retries(lambda: ray.init(num_cpus=2, include_dashboard=False, configure_logging=False), ray.shutdown)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "run"
    run_qd(RunConfig(**RUN, out=str(out)), progress=False)
    return out


def assert_same(left, right, where: str = "archive") -> None:
    assert type(left) is type(right), where
    if isinstance(left, torch.Tensor):
        assert left.dtype == right.dtype and torch.equal(left, right), where
    elif isinstance(left, dict):
        assert left.keys() == right.keys(), where
        for key in left:
            assert_same(left[key], right[key], f"{where}.{key}")
    else:
        assert left == right, where


def assert_same_archive(a: Path, b: Path) -> None:
    left, right = GridArchive.load(a / ARCHIVE_FILE), GridArchive.load(b / ARCHIVE_FILE)
    assert len(left) > 0  # elites with their trajectories: not a comparison of two empty grids
    assert_same(left.state_dict(), right.state_dict())


def history_rows(run_dir: Path) -> list[list[str]]:
    """history.csv without its timing columns (wall and evaluation times differ between runs)."""
    lines = (run_dir / HISTORY_FILE).read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.endswith("_s")]
    return [[line.split(",")[i] for i in keep] for line in lines]


def test_bad_backend_settings_are_named_before_anything_starts():
    with pytest.raises(EvaluatorSettingsError, match="backend must be one of"):
        Evaluator("experimental_box:hinge_close", backend="dask")
    with pytest.raises(QDTrajError, match="needs backend='ray'"):
        Evaluator("experimental_box:hinge_close", ray_address="auto")


@pytest.mark.slow  # minutes on the 2-core CI machine (Ray start-up, real simulator): -m slow
def test_cli_run_with_ray_leaves_the_local_archive(ray_session, local_run, tmp_path):
    out = tmp_path / "ray"
    flags = [
        "--task",
        RUN["task"],
        "--generations",
        "3",
        "--batch-size",
        "31",
        "--seed",
        "3",
        "--num-workers",
        "2",
        "--checkpoint-every",
        "1",
    ]
    assert main(["run", *flags, "--out", str(out), "--no-progress", "--ray"]) == 0
    assert_same_archive(local_run, out)
    assert history_rows(local_run) == history_rows(out)
    summary = read_summary(out)
    assert summary["ray_recoveries"] == [] and "ray_recoveries" not in read_summary(local_run)


class KillingEvaluator:
    """A Ray evaluator that SIGKILLs one actor's process while it evaluates generation ``kill_in``."""

    def __init__(self, evaluator: Evaluator, kill_in: int):
        self._evaluator, self._kill_in, self.calls = evaluator, kill_in, 0
        self.killed_pid = None

    def evaluate(self, genotypes):
        self.calls += 1
        if self.calls == self._kill_in:
            self.killed_pid = ray.get(self._evaluator.ray_pool.actors[0].pid.remote())
            threading.Timer(KILL_AFTER_S, os.kill, (self.killed_pid, signal.SIGKILL)).start()
        return self._evaluator.evaluate(genotypes)

    def __getattr__(self, name):
        return getattr(self._evaluator, name)


@pytest.mark.slow  # minutes on the 2-core CI machine (Ray start-up, real simulator): -m slow
def test_actor_killed_mid_generation_leaves_the_unkilled_archive(ray_session, local_run, tmp_path):
    out = tmp_path / "killed"
    wrappers = []

    def factory(config):
        wrappers.append(KillingEvaluator(make_evaluator(config, backend="ray"), kill_in=KILL_IN_GENERATION))
        return wrappers[-1]

    with pytest.warns(RuntimeWarning, match="died holding 16 genotypes of batch 1"):
        result = run_qd(RunConfig(**RUN, out=str(out)), evaluator_factory=factory, progress=False)
    assert wrappers[0].killed_pid is not None
    assert_same_archive(local_run, out)
    assert history_rows(local_run) == history_rows(out)
    assert result.summary["evaluations"] == RUN["generations"] * RUN["batch_size"]  # none lost, none twice
    (recovery,) = result.summary["ray_recoveries"]
    assert recovery["batch"] == KILL_IN_GENERATION - 1 and recovery["rows"] == 16
    assert recovery["lost_actor"] != recovery["rerun_actor"]
