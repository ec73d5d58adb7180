"""Evaluation throughput on the built-in box (``qdtraj bench``).

For the box hinge (Gamma_1, hinge_close) and slider (Gamma_2, slider_open) with both robots,
using every core, it prints: evaluations per second of random genotypes around the handle
(+-5 cm, orientation uniform on SO(3)), milliseconds per evaluation per core, the shares of the
workers' busy time spent inside PhysX steps and in the arm's IK solves, the batch's start
collision, grasp and success rates, and the cost of one full-length evaluation (the handle
genotype, grasp held for the whole schedule) on one core with its PhysX share (median repeat).

``--backend ray`` compares the Ray backend with the local one instead, and ``--sim-backend
physx_cuda`` times the GPU env's sub-scenes (``qdtraj_maniskill.experiments.bench_backends``).

Most random genotypes end at reset (start collisions, unreachable poses): their cost is the
placement (IK, one probe step per candidate), not the schedule, so the batch's PhysX share is
far lower than a full-length evaluation's.
"""

from __future__ import annotations

import argparse
import time

from qdtraj_maniskill.assets.box_handles import HANDLE_GENOTYPES, genotypes_around_handle, handle_genotype
from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int
from qdtraj_maniskill.evaluation.evaluator import Evaluator
from qdtraj_maniskill.experiments.settings import BENCH_DEFAULTS, BENCH_FLAG_MODES

CASES = [
    ("hinge_close", "panda"),
    ("slider_open", "panda"),
    ("hinge_close", "floating_panda_gripper"),
    ("slider_open", "floating_panda_gripper"),
]


def bench_case(task_name: str, robot: str, n: int, workers: int, seed: int, full_repeats: int) -> dict:
    task = f"experimental_box:{task_name}"
    genotypes = genotypes_around_handle(task_name, n, seed)
    with Evaluator(task, robot=robot, num_workers=workers, seed=seed) as evaluator:
        evaluator.evaluate(genotypes[:workers])  # warm-up: first scene builds, imports
        before = evaluator.timing()
        started = time.perf_counter()
        result = evaluator.evaluate(genotypes)
        wall = time.perf_counter() - started
        after = evaluator.timing()
    busy = after["busy_s"] - before["busy_s"]
    physics = after["physics_s"] - before["physics_s"]
    ik = after["ik_s"] - before["ik_s"]
    with Evaluator(task, robot=robot, num_workers=0, seed=seed) as single:
        handle = handle_genotype(task_name)
        single.evaluate(handle)
        walls, physics_parts = [], []
        for _ in range(full_repeats):
            physics_before = single.timing()["physics_s"]
            started = time.perf_counter()
            full = single.evaluate(handle)
            walls.append(time.perf_counter() - started)
            physics_parts.append(single.timing()["physics_s"] - physics_before)
        # The median repeat: one slow repeat (another process waking up) would skew a mean.
        middle = sorted(range(full_repeats), key=walls.__getitem__)[full_repeats // 2]
        full_wall, full_physics = walls[middle], physics_parts[middle]
    share = (lambda part: part / busy) if busy > 0 else (lambda part: float("nan"))
    return {
        "task": task_name,
        "robot": robot,
        "evals_per_s": n / wall,
        "ms_per_eval_per_core": wall * workers / n * 1000,
        "physics_share": share(physics),
        "ik_share": share(ik),
        "start_collision_rate": result.start_collision.float().mean().item(),
        "grasp_rate": result.grasp_success.float().mean().item(),
        "success_rate": result.success.float().mean().item(),
        "full_eval_ms": full_wall * 1000,
        "full_eval_physics_share": full_physics / full_wall,
        "full_eval_fitness": full.fitness.item(),
    }


def bench_mode(args: argparse.Namespace) -> str:
    """``gpu`` (``--sim-backend physx_cuda``), ``ray`` (``--backend ray``) or ``local``."""
    return "gpu" if args.sim_backend == "physx_cuda" else "ray" if args.backend == "ray" else "local"


def check_arguments(args: argparse.Namespace) -> None:
    """Checks parsed ``args`` before anything is built, and fills in the defaults of the flags the
    mode uses (``experiments.settings.BENCH_FLAG_MODES``).

    Raises:
        QDInputError: a flag the mode does not use, an unknown box task or robot, or a count below 1.
    """
    from qdtraj_maniskill.envs.articulation_activation import ArticulationActivationEnv

    if getattr(args, "checked", False):
        return  # defaults filled in already: they would now look given
    mode = bench_mode(args)
    names = {"local": "the local backend", "ray": "--backend ray", "gpu": "--sim-backend physx_cuda"}
    for name, modes in BENCH_FLAG_MODES.items():
        flag = "--" + name.replace("_", "-")
        if getattr(args, name) is None:
            setattr(args, name, BENCH_DEFAULTS[name])
        elif mode not in modes:
            users = " or ".join(names[m] for m in modes)
            raise QDInputError(f"{flag} is used with {users} only, not with {names[mode]}: drop it or choose that mode")
    for name in ("evaluations", "workers", "full_repeats", "generations"):
        check_int(getattr(args, name), name="--" + name.replace("_", "-"), minimum=1)
    check_choice(args.task, tuple(HANDLE_GENOTYPES), name="--task (a task of the experimental box)")
    check_choice(args.robot, ArticulationActivationEnv.SUPPORTED_ROBOTS, name="--robot")
    args.checked = True


def run(args: argparse.Namespace) -> None:
    """Prints the benchmark table for parsed ``args`` (the flags of ``qdtraj bench``), after
    :func:`check_arguments`."""
    check_arguments(args)
    if args.sim_backend == "physx_cuda" or args.backend == "ray":
        from qdtraj_maniskill.experiments import bench_backends

        if args.sim_backend == "physx_cuda":
            bench_backends.bench_gpu(args)
        else:
            bench_backends.compare_ray(args)
        return
    print(f"{args.evaluations} random genotypes per case around the handle, {args.workers} worker processes")
    print(
        f"{'task':12s} {'robot':22s} {'eval/s':>7s} {'ms/eval/core':>12s} {'physics':>8s} {'ik':>5s} "
        f"{'start coll':>10s} "
        f"{'grasp':>6s} {'success':>7s} {'full eval ms/core':>17s} {'full physics':>12s} {'handle fit':>10s}"
    )
    for task_name, robot in CASES:
        row = bench_case(task_name, robot, args.evaluations, args.workers, args.seed, args.full_repeats)
        print(
            f"{row['task']:12s} {row['robot']:22s} {row['evals_per_s']:7.1f} {row['ms_per_eval_per_core']:12.1f} "
            f"{row['physics_share']:8.2f} {row['ik_share']:5.2f} {row['start_collision_rate']:10.2f} "
            f"{row['grasp_rate']:6.2f} "
            f"{row['success_rate']:7.2f} {row['full_eval_ms']:17.1f} {row['full_eval_physics_share']:12.2f} "
            f"{row['full_eval_fitness']:10.2f}",
            flush=True,
        )
