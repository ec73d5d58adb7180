"""Run folders that cannot be corrupted: one writer per folder, task fingerprints on resume,
validation before anything is written, file-level errors for damaged files, readable modes."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.experiments.run import ConfigError, RunConfig, run_qd
from qdtraj_maniskill.experiments.study import StudyConfig, StudyRunError, run_study
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.checkpoint import load_checkpoint
from qdtraj_maniskill.runs import fingerprint as fingerprint_module
from qdtraj_maniskill.runs.fingerprint import FingerprintMismatchError, task_fingerprint
from qdtraj_maniskill.runs.lock import LOCK_FILE, RunFolderLock, RunLockedError
from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.uses.export import remove_stale_staging
from support.fake_evaluator import FakeEvaluator, fake_factory
from support.paths import REPO

FAKE = dict(task="fake:handle", batch_size=16, checkpoint_every=2, num_workers=0)


def run_fake_cli(args: list[str], delay_s: float) -> subprocess.Popen:
    env = {**os.environ, "FAKE_EVALUATOR_DELAY_S": str(delay_s), "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, str(REPO / "tests" / "support" / "fake_cli.py"), "run", *args],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def wait_for(condition, process: subprocess.Popen, what: str, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert process.poll() is None, process.communicate()[1][-2000:]
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.02)


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """``name -> (mtime, size)`` of the folder's files, leaving out the lock and the running
    writer's atomic-write temporaries (``.<name>.*.tmp``, renamed onto ``<name>`` when complete)."""
    names = [
        p for p in folder.iterdir() if p.name != LOCK_FILE and not (p.name.startswith(".") and p.name.endswith(".tmp"))
    ]
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in names}


# ------------------------------------------------------------------------------------ the lock
def test_a_second_writer_is_refused_and_the_first_run_stays_intact(tmp_path, capsys):
    out = tmp_path / "run"
    first = run_fake_cli(["--task", "fake:handle", "--generations", "8", "--batch-size", "16", "--seed", "1",
                          "--checkpoint-every", "2", "--out", str(out), "--no-progress"], delay_s=0.3)  # fmt: skip
    try:
        wait_for(lambda: (out / "checkpoint.pt").exists(), first, "first checkpoint")
        before = snapshot(out)
        # In this process (the same package, another pid): refused before it writes anything.
        with pytest.raises(RunLockedError, match=rf"pid {first.pid} on host "):
            run_qd(
                RunConfig(out=str(out), generations=3, seed=2, **FAKE), evaluator_factory=fake_factory, progress=False
            )
        assert (
            main(
                [
                    "run",
                    "--task",
                    "fake:handle",
                    "--out",
                    str(out),
                    "--generations",
                    "3",
                    "--seed",
                    "2",
                    "--no-progress",
                ],
                evaluator_factory=fake_factory,
            )
            == 2
        )
        error = capsys.readouterr().err.strip()
        assert error.startswith("qdtraj run: error:") and f"pid {first.pid}" in error and len(error.splitlines()) == 1
        assert main(["run", "--resume", str(out), "--no-progress"], evaluator_factory=fake_factory) == 2, (
            "a resume is a writer too"
        )
        assert "in use by another writer" in capsys.readouterr().err
        changed = {name for name, stat in snapshot(out).items() if before.get(name) != stat}
        assert changed <= {
            "history.csv",
            "checkpoint.pt",
            "archive.pt",
            "summary.json",
            "archive_3d.png",
            "filling_curve.png",
        }, changed
        assert first.wait(timeout=120) == 0, first.communicate()[1][-2000:]
    finally:
        first.kill()
        first.communicate()
    history = pd.read_csv(out / "history.csv")
    assert history["generation"].tolist() == list(range(8)), "one writer: no interleaved rows"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["seed"] == 1 and summary["generations"] == 8
    assert RunConfig.load_yaml(out / "config.yaml").seed == 1


def test_a_lock_left_by_a_killed_run_is_stale(tmp_path):
    out = tmp_path / "run"
    process = run_fake_cli(["--task", "fake:handle", "--generations", "50", "--batch-size", "16",
                            "--checkpoint-every", "2", "--out", str(out), "--no-progress"], delay_s=0.2)  # fmt: skip
    try:
        wait_for(lambda: (out / "checkpoint.pt").exists(), process, "checkpoint")
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        process.kill()
        process.communicate()
    assert json.loads((out / LOCK_FILE).read_text())["pid"] == process.pid, "the dead holder's record stays behind"
    result = run_qd(
        RunConfig(out=str(out), generations=6, **{**FAKE, "checkpoint_every": 2}),
        evaluator_factory=fake_factory,
        resume_run=True,
        progress=False,
    )
    assert result.resumed_from >= 2 and len(result.history) == 6


def test_the_lock_is_released_when_a_run_fails(tmp_path):
    out = tmp_path / "run"

    class Failing(FakeEvaluator):
        def evaluate(self, genotypes):
            if self.calls == 2:
                raise RuntimeError("simulated crash")
            return super().evaluate(genotypes)

    with pytest.raises(RuntimeError, match="simulated crash"):
        run_qd(
            RunConfig(out=str(out), generations=5, **FAKE),
            evaluator_factory=lambda c: Failing(task_ref=c.task),
            progress=False,
        )
    with RunFolderLock(out):  # free again
        pass
    result = run_qd(
        RunConfig(out=str(out), generations=5, **FAKE), evaluator_factory=fake_factory, resume_run=True, progress=False
    )
    assert len(result.history) == 5


def test_study_runs_take_the_lock_per_run(tmp_path):
    config = StudyConfig(tasks=("fake:handle",), selections=("random",), interactions=("adaptive",), seeds=(0, 1),
                         generations=2, batch_size=8, out=str(tmp_path / "study"), jobs=1)  # fmt: skip
    busy = tmp_path / "study" / "fake_handle" / "random-adaptive" / "seed1"
    busy.mkdir(parents=True)
    with RunFolderLock(busy, purpose="another study"):
        with pytest.raises(StudyRunError, match=r"seed1.*RunLockedError.*another study") as caught:
            run_study(config, evaluator_factory=fake_factory, progress=False)
    assert len(caught.value.failures) == 1
    assert (tmp_path / "study" / "fake_handle" / "random-adaptive" / "seed0" / "summary.json").is_file()
    assert list(busy.iterdir()) == [busy / LOCK_FILE], "the locked run's folder was not written"


# ------------------------------------------------------------------------------ fingerprints
@pytest.fixture()
def suite_copy(tmp_path) -> Path:
    path = tmp_path / "box_tasks.yaml"
    text = (
        (REPO / "partnet_tasks" / "experimental_box.yaml")
        .read_text()
        .replace("suite: experimental_box", "suite: box_tasks")
    )
    path.write_text(text)
    return path


def real_task_factory(config) -> FakeEvaluator:
    """The fake evaluator, carrying the real resolved task (what the fingerprint reads)."""
    evaluator = FakeEvaluator(task_ref=config.task, interaction=config.interaction)
    evaluator.task = load_task(config.task)
    return evaluator


def test_resume_refuses_an_edited_task_and_names_the_field(suite_copy, tmp_path, capsys):
    out = tmp_path / "run"
    config = RunConfig(out=str(out), generations=2, **{**FAKE, "task": f"{suite_copy}:hinge_close"})
    run_qd(config, evaluator_factory=real_task_factory, progress=False)
    stored = load_checkpoint(out / "checkpoint.pt").fingerprint
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fingerprint"] == stored and stored["fields"]["task.s_target"] == 0.0
    assert {"urdf", "schedule.move_steps", "sim.sim_freq", "robot", "version.qdtraj-maniskill"} <= set(stored["fields"])
    assert not any(name.startswith("mesh:") for name in stored["fields"]), (
        "the box collides with primitives; its meshes are visual only"
    )

    suite_copy.write_text(suite_copy.read_text().replace("s_target: 0deg", "s_target: 10deg", 1))
    before = snapshot(out)
    with pytest.raises(FingerprintMismatchError, match=r"task\.s_target \(0\.0 -> 0\.174") as caught:
        run_qd(config.replace(generations=4), evaluator_factory=real_task_factory, resume_run=True, progress=False)
    assert [name for name, _, _ in caught.value.differences] == ["task.s_target"]
    assert (
        main(["run", "--resume", str(out), "--generations", "4", "--no-progress"], evaluator_factory=real_task_factory)
        == 2
    )
    assert "task.s_target" in capsys.readouterr().err
    assert snapshot(out) == before, "a refused resume writes nothing"


def test_a_version_only_change_needs_the_flag(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    config = RunConfig(out=str(out), generations=2, **FAKE)
    run_qd(config, evaluator_factory=fake_factory, progress=False)
    real_version = fingerprint_module.package_version
    monkeypatch.setattr(
        fingerprint_module,
        "package_version",
        lambda name: "9.9.9" if name == "qdtraj-maniskill" else real_version(name),
    )
    with pytest.raises(FingerprintMismatchError, match="version.qdtraj-maniskill.*--accept-version-change") as caught:
        run_qd(config.replace(generations=3), evaluator_factory=fake_factory, resume_run=True, progress=False)
    assert caught.value.version_only
    assert (
        main(
            ["run", "--resume", str(out), "--generations", "4", "--no-progress", "--accept-version-change"],
            evaluator_factory=fake_factory,
        )
        == 0
    )
    assert load_checkpoint(out / "checkpoint.pt").fingerprint["fields"]["version.qdtraj-maniskill"] == "9.9.9"


def test_fingerprint_counts_mesh_content_not_paths(tmp_path):
    urdf_dir = tmp_path / "obj"
    urdf_dir.mkdir()
    for name in ("box.obj", "door.obj"):
        shutil.copy(
            REPO
            / "qdtraj_maniskill"
            / "assets"
            / "experimental_box"
            / "meshes"
            / ("cabinet.obj" if name == "box.obj" else "door.obj"),
            urdf_dir / name,
        )
    (urdf_dir / "thing.urdf").write_text(
        '<robot name="thing"><link name="base"><collision><geometry><mesh '
        'filename="box.obj"/></geometry></collision></link>'
        '<link name="door"><collision><geometry><mesh filename="door.obj"/></geometry></collision></link>'
        '<joint name="hinge" type="revolute"><parent link="base"/><child link="door"/><axis xyz="0 0 1"/>'
        '<limit lower="0" upper="1.5"/></joint></robot>'
    )
    spec = {"urdf": str(urdf_dir / "thing.urdf"), "joint": "hinge", "s_init": 0.0, "s_target": 1.0}
    settings = dict(robot="panda", interaction="adaptive", sim_backend="physx_cpu")
    first = task_fingerprint(load_task(spec), **settings)
    moved = tmp_path / "moved"
    shutil.copytree(urdf_dir, moved)
    assert (
        task_fingerprint(load_task({**spec, "urdf": str(moved / "thing.urdf")}), **settings)["digest"]
        == first["digest"]
    )
    with open(moved / "door.obj", "a") as handle:
        handle.write("v 0 0 0.5\n")
    changed = task_fingerprint(load_task({**spec, "urdf": str(moved / "thing.urdf")}), **settings)
    assert [name for name, _, _ in fingerprint_module.fingerprint_differences(first, changed)] == ["mesh:door/door.obj"]


# ------------------------------------------------------------------ validation before writing
@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--robot", "ur5"], "unknown robot 'ur5': known robots are panda"),
        (["--interaction", "teleport"], "interaction must be one of"),
        (["--sim-backend", "bullet"], "sim_backend must be one of"),
        (["--task", "experimental_box:no_such_task"], "unknown task 'no_such_task'"),
        (["--task", "no_suite_here:x"], "unknown task suite"),
        (["--batch-size", "0"], "batch_size"),
    ],
)
def test_a_failed_start_leaves_no_folder(tmp_path, capsys, flags, message):
    out = tmp_path / "parent" / "run"
    assert main(["run", *flags, "--out", str(out), "--no-progress"]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and len(error.splitlines()) == 1, error
    assert not out.parent.exists() or not out.exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on a machine without CUDA")
def test_physx_cuda_without_cuda_is_refused_before_the_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--sim-backend", "physx_cuda", "--out", str(out), "--no-progress"]) == 2
    assert "needs a CUDA device" in capsys.readouterr().err and not out.exists()


def test_an_evaluator_that_fails_to_start_leaves_no_folder_and_an_unwritable_one_is_named(tmp_path, capsys):
    out = tmp_path / "run"

    def broken(config):
        raise ConfigError("simulated evaluator start failure")

    with pytest.raises(ConfigError):
        run_qd(RunConfig(out=str(out), generations=2, **FAKE), evaluator_factory=broken, progress=False)
    assert not out.exists()
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert (
        main(
            ["run", "--task", "fake:handle", "--out", str(blocker / "run"), "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 2
    )
    assert f"cannot create the run folder {blocker / 'run'}" in capsys.readouterr().err
    assert (
        main(["run", "--task", "fake:handle", "--out", str(blocker), "--no-progress"], evaluator_factory=fake_factory)
        == 2
    )
    assert "exists and is not a folder" in capsys.readouterr().err


# ------------------------------------------------------------------------------- damaged files
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "run"
    run_qd(RunConfig(out=str(out), generations=2, **FAKE), evaluator_factory=fake_factory, progress=False)
    return out


def damage(path: Path, kind: str, good: bytes) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif kind == "random":
        path.write_bytes(os.urandom(4096))
    elif kind == "pickle":
        import pickle

        path.write_bytes(pickle.dumps({"not": "a torch zip"}))
    elif kind == "foreign":
        torch.save({"weights": torch.zeros(3)}, path)
    elif kind == "missing_field":
        import io

        payload = torch.load(io.BytesIO(good), weights_only=True)
        del payload["state" if "state" in payload else "elites"]
        torch.save(payload, path)


EXPECTED = {
    "directory": "is a directory",
    "empty": "the file is empty",
    "truncated": "truncated or damaged torch file",
    "random": "not a torch file",
    "pickle": "not a torch file",
    "foreign": "not a",
    "missing_field": "missing field",
}


@pytest.mark.parametrize("kind", list(EXPECTED))
@pytest.mark.parametrize("name", ["checkpoint.pt", "archive.pt"])
def test_damaged_torch_files_are_named_with_what_is_wrong(finished_run, tmp_path, kind, name, capsys):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    good = (run / name).read_bytes()
    damage(run / name, kind, good)
    load = load_checkpoint if name == "checkpoint.pt" else GridArchive.load
    with pytest.raises(CorruptFileError) as caught:
        load(run / name)
    message = str(caught.value)
    assert message.startswith(str(run / name)) and EXPECTED[kind] in message, message
    assert "weights_only" not in message
    assert isinstance(caught.value, QDTrajError)
    if name == "checkpoint.pt":
        assert (
            main(["run", "--resume", str(run), "--generations", "3", "--no-progress"], evaluator_factory=fake_factory)
            == 2
        )
        error = capsys.readouterr().err.strip()
        assert len(error.splitlines()) == 1 and str(run / name) in error and "weights_only" not in error


def test_yaml_errors_name_the_file_and_line(tmp_path, capsys):
    config = tmp_path / "config.yaml"
    config.write_text("task: fake:handle\ngenerations: [3\n")
    with pytest.raises(CorruptFileError, match=rf"{config}: invalid YAML at line \d+, column \d+"):
        RunConfig.load_yaml(config)
    assert (
        main(
            ["run", "--config", str(config), "--out", str(tmp_path / "run"), "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 2
    )
    assert str(config) in capsys.readouterr().err and not (tmp_path / "run").exists()
    config.write_text("")
    with pytest.raises(CorruptFileError, match="the file is empty"):
        RunConfig.load_yaml(config)
    config.write_text("task: fake:handle\nbogus: 1\n")
    with pytest.raises(ConfigError, match=rf"{config}: unknown run settings \['bogus'\]"):
        RunConfig.load_yaml(config)


# ------------------------------------------------------------------------------- file modes
@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_run_outputs_are_readable_as_the_umask_allows(tmp_path, umask, mode):
    out = tmp_path / "run"
    old = os.umask(umask)
    try:
        run_qd(RunConfig(out=str(out), generations=3, **FAKE), evaluator_factory=fake_factory, progress=False)
    finally:
        os.umask(old)
    modes = {path.name: path.stat().st_mode & 0o777 for path in out.iterdir()}
    assert {
        "checkpoint.pt",
        "archive.pt",
        "history.csv",
        "summary.json",
        "config.yaml",
        "archive_3d.png",
        "filling_curve.png",
    } <= set(modes)
    assert modes == dict.fromkeys(modes, mode), modes


# ---------------------------------------------------------------------------------- export
def test_stale_export_staging_is_removed_and_a_live_one_kept(tmp_path):
    target = tmp_path / "dataset"
    stale = tmp_path / ".dataset.deadbeef.tmp"
    stale.mkdir()
    (stale / "trajectory.h5").write_bytes(b"half")
    live = tmp_path / ".dataset.cafe.tmp"
    live.mkdir()
    other = tmp_path / ".other.dead.tmp"
    other.mkdir()
    with RunFolderLock(live, lock_file=tmp_path / ".dataset.cafe.lock"):
        assert remove_stale_staging(target) == [stale]
    assert not stale.exists() and live.is_dir() and other.is_dir()
