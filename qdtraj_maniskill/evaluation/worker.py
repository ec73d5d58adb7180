"""The worker process's side of the local backend: one env, evaluating the batches its pipe brings.

:class:`~qdtraj_maniskill.evaluation.evaluator.Evaluator` starts :func:`worker_main` with its task;
:func:`warm_worker_main` is a worker started before its task was known
(:mod:`~qdtraj_maniskill.evaluation.warm_workers`): it imports the simulator, then waits for
``(SERVE, worker_main's arguments)``.
"""

from __future__ import annotations

import threading
import time
import traceback

import torch
from tqdm import tqdm

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.evaluation.one_env import describe_env, evaluate_rows, import_env, make_env

SERVE = "serve"
"""The message that hands a warm worker its task: ``(SERVE, worker_main's arguments but the connection)``."""


def warm_worker_main(connection) -> None:
    import_env()
    try:
        message, arguments = connection.recv()
    except (EOFError, ConnectionResetError):
        return  # the parent is gone, or took no task
    if message == SERVE:
        worker_main(connection, *arguments)


def worker_main(connection, task: dict, robot: str | None, env_kwargs: dict, seed: int):
    # Started with SIGINT ignored (warm_workers.start_worker_processes): the parent answers a Ctrl-C.
    torch.set_num_threads(1)
    # Progress bars (a first use's CoACD) lock within this process: tqdm's default lock is a
    # process-shared semaphore, which a worker killed by its parent leaves to the resource
    # tracker's "leaked semaphore" warning.
    tqdm.set_lock(threading.RLock())
    try:
        _serve(connection, task, robot, env_kwargs, seed)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the parent is gone (killed): nothing to answer, nothing to say


def _serve(connection, task: dict, robot: str | None, env_kwargs: dict, seed: int):
    try:
        env = make_env(task, robot, "physx_cpu", 1, env_kwargs)
        (low, high), layout = describe_env(env)
        connection.send(("ready", ((low.numpy(), high.numpy()), layout)))
    except QDTrajError as error:  # a bad task or mesh: the parent raises the same error, without a traceback
        connection.send(("input_error", error))
        return
    except Exception:  # noqa: BLE001  (reported to the parent, which raises it)
        connection.send(("error", traceback.format_exc()))
        return
    busy_seconds = 0.0
    while True:
        message, payload = connection.recv()
        if message == "close":
            env.close()
            return
        if message == "timing":
            connection.send(
                ("timing", {"busy_s": busy_seconds, "physics_s": env.physics_seconds, "ik_s": env.ik_seconds})
            )
            continue
        if message == "grasp_candidates":
            connection.send(("grasp_candidates", env.grasp_candidates().numpy()))
            continue
        try:
            started = time.perf_counter()
            result = evaluate_rows(env, torch.from_numpy(payload), seed)
            busy_seconds += time.perf_counter() - started
            connection.send(("result", result.as_numpy_dict()))
        except Exception:  # noqa: BLE001
            connection.send(("error", traceback.format_exc()))
