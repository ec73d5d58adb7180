"""The batch Evaluator: worker sharding gives the same results as one in-process env."""

from __future__ import annotations

import pytest
import torch

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.errors import ClosedError
from qdtraj_maniskill.core.genotypes import GenotypeError, random_genotypes
from qdtraj_maniskill.evaluation.evaluator import Evaluator, EvaluatorSettingsError
from qdtraj_maniskill.evaluation.warm_workers import start_warm_workers, stop_warm_workers


def _batch() -> torch.Tensor:
    handle = handle_genotype("slider_open")
    around = handle.repeat(5, 1)
    around[:, :3] += torch.linspace(-0.02, 0.02, 5)[:, None]
    far = handle.clone()
    far[0, 0] -= 0.2
    return torch.cat([around, far])


def test_workers_match_in_process_and_order():
    genotypes = _batch()
    with Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", num_workers=0) as local:
        expected = local.evaluate(genotypes)
        low, high = local.search_region()
        layout = local.result_layout
    # Started in the background: the first call that needs the workers waits for their envs.
    pool = Evaluator(
        "experimental_box:slider_open", robot="floating_panda_gripper", num_workers=2, background_start=True
    )
    with pool:
        assert pool.num_workers == 2
        # Submitted while the workers build: the batch waits in their pipes, the caller does not.
        pool.submit(genotypes[:3])
        assert not pool.collected_ready() and not pool.workers_ready()
        with pytest.raises(EvaluatorSettingsError, match="not collected"):
            pool.evaluate(genotypes)
        submitted = pool.collect()
        assert pool.workers_ready()
        got = pool.evaluate(genotypes)
        assert all(torch.equal(a, b) for a, b in zip(pool.search_region(), (low, high)))
        assert pool.result_layout == layout
        single = pool.evaluate(genotypes[-1:])  # fewer rows than workers
        pool.submit(genotypes)  # a batch no one collects: close() kills the workers evaluating it
        processes = [process for _, process in pool._workers]
    assert not any(process.is_alive() for process in processes)
    assert torch.equal(got.fitness, expected.fitness)
    assert torch.equal(got.trajectory, expected.trajectory)
    assert torch.equal(single.fitness, expected.fitness[-1:])
    assert torch.equal(submitted.trajectory, expected.trajectory[:3])
    with Evaluator("experimental_box:slider_open", num_workers=0) as local:
        with pytest.raises(EvaluatorSettingsError, match="worker processes"):
            local.submit(genotypes)
    got.check_layout(layout)
    assert bool(got.success[0:5].any()) and not bool(got.grasp_success[-1])


def test_warm_workers_started_before_the_task_evaluate_as_any_worker():
    warm = start_warm_workers(1)  # importing the simulator while this process goes on
    idle = start_warm_workers(1)
    stop_warm_workers(idle)  # never handed a task: ended
    assert not idle[0][1].is_alive()
    genotypes = _batch()[:4]
    with Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", warm_workers=warm) as pool:
        assert pool.num_workers == 1
        got = pool.evaluate(genotypes)
    assert not warm[0][1].is_alive()
    with Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", num_workers=0) as local:
        expected = local.evaluate(genotypes)
    assert torch.equal(got.trajectory, expected.trajectory) and torch.equal(got.fitness, expected.fitness)
    with pytest.raises(EvaluatorSettingsError, match="local backend"):
        Evaluator("experimental_box:slider_open", backend="ray", warm_workers=[object()])


def test_closed_while_its_workers_build_it_leaves_none_running():
    pool = Evaluator("experimental_box:slider_open", num_workers=2, background_start=True)
    processes = [process for _, process in pool._workers]
    pool.close()
    assert processes and not any(process.is_alive() for process in processes)
    with pytest.raises(ClosedError):
        pool.evaluate(_batch())


def test_evaluator_rejects_bad_batches():
    with Evaluator("experimental_box:slider_open", num_workers=0) as local:
        with pytest.raises(GenotypeError):
            local.evaluate(torch.zeros(3, 6))
        low, high = local.search_region()
        assert torch.all(high > low)
        result = local.evaluate(random_genotypes(2, low, high, generator=torch.Generator().manual_seed(0)))
        assert len(result) == 2


def test_unknown_backend():
    with pytest.raises(ValueError, match="sim_backend"):
        Evaluator("experimental_box:slider_open", sim_backend="mujoco")


def test_timing_splits_busy_time_into_physics_and_ik():
    with Evaluator("experimental_box:hinge_close", robot="panda", num_workers=1) as pool:
        before = pool.timing()
        pool.evaluate(_batch())
        after = pool.timing()
    busy, physics, ik = (after[k] - before[k] for k in ("busy_s", "physics_s", "ik_s"))
    assert physics > 0 and ik > 0
    assert physics + ik < busy


def test_a_worker_killed_mid_run_is_an_error_not_a_hang():
    """A worker that dies (the system's out-of-memory killer, a kill) ends the evaluation with
    an error naming its exit code; the parent does not wait for it forever."""
    import os
    import signal
    import threading

    from qdtraj_maniskill.evaluation.evaluator import EvaluatorError

    with Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", num_workers=1) as pool:
        _, process = pool._workers[0]
        os.kill(process.pid, signal.SIGKILL)
        process.join(timeout=30)
        outcome = {}

        def evaluate():
            try:
                pool.evaluate(_batch())
            except EvaluatorError as error:
                outcome["error"] = str(error)

        thread = threading.Thread(target=evaluate, daemon=True)
        thread.start()
        thread.join(timeout=60)
        assert not thread.is_alive(), "the evaluation waits for a dead worker"
    assert "exit code -9" in outcome["error"]
