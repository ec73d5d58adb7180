"""``qdtraj suite``: per-task table, CSV and bar chart, build errors as rows, resuming.

The fake-evaluator tests use a suite of their own on the built-in experimental box (two objects
named apart, so the chart has two groups) plus a task whose PartNet object is missing. The
simulator test reads the shared PartNet-Mobility sample (``QDTRAJ_PARTNET_DIR`` or
``../shared/partnet-mobility`` beside the repository) and is skipped when it is absent.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import yaml
from matplotlib.image import imread

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.experiments.batch import read_summary
from qdtraj_maniskill.experiments.run import config_fingerprint
from qdtraj_maniskill.experiments.suite import (
    STATUS_BUILD_ERROR,
    STATUS_OK,
    STATUS_RUN_ERROR,
    SUITE_BARS_FILE,
    SUITE_CONFIG_FILE,
    SUITE_RESULT_COLUMNS,
    SUITE_RESULTS_FILE,
    SUITE_TABLE_FILE,
    SuiteConfig,
    SuiteError,
    plan_suite,
    run_suite,
    summary_lines,
)
from qdtraj_maniskill.partnet import PARTNET_DIR_ENV
from qdtraj_maniskill.tasks import load_task
from support.fake_evaluator import fake_factory
from support.paths import SAMPLE_DIR, needs_sample
from support.suites import BOX, RAN, TASKS, table_rows, tiny_config, write_suite  # noqa: F401

SUITE_FILES = (SUITE_CONFIG_FILE, SUITE_RESULTS_FILE, SUITE_TABLE_FILE, SUITE_BARS_FILE)


def test_tiny_suite_writes_table_csv_and_chart_with_build_errors_as_rows(tmp_path):
    config = tiny_config(tmp_path)
    out = Path(config.out)
    result = run_suite(config, evaluator_factory=fake_factory, progress=False)
    for name in SUITE_FILES:
        assert (out / name).is_file(), name
    assert not list(out.rglob("*.tmp"))
    assert [run.label for run in result.executed] == list(RAN)

    # As text, so that an error row's empty cells and the counts read back as written.
    results = pd.read_csv(out / SUITE_RESULTS_FILE, dtype=str, keep_default_na=False)
    assert list(results.columns) == list(SUITE_RESULT_COLUMNS)
    assert list(results.task) == list(TASKS)  # the suite's order, errors included
    by_task = results.set_index("task")
    missing = by_task.loc["missing_lid_open"]
    assert missing.status == STATUS_BUILD_ERROR and "424242" in missing.error
    assert (missing.run_dir, missing.object, missing.num_successes, missing.num_families) == ("", "", "", "")
    for name in RAN:
        row = by_task.loc[name]
        summary = read_summary(out / row.run_dir)
        assert row.status == STATUS_OK and row.error == ""
        assert (row.generations, row.evaluations) == ("2", "32")
        assert (row.num_grasps, row.num_successes) == (
            str(summary["final"]["num_grasps"]),
            str(summary["final"]["num_successes"]),
        )
        assert row.num_families == str(len(summary["grasp_families"]["families"]))
        assert float(row.wall_time_s) == pytest.approx(summary["wall_time_s"])
        assert summary["config"]["partnet_dir"] == str((tmp_path / "partnet").resolve())
        assert summary["config"]["task"] == f"{(tmp_path / 'tiny_suite.yaml').resolve()}:{name}"
    slider = by_task.loc["box_a_slider_open"]
    assert (slider.object, slider.category, slider.joint, slider.joint_type, slider.robot) == (
        "box_a",
        "",
        "drawer_slider",
        "prismatic",
        "panda",
    )
    assert by_task.loc["box_b_hinge_open"].joint_type == "revolute"

    successes = [int(by_task.loc[name].num_successes) for name in RAN]
    assert max(successes) > 0  # the fake's handle is found in 2 x 16 evaluations
    lines = summary_lines(result.results)
    assert lines == [
        f"Tasks with at least one successful trajectory: {sum(s > 0 for s in successes)} of 3; 1 task(s) with errors, "
        "not counted.",
        f"Mean successful trajectories per task: {sum(successes) / 3:.1f} (over 3 task(s)).",
    ]
    text = (out / SUITE_TABLE_FILE).read_text()
    assert all(f"**{line}**" in text for line in lines)
    table = table_rows(out)
    assert set(table) == set(TASKS)
    assert (
        table["box_a_hinge_close"]["traj"] == str(successes[0])
        and table["box_a_hinge_close"]["joint"] == "door_hinge (revolute)"
    )
    assert table["box_a_hinge_close"]["grasps"] == str(by_task.loc["box_a_hinge_close"].num_grasps)
    assert table["box_a_hinge_close"]["families"] == by_task.loc["box_a_hinge_close"].num_families
    assert table["missing_lid_open"]["traj"] == "-" and table["missing_lid_open"]["error"].startswith(
        "build_error: URDFError"
    )

    image = imread(out / SUITE_BARS_FILE)
    assert image.ndim == 3 and image.shape[1] >= image.shape[0] > 100


def test_suite_resumes_skips_and_retries_a_failed_run(tmp_path):
    config = tiny_config(
        tmp_path, checkpoint_every=1, tasks=("box_a_hinge_close", "box_a_slider_open", "box_b_hinge_open")
    )
    out = Path(config.out)

    def failing_factory(run_config):
        if run_config.task.endswith(":box_b_hinge_open"):
            raise RuntimeError("simulator exploded")
        return fake_factory(run_config)

    result = run_suite(config, evaluator_factory=failing_factory, progress=False)
    failed = result.results.set_index("task").loc["box_b_hinge_open"]
    assert failed.status == STATUS_RUN_ERROR and failed.error == "RuntimeError: simulator exploded"
    assert "run_error: RuntimeError: simulator exploded" in (out / SUITE_TABLE_FILE).read_text()
    assert len(result.errors) == 1

    interrupted, untouched = out / "box_a_hinge_close", out / "box_a_slider_open"
    (interrupted / "summary.json").unlink()
    untouched_mtime = (untouched / "summary.json").stat().st_mtime_ns
    started: list[str] = []

    def counting_factory(run_config):
        started.append(Path(run_config.out).name)
        return fake_factory(run_config)

    result = run_suite(config, evaluator_factory=counting_factory, progress=False)
    assert sorted(started) == ["box_a_hinge_close", "box_b_hinge_open"]
    assert {run.label: run.action for run in result.executed} == {
        "box_a_hinge_close": "resume",
        "box_b_hinge_open": "start",
    }
    assert read_summary(interrupted)["resumed_from_generation"] == 2
    assert (untouched / "summary.json").stat().st_mtime_ns == untouched_mtime
    assert (result.results.status == STATUS_OK).all() and result.errors.empty

    # Other settings than the runs in the folder stop the suite before anything runs.
    with pytest.raises(SuiteError, match="batch_size 16 .suite: 8."):
        plan_suite(dataclasses.replace(config, batch_size=8))
    # (An evaluator without fingerprints cannot tell the dataset's content: its location counts.)
    with pytest.raises(SuiteError, match="partnet_dir"):
        plan_suite(
            dataclasses.replace(config, partnet_dir=str(tmp_path)),
            evaluator_factory=lambda run_config: fake_factory(run_config),
        )
    with pytest.raises(SuiteError, match="no task \\['nope'\\]"):
        plan_suite(dataclasses.replace(config, tasks=("nope",)))
    shutil.rmtree(out / "box_b_hinge_open")
    assert [e.run.action for e in plan_suite(config, evaluator_factory=fake_factory)] == ["skip", "skip", "start"]


def real_task_factory(run_config):
    """The fake evaluator on the suite's real (built) task: its fingerprint is the simulation
    evaluator's (``config_fingerprint``), so edits of the suite YAML show in it."""
    evaluator = fake_factory(run_config)
    evaluator.task = load_task(run_config.task, partnet_dir=run_config.partnet_dir)
    return evaluator


real_task_factory.fingerprint = config_fingerprint


def edit_task(suite_path: Path, name: str, **fields) -> None:
    data = yaml.safe_load(suite_path.read_text())
    data["tasks"][name].update(fields)
    suite_path.write_text(yaml.safe_dump(data, sort_keys=False))


def test_a_suite_refuses_finished_and_checkpointed_runs_of_an_edited_task(tmp_path):
    config = tiny_config(tmp_path, checkpoint_every=1, tasks=("box_a_hinge_close", "box_a_slider_open"))
    run_suite(config, evaluator_factory=real_task_factory, progress=False)
    assert [e.run.action for e in plan_suite(config, evaluator_factory=real_task_factory)] == ["skip", "skip"]
    out = Path(config.out)
    tables = {name: (out / name).read_bytes() for name in (SUITE_RESULTS_FILE, SUITE_TABLE_FILE)}

    # A finished run whose task was edited is refused, not tabulated (nor skipped silently).
    edit_task(Path(config.suite), "box_a_hinge_close", s_target="10deg")
    with pytest.raises(
        SuiteError, match=r"cannot reuse the finished run .*box_a_hinge_close.*task\.s_target \(0\.0 -> 0\.17"
    ):
        run_suite(config, evaluator_factory=real_task_factory, progress=False)
    assert {name: (out / name).read_bytes() for name in tables} == tables  # refused before anything was written
    edit_task(Path(config.suite), "box_a_hinge_close", s_target="0deg")
    # An interrupted (checkpointed) run of an edited task is refused before it resumes.
    (out / "box_a_slider_open" / "summary.json").unlink()
    edit_task(Path(config.suite), "box_a_slider_open", s_target="15cm")
    with pytest.raises(SuiteError, match=r"cannot resume .*box_a_slider_open.*task\.s_target"):
        plan_suite(config, evaluator_factory=real_task_factory)
    edit_task(Path(config.suite), "box_a_slider_open", s_target="20cm")
    assert [e.run.action for e in plan_suite(config, evaluator_factory=real_task_factory)] == ["skip", "resume"]


def test_a_suite_moved_to_another_checkout_reuses_its_runs_by_content(tmp_path):
    config = tiny_config(tmp_path, checkpoint_every=1, tasks=("box_a_hinge_close", "box_a_slider_open"))
    run_suite(config, evaluator_factory=real_task_factory, progress=False)
    out = Path(config.out)
    (out / "box_a_slider_open" / "summary.json").unlink()  # one finished run, one checkpointed
    moved = tmp_path / "other_checkout" / Path(config.suite).name
    moved.parent.mkdir()
    shutil.copy2(config.suite, moved)
    moved_config = dataclasses.replace(config, suite=str(moved))
    # The runs recorded the old YAML's absolute path; the fingerprints show the same tasks.
    assert [e.run.action for e in plan_suite(moved_config, evaluator_factory=real_task_factory)] == ["skip", "resume"]
    # ... and the checkpointed one resumes from the moved copy (its run matches the task by content too).
    run_suite(moved_config, evaluator_factory=real_task_factory, progress=False)
    assert (out / "box_a_slider_open" / "summary.json").is_file()
    (out / "box_a_slider_open" / "summary.json").unlink()
    # An evaluator that cannot fingerprint cannot tell: the location still counts.
    with pytest.raises(SuiteError, match="other settings: task"):
        plan_suite(moved_config, evaluator_factory=lambda run_config: real_task_factory(run_config))
    # The moved copy edited is another task.
    edit_task(moved, "box_a_hinge_close", s_target="10deg")
    with pytest.raises(SuiteError, match=r"cannot reuse the finished run .*box_a_hinge_close.*task\.s_target"):
        plan_suite(moved_config, evaluator_factory=real_task_factory)


def test_a_suite_reuses_runs_of_other_package_versions_only_when_asked(tmp_path, capsys):
    config = tiny_config(tmp_path, tasks=("box_a_hinge_close",))
    run_suite(config, evaluator_factory=real_task_factory, progress=False)
    summary_path = Path(config.out) / "box_a_hinge_close" / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary["fingerprint"]["fields"]["version.torch"] = "0.0.1"
    summary_path.write_text(json.dumps(summary))
    with pytest.raises(SuiteError, match=r"other package versions: version\.torch .*--accept-version-change"):
        plan_suite(config, evaluator_factory=real_task_factory)
    (entry,) = plan_suite(config, evaluator_factory=real_task_factory, accept_version_change=True)
    assert entry.run.action == "skip" and entry.run.accept_version_change

    path, partnet_dir = Path(config.suite), config.partnet_dir
    argv = ["suite", str(path), "--partnet-dir", partnet_dir, "--tasks", "box_a_hinge_close", "--generations", "2",
            "--batch-size", "16", "--out", config.out, "--no-progress"]  # fmt: skip
    assert main(argv, evaluator_factory=real_task_factory) == 2
    assert "--accept-version-change" in capsys.readouterr().err
    assert main([*argv, "--accept-version-change"], evaluator_factory=real_task_factory) == 0
    assert "1 tasks (0 run now)" in capsys.readouterr().out


def test_the_table_names_the_sampler_and_the_interaction_each_task_ran_with(tmp_path):
    from support.fake_evaluator import FakeEvaluator

    class NoCandidatesOnTheSlider(FakeEvaluator):
        def grasp_candidates(self):
            return super().grasp_candidates()[:0] if "slider" in self.task.ref else super().grasp_candidates()

    config = tiny_config(tmp_path, sampler="surface", generations=1, tasks=RAN)
    suite_file = yaml.safe_load(Path(config.suite).read_text())
    suite_file["tasks"]["box_a_slider_open"]["interaction"] = "press"  # the task's own, in place of adaptive
    Path(config.suite).write_text(yaml.safe_dump(suite_file, sort_keys=False))
    out = Path(config.out)
    run_suite(
        config,
        evaluator_factory=lambda c: NoCandidatesOnTheSlider(task_ref=c.task, interaction=c.interaction),
        progress=False,
    )
    results = pd.read_csv(out / SUITE_RESULTS_FILE).set_index("task")
    assert list(results.sampler_used) == ["surface", "uniform", "surface"]
    assert list(results.interaction) == ["adaptive", "press", "adaptive"]
    text = (out / SUITE_TABLE_FILE).read_text()
    assert "| box_a_slider_open |" in text and "| press |" in text and "| adaptive |" in text
    assert "seed 0, sampler surface (uniform on box_a_slider_open: no grasp candidate on the moving link)" in text
    assert yaml.safe_load((out / SUITE_CONFIG_FILE).read_text())["sampler"] == "surface"
    with pytest.raises(SuiteError, match="sampler"):
        SuiteConfig(suite="s.yaml", sampler="nearby")


def test_suite_config_validation(tmp_path):
    with pytest.raises(SuiteError, match="repeated"):
        SuiteConfig(suite="s.yaml", tasks=("a", "a"))
    with pytest.raises(SuiteError, match="jobs must be 1"):
        SuiteConfig(suite="s.yaml", sim_backend="physx_cuda", jobs=2)
    with pytest.raises(SuiteError, match="generations"):
        SuiteConfig(suite="s.yaml", generations=0)
    assert SuiteConfig(suite="partnet_tasks/partnet_sample.yaml").out_dir == Path("runs/suite_partnet_sample")
    with pytest.raises(SuiteError, match="task suite file not found"):
        plan_suite(SuiteConfig(suite=str(tmp_path / "absent.yaml")))


def test_cli_suite(tmp_path, capsys):
    path, partnet_dir = write_suite(tmp_path)
    out = tmp_path / "out"
    argv = [
        "suite",
        str(path),
        "--partnet-dir",
        str(partnet_dir),
        "--generations",
        "1",
        "--batch-size",
        "8",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main([*argv, "--tasks", "box_a_hinge_close"], evaluator_factory=fake_factory) == 0
    printed = capsys.readouterr().out
    assert "| box_a_hinge_close | box_a |" in printed and "1 tasks (1 run now)" in printed
    assert main(argv, evaluator_factory=fake_factory) == 1  # the missing object is an error row
    captured = capsys.readouterr()
    assert "4 tasks (2 run now)" in captured.out and "Tasks with at least one successful trajectory" in captured.out
    assert "1 task(s) with errors" in captured.err
    assert main([*argv, "--tasks", "nope"], evaluator_factory=fake_factory) == 2


@needs_sample
def test_suite_on_a_partnet_task_with_the_simulator(tmp_path, monkeypatch):
    # One generation of 4 on the sample's cabinet door, in this process (jobs 1): the dataset
    # folder reaches the evaluator through the run config's partnet_dir, not the environment.
    monkeypatch.delenv(PARTNET_DIR_ENV, raising=False)
    config = SuiteConfig(
        suite="partnet_sample", partnet_dir=str(SAMPLE_DIR), tasks=("cabinet_45213_door_open",),
        generations=1, batch_size=4, jobs=1, out=str(tmp_path / "out"),
    )  # fmt: skip
    result = run_suite(config, progress=False)
    row = result.results.iloc[0]
    assert (row.status, row.object, row.category, row.joint_type, row.evaluations) == (
        STATUS_OK,
        "45213",
        "StorageFurniture",
        "revolute",
        4,
    )
    assert row.moving_link_label and (tmp_path / "out" / SUITE_BARS_FILE).is_file()
