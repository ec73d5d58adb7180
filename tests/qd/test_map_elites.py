"""The MAP-Elites loop, checkpoints, ``run_qd`` and ``qdtraj run``, with the fake evaluator."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
from matplotlib.image import imread

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.experiments.run import ConfigError, RunConfig, run_qd
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.checkpoint import PeriodicCheckpoint, load_checkpoint, resume
from qdtraj_maniskill.qd.map_elites import EvaluatorContractError, MapElites, archive_for
from qdtraj_maniskill.qd.metrics import HISTORY_COLUMNS, HistoryCsv, history_dataframe
from qdtraj_maniskill.qd.mutation import Mutation
from qdtraj_maniskill.qd.selection import make_selection
from qdtraj_maniskill.qd.settings import DEFAULT_PARENT_FRACTION
from support.fake_evaluator import NUM_STEPS, FakeEvaluator, fake_factory
from support.paths import REPO

OUTPUT_FILES = (
    "archive.pt",
    "history.csv",
    "summary.json",
    "config.yaml",
    "checkpoint.pt",
    "archive_3d.png",
    "filling_curve.png",
)


def make_algorithm(
    selection: str = "explore", seed: int = 0, batch_size: int = 32, evaluator=None, open_cell_retries: int = 3
) -> MapElites:
    evaluator = evaluator or FakeEvaluator()
    low, high = evaluator.search_region()
    return MapElites(
        evaluator=evaluator,
        archive=archive_for(evaluator),
        selection=make_selection(selection, low=low, high=high),
        mutation=Mutation(low=low, high=high),
        batch_size=batch_size,
        seed=seed,
        open_cell_retries=open_cell_retries,
    )


def archive_tensors(archive: GridArchive) -> dict[str, torch.Tensor]:
    elites = archive.elites
    tensors = {
        name: getattr(elites, name) for name in ("cell_id", "genotype", "fitness", "grasp", "generation", "trajectory")
    }
    tensors.update({f"extra.{name}": values for name, values in elites.extra.items()})
    return tensors


def assert_same_archive(a: GridArchive, b: GridArchive) -> None:
    ta, tb = archive_tensors(a), archive_tensors(b)
    assert ta.keys() == tb.keys()
    for name in ta:
        assert torch.equal(ta[name], tb[name]), name


def test_step_runs_one_generation():
    algorithm = make_algorithm()
    first = algorithm.step()
    assert (first.generation, first.evaluations, first.batch_parents) == (0, 32, 0)
    assert algorithm.generation == 1 and algorithm.evaluator.calls == 1
    assert first.batch_new_cells == algorithm.archive.num_elites
    second = algorithm.step()
    assert (second.generation, second.evaluations) == (1, 64)
    parents = math.floor(32 * DEFAULT_PARENT_FRACTION)  # three quarters of the batch of 32
    assert second.batch_parents == (parents if first.archive.num_grasps else 0)
    assert second.wall_time_s >= first.wall_time_s
    elites = algorithm.archive.elites
    assert elites.trajectory.shape[1:] == (NUM_STEPS + 1, 7)
    assert set(elites.extra) == {"detach_step", "joint_pos", "qpos"}


def test_explore_beats_random_on_the_fake_task():
    explore, random = make_algorithm("explore"), make_algorithm("random")
    explore.run(15)
    random.run(15)
    assert explore.history[-1].archive.num_successes > random.history[-1].archive.num_successes
    assert random.history[-1].batch_parents == 0


def closed_children(algorithm: MapElites) -> tuple[int, int]:
    """``(children in a solved cell, children sharing a cell with an earlier child)`` of one ``ask``."""
    elites = algorithm.archive.elites
    genotypes, num_parents = algorithm.ask()
    cells = algorithm.archive.cell_ids(genotypes[:num_parents, :3])
    return int(torch.isin(cells, elites.cell_id[elites.success]).sum()), num_parents - cells.unique().numel()


def test_children_are_drawn_again_out_of_solved_and_shared_cells():
    grown = make_algorithm(batch_size=64)
    grown.run(6)
    state = grown.state_dict()
    paper, aimed = make_algorithm(batch_size=64, open_cell_retries=0), make_algorithm(batch_size=64)
    paper.load_state_dict(state)
    aimed.load_state_dict(state)
    in_solved, shared = closed_children(paper)
    assert in_solved > 10 and shared > 0, "the fake task's archive should crowd the paper's children"
    aimed_in_solved, aimed_shared = closed_children(aimed)
    assert aimed_in_solved < in_solved / 3 and aimed_shared < shared


def test_without_retries_a_child_is_the_papers_mutation_of_its_parent():
    algorithm = make_algorithm(open_cell_retries=0)
    algorithm.run(3)
    generator_state = algorithm.generator.get_state()
    genotypes, num_parents = algorithm.ask()
    algorithm.generator.set_state(generator_state)
    selection = algorithm.selection.select(algorithm.archive, algorithm.batch_size, generator=algorithm.generator)
    children = algorithm.mutation.mutate(selection.genotypes[selection.is_parent], generator=algorithm.generator)
    assert num_parents and torch.equal(genotypes[:num_parents], children)


def test_children_aimed_at_open_cells_find_more_successes():
    paper, aimed = make_algorithm(open_cell_retries=0), make_algorithm()
    paper.run(12)
    aimed.run(12)
    assert aimed.history[-1].archive.num_successes > paper.history[-1].archive.num_successes


def test_state_dict_round_trip_continues_exactly():
    straight = make_algorithm(seed=3)
    straight.run(6)
    first = make_algorithm(seed=3)
    first.run(3)
    state = first.state_dict()
    second = make_algorithm(seed=99)  # its own seed is replaced by the saved generator state
    second.load_state_dict(state)
    second.run(3)
    assert_same_archive(second.archive, straight.archive)
    assert [m.archive.num_successes for m in second.history] == [m.archive.num_successes for m in straight.history]


def test_a_shuffling_evaluator_is_caught():
    class Shuffling(FakeEvaluator):
        def evaluate(self, genotypes: torch.Tensor) -> EvaluationResult:
            result = super().evaluate(genotypes)
            return result.index(torch.arange(len(result)).flip(0))

    with pytest.raises(EvaluatorContractError, match="out of order"):
        make_algorithm(evaluator=Shuffling()).step()


def test_periodic_checkpoint_and_resume(tmp_path):
    path = tmp_path / "checkpoint.pt"
    algorithm = make_algorithm(seed=1)
    algorithm.run(5, callback=PeriodicCheckpoint(path=path, every=2, config={"seed": 1}))
    checkpoint = load_checkpoint(path)
    assert checkpoint.generation == 4 and checkpoint.config == {"seed": 1}
    restored = make_algorithm(seed=1)
    resume(restored, path)
    assert restored.generation == 4 and len(restored.history) == 4
    restored.run(1)
    assert_same_archive(restored.archive, algorithm.archive)


def test_history_csv_appends_what_a_whole_rewrite_writes(tmp_path):
    algorithm = make_algorithm()
    for _ in range(4):
        algorithm.step()
    path = tmp_path / "history.csv"
    path.write_text("stale rows of an interrupted session\n")
    csv = HistoryCsv(path, algorithm.history[:2])  # a resumed run: rewritten from its checkpoint
    assert path.read_text() == history_dataframe(algorithm.history[:2]).to_csv(index=False)
    for metrics in algorithm.history[2:]:
        csv.append(metrics)
    assert path.read_text() == history_dataframe(algorithm.history).to_csv(index=False)
    pd.testing.assert_frame_equal(pd.read_csv(path), history_dataframe(algorithm.history), check_dtype=False)


def test_run_config_yaml_round_trip(tmp_path):
    config = RunConfig(
        task="fake:handle", generations=3, batch_size=8, selection="success", seed=4, out=str(tmp_path), num_workers=2
    )
    assert RunConfig.from_yaml(config.to_yaml()) == config
    assert RunConfig.from_yaml(RunConfig().to_yaml()) == RunConfig()
    with pytest.raises(ConfigError, match="unknown"):
        RunConfig.from_dict({"generation": 3})
    with pytest.raises(ConfigError, match="selection"):
        RunConfig(selection="greedy")
    with pytest.raises(ConfigError, match="batch_size"):
        RunConfig(batch_size=0)


def check_outputs(out: Path, generations: int, batch_size: int) -> None:
    for name in OUTPUT_FILES:
        assert (out / name).is_file(), name
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    archive = GridArchive.load(out / "archive.pt")
    history = pd.read_csv(out / "history.csv")
    assert list(history.columns) == list(HISTORY_COLUMNS)
    assert history["generation"].tolist() == list(range(generations))
    assert history["evaluations"].iloc[-1] == generations * batch_size
    summary = json.loads((out / "summary.json").read_text())
    assert summary["evaluations"] == generations * batch_size and summary["generations"] == generations
    assert summary["final"] == archive.stats().to_dict()
    assert summary["final"]["num_successes"] == history["num_successes"].iloc[-1]
    assert summary["evaluations_per_second"] > 0
    assert RunConfig.load_yaml(out / "config.yaml") == RunConfig.from_dict(summary["config"])
    assert load_checkpoint(out / "checkpoint.pt").generation == generations
    for name in ("archive_3d.png", "filling_curve.png"):
        image = imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_cli_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    argv = [
        "run",
        "--task",
        "fake:handle",
        "--generations",
        "3",
        "--batch-size",
        "16",
        "--seed",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv, evaluator_factory=fake_factory) == 0
    assert "3 generations, 48 evaluations" in capsys.readouterr().out
    check_outputs(out, 3, 16)
    assert RunConfig.load_yaml(out / "config.yaml").seed == 2
    # A second fresh run into the same folder is refused rather than overwriting it.
    assert main(argv, evaluator_factory=fake_factory) == 2
    # Resuming with a changed setting that alters results is refused too.
    assert main(["run", "--resume", str(out), "--seed", "3", "--no-progress"], evaluator_factory=fake_factory) == 2
    # Extending the run is allowed.
    assert (
        main(["run", "--resume", str(out), "--generations", "4", "--no-progress"], evaluator_factory=fake_factory) == 0
    )
    check_outputs(out, 4, 16)


def test_cli_flags_override_a_config_file(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text(
        RunConfig(task="fake:handle", batch_size=8, selection="success", out=str(tmp_path / "ignored")).to_yaml()
    )
    out = tmp_path / "run"
    assert (
        main(
            ["run", "--config", str(base), "--generations", "2", "--out", str(out), "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 0
    )
    used = RunConfig.load_yaml(out / "config.yaml")
    assert (used.batch_size, used.selection, used.generations, used.out) == (8, "success", 2, str(out))


def test_run_qd_closes_the_evaluator(tmp_path):
    evaluators = []

    def factory(config):
        evaluators.append(FakeEvaluator(task_ref=config.task))
        return evaluators[-1]

    result = run_qd(
        RunConfig(task="fake:handle", generations=2, batch_size=8, out=str(tmp_path / "r")),
        evaluator_factory=factory,
        progress=False,
    )
    assert evaluators[0].closed and result.resumed_from is None and len(result.history) == 2


def run_fake_cli(args: list[str], delay_s: float) -> subprocess.Popen:
    env = {**os.environ, "FAKE_EVALUATOR_DELAY_S": str(delay_s), "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, str(REPO / "tests" / "support" / "fake_cli.py"), "run", *args],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip


def test_sigkilled_run_resumes_to_the_uninterrupted_archive(tmp_path):
    common = [
        "--task",
        "fake:handle",
        "--generations",
        "12",
        "--batch-size",
        "24",
        "--seed",
        "5",
        "--checkpoint-every",
        "3",
        "--no-progress",
    ]
    killed = tmp_path / "killed"
    process = run_fake_cli([*common, "--out", str(killed)], delay_s=0.25)
    checkpoint = killed / "checkpoint.pt"
    deadline = time.monotonic() + 60
    try:
        while not checkpoint.exists():
            assert process.poll() is None, process.communicate()[1].decode()[-2000:]
            assert time.monotonic() < deadline, "no checkpoint within 60 s"
            time.sleep(0.02)
        # Mid-way: after the checkpoint of generation 3, while generation 4 is being evaluated.
        time.sleep(0.1)
        assert process.poll() is None, "the run ended before it could be killed"
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.kill()
        process.communicate()
    assert process.returncode == -signal.SIGKILL
    assert not (killed / "archive.pt").exists()
    done_when_killed = load_checkpoint(checkpoint).generation
    assert 3 <= done_when_killed < 12

    assert main(["run", "--resume", str(killed), "--no-progress"], evaluator_factory=fake_factory) == 0
    straight = tmp_path / "straight"
    assert main(["run", *common, "--out", str(straight)], evaluator_factory=fake_factory) == 0
    assert_same_archive(GridArchive.load(killed / "archive.pt"), GridArchive.load(straight / "archive.pt"))
    resumed_history, straight_history = pd.read_csv(killed / "history.csv"), pd.read_csv(straight / "history.csv")
    timing = ["generation_time_s", "evaluation_time_s", "wall_time_s"]
    pd.testing.assert_frame_equal(resumed_history.drop(columns=timing), straight_history.drop(columns=timing))
    assert json.loads((killed / "summary.json").read_text())["resumed_from_generation"] == done_when_killed


def test_run_qd_with_the_simulation_evaluator(tmp_path):
    # Small enough for every test run: 2 generations of 4 genotypes, in this process.
    out = tmp_path / "sim"
    config = RunConfig(
        task="experimental_box:hinge_close",
        generations=2,
        batch_size=4,
        num_workers=0,
        checkpoint_every=1,
        out=str(out),
    )
    result = run_qd(config, progress=False)
    check_outputs(out, 2, 4)
    archive = result.archive
    assert archive.trajectory_shape == (NUM_STEPS + 1, 7)  # the real schedule's T, as the fake evaluator's
    assert set(archive.extra_fields) == {"detach_step", "joint_pos", "qpos"}
    assert archive.extra_fields["qpos"][0] == (NUM_STEPS + 1, 9)  # the panda's 7 arm + 2 finger joints
    assert 1 <= archive.num_elites <= 8 and result.history[-1].evaluations == 8


def test_a_generation_validates_its_genotypes_where_they_are_handed_in(monkeypatch):
    """The evaluator (the fake one, like the real one, validates its batch) and the archive's add
    check the genotypes; the mutation of the archive's elites, checked when added, does not."""
    import qdtraj_maniskill.qd.archive as archive_module
    import qdtraj_maniskill.qd.mutation as mutation_module

    calls = []
    for module in (archive_module, mutation_module):
        original = module.validate_genotypes
        counting = lambda g, *a, _f=original, _m=module.__name__, **k: calls.append(_m) or _f(g, *a, **k)  # noqa: E731
        monkeypatch.setattr(module, "validate_genotypes", counting)
    algorithm = make_algorithm()
    for _ in range(3):
        calls.clear()
        algorithm.step()
        assert calls == ["qdtraj_maniskill.qd.archive"]
    assert algorithm.history[-1].batch_parents > 0, "the later generations mutated parents"
