"""The Ray backend of :class:`~qdtraj_maniskill.evaluation.evaluator.Evaluator`: its shards on
Ray actors, one env each, on any node of a Ray cluster.

Each :class:`EnvActor` builds one env: a single-scene ``physx_cpu`` env on one CPU
(``num_cpus=1``), or a ``physx_cuda`` env with ``num_envs`` sub-scenes on one GPU
(``num_gpus=1``). :class:`RayActorPool` deals a batch into round-robin shards exactly as the
local worker pool does and puts the results back in batch order; since every evaluation starts
in a fresh PhysX system, a row's result does not depend on the actor it lands on, and the two
backends return bit-identical results.

An actor that dies while it holds a shard (its process killed, its node lost) is dropped from
the pool, its shard is evaluated again on a live actor, and a replacement actor is started,
which joins the pool once its env is built. The lost actor's partial work never reaches the
caller, so no evaluation is lost or counted twice; each re-run is kept in
:attr:`RayActorPool.recoveries` and announced with a ``RuntimeWarning``. An exception raised
inside an evaluation (a simulator failure) is not retried: it would fail again.

Ray is an optional dependency (``pip install "qdtraj-maniskill[ray]"``); this module imports it
only when a pool is built.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import asdict, dataclass
from typing import Any

import torch

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.evaluation.one_env import describe_env, evaluate_in_env, make_env

ACTOR_START_TIMEOUT_S = 600.0
"""Longest wait for the pool's actors to be placed and to build their envs (a cluster without
the resources they need would otherwise wait for ever)."""


class RayBackendError(QDTrajError):
    """Ray is missing, the cluster cannot be reached, or it cannot hold the actors asked for."""


def require_ray():
    """The ``ray`` module.

    Raises:
        RayBackendError: Ray is not installed.
    """
    try:
        import ray
    except ImportError:
        raise RayBackendError('the Ray backend needs Ray: pip install "qdtraj-maniskill[ray]"') from None
    return ray


def connect(address: str | None) -> Any:
    """Connects this process to Ray and returns the ``ray`` module.

    A process already connected (``ray.init`` called by the caller, e.g. with a ``runtime_env``
    of their own) keeps its connection and ``address`` is not used.

    Args:
        address: ``None`` starts a Ray instance on this machine (or joins the cluster named by
            the ``RAY_ADDRESS`` environment variable); ``"auto"`` joins the cluster started on
            this machine with ``ray start``; ``"host:port"`` joins the cluster whose head is there.

    Raises:
        RayBackendError: Ray is missing, or no cluster answers at ``address``.
    """
    ray = require_ray()
    if ray.is_initialized():
        return ray
    try:
        ray.init(address=address, include_dashboard=False, configure_logging=False)
    except ConnectionError as error:
        where = "this machine (start one with `ray start --head`)" if address == "auto" else repr(address)
        raise RayBackendError(f"no Ray cluster answers at {where}: {error}") from None
    return ray


def cluster_count(resource: str) -> int:
    """How many ``resource`` (``"CPU"``, ``"GPU"``) the connected cluster holds, all nodes together."""
    return int(require_ray().cluster_resources().get(resource, 0))


class EnvActor:
    """One env in a Ray actor process; :class:`RayActorPool` sends it shards of genotypes.

    Args:
        task: the task as a dict (``ActivationTask.to_dict()``).
        robot: the robot uid.
        sim_backend: ``"physx_cpu"`` (one sub-scene) or ``"physx_cuda"`` (``num_envs`` sub-scenes).
        num_envs: sub-scenes of a GPU env.
        env_kwargs: the ``gym.make`` kwargs the local backend uses.
        seed: passed to every reset.
    """

    def __init__(self, task: dict, robot: str, sim_backend: str, num_envs: int, env_kwargs: dict, seed: int):

        # One core per CPU actor: torch's intra-op threads would compete with the other actors.
        torch.set_num_threads(1)
        self._env = make_env(task, robot, sim_backend, num_envs if sim_backend == "physx_cuda" else 1, env_kwargs)
        self._seed = seed
        self._busy_seconds = 0.0

    def search_region(self) -> tuple:
        low, high = self._env.search_region()
        return low.cpu().numpy(), high.cpu().numpy()

    def grasp_candidates(self):
        return self._env.grasp_candidates().cpu().numpy()

    def result_layout(self) -> dict:

        return describe_env(self._env)[1]

    def evaluate(self, genotypes) -> dict:
        """``[n, 7]`` numpy genotypes -> :meth:`EvaluationResult.as_numpy_dict` of their results."""

        started = time.perf_counter()
        # Ray hands arguments over as read-only views of its object store: copy before torch owns them.
        result = evaluate_in_env(self._env, torch.from_numpy(genotypes.copy()).to(self._env.device), self._seed)
        self._busy_seconds += time.perf_counter() - started
        return result.as_numpy_dict()

    def timing(self) -> dict[str, float]:
        return {"busy_s": self._busy_seconds, "physics_s": self._env.physics_seconds, "ik_s": self._env.ik_seconds}

    def ping(self) -> None:
        """Does nothing: its round trip is the backend's dispatch cost (``qdtraj bench --backend ray``)."""

    def pid(self) -> int:
        return os.getpid()

    def node_id(self) -> str:
        import ray

        return ray.get_runtime_context().get_node_id()


@dataclass(frozen=True)
class ShardRecovery:
    """A shard whose actor died before answering, evaluated again on another actor.

    Attributes:
        batch: the index of the batch (``evaluate`` call) of the pool, from 0.
        rows: how many genotypes the shard held.
        lost_actor: the dead actor's id.
        rerun_actor: the id of the actor that evaluated the shard again.
        error: the Ray error that reported the death, ``"Type: message"``.
    """

    batch: int
    rows: int
    lost_actor: str
    rerun_actor: str
    error: str

    def to_dict(self) -> dict:
        return asdict(self)


class RayActorPool:
    """``num_workers`` :class:`EnvActor` s on a Ray cluster, evaluating batches in shards.

    Args:
        task, robot, sim_backend, num_envs, env_kwargs, seed: see :class:`EnvActor`.
        num_workers: actors; ``None``: one per CPU of the cluster (``physx_cpu``) or one per GPU
            (``physx_cuda``).
        address: the cluster (:func:`connect`).
        start_timeout_s: see :data:`ACTOR_START_TIMEOUT_S`.

    Raises:
        RayBackendError: Ray is missing, the cluster cannot be reached, ``num_workers < 1``, or
            the actors were not all placed and built within ``start_timeout_s``.
    """

    def __init__(
        self,
        *,
        task: dict,
        robot: str,
        sim_backend: str,
        num_envs: int,
        env_kwargs: dict,
        seed: int,
        num_workers: int | None,
        address: str | None,
        start_timeout_s: float = ACTOR_START_TIMEOUT_S,
    ):
        self._ray = connect(address)
        gpu = sim_backend == "physx_cuda"
        if num_workers is None:
            num_workers = cluster_count("GPU" if gpu else "CPU")
        if num_workers < 1:
            kind = "GPUs" if gpu else "CPUs"
            raise RayBackendError(
                f"the Ray backend needs num_workers >= 1 (the cluster holds {cluster_count(kind[:-1])} {kind}), got "
                f"{num_workers}"
            )
        resources = {"num_cpus": 1, "num_gpus": 1} if gpu else {"num_cpus": 1}
        # No automatic restarts: the pool re-runs a lost shard itself, so it can report it.
        self._actor_class = self._ray.remote(EnvActor).options(max_restarts=0, max_task_retries=0, **resources)
        self._actor_args = (task, robot, sim_backend, num_envs, env_kwargs, seed)
        self._start_timeout_s = start_timeout_s
        self._batches = 0
        self.recoveries: list[ShardRecovery] = []
        """Every shard re-run after its actor died, oldest first."""
        self._lost_timing = {"busy_s": 0.0, "physics_s": 0.0, "ik_s": 0.0}
        self._last_timing: dict[str, dict[str, float]] = {}
        self._starting: dict[Any, Any] = {}  # region ref -> replacement actor still building its env
        actors = [self._actor_class.remote(*self._actor_args) for _ in range(num_workers)]
        regions = [actor.search_region.remote() for actor in actors]
        try:
            low, high = self._ray.get(regions[0], timeout=start_timeout_s)
            self._ray.get(regions, timeout=start_timeout_s)
        except self._ray.exceptions.GetTimeoutError:
            for actor in actors:
                self._ray.kill(actor)
            raise RayBackendError(
                f"{num_workers} Ray actors ({resources}) were not all placed and built within {start_timeout_s:.0f} s; "
                f"the cluster holds {self._ray.cluster_resources()}"
            ) from None
        except self._ray.exceptions.RayError as error:
            for actor in actors:
                self._ray.kill(actor)
            raise RuntimeError(f"a Ray evaluation actor failed to build its env:\n{error}") from None
        self._actors = actors
        self.search_region = (torch.from_numpy(low.copy()), torch.from_numpy(high.copy()))
        self.result_layout = self._ray.get(actors[0].result_layout.remote(), timeout=start_timeout_s)

    def grasp_candidates(self):
        """The env's ``grasp_candidates()`` as a numpy array, from the first live actor."""
        return self._ray.get(self._actors[0].grasp_candidates.remote(), timeout=self._start_timeout_s).copy()

    @property
    def num_workers(self) -> int:
        """Live actors (replacements still building their env not counted)."""
        return len(self._actors)

    @property
    def actors(self) -> list:
        """The live actors' handles (tests kill them)."""
        return list(self._actors)

    def evaluate(self, genotypes: torch.Tensor) -> EvaluationResult:
        """Evaluates validated ``[N, 7]`` CPU genotypes and returns their results in order (CPU tensors)."""
        ray = self._ray
        self._admit_replacements(wait=not self._actors)
        n = genotypes.shape[0]
        w = min(len(self._actors), n)
        # Round-robin like the local pool: selection puts cloned elites (long evaluations) first.
        rows = [torch.arange(i, n, w) for i in range(w)]
        shards = [genotypes[index].numpy() for index in rows]
        pending = {self._actors[i].evaluate.remote(shards[i]): (i, self._actors[i]) for i in range(w)}
        load = {self._key(actor): 1 for actor in self._actors[:w]}
        parts: list[EvaluationResult | None] = [None] * w
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            shard, actor = pending.pop(ref)
            load[self._key(actor)] -= 1
            try:
                parts[shard] = EvaluationResult.from_numpy_dict(
                    {name: array.copy() for name, array in ray.get(ref).items()}
                )
            except ray.exceptions.RayActorError as error:
                self._lose(actor)
                target = self._rerun_target(load)
                pending[target.evaluate.remote(shards[shard])] = (shard, target)
                load[self._key(target)] = load.get(self._key(target), 0) + 1
                recovery = ShardRecovery(
                    batch=self._batches,
                    rows=len(shards[shard]),
                    lost_actor=self._key(actor),
                    rerun_actor=self._key(target),
                    error=f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}",
                )
                self.recoveries.append(recovery)
                warnings.warn(
                    f"Ray evaluation actor {recovery.lost_actor} died holding {recovery.rows} genotypes of batch "
                    f"{recovery.batch}; "
                    f"they are evaluated again on actor {recovery.rerun_actor}",
                    RuntimeWarning,
                    stacklevel=2,
                )
            except ray.exceptions.RayTaskError as error:
                raise RuntimeError(f"a Ray evaluation actor failed:\n{error}") from None
        self._batches += 1
        order = torch.argsort(torch.cat(rows))
        return EvaluationResult.concatenate(parts).index(order)

    @staticmethod
    def _key(actor) -> str:
        return actor._actor_id.hex()

    def _lose(self, actor) -> None:
        if actor in self._actors:
            self._actors.remove(actor)
            self._lost_timing = _add(self._lost_timing, self._last_timing.pop(self._key(actor), {}))
            replacement = self._actor_class.remote(*self._actor_args)
            self._starting[replacement.search_region.remote()] = replacement

    def _rerun_target(self, load: dict[str, int]):
        """The live actor with the fewest shards in flight, waiting for a replacement if none is left."""
        self._admit_replacements(wait=not self._actors)
        return min(self._actors, key=lambda actor: load.get(self._key(actor), 0))

    def _admit_replacements(self, *, wait: bool) -> None:
        """Adds replacements whose env is built to the pool; with ``wait``, blocks until one is."""
        ray = self._ray
        while self._starting:
            ready, _ = ray.wait(list(self._starting), num_returns=1, timeout=self._start_timeout_s if wait else 0)
            if not ready:
                if wait:
                    raise RuntimeError(
                        "every Ray evaluation actor died and no replacement started within "
                        f"{self._start_timeout_s:.0f} s"
                    )
                return
            actor = self._starting.pop(ready[0])
            try:
                ray.get(ready[0])
            except ray.exceptions.RayError as error:
                warnings.warn(
                    f"a replacement Ray evaluation actor failed to start: {error}", RuntimeWarning, stacklevel=3
                )
                continue
            self._actors.append(actor)
            wait = False
        if not self._actors:
            raise RuntimeError("every Ray evaluation actor died and none could be started again")

    def ping_seconds(self, repeats: int = 20) -> float:
        """Median round trip of an empty call to every actor at once, seconds."""
        samples = []
        for _ in range(repeats):
            started = time.perf_counter()
            self._ray.get([actor.ping.remote() for actor in self._actors])
            samples.append(time.perf_counter() - started)
        return sorted(samples)[repeats // 2]

    def timing(self) -> dict[str, float]:
        """The evaluator's ``timing()``, summed over actors, lost ones up to their last report."""
        totals = dict(self._lost_timing)
        reports = self._ray.get([actor.timing.remote() for actor in self._actors])
        for actor, report in zip(self._actors, reports):
            self._last_timing[self._key(actor)] = report
            totals = _add(totals, report)
        return totals

    def close(self) -> None:
        for actor in [*self._actors, *self._starting.values()]:
            self._ray.kill(actor)
        self._actors, self._starting = [], {}


def _add(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    return {key: a.get(key, 0.0) + b.get(key, 0.0) for key in {*a, *b}}
