"""Every use of a run folder checked, no traceback a user can reach (issue 29): one test per
defect of the command line's second reliability round, on fake evaluators and tiny budgets
where the simulator is not what is tested."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.experiments.run import RunConfig, run_qd
from qdtraj_maniskill.qd.checkpoint import load_checkpoint
from qdtraj_maniskill.runs import fingerprint as fingerprint_module
from qdtraj_maniskill.runs.lock import LOCK_FILE
from support.fake_evaluator import fake_factory
from support.paths import REPO
from support.run_checks import (
    FAKE,
    copy_box_suite,
    fake_cli,
    finished_real_task_run,
    hears_ctrl_c,
    one_error_line,
    real_task_factory,
    tree,
    unwritable,
    wait_for,
)


@pytest.fixture()
def suite_copy(tmp_path) -> Path:
    return copy_box_suite(tmp_path)


# ---------------------------------------------------------------- 1: a new run in a user's folder
def test_a_new_run_writes_only_into_an_absent_empty_or_own_folder(tmp_path, capsys):
    users = tmp_path / "mine"
    users.mkdir()
    for name, text in (("history.csv", "my,own\n1,2\n"), ("config.yaml", "mine: true\n"), ("notes.txt", "keep me\n")):
        (users / name).write_text(text)
    before = tree(users)
    assert (
        main(
            ["run", "--task", "fake:handle", "--out", str(users), "--generations", "2", "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 2
    )
    error = one_error_line(capsys, "run")
    assert str(users) in error and "not a qdtraj run" in error, error
    assert tree(users) == before, "nothing written, not even the lock"

    empty = tmp_path / "empty"
    empty.mkdir()
    assert (
        main(
            ["run", "--task", "fake:handle", "--out", str(empty), "--generations", "2", "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 0
    )
    capsys.readouterr()
    # A folder a run made that was stopped before its first checkpoint is its own: a new run may start there.
    own = tmp_path / "own"
    run_qd(
        RunConfig(out=str(own), generations=1, **{**FAKE, "checkpoint_every": 5}),
        evaluator_factory=fake_factory,
        progress=False,
    )
    for name in ("checkpoint.pt", "archive.pt", "summary.json"):
        (own / name).unlink()
    assert (
        main(
            ["run", "--task", "fake:handle", "--out", str(own), "--generations", "2", "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 0
    )


# ------------------------------------------------- 2: every reader checks the task fingerprint
@pytest.fixture()
def real_run(suite_copy, tmp_path) -> Path:
    return finished_real_task_run(tmp_path / "run", f"{suite_copy}:hinge_close")


READERS = {
    "replay": lambda run, tmp: ["replay", str(run), "--no-progress"],
    "export": lambda run, tmp: ["export", str(run), "--out", str(tmp / "dataset"), "--no-progress"],
    "deploy": lambda run, tmp: ["deploy", str(run), "--out", str(tmp / "deployed"), "--no-progress"],
}


@pytest.mark.parametrize("command", list(READERS))
def test_readers_refuse_an_edited_task_naming_the_field(real_run, suite_copy, tmp_path, capsys, command):
    suite_copy.write_text(suite_copy.read_text().replace("s_target: 0deg", "s_target: 10deg", 1))
    before = tree(real_run)
    assert main(READERS[command](real_run, tmp_path)) == 2
    error = one_error_line(capsys, command)
    assert "task.s_target (0.0 -> 0.174" in error and "--accept-version-change" not in error, error
    assert tree(real_run) == before and not (tmp_path / "dataset").exists() and not (tmp_path / "deployed").exists()


@pytest.mark.parametrize("command", list(READERS))
def test_readers_refuse_another_task_in_config_yaml(real_run, suite_copy, tmp_path, capsys, command):
    config = real_run / "config.yaml"
    config.write_text(config.read_text().replace(":hinge_close", ":slider_open"))
    before = tree(real_run)
    assert main(READERS[command](real_run, tmp_path)) == 2
    error = one_error_line(capsys, command)
    assert "task.joint ('door_hinge' -> 'drawer_slider')" in error or "task" in error and "slider_open" in error, error
    assert tree(real_run) == before


@pytest.mark.parametrize("command", list(READERS))
def test_readers_refuse_another_runs_archive(real_run, suite_copy, tmp_path, capsys, command):
    other = finished_real_task_run(tmp_path / "other", f"{suite_copy}:slider_open", seed=1)
    shutil.copy(other / "archive.pt", real_run / "archive.pt")
    before = tree(real_run)
    assert main(READERS[command](real_run, tmp_path)) == 2
    error = one_error_line(capsys, command)
    assert f"{real_run / 'archive.pt'}" in error and "not the archive this run wrote" in error, error
    assert tree(real_run) == before


def test_readers_take_accept_version_change_as_resume_does(real_run, monkeypatch, capsys):
    from qdtraj_maniskill.uses.replay import load_run

    real_version = fingerprint_module.package_version
    monkeypatch.setattr(
        fingerprint_module, "package_version", lambda name: "9.9.9" if name == "sapien" else real_version(name)
    )
    assert main(["replay", str(real_run), "--limit", "0", "--no-progress"]) == 2
    capsys.readouterr()
    assert main(["replay", str(real_run), "--no-progress"]) == 2
    error = one_error_line(capsys, "replay")
    assert "version.sapien" in error and "--accept-version-change" in error, error
    assert load_run(real_run, accept_version_change=True).config.task.endswith(":hinge_close")


def test_a_folder_without_a_run_record_is_not_read_as_a_run(real_run, tmp_path, capsys):
    (real_run / "summary.json").unlink()
    assert main(["replay", str(real_run), "--no-progress"]) == 2
    error = one_error_line(capsys, "replay")
    assert "summary.json" in error and "--resume" in error, error


# ------------------------------------------------------------------- 3: links are never followed
def test_the_run_lock_and_the_outputs_refuse_symbolic_links(tmp_path, capsys):
    outside = tmp_path / "precious.txt"
    outside.write_text("do not empty me\n")
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_FILE).symlink_to(outside)
    assert (
        main(
            ["run", "--task", "fake:handle", "--out", str(out), "--generations", "2", "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 2
    )
    error = one_error_line(capsys, "run")
    assert "symbolic link" in error and LOCK_FILE in error, error
    assert outside.read_text() == "do not empty me\n"

    run = tmp_path / "finished"
    run_qd(RunConfig(out=str(run), generations=2, **FAKE), evaluator_factory=fake_factory, progress=False)
    (run / "history.csv").unlink()
    (run / "history.csv").symlink_to(outside)
    assert (
        main(["run", "--resume", str(run), "--generations", "4", "--no-progress"], evaluator_factory=fake_factory) == 2
    )
    error = one_error_line(capsys, "run")
    assert "symbolic link" in error and "history.csv" in error, error
    assert outside.read_text() == "do not empty me\n"


# --------------------------------------------------------------------------- 4: YAML alias bombs
ALIAS_BOMB = (
    "[&a [x, x, x, x, x, x, x, x, x], "
    + ", ".join(f"&{level} [{', '.join([f'*{below}'] * 9)}]" for below, level in zip("abcdefgh", "bcdefghi"))
    + "]"
)
"""A YAML value of nine levels of nine aliases (9^9 leaves in under 400 bytes): "billion laughs"."""


def test_a_yaml_alias_bomb_is_refused_at_once_in_one_short_line(tmp_path, capsys):
    assert len(ALIAS_BOMB) < 400
    suite = tmp_path / "bomb.yaml"
    suite.write_text(
        "suite: bomb\nobject: {urdf: builtin:experimental_box}\n"
        f"tasks:\n  t:\n    joint: door_hinge\n    s_init: 0\n    s_target: 1\n    description: {ALIAS_BOMB}\n"
    )
    config = tmp_path / "config.yaml"
    config.write_text(f"task: {ALIAS_BOMB}\n")
    obstacles = tmp_path / "obstacles.yaml"
    obstacles.write_text(f"frame: {ALIAS_BOMB}\n")
    started = time.monotonic()
    for command, argv in (
        ("suite", ["suite", str(suite), "--out", str(tmp_path / "s"), "--no-progress"]),
        ("run", ["run", "--task", f"{suite}:t", "--out", str(tmp_path / "r"), "--no-progress"]),
        ("run", ["run", "--config", str(config), "--out", str(tmp_path / "r"), "--no-progress"]),
        ("deploy", ["deploy", str(tmp_path / "no_run"), "--obstacles", str(obstacles), "--no-progress"]),
    ):
        assert main(argv) == 2, command
        error = one_error_line(capsys, command)
        assert "alias" in error and len(error) < 400, error[:1000]
    assert time.monotonic() - started < 60, "each refusal is immediate (the bomb took 45 s and 1.2 GB)"


def test_values_echoed_in_errors_are_short_excerpts(tmp_path, capsys):
    suite = tmp_path / "long.yaml"
    suite.write_text(
        "suite: long\nobject: {urdf: builtin:experimental_box}\ntasks:\n  t:\n    joint: door_hinge\n    s_init: 0\n"
        f"    s_target: [{', '.join(['1'] * 20000)}]\n"
    )
    assert main(["run", "--task", f"{suite}:t", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    error = one_error_line(capsys, "run")
    assert "s_target" in error and len(error) < 600, error[:1000]


# ------------------------------------------------- 6: batch size and workers against the machine
def test_a_batch_that_cannot_fit_in_memory_is_refused_before_the_folder(tmp_path, capsys):
    out = tmp_path / "run"
    started = time.monotonic()
    assert (
        main(
            ["run", "--task", "fake:handle", "--batch-size", "1000000000", "--out", str(out), "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 2
    )
    error = one_error_line(capsys, "run")
    assert "batch_size=1000000000" in error and "GB" in error and "memory" in error, error
    assert not out.exists()
    assert time.monotonic() - started < 30
    for argv in (["--num-workers", "1000"], ["--num-workers", str(10 * (os.cpu_count() or 1))]):
        assert (
            main(
                ["run", "--task", "fake:handle", *argv, "--out", str(out), "--no-progress"],
                evaluator_factory=fake_factory,
            )
            == 2
        )
        error = one_error_line(capsys, "run")
        assert "num_workers" in error and "cores" in error, error
        assert not out.exists()


def test_the_memory_estimate_comes_from_what_one_result_stores():
    from qdtraj_maniskill.core.result import EvaluationResult
    from qdtraj_maniskill.experiments.run import batch_memory_bytes

    layout = EvaluationResult.layout(48, 9)
    one = sum(
        torch.Size(shape).numel() * torch.empty((), dtype=dtype).element_size() for shape, dtype in layout.values()
    )
    assert batch_memory_bytes(1, layout) >= one and batch_memory_bytes(1000, layout) == 1000 * batch_memory_bytes(
        1, layout
    )


# ---------------------------------------------------------------------- 7: non-UTF-8 YAML files
def test_non_utf8_yaml_files_are_named(tmp_path, capsys):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("suite: latin1\n# caf\xe9\ntasks: {}\n".encode("latin-1"))
    cases = (
        ("run", ["run", "--task", f"{bad}:t", "--out", str(tmp_path / "r"), "--no-progress"]),
        ("suite", ["suite", str(bad), "--out", str(tmp_path / "s"), "--no-progress"]),
        ("deploy", ["deploy", str(tmp_path / "no_run"), "--obstacles", str(bad), "--no-progress"]),
        ("inspect", ["inspect", f"{bad}:t", "--picture", "none"]),
    )
    for command, argv in cases:
        assert main(argv) == 2, command
        error = one_error_line(capsys, command)
        assert str(bad) in error and "not UTF-8" in error, error


# ------------------------------------------------------------------ 8: unwritable run folders
def test_an_unwritable_run_folder_is_named_on_resume_replay_and_deploy(real_run, tmp_path, capsys):
    with unwritable(real_run):
        for command, argv in (
            ("run", ["run", "--resume", str(real_run), "--generations", "3", "--no-progress"]),
            ("replay", ["replay", str(real_run), "--no-progress"]),
            ("deploy", ["deploy", str(real_run), "--no-progress"]),
        ):
            assert main(argv, evaluator_factory=real_task_factory) == 2, command
            error = one_error_line(capsys, command)
            assert str(real_run) in error and "not writable" in error, error


# ------------------------------------------------------------------------------ 9: a full disk
def test_a_full_disk_is_one_line_and_the_last_checkpoint_resumes(tmp_path, monkeypatch, capsys):
    import qdtraj_maniskill.core.atomic as atomic

    out = tmp_path / "run"
    real_fdopen = os.fdopen
    state = {"writes": 0}

    class FullDisk:
        """A file whose writes fail with ENOSPC once the run has written its first checkpoint."""

        def __init__(self, handle):
            self._handle = handle

        def write(self, data):
            state["writes"] += 1
            if (out / "checkpoint.pt").exists():
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return self._handle.write(data)

        def __getattr__(self, name):
            return getattr(self._handle, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._handle.close()

    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, *a, **k: FullDisk(real_fdopen(fd, *a, **k)))
    argv = ["run", "--task", "fake:handle", "--generations", "6", "--batch-size", "16", "--checkpoint-every", "2",
            "--num-workers", "0", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv, evaluator_factory=fake_factory) == 2
    error = one_error_line(capsys, "run")
    assert "disk full" in error and str(out) in error and "--resume" in error, error
    monkeypatch.undo()
    assert load_checkpoint(out / "checkpoint.pt").generation == 2
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")], "no temporary file left"
    assert main(["run", "--resume", str(out), "--no-progress"], evaluator_factory=fake_factory) == 0
    assert json.loads((out / "summary.json").read_text())["generations"] == 6


# ------------------------------------------------------------ 10: files where folders belong
def test_study_out_on_a_file_and_inspect_json_on_a_folder_are_refused(tmp_path, capsys):
    existing = tmp_path / "a_file"
    existing.write_text("mine\n")
    study = ["study", "--tasks", "fake:handle", "--seeds", "0", "--generations", "1", "--batch-size", "4"]
    assert main([*study, "--out", str(existing), "--no-progress"], evaluator_factory=fake_factory) == 2
    error = one_error_line(capsys, "study")
    assert str(existing) in error and "not a folder" in error, error
    assert existing.read_text() == "mine\n"
    folder = tmp_path / "a_folder"
    folder.mkdir()
    started = time.monotonic()
    assert main(["inspect", "experimental_box:hinge_close", "--json", str(folder), "--picture", "none"]) == 2
    error = one_error_line(capsys, "inspect")
    assert str(folder) in error and "folder" in error, error
    assert time.monotonic() - started < 20, "refused before the diagnosis runs"


# ------------------------------------------------------------------------------------ 11: Ctrl-C
def test_ctrl_c_is_one_line_and_exit_130(tmp_path):
    out = tmp_path / "run"
    settings = ["--generations", "50", "--batch-size", "16", "--checkpoint-every", "2", "--num-workers", "0"]
    process = fake_cli(["run", "--task", "fake:handle", *settings, "--out", str(out), "--no-progress"], delay_s=0.2)
    try:
        wait_for(lambda: (out / "checkpoint.pt").exists(), process, "checkpoint")
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert (
        lines[0].startswith("qdtraj run: interrupted at generation ")
        and f"`qdtraj run --resume {out}` continues" in lines[0]
    ), lines
    assert (
        main(["run", "--resume", str(out), "--generations", "4", "--no-progress"], evaluator_factory=fake_factory) == 0
    )


WORKER_RUN = """
import sys
from qdtraj_maniskill.cli.commands import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("how", ["sigint", "sigkill"])
def test_workers_stay_quiet_on_ctrl_c_and_when_their_parent_is_killed(tmp_path, how):
    out = tmp_path / "run"
    argv = ["run", "--task", "experimental_box:slider_open", "--robot", "floating_panda_gripper",
            "--generations", "200", "--batch-size", "4", "--checkpoint-every", "1", "--num-workers", "1",
            "--sampler", "uniform", "--out", str(out), "--no-progress"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen([sys.executable, "-c", WORKER_RUN, *argv], cwd=REPO, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True,
                               preexec_fn=hears_ctrl_c)  # fmt: skip
    try:
        wait_for(lambda: (out / "checkpoint.pt").exists(), process, "checkpoint", timeout_s=600)
        if how == "sigint":
            os.killpg(process.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        else:
            os.kill(process.pid, signal.SIGKILL)
        # The workers hold the pipes open: reading to the end waits for every one of them to exit.
        stdout, stderr = process.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    assert "Traceback" not in stderr and "Error" not in stderr, stderr[-3000:]
    if how == "sigint":
        assert process.returncode == 130
        # ManiSkill warns about the floating gripper's controller once per env it builds, at start-up.
        lines = [line for line in stderr.strip().splitlines() if "mani_skill  - WARNING - Mimic targets" not in line]
        assert len(lines) == 1 and "interrupted at generation" in lines[0], stderr


# ------------------------------------------------------------------- 13: study checks its tasks
def test_study_checks_its_tasks_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "study"
    assert (
        main(
            [
                "study",
                "--tasks",
                "nosuch",
                "--seeds",
                "0",
                "--generations",
                "1",
                "--batch-size",
                "4",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 2
    )
    error = one_error_line(capsys, "study")
    assert "nosuch" in error, error
    assert not out.exists(), "no study.yaml, no run folder"


# ---------------------------------------------------------------- 14: YAML syntax errors, one line
def test_yaml_syntax_errors_are_one_line_with_file_line_and_column(tmp_path, capsys):
    bad = tmp_path / "broken.yaml"
    bad.write_text("suite: broken\ntasks:\n  t: [1, 2\n  u: 3\n")
    for command, argv in (
        ("run", ["run", "--task", f"{bad}:t", "--out", str(tmp_path / "r"), "--no-progress"]),
        ("suite", ["suite", str(bad), "--out", str(tmp_path / "s"), "--no-progress"]),
        ("deploy", ["deploy", str(tmp_path / "no_run"), "--obstacles", str(bad), "--no-progress"]),
        ("inspect", ["inspect", f"{bad}:t", "--picture", "none"]),
    ):
        assert main(argv) == 2, command
        error = one_error_line(capsys, command)
        assert f"{bad}: invalid YAML at line 4, column " in error and "<unicode string>" not in error, error


# --------------------------------------------------------------------- 15: bench validates first
@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--task", "nosuch:x"], "--task"),
        (["--robot", "nope"], "--robot"),
        (["--evaluations", "0"], "evaluations"),
        (["--workers", "0"], "workers"),
        (["--full-repeats", "0"], "full-repeats"),
        (["--backend", "ray", "--task", "nosuch"], "nosuch"),
        (["--backend", "ray", "--robot", "nope"], "nope"),
    ],
)
def test_bench_validates_its_flags_before_building_anything(flags, message, capsys):
    started = time.monotonic()
    assert main(["bench", *flags]) == 2
    error = one_error_line(capsys, "bench")
    assert message in error, error
    assert time.monotonic() - started < 10, "refused before any evaluator is built"


def test_bench_refuses_a_zero_batch_size_in_its_parser(capsys):
    with pytest.raises(SystemExit) as caught:
        main(["bench", "--backend", "ray", "--batch-sizes", "0"])
    assert caught.value.code == 2 and ">= 1" in capsys.readouterr().err


# ---------------------------------------------------------------------- 16: unclear messages
def test_a_zero_base_quaternion_is_printed_as_numbers(real_run, capsys):
    assert main(["deploy", str(real_run), "--robot-base", "0", "0", "0", "0", "0", "0", "0", "--no-progress"]) == 2
    error = one_error_line(capsys, "deploy")
    assert "np.float64" not in error and "[0.0, 0.0, 0.0, 0.0]" in error, error


def test_export_under_an_unwritable_parent_names_the_dataset_folder(real_run, tmp_path, capsys):
    parent = tmp_path / "locked"
    parent.mkdir()
    with unwritable(parent):
        assert main(["export", str(real_run), "--out", str(parent / "dataset"), "--no-progress"]) == 2
        error = one_error_line(capsys, "export")
    assert str(parent) in error and "not writable" in error and ".tmp" not in error and ".lock" not in error, error


def test_a_dangling_link_as_out_is_named_a_link(tmp_path, capsys):
    out = tmp_path / "run"
    out.symlink_to(tmp_path / "gone")
    assert (
        main(["run", "--task", "fake:handle", "--out", str(out), "--no-progress"], evaluator_factory=fake_factory) == 2
    )
    error = one_error_line(capsys, "run")
    assert "symbolic link" in error and "gone" in error and "exists and is not a folder" not in error, error


@pytest.mark.parametrize("content", [b"", b"this is not a mesh\n"])
def test_an_empty_or_garbage_mesh_prints_only_our_line(tmp_path, content):
    box_mesh = REPO / "qdtraj_maniskill" / "assets" / "experimental_box" / "meshes" / "door.obj"
    for name in ("base.obj", "door_visual.obj"):
        shutil.copy(box_mesh, tmp_path / name)
    (tmp_path / "door.obj").write_bytes(content)
    (tmp_path / "hinge.urdf").write_text(
        '<robot name="hinge"><link name="base">'
        '<collision><geometry><mesh filename="base.obj"/></geometry></collision></link>'
        '<link name="door"><visual><geometry><mesh filename="door_visual.obj"/></geometry></visual>'
        '<collision><geometry><mesh filename="door.obj"/></geometry></collision></link>'
        '<joint name="hinge" type="revolute"><parent link="base"/><child link="door"/>'
        '<origin xyz="0 0.5 0"/><axis xyz="0 0 1"/>'
        '<limit lower="0" upper="1.5"/></joint></robot>'
    )
    suite = tmp_path / "meshes.yaml"
    suite.write_text(
        f"suite: meshes\ntasks:\n  t:\n    object: {{urdf: {tmp_path / 'hinge.urdf'}}}\n"
        "    joint: hinge\n    s_init: 0\n    s_target: 1\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    inspect = [sys.executable, "-m", "qdtraj_maniskill.cli", "inspect", f"{suite}:t", "--picture", "none"]
    done = subprocess.run(inspect, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith("qdtraj inspect: error: ") and "door.obj" in lines[0] and "SAPIEN" not in done.stderr, (
        done.stderr
    )
