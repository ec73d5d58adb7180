"""The backend benchmarks of ``qdtraj bench``: the Ray backend beside the local one
(``--backend ray``), and the GPU env's sub-scenes (``--sim-backend physx_cuda``).

``--backend ray``: the same random genotypes around the handle go through the local worker
pool and through as many Ray actors, generation after generation, the two interleaved so a
change of machine load hits both alike. For each batch size it prints the median seconds per
generation of each backend, the Ray dispatch overhead per generation (their difference), the
throughput ratio (Ray / local evaluations per second) and whether the results were equal; then
the round trip of an empty call to every actor.

``--sim-backend physx_cuda``: one GPU env per sub-scene count and ``reconfiguration_freq``
(0: bodies reset in place; 1: scene rebuilt at every reset); after a warm-up batch it times
``--generations`` batches of ``num_envs`` genotypes and prints evaluations per second.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import fields

import torch

BENCH_TASK = "hinge_close"


def _equal(a, b) -> bool:
    return all(torch.equal(getattr(a, f.name).cpu(), getattr(b, f.name).cpu()) for f in fields(a))


def compare_ray(args: argparse.Namespace) -> list[dict]:
    """Prints (and returns) the local-versus-Ray table (module docstring)."""
    from qdtraj_maniskill.assets.box_handles import genotypes_around_handle
    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    task = f"experimental_box:{args.task}"
    sizes, generations, workers = args.batch_sizes, args.generations, args.workers
    genotypes = genotypes_around_handle(args.task, max(sizes) * generations, args.seed)
    print(
        f"{task} ({args.robot}): random genotypes around the handle, {workers} local workers vs {workers} Ray actors, "
        f"median of {generations} generations"
    )
    print(
        f"{'batch':>6s} {'local s/gen':>11s} {'ray s/gen':>10s} {'overhead ms/gen':>15s} {'ray/local eval/s':>16s} "
        f"{'local eval/s':>12s} {'ray eval/s':>10s} {'equal':>5s}"
    )
    rows = []
    with (
        Evaluator(task, robot=args.robot, num_workers=workers, seed=args.seed) as local,
        Evaluator(
            task, robot=args.robot, num_workers=workers, seed=args.seed, backend="ray", ray_address=args.ray_address
        ) as ray_backend,
    ):
        for evaluator in (local, ray_backend):
            evaluator.evaluate(genotypes[: 2 * workers])  # warm-up: first scene builds, imports
        for size in sizes:
            times = {"local": [], "ray": []}
            equal = True
            for generation in range(generations):
                batch = genotypes[generation * size : (generation + 1) * size]
                results = {}
                for name, evaluator in (("local", local), ("ray", ray_backend)):
                    started = time.perf_counter()
                    results[name] = evaluator.evaluate(batch)
                    times[name].append(time.perf_counter() - started)
                equal &= _equal(results["local"], results["ray"])
            local_s, ray_s = (sorted(times[name])[generations // 2] for name in ("local", "ray"))
            row = {
                "batch_size": size,
                "local_s_per_gen": local_s,
                "ray_s_per_gen": ray_s,
                "overhead_ms_per_gen": (ray_s - local_s) * 1000,
                "throughput_ratio": local_s / ray_s,
                "local_evals_per_s": size / local_s,
                "ray_evals_per_s": size / ray_s,
                "equal": equal,
            }
            rows.append(row)
            print(
                f"{size:6d} {local_s:11.3f} {ray_s:10.3f} {row['overhead_ms_per_gen']:15.1f} "
                f"{row['throughput_ratio']:16.3f} "
                f"{row['local_evals_per_s']:12.1f} {row['ray_evals_per_s']:10.1f} {'yes' if equal else 'NO':>5s}",
                flush=True,
            )
        ping = ray_backend.ray_pool.ping_seconds()
    print(f"Ray round trip of an empty call to {workers} actors: {ping * 1000:.2f} ms")
    return rows


def bench_gpu(args: argparse.Namespace) -> list[dict]:
    """Prints (and returns) evaluations per second of the GPU env (module docstring)."""
    from qdtraj_maniskill.assets.box_handles import genotypes_around_handle
    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    task = f"experimental_box:{args.task}"
    print(
        f"{task} ({args.robot}) on physx_cuda: random genotypes around the handle, {args.generations} timed batches of "
        "num_envs after a warm-up"
    )
    print(
        f"{'num_envs':>8s} {'reconf_freq':>11s} {'build s':>8s} {'s/batch':>8s} {'eval/s':>9s} {'grasp':>6s} "
        f"{'success':>7s}"
    )
    rows = []
    for num_envs in args.num_envs:
        genotypes = genotypes_around_handle(args.task, num_envs * (args.generations + 1), args.seed)
        for freq in args.reconfiguration_freq:
            started = time.perf_counter()
            with Evaluator(
                task,
                robot=args.robot,
                sim_backend="physx_cuda",
                num_envs=num_envs,
                seed=args.seed,
                env_kwargs={"reconfiguration_freq": freq},
            ) as evaluator:
                evaluator.evaluate(genotypes[:num_envs])
                build = time.perf_counter() - started
                torch.cuda.synchronize()
                started = time.perf_counter()
                result = evaluator.evaluate(genotypes[num_envs:])
                torch.cuda.synchronize()
                wall = time.perf_counter() - started
            row = {
                "num_envs": num_envs,
                "reconfiguration_freq": freq,
                "build_and_first_batch_s": build,
                "s_per_batch": wall / args.generations,
                "evals_per_s": num_envs * args.generations / wall,
                "grasp_rate": result.grasp_success.float().mean().item(),
                "success_rate": result.success.float().mean().item(),
            }
            rows.append(row)
            print(
                f"{num_envs:8d} {freq:11d} {build:8.1f} {row['s_per_batch']:8.3f} {row['evals_per_s']:9.1f} "
                f"{row['grasp_rate']:6.2f} {row['success_rate']:7.2f}",
                flush=True,
            )
    return rows
