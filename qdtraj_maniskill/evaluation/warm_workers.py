"""Starting worker processes (:func:`start_worker_processes`, the local backend's), and workers
started before their task is known.

A worker spends most of its start importing torch and the simulator (seconds on two cores).
:func:`start_warm_workers` starts them first, from a module that imports neither, so that they
import while the caller imports its own modules and loads its task; an
:class:`~qdtraj_maniskill.evaluation.evaluator.Evaluator` given them (``warm_workers=``) then
hands them the task, and they build their envs and serve it as any worker does. ``qdtraj
inspect`` starts its workers this way.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while processes start (they inherit it); the main thread only, where Python
    handles signals (elsewhere the disposition is left as it is)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def workers_beside_this_process(num_workers: int | None) -> int:
    """``num_workers``, or for ``None`` one fewer than the cores: the caller evaluates too.

    Raises:
        ValueError: ``num_workers < 0``.
    """
    if num_workers is not None and int(num_workers) < 0:
        raise ValueError(f"num_workers must be >= 0, got {num_workers}")
    return (os.cpu_count() or 1) - 1 if num_workers is None else int(num_workers)


def start_worker_processes(target, count: int, arguments: tuple = ()) -> list[tuple[Any, Any]]:
    """Starts ``count`` daemon processes running ``target(connection, *arguments)``, spawned
    (fork after torch/PhysX initialisation is unsafe) with SIGINT ignored: a Ctrl-C reaches the
    whole process group, and the parent, which stops the work and ends them, answers it.

    Returns:
        ``(connection, process)`` per process; on an error none is left running.
    """
    context = mp.get_context("spawn")
    workers = []
    try:
        with sigint_ignored():  # inherited through exec: the workers ignore Ctrl-C from their first instruction
            for _ in range(int(count)):
                parent, child = context.Pipe()
                process = context.Process(target=target, args=(child, *arguments), daemon=True)
                process.start()
                # The worker holds the only other end now: its death (killed, out of memory) is
                # an EOF on ``parent``, not a wait that never ends.
                child.close()
                workers.append((parent, process))
    except BaseException:
        stop_warm_workers(workers)
        raise
    return workers


def start_warm_workers(num_workers: int) -> list[tuple[Any, Any]]:
    """Starts ``num_workers`` worker processes that import the simulator and wait for a task.

    Returns:
        ``(connection, process)`` per worker, for ``Evaluator(..., warm_workers=...)``, which
        owns them from then on; :func:`stop_warm_workers` ends workers no Evaluator took.
    """
    return start_worker_processes(_warm_worker_main, num_workers)


def stop_warm_workers(workers: list[tuple[Any, Any]]) -> None:
    """Ends worker processes that were never handed a task, or that failed to start."""
    for _, process in workers:
        process.kill()
    for _, process in workers:
        process.join(timeout=10)


def _warm_worker_main(connection) -> None:
    # Imported in the worker only: this module stays free of torch and the simulator.
    from qdtraj_maniskill.evaluation.worker import warm_worker_main

    warm_worker_main(connection)
