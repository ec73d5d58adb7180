"""What the run-folder and command-line reliability tests share: a refused command's one line,
the fake CLI in a process, folder snapshots, an unwritable folder, and run folders of a real task
filled by the fake evaluator (what replay, export and deploy read, without a search)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qdtraj_maniskill.experiments.run import RunConfig, run_qd
from qdtraj_maniskill.tasks import load_task
from support.fake_evaluator import FakeEvaluator
from support.paths import REPO

FAKE = dict(task="fake:handle", batch_size=16, checkpoint_every=2, num_workers=0)


def one_error_line(capsys, command: str) -> str:
    """The one stderr line of a refused command (and nothing on stdout that looks like a traceback)."""
    captured = capsys.readouterr()
    error = captured.err.strip()
    assert "Traceback" not in captured.err + captured.out, captured.err[-3000:]
    assert len(error.splitlines()) == 1, error[-3000:]
    assert error.startswith(f"qdtraj {command}: error: "), error
    return error


def hears_ctrl_c() -> None:
    """A child's ``preexec_fn``: Ctrl-C's default action, so that Python raises KeyboardInterrupt on
    SIGINT although the test runner may have been started in the background of a shell, which
    starts it (and so every child) with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def fake_cli(args: list[str], *, delay_s: float = 0.0, **popen) -> subprocess.Popen:
    """``qdtraj`` with the fake evaluator in its own process (``support/fake_cli.py``)."""
    env = {**os.environ, "FAKE_EVALUATOR_DELAY_S": str(delay_s), "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, str(REPO / "tests" / "support" / "fake_cli.py"), *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=hears_ctrl_c,
                            **popen)  # fmt: skip


def wait_for(condition, process: subprocess.Popen, what: str, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert process.poll() is None, process.communicate()[1][-3000:]
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.02)


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its content (links as their target)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        out[key] = (
            ("-> " + os.readlink(path)).encode()
            if path.is_symlink()
            else path.read_bytes()
            if path.is_file()
            else b"<dir>"
        )
    return out


@contextlib.contextmanager
def unwritable(folder: Path):
    """``folder`` made unwritable for this process: read-only permissions, or for root (whom
    permissions do not stop) a read-only bind mount over it."""
    if os.geteuid() != 0:
        mode = folder.stat().st_mode
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(mode)
        return
    mounted = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"running as root and no read-only bind mount possible: {mounted.stderr.decode().strip()}")
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)], check=True, capture_output=True)
        yield
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def copy_box_suite(tmp_path: Path) -> Path:
    """The experimental box's suite copied into ``tmp_path`` as ``box_tasks.yaml`` (to be edited)."""
    path = tmp_path / "box_tasks.yaml"
    text = (
        (REPO / "partnet_tasks" / "experimental_box.yaml")
        .read_text()
        .replace("suite: experimental_box", "suite: box_tasks")
    )
    path.write_text(text)
    return path


def real_task_factory(config) -> FakeEvaluator:
    """The fake evaluator, carrying the real resolved task (what fingerprints read)."""
    evaluator = FakeEvaluator(task_ref=config.task, interaction=config.interaction)
    evaluator.task = load_task(config.task, partnet_dir=config.partnet_dir)
    return evaluator


def finished_real_task_run(folder: Path, task: str, **settings) -> Path:
    """A finished run folder of the real ``task`` (its fingerprint, config and summary) whose
    archive the fake evaluator filled: what replay, export and deploy read, without a search."""
    run_qd(
        RunConfig(out=str(folder), generations=2, **{**FAKE, "task": task, **settings}),
        evaluator_factory=real_task_factory,
        progress=False,
    )
    return folder
