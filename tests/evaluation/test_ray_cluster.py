"""``qdtraj suite --ray`` on a two-node Ray cluster simulated on this machine
(``ray.cluster_utils.Cluster``, one CPU per node) that loses a node mid-way.

The runs use the fake evaluator (slowed down, so they last long enough to be interrupted) on
the packaged box suite. When two runs are under way, one on each node, the worker node is
removed: its run must be retried on the head node from its last checkpoint, and the suite must
end with every task's result present exactly once, equal to a suite run without Ray.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from qdtraj_maniskill.experiments.batch import read_summary
from qdtraj_maniskill.experiments.run import CHECKPOINT_FILE, HISTORY_FILE, SUMMARY_FILE
from qdtraj_maniskill.experiments.suite import SUITE_RESULTS_FILE, SuiteConfig, run_suite
from support.fake_evaluator import SlowFakeFactory, fake_factory
from support.paths import TESTS as TESTS_DIR
from support.ray_start import with_retries

ray = pytest.importorskip("ray", reason="the Ray backend needs the [ray] extra")

# Several minutes on the 2-core CI machine (Ray start-up of two nodes, a suite): run with -m slow.
pytestmark = pytest.mark.slow
from ray.cluster_utils import Cluster  # noqa: E402

GENERATIONS = 8
STEP_DELAY_S = 0.4
# Node death is noticed after a few missed health checks; the defaults take about 30 s.
FAST_FAILURE_DETECTION = {
    "health_check_initial_delay_ms": 0,
    "health_check_period_ms": 500,
    "health_check_failure_threshold": 3,
}
RESULT_COLUMNS = ["task", "status", "generations", "evaluations", "num_grasps", "num_successes", "coverage_percent"]


@pytest.fixture(scope="module")
def cluster():
    # The workers import the fake evaluator the factory pickles by reference.
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(TESTS_DIR), os.environ.get("PYTHONPATH")])))
        clusters = []

        def start():
            clusters.append(Cluster())
            clusters[-1].add_node(
                num_cpus=1, include_dashboard=False, _system_config=FAST_FAILURE_DETECTION
            )  # the head
            worker = clusters[-1].add_node(num_cpus=1)
            ray.init(address=clusters[-1].address, configure_logging=False)
            clusters[-1].wait_for_nodes()
            return clusters[-1], worker

        def cleanup():
            ray.shutdown()
            clusters[-1].shutdown()

        cluster, worker = with_retries(start, cleanup)
        yield cluster, worker
        ray.shutdown()
        cluster.shutdown()


def running_runs(out: Path) -> list[Path]:
    """Run folders holding a checkpoint but no summary yet: runs under way."""
    return [run for run in out.glob("*/") if (run / CHECKPOINT_FILE).exists() and not (run / SUMMARY_FILE).exists()]


def test_suite_survives_a_lost_node_with_every_result_once(cluster, tmp_path):
    head_cluster, worker = cluster
    settings = dict(suite="experimental_box", generations=GENERATIONS, batch_size=8, checkpoint_every=1)
    config = SuiteConfig(**settings, out=str(tmp_path / "ray"))
    outcome = {}

    def run():
        outcome["result"] = run_suite(
            config, evaluator_factory=SlowFakeFactory(STEP_DELAY_S), progress=False, backend="ray"
        )

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 900  # a loaded machine takes minutes to start the workers
    # One CPU per node: two runs under way means one on each node.
    while len(running_runs(Path(config.out))) < 2 and thread.is_alive():
        assert time.monotonic() < deadline, "two runs never ran at once"
        time.sleep(0.05)
    head_cluster.remove_node(worker)
    thread.join(timeout=300)
    assert not thread.is_alive()

    result = outcome["result"]
    results = pd.read_csv(Path(config.out) / SUITE_RESULTS_FILE)
    tasks = ["hinge_close", "hinge_open", "slider_open", "slider_close"]
    assert sorted(results["task"]) == sorted(tasks)  # each task once
    assert (results["status"] == "ok").all(), results
    resumed = []
    for task in tasks:
        summary = read_summary(Path(config.out) / task)
        assert summary["generations"] == GENERATIONS and summary["evaluations"] == GENERATIONS * 8
        generations = pd.read_csv(Path(config.out) / task / HISTORY_FILE)["generation"].tolist()
        assert generations == list(range(GENERATIONS))  # no generation lost or written twice
        if summary["resumed_from_generation"] is not None:
            resumed.append(task)
    assert len(resumed) == 1, f"exactly the run on the removed node is resumed, got {resumed}"
    assert len(result.entries) == len(tasks)

    local = run_suite(
        SuiteConfig(**settings, out=str(tmp_path / "local")), evaluator_factory=fake_factory, progress=False
    )
    columns = [c for c in RESULT_COLUMNS if c in results.columns]
    assert len(columns) >= 4
    expected = local.results.sort_values("task")[columns].reset_index(drop=True)
    pd.testing.assert_frame_equal(
        results.sort_values("task")[columns].reset_index(drop=True), expected, check_dtype=False
    )
