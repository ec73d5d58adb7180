"""``run_study`` and ``qdtraj study``: tables, figure, results, resume, with the fake evaluator
(and one small run on the simulator)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.experiments.study import (
    FILLING_CURVES_FILE,
    RESULT_COLUMNS,
    RESULTS_FILE,
    STUDY_FILE,
    TABLE_MD_FILE,
    TABLE_TEX_FILE,
    StudyConfig,
    StudyError,
    StudyRunError,
    parse_seeds,
    plan_study,
    run_study,
    task_folder_name,
)
from qdtraj_maniskill.experiments.study_tables import filling_curve_lines
from qdtraj_maniskill.runs.config import RunConfig
from support.fake_evaluator import fake_factory

TASKS = ("fake:hinge", "fake:slider")
SELECTIONS = ("explore", "random")
INTERACTIONS = ("adaptive", "vatmart")
SEEDS = (0, 1)
STUDY_FILES = (RESULTS_FILE, TABLE_MD_FILE, TABLE_TEX_FILE, FILLING_CURVES_FILE, STUDY_FILE)


def tiny_config(out: Path, **changes) -> StudyConfig:
    settings = dict(
        tasks=TASKS,
        selections=SELECTIONS,
        interactions=INTERACTIONS,
        seeds=SEEDS,
        generations=2,
        batch_size=8,
        out=str(out),
    )
    return StudyConfig(**{**settings, **changes})


def run_dir(out: Path, task: str, selection: str, interaction: str, seed: int) -> Path:
    return out / task_folder_name(task) / f"{selection}-{interaction}" / f"seed{seed}"


def summary_finals(
    out: Path, task: str, selection: str, interaction: str, seeds=SEEDS
) -> tuple[np.ndarray, np.ndarray]:
    finals = [
        json.loads((run_dir(out, task, selection, interaction, s) / "summary.json").read_text())["final"] for s in seeds
    ]
    return np.array([f["num_grasps"] for f in finals], float), np.array([f["num_successes"] for f in finals], float)


def markdown_rows(out: Path) -> dict[tuple[str, str], dict[str, str]]:
    """``(task, selection) -> {header: cell}`` of table.md, bold marks removed."""
    lines = [line for line in (out / TABLE_MD_FILE).read_text().splitlines() if line.startswith("|")]
    split = [[cell.strip().replace("**", "") for cell in line.strip("|").split("|")] for line in lines]
    header, rows = split[0], split[2:]
    return {(row[0], row[1]): dict(zip(header, row)) for row in rows}


def test_tiny_study_writes_tables_figure_and_results(tmp_path):
    out = tmp_path / "study"
    result = run_study(tiny_config(out, batch_size=32), evaluator_factory=fake_factory, progress=False)
    for name in STUDY_FILES:
        assert (out / name).is_file(), name
    assert not list(out.rglob("*.tmp"))
    assert [run.action for run in result.runs] == ["start"] * 16

    results = pd.read_csv(out / RESULTS_FILE)
    assert list(results.columns) == list(RESULT_COLUMNS) and len(results) == 16
    assert (results.generations == 2).all() and (results.evaluations == 64).all()
    row = results[
        (results.task == "fake:slider")
        & (results.selection == "random")
        & (results.interaction == "vatmart")
        & (results.seed == 1)
    ].iloc[0]
    final = json.loads((out / row.run_dir / "summary.json").read_text())["final"]
    assert (row.num_grasps, row.num_successes) == (final["num_grasps"], final["num_successes"])

    # One cell against its runs' summaries: mean and population std over the seeds.
    grasps, successes = summary_finals(out, "fake:hinge", "explore", "adaptive")
    cell = result.cells.set_index(["task", "selection", "interaction"]).loc[("fake:hinge", "explore", "adaptive")]
    assert cell.num_seeds == 2
    assert (cell.grasps_mean, cell.grasps_std) == pytest.approx((grasps.mean(), grasps.std()))
    assert (cell.successes_mean, cell.successes_std) == pytest.approx((successes.mean(), successes.std()))
    table = markdown_rows(out)
    assert set(table) == {(t, s) for t in TASKS for s in SELECTIONS} | {("column mean", "")}
    explore = table[("fake:hinge", "explore")]
    assert explore["adaptive grasps"] == f"{grasps.mean():.1f} ± {grasps.std():.1f}"
    assert explore["adaptive traj"] == f"{successes.mean():.1f} ± {successes.std():.1f}"
    # The fake's adaptive gain is the highest: more successes than vatmart under explore.
    assert successes.mean() > summary_finals(out, "fake:hinge", "explore", "vatmart")[1].mean()

    # Row mean: over interactions; column mean: over tasks and selections (means of means and of stds).
    cells = result.cells
    in_row = cells[(cells.task == "fake:hinge") & (cells.selection == "explore")]
    assert explore["row mean traj"] == f"{in_row.successes_mean.mean():.1f} ± {in_row.successes_std.mean():.1f}"
    in_column = cells[cells.interaction == "vatmart"]
    assert len(in_column) == 4
    assert (
        table[("column mean", "")]["vatmart grasps"]
        == f"{in_column.grasps_mean.mean():.1f} ± {in_column.grasps_std.mean():.1f}"
    )
    assert (
        table[("column mean", "")]["row mean traj"]
        == f"{cells.successes_mean.mean():.1f} ± {cells.successes_std.mean():.1f}"
    )

    tex = (out / TABLE_TEX_FILE).read_text()
    assert tex.count(r"\begin{tabular}{lcccccc}") == 1 and tex.rstrip().endswith(r"\end{tabular}")
    assert (
        r"\multicolumn{7}{c}{\textbf{fake:hinge}}" in tex
        and "MAP-Elites-Explore" in tex
        and r"\textbf{Column Mean}" in tex
    )
    assert rf"${successes.mean():.1f}" in tex or rf"$\mathbf{{{successes.mean():.1f}}}" in tex

    image = imread(out / FILLING_CURVES_FILE)
    assert image.ndim == 3 and image.shape[1] > image.shape[0] > 100  # two subplots side by side


@pytest.mark.slow  # CI: the batch's resume (experiments/batch.py) in test_suite_resumes_skips_and_retries_a_failed_run
def test_study_resumes_an_interrupted_run_and_starts_a_missing_one(tmp_path):
    out = tmp_path / "study"
    config = tiny_config(out, tasks=("fake:hinge",), selections=("explore",), generations=3, checkpoint_every=1)
    started: list[str] = []

    def counting_factory(run_config):
        started.append(run_config.out)
        return fake_factory(run_config)

    run_study(config, evaluator_factory=counting_factory, progress=False)
    assert len(started) == 4
    interrupted = run_dir(out, "fake:hinge", "explore", "vatmart", 1)
    missing = run_dir(out, "fake:hinge", "explore", "adaptive", 0)
    untouched = run_dir(out, "fake:hinge", "explore", "adaptive", 1)
    (interrupted / "summary.json").unlink()
    shutil.rmtree(missing)
    untouched_mtime = (untouched / "summary.json").stat().st_mtime_ns
    (out / TABLE_MD_FILE).write_text("stale\n")
    (out / RESULTS_FILE).unlink()

    started.clear()
    result = run_study(config, evaluator_factory=counting_factory, progress=False)
    assert sorted(started) == sorted([str(interrupted), str(missing)])
    assert {run.run_dir: run.action for run in result.executed} == {interrupted: "resume", missing: "start"}
    assert json.loads((interrupted / "summary.json").read_text())["resumed_from_generation"] == 3
    assert (untouched / "summary.json").stat().st_mtime_ns == untouched_mtime
    assert len(pd.read_csv(out / RESULTS_FILE)) == 4 and "stale" not in (out / TABLE_MD_FILE).read_text()

    # Asking for more generations extends every run from its checkpoint.
    started.clear()
    result = run_study(dataclasses.replace(config, generations=4), evaluator_factory=counting_factory, progress=False)
    assert len(started) == 4 and {run.action for run in result.runs} == {"resume"}
    assert (pd.read_csv(out / RESULTS_FILE).generations == 4).all()


def test_finished_runs_are_tabulated_again_from_their_small_files_alone(tmp_path):
    # What a commit keeps of a study (summary.json, history.csv, config.yaml per run) is enough
    # for a fresh copy to recognise every run as finished and rewrite the same tables.
    out, copy = tmp_path / "study", tmp_path / "copy"
    config = tiny_config(
        out, tasks=("fake:hinge",), selections=("explore", "success_unsolved"), interactions=("adaptive",)
    )
    run_study(config, evaluator_factory=fake_factory, progress=False)
    kept = ("summary.json", "history.csv", "config.yaml")
    for path in out.rglob("*"):
        if path.is_file() and path.name in kept and path.parent != out:
            target = copy / path.relative_to(out)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)
    assert not list(copy.rglob("checkpoint.pt")) and not list(copy.rglob("archive.pt"))

    def no_evaluations(run_config):
        raise AssertionError(f"{run_config.out} was run again")

    result = run_study(dataclasses.replace(config, out=str(copy)), evaluator_factory=no_evaluations, progress=False)
    assert {run.action for run in result.runs} == {"skip"}
    for name in (RESULTS_FILE, TABLE_MD_FILE, TABLE_TEX_FILE):
        assert (copy / name).read_text() == (out / name).read_text(), name
    assert (copy / FILLING_CURVES_FILE).is_file()


def test_a_study_refuses_runs_made_with_other_settings(tmp_path):
    out = tmp_path / "study"
    config = tiny_config(out, tasks=("fake:hinge",), selections=("explore",), interactions=("adaptive",), seeds=(0,))
    run_study(config, evaluator_factory=fake_factory, progress=False)
    with pytest.raises(StudyError, match="batch_size 8 .study: 16."):
        plan_study(
            tiny_config(
                out,
                tasks=("fake:hinge",),
                selections=("explore",),
                interactions=("adaptive",),
                seeds=(0,),
                batch_size=16,
            ),
            evaluator_factory=fake_factory,
        )
    with pytest.raises(StudyError, match="more than the requested 1"):
        plan_study(
            tiny_config(
                out,
                tasks=("fake:hinge",),
                selections=("explore",),
                interactions=("adaptive",),
                seeds=(0,),
                generations=1,
            ),
            evaluator_factory=fake_factory,
        )


def test_a_study_refuses_finished_runs_of_another_task_definition_or_version(tmp_path, capsys):
    out = tmp_path / "study"
    config = tiny_config(out, tasks=("fake:hinge",), selections=("explore",), interactions=("adaptive",), seeds=(0,))
    run_study(config, evaluator_factory=fake_factory, progress=False)
    summary_path = run_dir(out, "fake:hinge", "explore", "adaptive", 0) / "summary.json"
    original = summary_path.read_text()
    summary = json.loads(original)
    summary["fingerprint"]["fields"]["task.s_target"] = 0.5  # as if the task had been edited since
    summary_path.write_text(json.dumps(summary))
    with pytest.raises(StudyError, match=r"cannot reuse the finished run .*task\.s_target \(0\.5 -> 1\.57\)"):
        plan_study(config, evaluator_factory=fake_factory)
    with pytest.raises(StudyError, match="task.s_target"):
        plan_study(config, evaluator_factory=fake_factory, accept_version_change=True)  # not a version change

    summary = json.loads(original)
    summary["fingerprint"]["fields"]["version.mani-skill"] = "0.0.1"
    summary_path.write_text(json.dumps(summary))
    with pytest.raises(StudyError, match="--accept-version-change"):
        plan_study(config, evaluator_factory=fake_factory)
    assert [run.action for run in plan_study(config, evaluator_factory=fake_factory, accept_version_change=True)] == [
        "skip"
    ]
    argv = ["study", "--tasks", "fake:hinge", "--selections", "explore", "--interactions", "adaptive", "--seeds", "0",
            "--generations", "2", "--batch-size", "8", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv, evaluator_factory=fake_factory) == 2
    assert main([*argv, "--accept-version-change"], evaluator_factory=fake_factory) == 0
    assert "1 runs (0 run now)" in capsys.readouterr().out


def test_a_failed_run_does_not_stop_the_others(tmp_path):
    out = tmp_path / "study"
    config = tiny_config(out, tasks=("fake:hinge",), selections=("explore",), seeds=(0,))

    def failing_factory(run_config):
        if run_config.interaction == "adaptive":
            raise RuntimeError("simulator exploded")
        return fake_factory(run_config)

    with pytest.raises(StudyRunError, match="adaptive seed0: RuntimeError: simulator exploded") as caught:
        run_study(config, evaluator_factory=failing_factory, progress=False)
    assert len(caught.value.failures) == 1
    assert (run_dir(out, "fake:hinge", "explore", "vatmart", 0) / "summary.json").is_file()
    assert not (out / TABLE_MD_FILE).exists()
    result = run_study(config, evaluator_factory=fake_factory, progress=False)
    assert [run.action for run in result.runs] == ["start", "skip"]


def test_the_filling_curves_compare_interactions_or_with_one_interaction_selections():
    fixed, lines = filling_curve_lines(tiny_config(Path("unused"), selections=("random", "explore")))
    assert fixed == "explore" and [key for _, key in lines] == [("explore", "adaptive"), ("explore", "vatmart")]
    fixed, lines = filling_curve_lines(tiny_config(Path("unused"), selections=("random", "success")))
    assert fixed == "random" and [key for _, key in lines] == [("random", "adaptive"), ("random", "vatmart")]
    one = tiny_config(
        Path("unused"), selections=("explore", "success", "success_unsolved", "random"), interactions=("adaptive",)
    )
    fixed, lines = filling_curve_lines(one)
    assert fixed == "adaptive" and [key for _, key in lines] == [(s, "adaptive") for s in one.selections]
    assert len({label for label, _ in lines}) == 4  # the two success readings are told apart


def test_study_config_validation():
    with pytest.raises(StudyError, match="unknown interactions"):
        StudyConfig(interactions=("adaptive", "push"))
    with pytest.raises(StudyError, match="repeated"):
        StudyConfig(seeds=(0, 0))
    with pytest.raises(StudyError, match="folder name"):
        StudyConfig(tasks=("box:a", "box/a"))
    with pytest.raises(StudyError, match="jobs must be 1"):
        StudyConfig(sim_backend="physx_cuda", jobs=2)
    assert StudyConfig(sim_backend="physx_cuda").resolved_jobs == 1
    assert parse_seeds("0-2,5") == (0, 1, 2, 5)
    with pytest.raises(StudyError):
        parse_seeds("3-1")


@pytest.mark.slow  # CI: the study's tables in test_tiny_study, its command line's checks in tests/cli
def test_cli_study(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["study", "--tasks", "fake:hinge", "--selections", "explore,success",
            "--interactions", "adaptive,where2act", "--seeds", "0-1", "--generations", "2", "--batch-size", "8",
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv, evaluator_factory=fake_factory) == 0
    printed = capsys.readouterr().out
    assert "| fake:hinge | explore |" in printed and "8 runs (8 run now)" in printed
    assert main(argv, evaluator_factory=fake_factory) == 0
    assert "8 runs (0 run now)" in capsys.readouterr().out
    assert main([*argv, "--batch-size", "4"], evaluator_factory=fake_factory) == 2  # other settings than its runs
    assert main(["study", "--interactions", "push", "--out", str(out)], evaluator_factory=fake_factory) == 2


@pytest.mark.slow  # CI: the real simulator runs in test_map_elites::test_run_qd_with_the_simulation_evaluator
def test_study_with_the_simulator_in_parallel_processes(tmp_path):
    # jobs=2: the two runs go through the spawned process pool the default study uses.
    out = tmp_path / "study"
    config = StudyConfig(
        tasks=("experimental_box:hinge_close",), selections=("explore",), interactions=("adaptive", "where2act"),
        seeds=(0,), generations=1, batch_size=4, jobs=2, out=str(out),
    )  # fmt: skip
    result = run_study(config, progress=False)
    for name in STUDY_FILES:
        assert (out / name).is_file(), name
    assert (result.results.evaluations == 4).all() and len(result.results) == 2


def test_a_study_runs_the_papers_search_and_a_plain_run_the_default_one(tmp_path):
    from qdtraj_maniskill.qd.settings import DEFAULT_OPEN_CELL_RETRIES, DEFAULT_PARENT_FRACTION, PAPER_PARENT_FRACTION

    paper = tiny_config(tmp_path).run_config(TASKS[0], SELECTIONS[0], INTERACTIONS[0], SEEDS[0])
    assert (paper.parent_fraction, paper.open_cell_retries) == (PAPER_PARENT_FRACTION, 0) == (0.5, 0)
    plain = RunConfig(task=TASKS[0])
    assert (plain.parent_fraction, plain.open_cell_retries) == (DEFAULT_PARENT_FRACTION, DEFAULT_OPEN_CELL_RETRIES)
    assert plain.parent_fraction != paper.parent_fraction
