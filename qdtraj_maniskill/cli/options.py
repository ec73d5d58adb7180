"""The flag groups several ``qdtraj`` commands share, each defined once. The defaults they show
live with the code they configure (``runs.config``, ``qd.settings``, ``experiments.settings``,
``uses.settings``), all importable without torch or the simulator."""

from __future__ import annotations

import argparse

from qdtraj_maniskill.experiments.settings import BENCH_DEFAULTS
from qdtraj_maniskill.qd.settings import SAMPLERS
from qdtraj_maniskill.runs.config import DEFAULT_CHECKPOINT_EVERY, SIM_BACKENDS


# --- the flag groups ----------------------------------------------------------------------------
def add_no_progress(parser: argparse.ArgumentParser, help: str = "no progress bar") -> None:
    parser.add_argument("--no-progress", action="store_true", help=help)


def add_accept_version_change(parser: argparse.ArgumentParser, help: str) -> None:
    parser.add_argument("--accept-version-change", action="store_true", help=help)


def add_ray(parser: argparse.ArgumentParser, what: str) -> None:
    """``--ray [ADDRESS]``: ``what`` happens on a Ray cluster (``backend="ray"``)."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help=f"{what} on a Ray cluster: ADDRESS 'auto' (the cluster `ray start` runs here) or HOST:PORT of its head; "
        "without ADDRESS, Ray starts on this machine (needs the [ray] extra)",
    )


def ray_options(args: argparse.Namespace) -> dict:
    """``backend``/``ray_address`` keywords from :func:`add_ray`'s ``--ray`` (``Evaluator``,
    ``run_study``, ``run_suite``)."""
    if args.ray is None:
        return {"backend": "local", "ray_address": None}
    return {"backend": "ray", "ray_address": args.ray or None}


def add_partnet_dir(parser: argparse.ArgumentParser, *, default: str) -> None:
    parser.add_argument(
        "--partnet-dir",
        default=None,
        help=f"PartNet-Mobility dataset folder (default: {default}, else $QDTRAJ_PARTNET_DIR)",
    )


def add_remedies(parser: argparse.ArgumentParser) -> None:
    """``--remedies``: the loader's own choices for what a task leaves unset (``RunConfig.remedies``)."""
    from qdtraj_maniskill.runs.config import REMEDY_MODES

    parser.add_argument(
        "--remedies",
        choices=REMEDY_MODES,
        default="auto",
        help="auto: place the robot base from the geometry, decompose pieces whose hull swallows the part and "
        "press a part too shallow to pinch (interaction: press), where the task leaves these settings unset, and "
        "say so; off: the fixed base, convex hulls and the run's interaction (default: %(default)s)",
    )


def add_run_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a qdtraj run output folder (archive.pt, config.yaml)")


def add_run_folder_options(parser: argparse.ArgumentParser, *, limit_help: str) -> None:
    """The options ``qdtraj replay`` and ``qdtraj export`` share: the run folder and which elites."""
    add_run_dir(parser)
    parser.add_argument("--limit", type=int, default=None, metavar="K", help=limit_help)
    add_no_progress(parser)


def add_batch_options(
    parser: argparse.ArgumentParser, *, generations: int, batch_size: int, robot: str | None, robot_help: str,
    out: str | None, out_help: str,
    sampler: str,
) -> None:  # fmt: skip
    """The options ``qdtraj study`` and ``qdtraj suite`` share: the settings of every run of the
    batch (:data:`BATCH_SETTINGS`), how its runs execute (:func:`execution_options`)."""
    parser.add_argument(
        "--generations", type=int, default=generations, help="generations per run (default: %(default)s)"
    )
    parser.add_argument(
        "--batch-size", type=int, default=batch_size, help="genotypes per generation (default: %(default)s)"
    )
    parser.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default=sampler,
        help="fresh genotypes: uniform in the search region (the paper's) or varied grasp candidates on the moving "
        "link's surface (default: %(default)s)",
    )
    parser.add_argument("--robot", default=robot, help=robot_help)
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="runs at once, one process each (default: one per core; 1 with physx_cuda, which allows no other)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=DEFAULT_CHECKPOINT_EVERY,
        help="generations between a run's checkpoints (default: %(default)s)",
    )
    parser.add_argument(
        "--sim-backend",
        choices=SIM_BACKENDS,
        default="physx_cpu",
        help="simulation backend of every run (default: %(default)s)",
    )
    parser.add_argument("--out", default=out, help=out_help)
    add_accept_version_change(
        parser,
        "reuse finished runs and resume checkpointed ones although the package versions in their task fingerprints "
        "differ (nothing else may)",
    )
    add_no_progress(parser, "no progress bars or per-run lines")
    add_ray(
        parser,
        "run each run as a Ray task (one CPU, or one GPU with physx_cuda), resumed elsewhere if its node is lost,",
    )


BATCH_SETTINGS = ("generations", "batch_size", "sampler", "robot", "jobs", "checkpoint_every", "sim_backend", "out")
"""The ``StudyConfig`` / ``SuiteConfig`` fields :func:`add_batch_options` sets, by flag."""


def batch_settings(args: argparse.Namespace) -> dict:
    """The values of :func:`add_batch_options`' settings, by ``StudyConfig`` / ``SuiteConfig`` field name."""
    return {name: getattr(args, name) for name in BATCH_SETTINGS}


def execution_options(args: argparse.Namespace, evaluator_factory: object) -> dict:
    """How the work of ``qdtraj run``, ``study`` and ``suite`` executes: the keywords ``run_qd``,
    ``run_study`` and ``run_suite`` share (``evaluator_factory``, ``progress``,
    ``accept_version_change``, ``backend``, ``ray_address``), from ``--no-progress``,
    ``--accept-version-change`` and ``--ray``."""
    return {
        "evaluator_factory": evaluator_factory,
        "progress": not args.no_progress,
        "accept_version_change": args.accept_version_change,
        **ray_options(args),
    }


# --- qdtraj bench -------------------------------------------------------------------------------
def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options, of ``qdtraj bench``. The flags of ``BENCH_FLAG_MODES``
    (``experiments.settings``) default to ``None``, so that given or not is known:
    ``bench.check_arguments`` refuses those the chosen mode does not use and fills in the
    others from ``BENCH_DEFAULTS``."""
    d = BENCH_DEFAULTS
    parser.add_argument(
        "--evaluations", type=int, default=None, help=f"random genotypes per case (default: {d['evaluations']})"
    )
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random genotypes (default: 0)")
    parser.add_argument(
        "--full-repeats",
        type=int,
        default=None,
        help=f"repeats of the full-length evaluation, the median is printed (default: {d['full_repeats']})",
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="ray: the Ray backend beside the local one, same workers and genotypes (default: local)",
    )
    parser.add_argument(
        "--ray-address", default=None, help="Ray cluster of --backend ray: auto or HOST:PORT (default: start Ray here)"
    )
    parser.add_argument(
        "--sim-backend",
        choices=SIM_BACKENDS,
        default="physx_cpu",
        help="physx_cuda: evaluations per second of the GPU env's sub-scenes (default: %(default)s)",
    )
    parser.add_argument(
        "--batch-sizes",
        type=_positive_int_list,
        default=None,
        help=f"--backend ray: genotypes per generation, comma list (default: {','.join(map(str, d['batch_sizes']))})",
    )
    parser.add_argument(
        "--generations",
        type=int,
        default=None,
        help=f"--backend ray / physx_cuda: timed generations per setting (default: {d['generations']})",
    )
    parser.add_argument(
        "--num-envs",
        type=_positive_int_list,
        default=None,
        help=f"physx_cuda: sub-scene counts, comma list (default: {','.join(map(str, d['num_envs']))})",
    )
    parser.add_argument(
        "--reconfiguration-freq",
        type=_int_list,
        default=None,
        help="physx_cuda: reconfiguration_freq values, comma list "
        f"(default: {','.join(map(str, d['reconfiguration_freq']))})",
    )
    parser.add_argument(
        "--task", default=None, help=f"--backend ray / physx_cuda: box task (default: {d['task']}, the door)"
    )
    parser.add_argument("--robot", default=None, help=f"--backend ray / physx_cuda: robot (default: {d['robot']})")


def _int_list(text: str, minimum: int = 0) -> tuple[int, ...]:
    try:
        values = tuple(int(item) for item in text.split(",") if item.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of integers, got {text!r}") from None
    if not values or min(values) < minimum:
        raise argparse.ArgumentTypeError(f"expected a comma list of integers >= {minimum}, got {text!r}")
    return values


def _positive_int_list(text: str) -> tuple[int, ...]:
    return _int_list(text, minimum=1)
