"""One call to evaluate any batch of genotypes: worker processes on CPU, sub-scenes on GPU."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from typing import Any

import torch

from qdtraj_maniskill.genotypes import validate_genotypes
from qdtraj_maniskill.tasks import ActivationTask, load_task

from .result import EvaluationResult

ENV_ID = "ArticulationActivation-v0"


def _make_env(task: dict, robot: str | None, sim_backend: str, num_envs: int, env_kwargs: dict):
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env in a fresh worker process)

    env = gym.make(ENV_ID, task=task, robot_uids=robot, num_envs=num_envs, sim_backend=sim_backend, **env_kwargs)
    return env.unwrapped


def _evaluate_rows(env, genotypes: torch.Tensor, seed: int) -> EvaluationResult:
    """Evaluates rows one by one in a single-sub-scene env (the CPU backend)."""
    parts = [env.evaluate_genotypes(genotypes[i : i + 1], seed=seed) for i in range(genotypes.shape[0])]
    return EvaluationResult.concatenate(parts)


def _worker_main(connection, task: dict, robot: str | None, env_kwargs: dict, seed: int):
    torch.set_num_threads(1)
    try:
        env = _make_env(task, robot, "physx_cpu", 1, env_kwargs)
        low, high = env.search_region()
        connection.send(("ready", (low.numpy(), high.numpy())))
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
            connection.send(("timing", {"busy_s": busy_seconds, "physics_s": env.physics_seconds, "ik_s": env.ik_seconds}))
            continue
        try:
            started = time.perf_counter()
            result = _evaluate_rows(env, torch.from_numpy(payload), seed)
            busy_seconds += time.perf_counter() - started
            connection.send(("result", result.as_numpy_dict()))
        except Exception:  # noqa: BLE001
            connection.send(("error", traceback.format_exc()))


class EvaluatorError(RuntimeError):
    """A worker process failed; the message holds its traceback."""


class Evaluator:
    """Evaluates batches of genotypes of one activation task.

    On the CPU backend (``sim_backend="physx_cpu"``) the batch is dealt round-robin into shards,
    one per worker process; each worker keeps one single-scene env alive across batches. Every
    evaluation starts in a fresh PhysX system (the env moves its bodies into a new one at each
    reset, ~0.1 ms; ``envs/fresh_physx.py``), so a genotype's result does not depend on the
    shard it lands in or on what was evaluated before. Envs are built with
    ``render_backend="none"`` and ``obs_mode="none"`` unless ``env_kwargs`` names others: a
    search reads results, not observations, and a scene with a render system is rebuilt at
    every reset instead. ``num_workers=0`` evaluates in this process (debugging, tests).

    On the GPU backend (``"physx_cuda"``) one env holds ``num_envs`` sub-scenes; batches are cut
    into chunks of ``num_envs`` rows, the last chunk padded with copies of its last row.

    Args:
        task: an ``ActivationTask``, a task reference such as ``"experimental_box:hinge_close"``,
            or an inline task dict.
        robot: ``"panda"`` or ``"floating_panda_gripper"``; ``None`` takes the task's robot.
        num_workers: CPU worker processes; ``None`` uses every core.
        sim_backend: ``"physx_cpu"`` or ``"physx_cuda"``.
        num_envs: sub-scenes of the GPU env.
        seed: passed to every reset, for the (seeded) parts of an evaluation.
        interaction: the env's interaction mode (``"adaptive"``: QDTraj's compliant evaluation).
        env_kwargs: extra ``gym.make`` kwargs for ``ArticulationActivation-v0``.
    """

    def __init__(
        self,
        task: ActivationTask | str | dict,
        *,
        robot: str | None = None,
        num_workers: int | None = None,
        sim_backend: str = "physx_cpu",
        num_envs: int = 1024,
        seed: int = 0,
        interaction: str = "adaptive",
        env_kwargs: dict[str, Any] | None = None,
    ):
        self.task = load_task(task)
        self.robot = robot or self.task.robot
        self.seed = int(seed)
        self.sim_backend = sim_backend
        self.interaction = interaction
        self._env_kwargs = {"interaction": interaction, "render_backend": "none", "obs_mode": "none", **(env_kwargs or {})}
        self._workers: list[tuple[Any, Any]] = []
        self._env = None
        task_dict = self.task.to_dict()
        if sim_backend in ("physx_cpu", "cpu"):
            self.device = torch.device("cpu")
            num_workers = os.cpu_count() or 1 if num_workers is None else num_workers
            if num_workers < 0:
                raise ValueError(f"num_workers must be >= 0, got {num_workers}")
            if num_workers == 0:
                self._env = _make_env(task_dict, self.robot, "physx_cpu", 1, self._env_kwargs)
                self._region = self._env.search_region()
            else:
                self._start_workers(num_workers, task_dict)
        elif sim_backend in ("physx_cuda", "cuda", "gpu"):
            self._env = _make_env(task_dict, self.robot, "physx_cuda", num_envs, self._env_kwargs)
            self.device = self._env.device
            self._region = self._env.search_region()
        else:
            raise ValueError(f"sim_backend must be 'physx_cpu' or 'physx_cuda', got {sim_backend!r}")

    def _start_workers(self, num_workers: int, task_dict: dict):
        context = mp.get_context("spawn")  # fork after torch/PhysX initialisation is unsafe
        for _ in range(num_workers):
            parent, child = context.Pipe()
            process = context.Process(
                target=_worker_main, args=(child, task_dict, self.robot, self._env_kwargs, self.seed), daemon=True
            )
            process.start()
            self._workers.append((parent, process))
        regions = [self._receive(parent) for parent, _ in self._workers]
        low, high = regions[0]
        self._region = (torch.from_numpy(low), torch.from_numpy(high))

    @staticmethod
    def _receive(connection):
        kind, payload = connection.recv()
        if kind == "error":
            raise EvaluatorError(f"evaluation worker failed:\n{payload}")
        return payload

    @property
    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)``: the task's moving part's bounding box in the object frame, plus the env's margin."""
        return self._region[0].clone(), self._region[1].clone()

    @property
    def num_workers(self) -> int:
        return len(self._workers)

    def evaluate(self, genotypes: torch.Tensor) -> EvaluationResult:
        """Evaluates ``[N, 7]`` genotypes (any ``N >= 1``) and returns their results in order."""
        genotypes = validate_genotypes(genotypes.detach().cpu() if self._env is None or self.device.type == "cpu" else genotypes)
        if self._workers:
            # Round-robin shards: selection puts cloned elites (long, grasping evaluations) first,
            # so contiguous shards would load one worker with all the expensive rows.
            n, w = genotypes.shape[0], min(len(self._workers), genotypes.shape[0])
            rows = [torch.arange(i, n, w) for i in range(w)]
            for (parent, _), index in zip(self._workers, rows):
                parent.send(("evaluate", genotypes[index].numpy()))
            parts = [EvaluationResult.from_numpy_dict(self._receive(parent)) for (parent, _), _ in zip(self._workers, rows)]
            order = torch.argsort(torch.cat(rows))
            return EvaluationResult.concatenate(parts).index(order)
        if self._env.num_envs == 1:
            return _evaluate_rows(self._env, genotypes.to(self.device), self.seed)
        return self._evaluate_gpu(genotypes.to(self.device))

    def _evaluate_gpu(self, genotypes: torch.Tensor) -> EvaluationResult:
        n, size = genotypes.shape[0], self._env.num_envs
        parts = []
        for start in range(0, n, size):
            chunk = genotypes[start : start + size]
            rows = chunk.shape[0]
            if rows < size:
                chunk = torch.cat([chunk, chunk[-1:].expand(size - rows, -1)])
            result = self._env.evaluate_genotypes(chunk, seed=self.seed)
            parts.append(result.index(slice(0, rows)))
        return EvaluationResult.concatenate(parts)

    def timing(self) -> dict[str, float]:
        """Seconds spent evaluating (``busy_s``), inside PhysX steps (``physics_s``) and in the
        arm's IK solves (``ik_s``), summed over workers; ``busy_s`` is NaN without workers."""
        if not self._workers:
            return {"busy_s": float("nan"), "physics_s": self._env.physics_seconds, "ik_s": self._env.ik_seconds}
        totals = {"busy_s": 0.0, "physics_s": 0.0, "ik_s": 0.0}
        for parent, _ in self._workers:
            parent.send(("timing", None))
            for key, value in self._receive(parent).items():
                totals[key] += value
        return totals

    def close(self):
        for parent, process in self._workers:
            try:
                parent.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for _, process in self._workers:
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
        self._workers = []
        if self._env is not None:
            self._env.close()
            self._env = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
