"""The runs of a study or suite as Ray tasks across a cluster (``qdtraj study/suite --ray``).

Each run that is not skipped becomes one Ray task pinned to what it needs: one CPU on
``physx_cpu`` (the run evaluates in its own process, ``num_workers=0``, as in a local batch),
one GPU and one CPU on ``physx_cuda``. Ray places the tasks on the cluster's nodes; every task
works in the driver's working directory, so relative run folders, task files and
``partnet_dir`` mean what they mean on the driver: on a cluster of several machines that
directory must be on a filesystem every node mounts at the same path (NFS, ...).

A task whose node dies (or whose process is killed) is retried by Ray on another node, up to
``max_retries`` times. The task decides at each start whether to resume: a retry finds the
checkpoint its lost try wrote and continues from it, so the run's folder ends up as one
uninterrupted run's (``history.csv`` is rewritten from the checkpoint's history). The batch
reports each such resume. An exception inside a run is not retried; it fails that run only.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from qdtraj_maniskill.evaluation.ray_backend import connect
from qdtraj_maniskill.experiments.run import CHECKPOINT_FILE, EvaluatorFactory, RunConfig, run_qd
from qdtraj_maniskill.qd.checkpoint import load_checkpoint

DEFAULT_MAX_RETRIES = 3
"""Tries after the first of a run whose node or process is lost (Ray's ``max_retries``)."""


def run_task(
    config: dict, cwd: str, evaluator_factory: EvaluatorFactory | None, accept_version_change: bool = False
) -> dict:
    """One run inside a Ray worker (module docstring).

    Returns:
        ``{"resumed_from": generation or None, "node": Ray node id}``.
    """
    import ray
    import torch

    os.chdir(cwd)
    # One run per CPU: torch's intra-op threads would otherwise compete with the node's other runs.
    torch.set_num_threads(1)
    run = RunConfig.from_dict(config)
    resume = (Path(run.out) / CHECKPOINT_FILE).exists()
    result = run_qd(
        run,
        evaluator_factory=evaluator_factory,
        progress=False,
        accept_version_change=accept_version_change,
        resume_run=resume,
    )
    return {"resumed_from": result.resumed_from, "node": ray.get_runtime_context().get_node_id()}


def execute_on_ray(
    todo: Sequence,
    *,
    ray_address: str | None,
    jobs: int | None,
    evaluator_factory: EvaluatorFactory | None,
    on_finished: Callable[[object, list], None],
    max_retries: int = DEFAULT_MAX_RETRIES,
) -> list:
    """Runs the planned runs ``todo`` (``batch.PlannedRun``, none skipped) as Ray tasks.

    Args:
        todo: the runs to start or resume.
        ray_address: the Ray cluster (``ray_backend.connect``).
        jobs: runs in flight at most; ``None``: as many as the cluster's resources hold.
        evaluator_factory: built inside each task (it travels pickled); ``None``: the simulation
            evaluator.
        on_finished: called as ``on_finished(run, failures)`` when each run ends.
        max_retries: see :data:`DEFAULT_MAX_RETRIES`.

    Returns:
        ``(run, "ErrorType: message")`` of every failed run. A run resumed after a lost try
        is announced on stderr.
    """
    ray = connect(ray_address)
    gpu = bool(todo) and todo[0].config.sim_backend == "physx_cuda"
    resources = {"num_cpus": 1, "num_gpus": 1} if gpu else {"num_cpus": 1}
    remote = ray.remote(run_task).options(max_retries=max_retries, retry_exceptions=False, **resources)
    cwd = os.getcwd()
    planned_from = {run.label: _checkpoint_generation(run) for run in todo}
    queue, pending, failures = list(todo), {}, []
    limit = jobs or len(todo)
    while queue or pending:
        while queue and len(pending) < limit:
            run = queue.pop(0)
            pending[remote.remote(run.config.to_dict(), cwd, evaluator_factory, run.accept_version_change)] = run
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        run = pending.pop(ref)
        try:
            outcome = ray.get(ref)
        except Exception as error:  # noqa: BLE001  (reported with the other failures at the end)
            failures.append((run, f"{type(error).__name__}: {error}"))
        else:
            resumed = outcome["resumed_from"]
            if resumed is not None and resumed != planned_from[run.label]:
                print(
                    f"{run.label}: a try was lost (node or process); resumed from its checkpoint at generation "
                    f"{resumed}",
                    file=sys.stderr,
                )
        on_finished(run, failures)
    return failures


def _checkpoint_generation(run) -> int | None:
    path = run.run_dir / CHECKPOINT_FILE
    return load_checkpoint(path).generation if run.action == "resume" and path.exists() else None
