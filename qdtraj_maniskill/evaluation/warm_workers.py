"""Worker processes started before their task is known.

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
    """``num_workers``, or for ``None`` one fewer than the cores: the caller evaluates too."""
    return (os.cpu_count() or 1) - 1 if num_workers is None else int(num_workers)


def start_warm_workers(num_workers: int) -> list[tuple[Any, Any]]:
    """Starts ``num_workers`` worker processes that import the simulator and wait for a task.

    Returns:
        ``(connection, process)`` per worker, for ``Evaluator(..., warm_workers=...)``, which
        owns them from then on; :func:`stop_warm_workers` ends workers no Evaluator took.
    """
    context = mp.get_context("spawn")  # fork after torch/PhysX initialisation is unsafe
    workers = []
    try:
        with sigint_ignored():  # inherited through exec: the workers ignore Ctrl-C from their first instruction
            for _ in range(int(num_workers)):
                parent, child = context.Pipe()
                process = context.Process(target=_warm_worker_main, args=(child,), daemon=True)
                process.start()
                child.close()  # the worker holds the only other end: its death is an EOF here
                workers.append((parent, process))
    except BaseException:
        stop_warm_workers(workers)
        raise
    return workers


def stop_warm_workers(workers: list[tuple[Any, Any]]) -> None:
    """Ends warm workers that were never handed a task."""
    for _, process in workers:
        process.kill()
    for _, process in workers:
        process.join(timeout=10)


def _warm_worker_main(connection) -> None:
    # Imported in the worker only: this module stays free of torch and the simulator.
    from qdtraj_maniskill.evaluation.worker import warm_worker_main

    warm_worker_main(connection)
