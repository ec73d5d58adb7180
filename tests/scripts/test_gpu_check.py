"""``scripts/gpu_check.sh``'s CPU-side logic: arguments, the no-GPU path, step budgets and the
summary file, with a fake command runner standing in for the GPU tests and the benchmark."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from support.paths import SCRIPTS

_spec = importlib.util.spec_from_file_location("gpu_check", SCRIPTS / "gpu_check.py")
gpu_check = importlib.util.module_from_spec(_spec)
sys.modules["gpu_check"] = gpu_check  # dataclasses look their module up there
_spec.loader.exec_module(gpu_check)

JUNIT = """<?xml version="1.0" encoding="utf-8"?><testsuites><testsuite name="pytest" tests="3">
<testcase classname="tests.test_gpu" name="test_handle_genotypes_succeed_in_every_sub_scene[hinge_close-panda]" time="9.1"/>
<testcase classname="tests.test_gpu" name="test_gpu_equals_cpu_within_tolerance[slider_open-panda]" time="4.0">
<failure message="AssertionError: grasp_success: GPU and CPU agree on 80% of the random genotypes">trace</failure></testcase>
<testcase classname="tests.test_gpu" name="test_gpu_run_replays_and_exports" time="0.0"><skipped message="no CUDA"/></testcase>
</testsuite></testsuites>"""  # noqa: E501  (a JUnit report as pytest writes it, one element a line)


def bench_output(rate_at_4096: float) -> str:
    return "\n".join(
        [
            "experimental_box:hinge_close (panda) on physx_cuda: ...",
            "num_envs reconf_freq  build s  s/batch    eval/s  grasp success",
            "    1024           0     20.0    0.800    1280.0   0.10    0.05",
            "    1024           1     25.0    1.500     682.7   0.10    0.05",
            f"    4096           0     40.0    1.700    {rate_at_4096:.1f}   0.10    0.05",
            "    4096           1     60.0    5.000     819.2   0.10    0.05",
        ]
    )


class FakeRunner:
    def __init__(self, rate_at_4096: float):
        self.rate, self.calls = rate_at_4096, []

    def __call__(self, command, timeout_s):
        self.calls.append((command, timeout_s))
        if "pytest" in command:
            junit = next(arg.split("=", 1)[1] for arg in command if arg.startswith("--junitxml="))
            Path(junit).write_text(JUNIT)
            return 1, "1 failed, 1 passed, 1 skipped"
        return 0, bench_output(self.rate)


def test_arguments_are_checked():
    assert gpu_check.parse_args([]).budget_s == gpu_check.DEFAULT_BUDGET_S
    for bad in (["--budget-s", "0"], ["--skip-tests", "--skip-bench"]):
        with pytest.raises(SystemExit):
            gpu_check.parse_args(bad)


def test_without_cuda_nothing_runs_and_the_summary_says_so(tmp_path):
    runner = FakeRunner(2500)
    out = tmp_path / "summary.md"
    assert gpu_check.main(["--out", str(out)], runner=runner, cuda_available=lambda: False) == gpu_check.EXIT_NO_GPU
    assert runner.calls == [] and "No CUDA device" in out.read_text()


@pytest.mark.parametrize("rate", [2500.0, 1500.0])
def test_summary_holds_tests_bench_and_target(tmp_path, rate):
    runner = FakeRunner(rate)
    out = tmp_path / "check" / "summary.md"
    assert (
        gpu_check.main(["--out", str(out), "--budget-s", "100"], runner=runner, cuda_available=lambda: True)
        == gpu_check.EXIT_FAILED
    )
    (tests, tests_timeout), (bench, bench_timeout) = runner.calls
    assert "tests/envs/test_gpu.py" in tests and tests_timeout <= 100 * gpu_check.TESTS_SHARE
    assert bench[-len(gpu_check.BENCH_ARGS) :] == list(gpu_check.BENCH_ARGS) and bench_timeout <= 100
    text = out.read_text()
    assert sorted(p.name for p in out.parent.iterdir()) == ["summary.md"]  # one file
    assert "1 passed, 1 failed, 0 error, 1 skipped" in text and "agree on 80%" in text
    assert f"| 4096 | 0 | {rate:.0f} |" in text
    assert ("Target >= 2000 eval/s at 4096 sub-scenes: met" in text) == (rate >= 2000)


def test_bench_only_meeting_the_target_passes(tmp_path):
    out = tmp_path / "summary.md"
    assert (
        gpu_check.main(["--out", str(out), "--skip-tests"], runner=FakeRunner(2500), cuda_available=lambda: True)
        == gpu_check.EXIT_OK
    )
    assert "All passed" in out.read_text()


def test_shell_script_on_this_machine(tmp_path):
    out = tmp_path / "summary.md"
    done = subprocess.run(
        ["bash", str(SCRIPTS / "gpu_check.sh"), "--out", str(out)],
        env={"PYTHON": sys.executable, "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present: the full check is scripts/gpu_check.sh itself")
    assert done.returncode == gpu_check.EXIT_NO_GPU, done.stderr
    assert "No CUDA device" in out.read_text()
