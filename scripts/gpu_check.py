"""The GPU check in one command (``scripts/gpu_check.sh`` runs this): the ``gpu`` tests, then
``qdtraj bench --sim-backend physx_cuda`` at 1,024 and 4,096 sub-scenes with
``reconfiguration_freq`` 0 and 1, all within a time budget, summed up in one Markdown file.

Exit status: 0 when every step passed and the throughput target was met, 1 when something
failed, timed out or missed the target, 3 when there is no CUDA device (nothing is run; the
summary says so).
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = "runs/gpu_check/summary.md"
DEFAULT_BUDGET_S = 480
TARGET_EVALS_PER_S = 2000.0
TARGET_NUM_ENVS = 4096
BENCH_ARGS = (
    "--sim-backend",
    "physx_cuda",
    "--num-envs",
    "1024,4096",
    "--reconfiguration-freq",
    "0,1",
    "--generations",
    "3",
)
TESTS_SHARE = 0.6
"""Share of the budget the tests may take when the benchmark follows."""
EXIT_OK, EXIT_FAILED, EXIT_NO_GPU = 0, 1, 3


@dataclass
class Step:
    """One command of the check and what came of it."""

    name: str
    command: list[str]
    returncode: int | None = None  # None: not run; -1: timed out
    seconds: float = 0.0
    output: str = ""

    @property
    def passed(self) -> bool:
        return self.returncode == 0


@dataclass
class Summary:
    environment: dict[str, str]
    steps: list[Step] = field(default_factory=list)
    tests: list[tuple[str, str, str]] = field(default_factory=list)  # (test id, outcome, message)
    bench_rows: list[dict[str, float]] = field(default_factory=list)
    note: str = ""


Runner = Callable[[list[str], float], tuple[int, str]]
"""``(command, timeout_s) -> (returncode, stdout and stderr)``; -1 on timeout."""


def run_command(command: list[str], timeout_s: float) -> tuple[int, str]:
    try:
        done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=max(timeout_s, 1))
    except subprocess.TimeoutExpired as error:
        output = (error.stdout or b"").decode() if isinstance(error.stdout, bytes) else error.stdout or ""
        return -1, output + f"\n[timed out after {timeout_s:.0f} s]"
    return done.returncode, done.stdout + done.stderr


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="scripts/gpu_check.sh", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=DEFAULT_OUT, help="the summary file to write (default: %(default)s)")
    parser.add_argument(
        "--budget-s", type=float, default=DEFAULT_BUDGET_S, help="time for everything, seconds (default: %(default)s)"
    )
    parser.add_argument("--skip-tests", action="store_true", help="only the benchmark")
    parser.add_argument("--skip-bench", action="store_true", help="only the gpu tests")
    parser.add_argument("--python", default=sys.executable, help="the interpreter to run them with (default: this one)")
    args = parser.parse_args(argv)
    if args.budget_s <= 0:
        parser.error(f"--budget-s must be > 0, got {args.budget_s}")
    if args.skip_tests and args.skip_bench:
        parser.error("--skip-tests and --skip-bench leave nothing to run")
    return args


def environment() -> dict[str, str]:
    import torch

    info = {"python": platform.python_version(), "torch": torch.__version__, "cuda": str(torch.cuda.is_available())}
    if torch.cuda.is_available():
        info["device"] = torch.cuda.get_device_name(0)
        info["cuda_version"] = str(torch.version.cuda)
    for package in ("mani_skill", "sapien"):
        try:
            info[package] = __import__(package).__version__
        except Exception as error:  # noqa: BLE001  (reported, not fatal)
            info[package] = f"unavailable ({type(error).__name__})"
    return info


def parse_junit(path: Path) -> list[tuple[str, str, str]]:
    """``(test id, passed|failed|error|skipped, message)`` per test case of a pytest JUnit XML."""
    if not path.exists():
        return []
    cases = []
    for case in ElementTree.parse(path).getroot().iter("testcase"):
        test_id = f"{case.get('classname', '')}::{case.get('name', '')}"
        outcome, message = "passed", ""
        for kind in ("failure", "error", "skipped"):
            element = case.find(kind)
            if element is not None:
                outcome = {"failure": "failed"}.get(kind, kind)
                message = (element.get("message") or "").splitlines()[0][:200] if element.get("message") else ""
                break
        cases.append((test_id, outcome, message))
    return cases


def parse_bench(output: str) -> list[dict[str, float]]:
    """The rows of ``qdtraj bench --sim-backend physx_cuda``'s table (``bench_backends.bench_gpu``)."""
    rows, header = [], None
    for line in output.splitlines():
        words = line.split()
        if words[:2] == ["num_envs", "reconf_freq"]:
            header = [
                "num_envs",
                "reconfiguration_freq",
                "build_s",
                "s_per_batch",
                "evals_per_s",
                "grasp_rate",
                "success_rate",
            ]
            continue
        if header and len(words) == len(header):
            try:
                rows.append(dict(zip(header, map(float, words))))
            except ValueError:
                continue
    return rows


def target_met(rows: list[dict[str, float]]) -> bool:
    """At least :data:`TARGET_EVALS_PER_S` at :data:`TARGET_NUM_ENVS` sub-scenes, best ``reconfiguration_freq``."""
    best = [row["evals_per_s"] for row in rows if int(row["num_envs"]) == TARGET_NUM_ENVS]
    return bool(best) and max(best) >= TARGET_EVALS_PER_S


def write_summary(path: Path, summary: Summary) -> None:
    lines = ["# GPU check", ""]
    if summary.note:
        lines += [f"**{summary.note}**", ""]
    lines += ["## Environment", ""] + [f"- {key}: {value}" for key, value in summary.environment.items()] + [""]
    if summary.steps:
        lines += ["## Steps", "", "| step | status | seconds | command |", "| --- | --- | --- | --- |"]
        for step in summary.steps:
            status = {None: "not run", -1: "TIMED OUT", 0: "passed"}.get(step.returncode, f"FAILED ({step.returncode})")
            lines.append(f"| {step.name} | {status} | {step.seconds:.0f} | `{' '.join(step.command)}` |")
        lines.append("")
    if summary.tests:
        counts = {
            outcome: sum(t[1] == outcome for t in summary.tests) for outcome in ("passed", "failed", "error", "skipped")
        }
        lines += [
            "## GPU tests",
            "",
            ", ".join(f"{n} {outcome}" for outcome, n in counts.items()),
            "",
            "| test | outcome | message |",
            "| --- | --- | --- |",
        ]
        lines += [
            f"| {test} | {outcome} | {message.replace('|', '/')} |" for test, outcome, message in summary.tests
        ] + [""]
    if summary.bench_rows:
        lines += ["## Throughput (qdtraj bench --sim-backend physx_cuda, panda, door hinge_close)", ""]
        lines += [
            "| num_envs | reconfiguration_freq | eval/s | s/batch | build + first batch s |",
            "| --- | --- | --- | --- | --- |",
        ]
        for row in summary.bench_rows:
            lines.append(
                f"| {int(row['num_envs'])} | {int(row['reconfiguration_freq'])} | {row['evals_per_s']:.0f} | "
                f"{row['s_per_batch']:.3f} | {row['build_s']:.1f} |"
            )
        verdict = "met" if target_met(summary.bench_rows) else "NOT met"
        lines += ["", f"Target >= {TARGET_EVALS_PER_S:.0f} eval/s at {TARGET_NUM_ENVS} sub-scenes: {verdict}", ""]
    failed = [step for step in summary.steps if step.returncode not in (0, None)]
    for step in failed:
        lines += [f"## Output of {step.name} (last 60 lines)", "", "```", *step.output.splitlines()[-60:], "```", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines), encoding="utf-8")


def main(
    argv: Sequence[str] | None = None, *, runner: Runner = run_command, cuda_available: Callable[[], bool] | None = None
) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    if cuda_available is None:
        import torch

        cuda_available = torch.cuda.is_available
    summary = Summary(environment=environment())
    if not cuda_available():
        summary.note = "No CUDA device: nothing was run (the gpu tests skip, the benchmark needs physx_cuda)."
        write_summary(out, summary)
        print(f"gpu_check: no CUDA device, nothing run -> {out}", file=sys.stderr)
        return EXIT_NO_GPU
    started = time.monotonic()
    out.parent.mkdir(parents=True, exist_ok=True)
    junit = out.with_name(out.stem + "_junit.xml")
    if not args.skip_tests:
        summary.steps.append(
            Step(
                "gpu tests",
                [
                    args.python,
                    "-m",
                    "pytest",
                    "-q",
                    "-m",
                    "gpu",
                    "tests/envs/test_gpu.py",
                    f"--junitxml={junit}",
                    "-p",
                    "no:cacheprovider",
                ],
            )
        )
    if not args.skip_bench:
        summary.steps.append(Step("bench", [args.python, "-m", "qdtraj_maniskill.cli", "bench", *BENCH_ARGS]))
    for index, step in enumerate(summary.steps):
        left = args.budget_s - (time.monotonic() - started)
        if left <= 1:
            break
        if index + 1 < len(summary.steps):
            left *= TESTS_SHARE  # keep time for the benchmark
        step_started = time.monotonic()
        step.returncode, step.output = runner(step.command, left)
        step.seconds = time.monotonic() - step_started
        print(
            f"gpu_check: {step.name}: {'passed' if step.passed else 'FAILED'} in {step.seconds:.0f} s", file=sys.stderr
        )
    summary.tests = parse_junit(junit)
    junit.unlink(missing_ok=True)  # its content is in the summary: one file
    bench = next((step for step in summary.steps if step.name == "bench"), None)
    if bench is not None:
        summary.bench_rows = parse_bench(bench.output)
    ok = all(step.passed for step in summary.steps) and (bench is None or target_met(summary.bench_rows))
    outcome = "All passed" if ok else "Something failed, timed out or missed the target"
    summary.note = f"{outcome} in {time.monotonic() - started:.0f} s (budget {args.budget_s:.0f} s)."
    write_summary(out, summary)
    print(f"gpu_check: {summary.note} -> {out}", file=sys.stderr)
    return EXIT_OK if ok else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
