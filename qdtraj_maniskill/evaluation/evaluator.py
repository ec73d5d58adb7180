"""One call to evaluate any batch of genotypes: worker processes on CPU, sub-scenes on GPU."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from qdtraj_maniskill.core.errors import ClosedError, QDTrajError
from qdtraj_maniskill.core.genotypes import GenotypeError, as_genotype_tensor, validate_genotypes
from qdtraj_maniskill.core.result import EvaluationResult, FieldLayout
from qdtraj_maniskill.core.validation import QDInputError, check_int
from qdtraj_maniskill.evaluation.one_env import describe_env, evaluate_in_env, make_env
from qdtraj_maniskill.evaluation.warm_workers import start_worker_processes
from qdtraj_maniskill.evaluation.worker import SERVE, worker_main
from qdtraj_maniskill.tasks import ActivationTask, load_task

BACKENDS = ("local", "ray")


class EvaluatorError(QDTrajError, RuntimeError):
    """A worker process failed; the message holds its traceback."""


class EvaluatorSettingsError(QDTrajError, ValueError):
    """An Evaluator setting names no backend it has."""


class Evaluator:
    """Evaluates batches of genotypes of one activation task.

    On the CPU backend (``sim_backend="physx_cpu"``) the batch is dealt round-robin into shards,
    one per worker process; each worker keeps one single-scene env alive across batches. Every
    evaluation starts in a fresh PhysX system (the env moves its bodies into a new one at each
    reset; ``envs/fresh_physx.py``), so a genotype's result does not depend on the
    shard it lands in or on what was evaluated before. Envs are built with
    ``render_backend="none"`` and ``obs_mode="none"`` unless ``env_kwargs`` names others: a
    search reads results, not observations, and a scene with a render system is rebuilt at
    every reset instead. ``num_workers=0`` evaluates in this process (debugging, tests).

    On the GPU backend (``"physx_cuda"``) one env holds ``num_envs`` sub-scenes; batches are cut
    into chunks of ``num_envs`` rows, the last chunk padded with copies of its last row.

    With ``backend="ray"`` the workers are Ray actors on any node of a Ray cluster, one env each
    (one CPU, or one GPU with ``num_envs`` sub-scenes), fed the same round-robin shards: results
    are bit-identical to the local backend's, and a shard whose actor dies is evaluated again on
    another one (``ray_backend.py``; :attr:`recoveries` lists them).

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
        backend: ``"local"`` (worker processes of this machine) or ``"ray"`` (Ray actors;
            ``num_workers=None``: one per CPU of the cluster, one per GPU with ``physx_cuda``).
        ray_address: the Ray cluster of ``backend="ray"``: ``None`` starts Ray on this machine
            (or joins ``$RAY_ADDRESS``), ``"auto"`` joins the one ``ray start`` runs here,
            ``"host:port"`` joins that head node. Unused when this process is already connected.
        background_start: CPU workers only: return once the worker processes are started; they
            build their envs meanwhile, and the first call that needs them waits for them (and
            raises a worker's build error there). :meth:`submit` does not wait: its batch waits
            in the workers' pipes until their envs are built.
        warm_workers: CPU worker processes started before the task was known
            (:func:`~qdtraj_maniskill.evaluation.warm_workers.start_warm_workers`, importing the
            simulator meanwhile): they become this Evaluator's workers, ``num_workers`` being
            their number, and are handed the task.

    Raises:
        EvaluatorSettingsError: an unknown ``backend``, or ``ray_address`` without it.
        RayBackendError: Ray is missing, unreachable, or cannot place the actors.
        QDInputError: ``num_workers < 0`` or an unknown ``sim_backend``.
        TaskError, URDFError: the task does not resolve.
        EvaluatorError: a worker process failed to build its env (its traceback in the message).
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
        backend: str = "local",
        ray_address: str | None = None,
        background_start: bool = False,
        warm_workers: list | None = None,
    ):
        if warm_workers and (backend != "local" or sim_backend not in ("physx_cpu", "cpu")):
            raise EvaluatorSettingsError("warm_workers are CPU worker processes of the local backend")
        if backend not in BACKENDS:
            raise EvaluatorSettingsError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if ray_address is not None and backend != "ray":
            raise EvaluatorSettingsError(f"ray_address={ray_address!r} needs backend='ray'")
        self.task = load_task(task, robot=robot)
        self.robot = robot or self.task.robot
        self.seed = int(seed)
        self.sim_backend = sim_backend
        self.interaction = interaction
        self._env_kwargs = {
            "interaction": interaction,
            "render_backend": "none",
            "obs_mode": "none",
            **(env_kwargs or {}),
        }
        self._workers: list[tuple[Any, Any]] = []
        self._building = False
        """The workers are started and have not all said that their envs are built."""
        self._descriptions: dict[int, Any] = {}
        """What each worker said once its env was built, by worker index."""
        self._pending: list[torch.Tensor] | None = None
        """The rows of the submitted batch each worker evaluates (:meth:`submit`), until collected."""
        self._parts: dict[int, EvaluationResult] = {}
        """The shards of the submitted batch received so far, by worker index."""
        self._closed = False
        self._env = None
        self._candidates: torch.Tensor | None = None
        self._ray_pool = None
        task_dict = self.task.to_dict()
        if backend == "ray":
            self._start_ray_pool(task_dict, num_workers, num_envs, ray_address)
        elif sim_backend in ("physx_cpu", "cpu"):
            self.device = torch.device("cpu")
            num_workers = (
                os.cpu_count() or 1 if num_workers is None else check_int(num_workers, name="num_workers", minimum=0)
            )
            if warm_workers:
                num_workers = len(warm_workers)
            if num_workers == 0:
                self._env = make_env(task_dict, self.robot, "physx_cpu", 1, self._env_kwargs)
                self._region, self._layout = describe_env(self._env)
            else:
                self._start_workers(num_workers, task_dict, warm_workers)
                if not background_start:
                    self._wait_for_workers()
        elif sim_backend in ("physx_cuda", "cuda", "gpu"):
            self._env = make_env(task_dict, self.robot, "physx_cuda", num_envs, self._env_kwargs)
            self.device = self._env.device
            self._region, self._layout = describe_env(self._env)
        else:
            raise QDInputError(f"sim_backend must be 'physx_cpu' or 'physx_cuda', got {sim_backend!r}")

    def _start_workers(self, num_workers: int, task_dict: dict, warm_workers: list | None = None):
        arguments = (task_dict, self.robot, self._env_kwargs, self.seed)
        if warm_workers:  # started already, importing the simulator: they are handed the task
            self._workers = list(warm_workers)
            for parent, _ in self._workers:
                self._send(parent, (SERVE, arguments))
        else:
            self._workers = start_worker_processes(worker_main, num_workers, arguments)
        self._building = True

    def _wait_for_workers(self, wait: bool = True) -> None:
        """Reads what every started worker says once its env is built (once); ``wait=False``
        reads only what has arrived."""
        if not self._building:
            return
        try:
            for i, (parent, _) in enumerate(self._workers):
                if i not in self._descriptions and (wait or parent.poll()):
                    self._descriptions[i] = self._receive(parent)
        except BaseException:
            self.close()  # a worker that failed to start its env: none is left running
            raise
        if len(self._descriptions) < len(self._workers):
            return
        self._building = False
        (low, high), self._layout = self._descriptions[0]
        self._region = (torch.from_numpy(low), torch.from_numpy(high))

    def _start_ray_pool(self, task_dict: dict, num_workers: int | None, num_envs: int, address: str | None):
        from .ray_backend import RayActorPool

        names = {
            "physx_cpu": "physx_cpu",
            "cpu": "physx_cpu",
            "physx_cuda": "physx_cuda",
            "cuda": "physx_cuda",
            "gpu": "physx_cuda",
        }
        if self.sim_backend not in names:
            raise QDInputError(f"sim_backend must be 'physx_cpu' or 'physx_cuda', got {self.sim_backend!r}")
        self.device = torch.device("cpu")  # actors send their results back as CPU arrays
        self._ray_pool = RayActorPool(
            task=task_dict,
            robot=self.robot,
            sim_backend=names[self.sim_backend],
            num_envs=num_envs,
            env_kwargs=self._env_kwargs,
            seed=self.seed,
            num_workers=num_workers,
            address=address,
        )
        self._region = self._ray_pool.search_region
        self._layout = self._ray_pool.result_layout

    def _send(self, connection, message) -> None:
        try:
            connection.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            raise EvaluatorError(self._lost_worker_message()) from None

    def _receive(self, connection):
        try:
            kind, payload = connection.recv()
        except (EOFError, ConnectionResetError):
            raise EvaluatorError(self._lost_worker_message()) from None
        if kind == "input_error":
            raise payload
        if kind == "error":
            raise EvaluatorError(f"evaluation worker failed:\n{payload}")
        return payload

    def _lost_worker_message(self) -> str:
        """What ended the workers that are gone (exit codes; a negative one is the signal)."""
        for _, process in self._workers:
            process.join(timeout=1)
        codes = [f"worker {i}: exit code {p.exitcode}" for i, (_, p) in enumerate(self._workers) if not p.is_alive()]
        return (
            "an evaluation worker exited while evaluating ("
            + ("; ".join(codes) or "no exit code yet")
            + "; -9 is a kill, often the system running out of memory)"
        )

    def _check_open(self, wait: bool = True) -> None:
        if self._closed:
            raise ClosedError("the Evaluator is closed (close() was called): make a new one")
        if self._pending is not None:
            raise EvaluatorSettingsError("a submitted batch is not collected yet: call collect() first")
        if wait:
            self._wait_for_workers()

    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)``: the task's moving part's bounding box in the object frame, plus the env's margin."""
        self._wait_for_workers()
        return self._region[0].clone(), self._region[1].clone()

    def grasp_candidates(self) -> torch.Tensor:
        """``[G, 7]`` float32 CPU start poses that straddle the moving link at ``s_init`` (object
        frame; the env's ``grasp_candidates()``, read from one worker; ``G = 0`` when the link
        has none), where the surface genotype sampler draws. Asked on first use and kept: it
        reads no simulation state and changes no evaluation."""
        self._check_open()
        if self._candidates is None:
            if self._ray_pool is not None:
                poses = self._ray_pool.grasp_candidates()
            elif self._workers:
                parent = self._workers[0][0]
                self._send(parent, ("grasp_candidates", None))
                poses = self._receive(parent)
            else:
                poses = self._env.grasp_candidates().cpu().numpy()
            self._candidates = torch.from_numpy(poses)
        return self._candidates.clone()

    @property
    def result_layout(self) -> FieldLayout:
        """Per-row shape and dtype of each field of :meth:`evaluate`'s result (``EvaluationResult.layout``)."""
        self._wait_for_workers()
        return dict(self._layout)

    @property
    def num_workers(self) -> int:
        return self._ray_pool.num_workers if self._ray_pool is not None else len(self._workers)

    @property
    def backend(self) -> str:
        return "ray" if self._ray_pool is not None else "local"

    @property
    def ray_pool(self):
        """The :class:`~.ray_backend.RayActorPool` of ``backend="ray"``, else ``None``."""
        return self._ray_pool

    @property
    def recoveries(self) -> list:
        """Shards evaluated again after their Ray actor died (:class:`~.ray_backend.ShardRecovery`);
        always empty on the local backend, whose worker failures raise :class:`EvaluatorError`."""
        return list(self._ray_pool.recoveries) if self._ray_pool is not None else []

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The extra ``gym.make`` kwargs of the evaluator's envs (a copy)."""
        return dict(self._env_kwargs)

    def evaluate(self, genotypes: torch.Tensor | np.ndarray | Sequence) -> EvaluationResult:
        """Evaluates ``[N, 7]`` genotypes (``N >= 1``; a tensor, numpy array or nested list)
        and returns their results in order.

        Raises:
            GenotypeError: not ``[N, 7]`` finite numbers with unit quaternions, or ``N == 0``
                (``genotypes.as_genotype_tensor`` and ``validate_genotypes``, as the env).
            ClosedError: the evaluator is closed.
        """
        self._check_open()
        genotypes = self._checked(genotypes, "Evaluator.evaluate genotypes")
        if self._ray_pool is not None:
            return self._ray_pool.evaluate(genotypes)
        if self._workers:
            self._deal(genotypes)
            return self.collect()
        return evaluate_in_env(self._env, genotypes.to(self.device), self.seed)

    def submit(self, genotypes: torch.Tensor | np.ndarray | Sequence) -> None:
        """Deals ``genotypes`` to the CPU workers as :meth:`evaluate` does and returns at once;
        :meth:`collect` returns their results, :meth:`collected_ready` says whether it would
        wait. One batch at a time; the caller goes on with its own work meanwhile (``qdtraj
        inspect`` evaluates in its own env while the workers take the last rows).

        Raises:
            EvaluatorSettingsError: no local worker processes (``num_workers=0``, Ray, GPU), or
                a batch not collected yet.
            GenotypeError, ClosedError: as :meth:`evaluate`.
        """
        self._check_open(wait=False)
        if not self._workers:
            raise EvaluatorSettingsError("Evaluator.submit needs local worker processes (num_workers >= 1)")
        self._deal(self._checked(genotypes, "Evaluator.submit genotypes"))

    def workers_ready(self) -> bool:
        """Every CPU worker has built its env (reads what they said, without waiting)."""
        if self._closed:
            raise ClosedError("the Evaluator is closed (close() was called): make a new one")
        self._wait_for_workers(wait=False)
        return not self._building

    def collected_ready(self) -> bool:
        """Every shard of the submitted batch has come back: :meth:`collect` returns without waiting."""
        if self._pending is None:
            raise EvaluatorSettingsError("Evaluator.collected_ready: no batch was submitted")
        self._receive_parts(wait=False)
        return len(self._parts) == len(self._pending)

    def collect(self) -> EvaluationResult:
        """The results of the submitted batch in its order, waiting for the workers."""
        if self._pending is None:
            raise EvaluatorSettingsError("Evaluator.collect: no batch was submitted")
        self._receive_parts(wait=True)
        rows, parts = self._pending, [self._parts[i] for i in range(len(self._pending))]
        self._pending, self._parts = None, {}
        return EvaluationResult.concatenate(parts).index(torch.argsort(torch.cat(rows)))

    def _checked(self, genotypes, name: str) -> torch.Tensor:
        genotypes = as_genotype_tensor(genotypes, name=name)
        if self._env is None or self.device.type == "cpu":
            genotypes = genotypes.detach().cpu()
        genotypes = validate_genotypes(genotypes, name=name)
        if genotypes.shape[0] == 0:
            raise GenotypeError(f"{name} has 0 rows: nothing to evaluate")
        return genotypes

    def _deal(self, genotypes: torch.Tensor) -> None:
        """Sends the workers their round-robin shards: selection puts cloned elites (long,
        grasping evaluations) first, so contiguous shards would load one worker with all the
        expensive rows."""
        n, w = genotypes.shape[0], min(len(self._workers), genotypes.shape[0])
        rows = [torch.arange(i, n, w) for i in range(w)]
        for (parent, _), index in zip(self._workers, rows):
            self._send(parent, ("evaluate", genotypes[index].numpy()))
        self._pending, self._parts = rows, {}

    def _receive_parts(self, wait: bool) -> None:
        """Reads the submitted batch's shards that have come back (all of them with ``wait``),
        after each worker's word that its env is built."""
        self._wait_for_workers(wait=wait)
        for i, (parent, _) in enumerate(self._workers[: len(self._pending)]):
            built = not self._building or i in self._descriptions
            if i not in self._parts and built and (wait or parent.poll()):
                self._parts[i] = EvaluationResult.from_numpy_dict(self._receive(parent))

    def timing(self) -> dict[str, float]:
        """Seconds spent evaluating (``busy_s``), inside PhysX steps (``physics_s``) and in the
        arm's IK solves (``ik_s``), summed over workers; ``busy_s`` is NaN without workers."""
        self._check_open()
        if self._ray_pool is not None:
            return self._ray_pool.timing()
        if not self._workers:
            return {"busy_s": float("nan"), "physics_s": self._env.physics_seconds, "ik_s": self._env.ik_seconds}
        totals = {"busy_s": 0.0, "physics_s": 0.0, "ik_s": 0.0}
        for parent, _ in self._workers:
            self._send(parent, ("timing", None))
            for key, value in self._receive(parent).items():
                totals[key] += value
        return totals

    def close(self, wait: bool = True):
        """Ends the workers (and the env): asks each to close its env and waits for it; with
        ``wait=False``, or while they build or evaluate rows no one will read, kills them."""
        self._closed = True
        if self._ray_pool is not None:
            self._ray_pool.close()
            self._ray_pool = None
        for parent, process in self._workers:
            if not wait or self._building or self._pending is not None:
                process.kill()
                continue
            try:
                parent.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        self._building, self._pending = False, None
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
