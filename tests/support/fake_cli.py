"""``qdtraj`` with the fake evaluator, for tests that need a separate process (SIGKILL).

Usage: ``python tests/fake_cli.py run --out DIR ...``; ``FAKE_EVALUATOR_DELAY_S`` (seconds per
batch, default 0) slows evaluation down so the test can kill the run mid-way.
"""

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, where support/ is

from qdtraj_maniskill.cli.commands import main  # noqa: E402
from support.fake_evaluator import FakeEvaluator  # noqa: E402


def slow_factory(config) -> FakeEvaluator:
    return FakeEvaluator(task_ref=config.task, step_delay_s=float(os.environ.get("FAKE_EVALUATOR_DELAY_S", "0")))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:], evaluator_factory=slow_factory))
