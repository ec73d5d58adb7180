"""Adversarial probes of the ``qdtraj`` command line, tried as a careless or hostile user would.

``python benchmarks/adversarial_cli.py [--families F1,F2] [--no-simulator] [--keep DIR]`` runs
each probe as a separate ``qdtraj`` process on tiny budgets (the fake evaluator of
``tests/support`` where the simulator is not what is probed) and prints one line per probe and
a table per family: probes, refused cleanly, survived, defects, tracebacks.

* **refused cleanly**: exit status 2 (130 after Ctrl-C) with one line on stderr, ``qdtraj
  <command>: error: ...`` naming the problem (argparse's usage line and error for a malformed
  flag), and nothing written or changed that the probe watches;
* **survived**: the command did what it should despite the provocation (a resume after a kill
  gives the uninterrupted archive bit for bit, an accepted version change replays);
* **defect**: anything else (a wrong status, data overwritten or mixed, a message that does not
  name the problem); **tracebacks** counts the probes whose output holds a Python traceback
  (each is a defect too).

The families: ``flags`` (bad values of every command), ``files`` (damaged, non-UTF-8, bomb and
syntax-error YAML, damaged ``.pt`` and JSON files), ``writers`` (two writers of one folder),
``kills`` (SIGKILL and Ctrl-C mid-run, then resume; with the simulator: its worker processes),
``edits`` (the task, ``config.yaml`` or ``archive.pt`` changed between commands), ``links``
(symbolic links where outputs or the lock belong), ``folders`` (a user's folder, a file, an
unwritable folder, a full disk: the last two need root, for a read-only bind mount and a tiny
tmpfs) and ``library`` (the Python API's errors). Not a timed test; a few minutes on two cores.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FAMILIES = ("flags", "files", "writers", "kills", "edits", "links", "folders", "library")
REFUSED, SURVIVED, DEFECT = "refused cleanly", "survived", "defect"

DRIVER = textwrap.dedent(
    '''
    """``qdtraj`` for the probes: QDTRAJ_PROBE_EVALUATOR=fake (the tests' fake evaluator, carrying the
    real task when the reference resolves), slow (the same, FAKE_EVALUATOR_DELAY_S per batch) or
    sim; QDTRAJ_PROBE_VERSION: the sapien version the fingerprint reads."""
    import os
    import sys


    def fake_factory(config):
        from support.fake_evaluator import FakeEvaluator

        from qdtraj_maniskill.core.errors import QDTrajError
        from qdtraj_maniskill.tasks import load_task

        delay_s = float(os.environ.get("FAKE_EVALUATOR_DELAY_S", "0"))
        evaluator = FakeEvaluator(task_ref=config.task, interaction=config.interaction, step_delay_s=delay_s)
        try:
            evaluator.task = load_task(config.task, partnet_dir=config.partnet_dir)
        except QDTrajError:
            pass  # fake:handle
        return evaluator


    if __name__ == "__main__":  # the evaluator's spawned workers import this file again
        sys.path.insert(0, os.path.join(os.environ["QDTRAJ_PROBE_REPO"], "tests"))
        from qdtraj_maniskill.cli import main

        if os.environ.get("QDTRAJ_PROBE_VERSION"):
            from qdtraj_maniskill.runs import fingerprint

            real_version = fingerprint.package_version
            version = os.environ["QDTRAJ_PROBE_VERSION"]
            fingerprint.package_version = lambda name: version if name == "sapien" else real_version(name)
        simulation = os.environ.get("QDTRAJ_PROBE_EVALUATOR", "sim") == "sim"
        sys.exit(main(sys.argv[1:], evaluator_factory=None if simulation else fake_factory))
    '''
)

ALIAS_BOMB = (
    "[&a [x, x, x, x, x, x, x, x, x], "
    + ", ".join(f"&{level} [{', '.join([f'*{below}'] * 9)}]" for below, level in zip("abcdefgh", "bcdefghi"))
    + "]"
)
"""A YAML value of nine levels of nine aliases (9^9 leaves in under 400 bytes)."""
TINY = ["--generations", "2", "--batch-size", "8", "--checkpoint-every", "1", "--num-workers", "0", "--no-progress"]


@dataclass
class Result:
    """One ``qdtraj`` process: its status and output."""

    rc: int | None
    out: str
    err: str

    @property
    def traceback(self) -> bool:
        return "Traceback (most recent call last)" in self.out + self.err

    @property
    def lines(self) -> list[str]:
        return [line for line in self.err.strip().splitlines() if not _startup_noise(line)]


def _startup_noise(line: str) -> bool:
    """ManiSkill's start-up warning about the floating gripper's controller (its own, once per env)."""
    return "mani_skill  - WARNING - Mimic targets" in line


@dataclass
class Outcome:
    family: str
    name: str
    status: str
    detail: str
    traceback: bool = False


@dataclass
class Context:
    """The probes' scratch folder, the driver, and the helpers that run and judge commands."""

    root: Path
    simulator: bool
    outcomes: list[Outcome] = field(default_factory=list)
    _counter: int = 0

    def __post_init__(self) -> None:
        self.driver = self.root / "qdtraj_probe.py"
        self.driver.write_text(DRIVER)
        self.suite = self.root / "box_tasks.yaml"
        self.suite.write_text(
            (REPO / "partnet_tasks" / "experimental_box.yaml")
            .read_text()
            .replace("suite: experimental_box", "suite: box_tasks")
        )

    def folder(self, name: str) -> Path:
        self._counter += 1
        path = self.root / f"{self._counter:03d}_{name}"
        path.mkdir()
        return path

    def env(self, evaluator: str = "fake", **extra: str) -> dict:
        return {
            **os.environ,
            "PYTHONPATH": str(REPO),
            "QDTRAJ_PROBE_REPO": str(REPO),
            "QDTRAJ_PROBE_EVALUATOR": evaluator,
            "OMP_NUM_THREADS": "1",
            **extra,
        }

    def start(
        self, args: list[str], *, evaluator: str = "fake", cwd: Path | None = None, **extra: str
    ) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, str(self.driver), *args],
            cwd=cwd or self.root,
            env=self.env(evaluator, **extra),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )

    def qdtraj(self, args: list[str], *, evaluator: str = "fake", timeout: float = 600, **extra: str) -> Result:
        process = self.start(args, evaluator=evaluator, **extra)
        try:
            out, err = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            out, err = process.communicate()
            return Result(None, out, err + f"\n(probe: killed after {timeout} s)")
        return Result(process.returncode, out, err)

    def python(self, code: str, timeout: float = 600) -> Result:
        done = subprocess.run(
            [sys.executable, "-c", textwrap.dedent(code)],
            cwd=self.root,
            env=self.env("sim"),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        return Result(done.returncode, done.stdout, done.stderr)

    def finished_run(self, name: str, task: str | None = None, *extra: str) -> Path:
        """A finished run folder of the real ``task`` (default: the box suite copy's hinge_close)
        whose archive the fake evaluator filled."""
        out = self.folder(name) / "run"
        result = self.qdtraj(["run", "--task", task or f"{self.suite}:hinge_close", "--out", str(out), *TINY, *extra])
        if result.rc != 0:
            raise RuntimeError(f"could not make the run folder {out}: {result.err[-2000:]}")
        return out

    # ----------------------------------------------------------------------------- verdicts
    def record(self, family: str, name: str, status: str, detail: str, result: Result | None = None) -> None:
        traceback = result is not None and result.traceback
        if traceback:
            status = DEFECT
            detail = f"traceback: {result.err.strip().splitlines()[-1] if result.err.strip() else ''}"
        self.outcomes.append(Outcome(family, name, status, detail, traceback))
        print(f"  [{status:>15}] {family}/{name}: {detail[:150]}", flush=True)

    def refused(
        self,
        family: str,
        name: str,
        result: Result,
        *,
        names: tuple[str, ...] = (),
        unchanged: Callable[[], bool] | None = None,
        status: int = 2,
    ) -> None:
        """Judges a command that must refuse: ``status``, one line (or argparse's two) naming each of ``names``."""
        lines = result.lines
        argparse_style = len(lines) >= 2 and lines[0].startswith("usage:") and ": error: " in lines[-1]
        one_line = len(lines) == 1 and lines[0].startswith("qdtraj ")
        problems = []
        if result.rc != status:
            problems.append(f"exit {result.rc}, not {status}")
        if not (one_line or argparse_style):
            problems.append(f"{len(lines)} lines on stderr")
        missing = [n for n in names if n not in result.err]
        if missing:
            problems.append(f"does not name {missing}")
        if unchanged is not None and not unchanged():
            problems.append("changed what it must not")
        message = lines[-1] if lines else "(no message)"
        self.record(
            family,
            name,
            DEFECT if problems else REFUSED,
            "; ".join(problems) + f" | {message}" if problems else message,
            result,
        )

    def survived(self, family: str, name: str, result: Result, ok: bool, what: str) -> None:
        status = SURVIVED if result.rc == 0 and ok else DEFECT
        self.record(
            family,
            name,
            status,
            what if status == SURVIVED else f"exit {result.rc}; {what} | {result.err.strip()[-300:]}",
            result,
        )


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every entry under ``folder`` with its content (links by their target): what must stay unchanged."""
    if not folder.exists():
        return {}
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


def unchanged(*folders: Path) -> Callable[[], bool]:
    before = [snapshot(folder) for folder in folders]
    return lambda: [snapshot(folder) for folder in folders] == before


def archives_equal(a: Path, b: Path) -> bool:
    import torch

    def flat(prefix, value, out):
        if isinstance(value, dict):
            for key, item in value.items():
                flat(f"{prefix}.{key}", item, out)
        else:
            out[prefix] = value

    left, right = {}, {}
    flat("", torch.load(a, weights_only=True), left)
    flat("", torch.load(b, weights_only=True), right)
    if set(left) != set(right):
        return False
    return all(
        torch.equal(left[k], right[k]) if isinstance(left[k], torch.Tensor) else left[k] == right[k] for k in left
    )


# ===================================================================================== families
def family_flags(ctx: Context) -> None:
    f = "flags"
    for flags, names in (
        (["--batch-size", "0"], ("batch_size",)),
        (["--batch-size", "-5"], ("batch_size",)),
        (["--batch-size", "1000000000"], ("batch_size=1000000000", "GB")),
        (["--num-workers", "1000"], ("num_workers=1000", "cores")),
        (["--num-workers", "-1"], ("num_workers",)),
        (["--generations", "0"], ("generations",)),
        (["--cell-size", "0"], ("cell_size",)),
        (["--checkpoint-every", "0"], ("checkpoint_every",)),
        (["--seed", "-1"], ("seed",)),
        (["--parent-fraction", "2"], ("parent_fraction",)),
        (["--max-rotation-deg", "nan"], ("max_rotation_deg",)),
        (["--selection", "greedy"], ("selection",)),
        (["--batch-size", "many"], ("batch-size",)),
    ):
        out = ctx.folder("flag") / "run"
        ctx.refused(
            f,
            f"run {' '.join(flags)}",
            ctx.qdtraj(["run", "--task", "fake:handle", *flags, "--out", str(out), "--no-progress"]),
            names=names,
            unchanged=lambda out=out: not out.exists(),
        )
    for flags, names in (
        (["--robot", "nope"], ("robot", "nope")),
        (["--task", "nosuch:x"], ("nosuch",)),
        (["--task", "experimental_box:nosuch"], ("nosuch",)),
        (["--sim-backend", "bogus"], ("sim_backend", "bogus")),
        (["--interaction", "teleport"], ("interaction",)),
    ):
        out = ctx.folder("flag") / "run"
        ctx.refused(
            f,
            f"run (simulator) {' '.join(flags)}",
            ctx.qdtraj(["run", *flags, "--out", str(out), "--no-progress"], evaluator="sim"),
            names=names,
            unchanged=lambda out=out: not out.exists(),
        )
    run = ctx.finished_run("flags")
    keep = unchanged(run)
    ctx.refused(
        f,
        "run --resume with --config",
        ctx.qdtraj(["run", "--resume", str(run), "--config", str(run / "config.yaml"), "--no-progress"]),
        names=("--config",),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "run --resume with fewer generations",
        ctx.qdtraj(["run", "--resume", str(run), "--generations", "1", "--no-progress"]),
        names=("generations",),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "run --resume with another seed",
        ctx.qdtraj(["run", "--resume", str(run), "--seed", "7", "--no-progress"]),
        names=("seed",),
        unchanged=keep,
    )
    study = ctx.folder("study") / "study"
    for flags, names in (
        (["--tasks", "nosuch"], ("nosuch",)),
        (["--tasks", ""], ("tasks",)),
        (["--seeds", "3-1"], ("seeds",)),
        (["--selections", "greedy"], ("greedy",)),
        (["--jobs", "0"], ("jobs",)),
        (["--batch-size", "1000000000"], ("GB",)),
    ):
        ctx.refused(
            f,
            f"study {' '.join(flags)}",
            ctx.qdtraj(["study", *flags, "--generations", "1", "--out", str(study), "--no-progress"], evaluator="sim"),
            names=names,
            unchanged=lambda: not study.exists(),
        )
    suite_out = ctx.folder("suite") / "out"
    ctx.refused(
        f,
        "suite nosuchsuite",
        ctx.qdtraj(["suite", "nosuchsuite", "--out", str(suite_out), "--no-progress"], evaluator="sim"),
        names=("nosuchsuite",),
        unchanged=lambda: not suite_out.exists(),
    )
    ctx.refused(
        f,
        "suite --tasks nosuch",
        ctx.qdtraj(
            ["suite", str(ctx.suite), "--tasks", "nosuch", "--out", str(suite_out), "--no-progress"], evaluator="sim"
        ),
        names=("nosuch",),
        unchanged=lambda: not suite_out.exists(),
    )
    for flags, names in (
        (["--task", "nosuch:x"], ("--task",)),
        (["--robot", "nope"], ("--robot",)),
        (["--evaluations", "0"], ("evaluations",)),
        (["--workers", "0"], ("workers",)),
        (["--backend", "ray", "--batch-sizes", "0"], ("batch-sizes",)),
        (["--backend", "ray", "--task", "nosuch"], ("nosuch",)),
        (["--num-envs", "1024"], ("--num-envs",)),
    ):
        ctx.refused(
            f, f"bench {' '.join(flags)}", ctx.qdtraj(["bench", *flags], evaluator="sim", timeout=120), names=names
        )
    for flags, names in (
        (["deploy", "--robot-base", "0", "0", "0", "0", "0", "0", "0"], ("quaternion", "[0.0, 0.0, 0.0, 0.0]")),
        (["deploy", "--robot-base", "0", "0", "0", "nan", "0", "0", "1"], ("base pose",)),
        (["deploy", "--top", "0"], ("top",)),
        (["deploy", "--min-fitness", "2"], ("min_fitness",)),
        (["deploy", "--robot", "ur5"], ("ur5",)),
        (["replay", "--limit", "0"], ("limit",)),
        (["replay", "--variant", "cartesian"], ("cartesian",)),
        (["export", "--control-mode", "pd_joint_vel", "--out", str(run.parent / "ds")], ("pd_joint_vel",)),
        (["export", "--limit", "-2", "--out", str(run.parent / "ds")], ("limit",)),
    ):
        command, rest = flags[0], flags[1:]
        result = ctx.qdtraj([command, str(run), *rest, "--no-progress"], evaluator="sim")
        ctx.refused(f, " ".join(flags), result, names=names, unchanged=keep)
        if "np.float64" in result.err:
            ctx.record(f, f"{' '.join(flags)}: numbers printed as numbers", DEFECT, result.lines[-1])
    ctx.refused(
        f,
        "inspect --evaluations 0",
        ctx.qdtraj(
            ["inspect", "experimental_box:hinge_close", "--evaluations", "0", "--picture", "none"], evaluator="sim"
        ),
        names=("evaluations",),
    )
    ctx.refused(
        f,
        "inspect nosuch:x",
        ctx.qdtraj(["inspect", "nosuch:x", "--picture", "none"], evaluator="sim"),
        names=("nosuch",),
    )


def family_files(ctx: Context) -> None:
    f = "files"
    bad_yaml = {
        "syntax error": ("suite: s\ntasks:\n  t: [1, 2\n  u: 3\n", ("invalid YAML at line 4, column",)),
        "non-UTF-8": ("suite: s\n# caf\xe9\ntasks: {}\n".encode("latin-1"), ("not UTF-8",)),
        "alias bomb": (f"suite: s\ntasks: {ALIAS_BOMB}\n", ("alias",)),
        "empty": ("", ("empty",)),
        "binary": (os.urandom(512), ("UTF-8",)),
        "a list": ("- 1\n- 2\n", ("mapping",)),
    }
    for kind, (content, names) in bad_yaml.items():
        folder = ctx.folder("yaml")
        path = folder / "s.yaml"
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        out = folder / "out"
        fixed = {
            "run --config": ["run", "--config", str(path), "--out", str(out), "--no-progress"],
            "run --task F:t": ["run", "--task", f"{path}:t", "--out", str(out), "--no-progress"],
            "suite F": ["suite", str(path), "--out", str(out), "--no-progress"],
            "deploy --obstacles F": ["deploy", str(folder / "no_run"), "--obstacles", str(path), "--no-progress"],
            "inspect F:t": ["inspect", f"{path}:t", "--picture", "none"],
        }
        for label, argv in fixed.items():
            if kind == "a list" and label != "run --config" or kind == "empty" and label.startswith("deploy"):
                continue  # an empty obstacle file is a valid one: no obstacles
            started = time.monotonic()
            result = ctx.qdtraj(argv, evaluator="sim", timeout=120)
            ctx.refused(
                f, f"{label} ({kind})", result, names=(str(path), *names), unchanged=lambda out=out: not out.exists()
            )
            if len(result.err) > 2000 or time.monotonic() - started > 60:
                ctx.record(
                    f,
                    f"{label} ({kind}) short and quick",
                    DEFECT,
                    f"{len(result.err)} characters, {time.monotonic() - started:.0f} s",
                )
    run = ctx.finished_run("files")
    damages = {
        "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
        "random bytes": lambda p: p.write_bytes(os.urandom(4096)),
        "empty": lambda p: p.write_bytes(b""),
        "a pickle": lambda p: p.write_bytes(__import__("pickle").dumps({"not": "torch"})),
        "a directory": lambda p: (p.unlink(), p.mkdir()),
    }
    for name in ("checkpoint.pt", "archive.pt"):
        for kind, damage in damages.items():
            copy = ctx.folder("damaged") / "run"
            shutil.copytree(run, copy)
            damage(copy / name)
            keep = unchanged(copy)
            argv = (
                ["run", "--resume", str(copy), "--generations", "3", "--no-progress"]
                if name == "checkpoint.pt"
                else ["replay", str(copy), "--no-progress"]
            )
            ctx.refused(
                f,
                f"{argv[0]} with {name} {kind}",
                ctx.qdtraj(argv, evaluator="fake" if name == "checkpoint.pt" else "sim"),
                names=(str(copy / name),),
                unchanged=keep,
            )
    import torch

    impossible = {
        "NaN genotype": (lambda s, row: s["elites"]["genotype"].__setitem__(row, float("nan")), "not finite"),
        "fitness 5": (lambda s, row: s["elites"]["fitness"].__setitem__(row, 5.0), "outside [0, 1]"),
        "fitness without a grasp": (
            lambda s, row: (s["elites"]["grasp"].__setitem__(row, False), s["elites"]["fitness"].__setitem__(row, 0.9)),
            "without a grasp",
        ),
        "quaternion of norm 3": (
            lambda s, row: s["elites"]["genotype"][row].__setitem__(slice(3, 7), torch.tensor([3.0, 0, 0, 0])),
            "norm 3",
        ),
    }
    for kind, (edit, message) in impossible.items():
        copy = ctx.folder("impossible") / "run"
        shutil.copytree(run, copy)
        state = torch.load(copy / "archive.pt", weights_only=True)
        edit(state, int(state["elites"]["grasp"].nonzero()[0]))
        torch.save(state, copy / "archive.pt")
        summary = json.loads((copy / "summary.json").read_text())
        summary.pop("archive_sha256", None)  # so the archive's own check is what refuses it
        (copy / "summary.json").write_text(json.dumps(summary))
        ctx.refused(
            f,
            f"replay with an archive holding a {kind}",
            ctx.qdtraj(["replay", str(copy), "--no-progress"], evaluator="sim"),
            names=("archive.pt", message),
            unchanged=unchanged(copy),
        )
    for name, content in (
        ("summary.json", b"{not json"),
        ("config.yaml", b"task: [unclosed\n"),
        ("summary.json", b"[1, 2]"),
    ):
        copy = ctx.folder("damaged_text") / "run"
        shutil.copytree(run, copy)
        (copy / name).write_bytes(content)
        ctx.refused(
            f,
            f"replay with {name} {content[:12]!r}",
            ctx.qdtraj(["replay", str(copy), "--no-progress"], evaluator="sim"),
            names=(name,),
            unchanged=unchanged(copy),
        )


def family_writers(ctx: Context) -> None:
    f = "writers"
    out = ctx.folder("writers") / "run"
    first = ctx.start(
        [
            "run",
            "--task",
            "fake:handle",
            "--generations",
            "40",
            "--batch-size",
            "8",
            "--checkpoint-every",
            "2",
            "--seed",
            "1",
            "--num-workers",
            "0",
            "--out",
            str(out),
            "--no-progress",
        ],
        evaluator="slow",
        FAKE_EVALUATOR_DELAY_S="0.5",
    )
    try:
        _wait(lambda: (out / "checkpoint.pt").exists(), first)
        ctx.refused(
            f,
            "a second run into a running run's folder",
            ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(out), *TINY]),
            names=("in use by another writer", f"pid {first.pid}"),
        )
        ctx.refused(
            f,
            "a resume of a running run",
            ctx.qdtraj(["run", "--resume", str(out), "--no-progress"]),
            names=("in use by another writer",),
        )
        first_out, first_err = first.communicate(timeout=300)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(first.pid, signal.SIGKILL)
    history = (out / "history.csv").read_text().splitlines()
    summary = json.loads((out / "summary.json").read_text())
    ctx.survived(
        f,
        "the first writer finishes intact",
        Result(first.returncode, first_out, first_err),
        len(history) == 41 and summary["config"]["seed"] == 1,
        f"{len(history) - 1} history rows, seed {summary['config']['seed']}",
    )


def _wait(condition: Callable[[], bool], process: subprocess.Popen, timeout: float = 600) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if process.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"probe setup: the process ended or took too long: {process.communicate()[1][-2000:]}")
        time.sleep(0.05)


def family_kills(ctx: Context) -> None:
    f = "kills"
    base = [
        "run",
        "--task",
        "fake:handle",
        "--generations",
        "8",
        "--batch-size",
        "8",
        "--checkpoint-every",
        "2",
        "--num-workers",
        "0",
        "--no-progress",
    ]
    straight = ctx.folder("straight") / "run"
    ctx.qdtraj([*base, "--out", str(straight)])
    for how in ("SIGKILL", "SIGINT"):
        out = ctx.folder(how) / "run"
        process = ctx.start([*base, "--out", str(out)], evaluator="slow", FAKE_EVALUATOR_DELAY_S="0.3")
        try:
            _wait(lambda: (out / "checkpoint.pt").exists(), process)
            os.killpg(process.pid, signal.SIGKILL if how == "SIGKILL" else signal.SIGINT)
            stdout, stderr = process.communicate(timeout=120)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
        interrupted = Result(process.returncode, stdout, stderr)
        if how == "SIGINT":
            ctx.refused(
                f,
                "Ctrl-C mid-run",
                interrupted,
                names=("interrupted at generation", f"qdtraj run --resume {out}"),
                status=130,
            )
        resumed = ctx.qdtraj(["run", "--resume", str(out), "--no-progress"])
        same = resumed.rc == 0 and archives_equal(out / "archive.pt", straight / "archive.pt")
        ctx.survived(
            f,
            f"{how} mid-run, then --resume",
            resumed,
            same,
            "the uninterrupted run's archive, bit for bit" if same else "another archive",
        )
    early = ctx.folder("early") / "run"
    process = ctx.start(
        [*base, "--checkpoint-every", "50", "--out", str(early)], evaluator="slow", FAKE_EVALUATOR_DELAY_S="0.3"
    )
    try:
        _wait(
            lambda: (early / "history.csv").exists() and len((early / "history.csv").read_text().splitlines()) > 1,
            process,
        )
        os.killpg(process.pid, signal.SIGINT)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    ctx.refused(
        f,
        "Ctrl-C before the first checkpoint",
        Result(process.returncode, stdout, stderr),
        names=("before the first checkpoint",),
        status=130,
    )
    again = ctx.qdtraj([*base, "--out", str(early)])
    ctx.survived(
        f,
        "a new run in the folder of one stopped before its first checkpoint",
        again,
        (early / "summary.json").exists(),
        "started over",
    )
    if not ctx.simulator:
        return
    sim_run = [
        "run",
        "--task",
        "experimental_box:slider_open",
        "--robot",
        "floating_panda_gripper",
        "--generations",
        "200",
        "--batch-size",
        "4",
        "--checkpoint-every",
        "1",
        "--num-workers",
        "2",
        "--sampler",
        "uniform",
        "--no-progress",
    ]
    for how in ("SIGINT", "SIGKILL"):
        out = ctx.folder(f"workers_{how}") / "run"
        process = ctx.start([*sim_run, "--out", str(out)], evaluator="sim")
        try:
            _wait(lambda: (out / "checkpoint.pt").exists(), process)
            if how == "SIGINT":
                os.killpg(process.pid, signal.SIGINT)
            else:
                os.kill(process.pid, signal.SIGKILL)  # the parent only: its workers are orphaned
            stdout, stderr = process.communicate(timeout=180)  # to the end of the pipes: every worker has exited
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
        result = Result(process.returncode, stdout, stderr)
        if how == "SIGINT":
            ctx.refused(
                f, "Ctrl-C of a run with 2 worker processes", result, names=("interrupted at generation",), status=130
            )
        else:
            quiet = not result.lines and not result.traceback
            ctx.record(
                f,
                "kill -9 of a run's parent: the orphaned workers exit quietly",
                SURVIVED if quiet else DEFECT,
                "no output" if quiet else result.err.strip()[-300:],
                result,
            )


def family_edits(ctx: Context) -> None:
    f = "edits"
    readers = {
        "replay": lambda run: ["replay", str(run), "--no-progress"],
        "export": lambda run: ["export", str(run), "--out", str(run.parent / "dataset"), "--no-progress"],
        "deploy": lambda run: ["deploy", str(run), "--out", str(run.parent / "deployed"), "--no-progress"],
    }
    edits = {}

    def s_target(run: Path, suite: Path) -> None:
        suite.write_text(suite.read_text().replace("s_target: 0deg", "s_target: 10deg", 1))

    def other_task(run: Path, suite: Path) -> None:
        config = run / "config.yaml"
        config.write_text(config.read_text().replace(":hinge_close", ":slider_open"))

    def other_archive(run: Path, suite: Path) -> None:
        other = ctx.finished_run("other", f"{suite}:slider_open", "--seed", "3")
        shutil.copy(other / "archive.pt", run / "archive.pt")

    def other_seed(run: Path, suite: Path) -> None:
        config = run / "config.yaml"
        config.write_text(config.read_text().replace("seed: 0", "seed: 5"))

    edits = {
        "the task's s_target edited": (s_target, "task.s_target"),
        "config.yaml names another task": (other_task, "task.joint"),
        "another run's archive.pt dropped in": (other_archive, "not the archive this run wrote"),
        "config.yaml's seed edited": (other_seed, "seed"),
    }
    for label, (edit, message) in edits.items():
        folder = ctx.folder("edit")
        suite = folder / "box_tasks.yaml"
        shutil.copy(ctx.suite, suite)
        run = folder / "run"
        made = ctx.qdtraj(["run", "--task", f"{suite}:hinge_close", "--out", str(run), *TINY])
        assert made.rc == 0, made.err
        edit(run, suite)
        keep = unchanged(run)
        if label.startswith("the task"):
            ctx.refused(
                f,
                f"run --resume after {label}",
                ctx.qdtraj(["run", "--resume", str(run), "--generations", "3", "--no-progress"]),
                names=(message,),
                unchanged=keep,
            )
        for command, argv in readers.items():
            ctx.refused(
                f,
                f"{command} after {label}",
                ctx.qdtraj(argv(run), evaluator="sim"),
                names=(message,),
                unchanged=lambda run=run: (
                    keep() and not (run.parent / "dataset").exists() and not (run.parent / "deployed").exists()
                ),
            )
    run = ctx.finished_run("version")
    keep = unchanged(run)
    ctx.refused(
        f,
        "replay after a package version changed",
        ctx.qdtraj(["replay", str(run), "--no-progress"], evaluator="sim", QDTRAJ_PROBE_VERSION="9.9.9"),
        names=("version.sapien", "--accept-version-change"),
        unchanged=keep,
    )
    accepted = ctx.qdtraj(
        ["replay", str(run), "--limit", "1", "--no-progress", "--accept-version-change"],
        evaluator="sim",
        QDTRAJ_PROBE_VERSION="9.9.9",
    )
    ctx.survived(
        f,
        "replay --accept-version-change after a version change",
        accepted,
        "replay" in json.loads((run / "summary.json").read_text()),
        "replayed",
    )
    (run / "summary.json").unlink()
    ctx.refused(
        f,
        "replay of a folder without summary.json",
        ctx.qdtraj(["replay", str(run), "--no-progress"], evaluator="sim"),
        names=("summary.json", "--resume"),
    )


def family_links(ctx: Context) -> None:
    f = "links"
    outside = ctx.folder("outside") / "precious.txt"
    outside.write_text("precious\n")
    intact = lambda: outside.read_text() == "precious\n"  # noqa: E731
    out = ctx.folder("lock_link") / "run"
    out.mkdir()
    (out / ".qdtraj.lock").symlink_to(outside)
    ctx.refused(
        f,
        ".qdtraj.lock links outside --out",
        ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(out), *TINY]),
        names=("symbolic link",),
        unchanged=intact,
    )
    run = ctx.finished_run("links")
    for name in ("history.csv", "summary.json", "checkpoint.pt", "config.yaml"):
        copy = ctx.folder("output_link") / "run"
        shutil.copytree(run, copy)
        shutil.copy(copy / name, outside.parent / f"{name}.target")
        (copy / name).unlink()
        (copy / name).symlink_to(outside.parent / f"{name}.target")
        target = unchanged(outside.parent)
        ctx.refused(
            f,
            f"run --resume with {name} a link",
            ctx.qdtraj(["run", "--resume", str(copy), "--generations", "4", "--no-progress"]),
            names=("symbolic link", name),
            unchanged=lambda target=target: target() and intact(),
        )
    copy = ctx.folder("log_link") / "run"
    shutil.copytree(run, copy)
    (copy / "replay_joint.jsonl").symlink_to(outside)
    ctx.refused(
        f,
        "replay with replay_joint.jsonl a link",
        ctx.qdtraj(["replay", str(copy), "--no-progress"], evaluator="sim"),
        names=("symbolic link",),
        unchanged=intact,
    )
    dangling = ctx.folder("dangling") / "run"
    dangling.symlink_to(dangling.parent / "gone")
    ctx.refused(
        f,
        "run --out a dangling link",
        ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(dangling), *TINY]),
        names=("symbolic link", "gone"),
        unchanged=lambda: not (dangling.parent / "gone").exists(),
    )
    ctx.refused(
        f,
        "export --out a dangling link",
        ctx.qdtraj(["export", str(run), "--out", str(dangling), "--no-progress"], evaluator="sim"),
        names=("symbolic link",),
        unchanged=lambda: not (dangling.parent / "gone").exists(),
    )
    linked = ctx.folder("linked_out")
    (linked / "real").mkdir()
    (linked / "run").symlink_to(linked / "real")
    result = ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(linked / "run"), *TINY])
    ctx.survived(
        f,
        "run --out a link to an empty folder (the user's choice)",
        result,
        (linked / "real" / "summary.json").exists(),
        "ran in the linked folder",
    )


@contextlib.contextmanager
def read_only(folder: Path):
    """``folder`` unwritable: a read-only bind mount as root, else its permissions."""
    if os.geteuid() != 0:
        mode = folder.stat().st_mode
        folder.chmod(0o555)
        try:
            yield True
        finally:
            folder.chmod(mode)
        return
    if subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True).returncode != 0:
        yield False
        return
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)], check=True, capture_output=True)
        yield True
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def family_folders(ctx: Context) -> None:
    f = "folders"
    mine = ctx.folder("users_folder")
    for name, text in (("history.csv", "a,b\n1,2\n"), ("config.yaml", "mine: true\n"), ("notes.txt", "keep\n")):
        (mine / name).write_text(text)
    ctx.refused(
        f,
        "run --out a folder of the user's files",
        ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(mine), *TINY]),
        names=("not a qdtraj run folder",),
        unchanged=unchanged(mine),
    )
    a_file = ctx.folder("a_file") / "file"
    a_file.write_text("mine\n")
    keep = unchanged(a_file.parent)
    ctx.refused(
        f,
        "run --out a file",
        ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(a_file), *TINY]),
        names=("not a folder",),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "run --out under a file",
        ctx.qdtraj(["run", "--task", "fake:handle", "--out", str(a_file / "run"), *TINY]),
        names=(str(a_file),),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "study --out a file",
        ctx.qdtraj(
            [
                "study",
                "--tasks",
                "fake:handle",
                "--seeds",
                "0",
                "--generations",
                "1",
                "--batch-size",
                "4",
                "--out",
                str(a_file),
                "--no-progress",
            ]
        ),
        names=("not a folder",),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "suite --out a file",
        ctx.qdtraj(["suite", str(ctx.suite), "--out", str(a_file), "--no-progress"], evaluator="sim"),
        names=("not a folder",),
        unchanged=keep,
    )
    ctx.refused(
        f,
        "inspect --json a folder",
        ctx.qdtraj(
            ["inspect", "experimental_box:hinge_close", "--json", str(a_file.parent), "--picture", "none"],
            evaluator="sim",
        ),
        names=("--json",),
        unchanged=keep,
    )
    run = ctx.finished_run("folders")
    taken = ctx.folder("taken")
    (taken / "keep.txt").write_text("x")
    ctx.refused(
        f,
        "export --out a folder with files",
        ctx.qdtraj(["export", str(run), "--out", str(taken), "--no-progress"], evaluator="sim"),
        names=("not an empty folder",),
        unchanged=unchanged(taken),
    )
    ctx.refused(
        f,
        "deploy --out a folder with files",
        ctx.qdtraj(["deploy", str(run), "--out", str(taken), "--no-progress"], evaluator="sim"),
        names=("not an empty folder",),
        unchanged=unchanged(taken),
    )
    with read_only(run) as possible:
        if possible:
            for argv in (
                ["run", "--resume", str(run), "--generations", "3", "--no-progress"],
                ["replay", str(run), "--no-progress"],
                ["deploy", str(run), "--no-progress"],
            ):
                ctx.refused(
                    f,
                    f"{argv[0]} on an unwritable run folder",
                    ctx.qdtraj(argv, evaluator="fake" if argv[0] == "run" else "sim"),
                    names=(str(run), "not writable"),
                )
    locked = ctx.folder("locked_parent")
    with read_only(locked) as possible:
        if possible:
            ctx.refused(
                f,
                "export under an unwritable parent",
                ctx.qdtraj(["export", str(run), "--out", str(locked / "ds"), "--no-progress"], evaluator="sim"),
                names=(str(locked), "not writable"),
            )
            result = ctx.qdtraj(["export", str(run), "--out", str(locked / "ds"), "--no-progress"], evaluator="sim")
            if ".tmp" in result.err or ".lock" in result.err:
                ctx.record(f, "export under an unwritable parent names no staging file", DEFECT, result.lines[-1])
    if os.geteuid() == 0:
        disk = ctx.folder("disk")
        if (
            subprocess.run(
                ["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(disk)], capture_output=True
            ).returncode
            == 0
        ):
            try:
                out = disk / "run"
                full = ctx.qdtraj(
                    [
                        "run",
                        "--task",
                        "fake:handle",
                        "--generations",
                        "8",
                        "--batch-size",
                        "16",
                        "--checkpoint-every",
                        "2",
                        "--num-workers",
                        "0",
                        "--out",
                        str(out),
                        "--no-progress",
                    ]
                )
                ctx.refused(f, "a full disk mid-run", full, names=("disk full", "--resume"))
                subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
                resumed = ctx.qdtraj(["run", "--resume", str(out), "--no-progress"])
                ctx.survived(
                    f,
                    "--resume once space is freed",
                    resumed,
                    (out / "summary.json").exists(),
                    "finished from the last checkpoint",
                )
            finally:
                subprocess.run(["umount", str(disk)], check=True)


LIBRARY_PRELUDE = """
import sys

import gymnasium as gym

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.core.errors import QDTrajError

ENV = "ArticulationActivation-v0"


def refused(call):
    try:
        call()
    except QDTrajError as error:
        print(f"qdtraj library: error: {error}", file=sys.stderr)
        sys.exit(2)
    sys.exit(0)
"""
LIBRARY_CASES = {
    "gym.make(num_envs=0)": ("refused(lambda: gym.make(ENV, num_envs=0, render_backend='none'))", "num_envs"),
    "gym.make(num_envs=-1)": ("refused(lambda: gym.make(ENV, num_envs=-1, render_backend='none'))", "num_envs"),
    "gym.make(sim_backend='bogus')": (
        "refused(lambda: gym.make(ENV, sim_backend='bogus', render_backend='none'))",
        "bogus",
    ),
    "gym.make(robot_uids='nope')": ("refused(lambda: gym.make(ENV, robot_uids='nope', render_backend='none'))", "nope"),
    "env.evaluate_genotypes after close()": (
        """
env = gym.make(ENV, robot_uids="floating_panda_gripper", render_backend="none").unwrapped
env.close()
refused(lambda: env.evaluate_genotypes(None))
""",
        "closed",
    ),
    "Evaluator.evaluate after close()": (
        """
from qdtraj_maniskill.evaluation.evaluator import Evaluator

evaluator = Evaluator("experimental_box:hinge_close", robot="floating_panda_gripper", num_workers=0)
evaluator.close()
refused(lambda: evaluator.evaluate([[0, 0, 0, 1, 0, 0, 0]]))
""",
        "closed",
    ),
    "Evaluator(robot='nope', num_workers=1)": (
        """
import multiprocessing
import time

from qdtraj_maniskill.evaluation.evaluator import Evaluator

try:
    Evaluator("experimental_box:hinge_close", robot="nope", num_workers=1)
except QDTrajError as error:
    time.sleep(1)
    alive = multiprocessing.active_children()
    print(f"qdtraj library: error: {error}" + (f" ({len(alive)} workers alive)" if alive else ""), file=sys.stderr)
    sys.exit(1 if alive else 2)
""",
        "nope",
    ),
    "GridArchive.load of fitness 5": (
        """
import os
import tempfile

import torch

from qdtraj_maniskill.qd.archive import GridArchive

archive = GridArchive(low=[0, 0, 0], high=[1, 1, 1], cell_size=0.5)
genotype = torch.tensor([[0.1, 0.1, 0.1, 1, 0, 0, 0.0]])
archive.add_batch(genotype, genotype[:, :3], torch.tensor([0.5]), torch.tensor([True]))
state = archive.state_dict()
state["elites"]["fitness"][0] = 5.0
path = os.path.join(tempfile.mkdtemp(), "a.pt")
torch.save(state, path)
refused(lambda: GridArchive.load(path))
""",
        "outside [0, 1]",
    ),
}
"""The Python API's probes: each a script after :data:`LIBRARY_PRELUDE`, the message it must name."""
GRAD_GENOTYPES = """
import gymnasium as gym
import torch

import qdtraj_maniskill  # noqa: F401
from qdtraj_maniskill.assets.box_handles import handle_genotype

env = gym.make("ArticulationActivation-v0", task="experimental_box:slider_open", robot_uids="floating_panda_gripper",
               render_backend="none").unwrapped
genotype = handle_genotype("slider_open") + torch.tensor([[0, 0, 0.2, 0, 0, 0, 0.0]])
plain, with_grad = env.evaluate_genotypes(genotype), env.evaluate_genotypes(genotype.clone().requires_grad_(True))
assert torch.equal(plain.trajectory, with_grad.trajectory)
"""


def family_library(ctx: Context) -> None:
    f = "library"
    for name, (code, message) in LIBRARY_CASES.items():
        ctx.refused(f, name, ctx.python(LIBRARY_PRELUDE + code), names=(message,))
    grad = ctx.python(GRAD_GENOTYPES)
    ctx.survived(f, "env.evaluate_genotypes of genotypes that require grad", grad, True, "evaluated as their values")


# ====================================================================================== the table
def table(outcomes: list[Outcome]) -> str:
    rows = [("family", "probes", REFUSED, SURVIVED, "defects", "tracebacks")]
    for family in [*FAMILIES, "all"]:
        chosen = [o for o in outcomes if family in ("all", o.family)]
        if not chosen:
            continue
        count = lambda status: sum(o.status == status for o in chosen)  # noqa: E731
        rows.append(
            (family, len(chosen), count(REFUSED), count(SURVIVED), count(DEFECT), sum(o.traceback for o in chosen))
        )
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(rows[0]))]
    lines = [
        "| "
        + " | ".join(str(v).ljust(w) if i == 0 else str(v).rjust(w) for i, (v, w) in enumerate(zip(row, widths)))
        + " |"
        for row in rows
    ]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--families", default=",".join(FAMILIES), help=f"comma list of {', '.join(FAMILIES)} (default: all)"
    )
    parser.add_argument(
        "--no-simulator", action="store_true", help="skip the probes of the simulation's worker processes (the slowest)"
    )
    parser.add_argument(
        "--keep", metavar="DIR", default=None, help="probe in DIR and keep it (default: a temporary folder, removed)"
    )
    args = parser.parse_args(argv)
    families = [name.strip() for name in args.families.split(",") if name.strip()]
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        parser.error(f"unknown families {unknown}; known: {list(FAMILIES)}")
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="qdtraj_probes_"))
    root.mkdir(parents=True, exist_ok=True)
    ctx = Context(root=root.resolve(), simulator=not args.no_simulator)
    started = time.monotonic()
    try:
        for name in families:
            print(f"{name}:", flush=True)
            family_started = time.monotonic()
            try:
                globals()[f"family_{name}"](ctx)
            except Exception as error:  # noqa: BLE001  (a probe's own setup failing is a defect to report, not a crash)
                ctx.record(name, "probe setup", DEFECT, f"{type(error).__name__}: {error}"[:300])
            print(f"  ({time.monotonic() - family_started:.0f} s)", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print()
    print(table(ctx.outcomes))
    print(f"\n{len(ctx.outcomes)} probes in {time.monotonic() - started:.0f} s")
    return 1 if any(o.status == DEFECT for o in ctx.outcomes) else 0


if __name__ == "__main__":
    sys.exit(main())
