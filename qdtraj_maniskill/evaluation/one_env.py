"""One activation env in this process: building it, describing it, evaluating genotypes in it.
What every backend's worker (a local process, a Ray actor, the GPU env) does."""

from __future__ import annotations

import torch

from qdtraj_maniskill.core.result import EvaluationResult, FieldLayout
from qdtraj_maniskill.registration import ENV_ID


def make_env(task: dict, robot: str | None, sim_backend: str, num_envs: int, env_kwargs: dict):
    """The unwrapped activation env of ``task`` (a task dict) in this process."""
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env in a fresh worker process)

    env = gym.make(ENV_ID, task=task, robot_uids=robot, num_envs=num_envs, sim_backend=sim_backend, **env_kwargs)
    return env.unwrapped


def import_env() -> None:
    """Imports the activation env's module, and with it the simulator (seconds, once per
    process), without building an env."""
    import qdtraj_maniskill  # noqa: F401  (registers the env in a fresh worker process)
    from qdtraj_maniskill.registration import load_env_module

    load_env_module()


def evaluate_rows(env, genotypes: torch.Tensor, seed: int) -> EvaluationResult:
    """Evaluates rows one by one in a single-sub-scene env (the CPU backend)."""
    parts = [env.evaluate_genotypes(genotypes[i : i + 1], seed=seed, checked=True) for i in range(genotypes.shape[0])]
    return EvaluationResult.concatenate(parts)


def evaluate_chunks(env, genotypes: torch.Tensor, seed: int) -> EvaluationResult:
    """Evaluates ``num_envs`` rows at a time in a GPU env, the last chunk padded with copies of its last row."""
    n, size = genotypes.shape[0], env.num_envs
    parts = []
    for start in range(0, n, size):
        chunk = genotypes[start : start + size]
        rows = chunk.shape[0]
        if rows < size:
            chunk = torch.cat([chunk, chunk[-1:].expand(size - rows, -1)])
        result = env.evaluate_genotypes(chunk, seed=seed, checked=True)
        parts.append(result.index(slice(0, rows)))
    return EvaluationResult.concatenate(parts)


def evaluate_in_env(env, genotypes: torch.Tensor, seed: int) -> EvaluationResult:
    """Evaluates ``[N, 7]`` genotypes that ``Evaluator.evaluate`` validated (on ``env.device``) in
    one env, which does not check them again: row by row in a single-scene env, in chunks of
    ``num_envs`` sub-scenes otherwise."""
    if env.num_envs == 1:
        return evaluate_rows(env, genotypes, seed)
    return evaluate_chunks(env, genotypes, seed)


def describe_env(env) -> tuple[tuple[torch.Tensor, torch.Tensor], FieldLayout]:
    """The env's search region and the layout of its results."""
    return env.search_region(), EvaluationResult.layout(env.schedule.total_steps, env.agent.robot.max_dof)
