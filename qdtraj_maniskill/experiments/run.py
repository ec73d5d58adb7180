"""One QDTraj run from a configuration to an output folder (what ``qdtraj run`` does).

The folder's files are listed in :mod:`qdtraj_maniskill.runs.layout`; the run's settings are
:class:`~qdtraj_maniskill.runs.config.RunConfig` (importable from here too); the search itself
is ``qdtraj_maniskill.qd.map_elites``, the evaluators ``qdtraj_maniskill.evaluation``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from tqdm import tqdm

from qdtraj_maniskill.core.atomic import DiskFullError, atomic_write_text, disk_full_cause, refuse_link
from qdtraj_maniskill.core.result import EvaluationResult, FieldLayout
from qdtraj_maniskill.core.safe_load import MissingFileError
from qdtraj_maniskill.core.validation import QDInputError, check_choice
from qdtraj_maniskill.evaluation.evaluator import BACKENDS, Evaluator
from qdtraj_maniskill.experiments.plots import plot_archive_3d, plot_filling_curve
from qdtraj_maniskill.qd.archive import ArchiveStats, GridArchive
from qdtraj_maniskill.qd.checkpoint import Checkpoint, PeriodicCheckpoint, load_checkpoint, resume, save_checkpoint
from qdtraj_maniskill.qd.initialisation import UniformSampler
from qdtraj_maniskill.qd.map_elites import EvaluatorLike, MapElites, archive_for
from qdtraj_maniskill.qd.metrics import GenerationMetrics, HistoryCsv
from qdtraj_maniskill.qd.mutation import Mutation
from qdtraj_maniskill.qd.selection import make_selection
from qdtraj_maniskill.qd.surface_sampling import SurfaceSampler
from qdtraj_maniskill.registration import MAX_EPISODE_STEPS
from qdtraj_maniskill.runs.config import (  # noqa: F401  (the settings, importable from here too)
    DEFAULT_BATCH_SIZE,
    DEFAULT_CHECKPOINT_EVERY,
    DEFAULT_GENERATIONS,
    DEFAULT_OUT,
    DEFAULT_SAMPLER,
    LEGACY_SAMPLER,
    RESUME_MUTABLE_FIELDS,
    SIM_BACKENDS,
    TASK_LOCATION_FIELDS,
    ConfigError,
    RunConfig,
    run_config_fields,
)
from qdtraj_maniskill.runs.fingerprint import (
    ARCHIVE_DIGEST_KEY,
    check_resume_fingerprint,
    evaluated_interaction,
    file_sha256,
    task_fingerprint,
)
from qdtraj_maniskill.runs.layout import (  # noqa: F401  (the folder's file names, importable from here too)
    ARCHIVE_FILE,
    ARCHIVE_PLOT_FILE,
    CHECKPOINT_FILE,
    CONFIG_FILE,
    FILLING_PLOT_FILE,
    HISTORY_FILE,
    SUMMARY_FILE,
)
from qdtraj_maniskill.runs.lock import (
    RunExistsError,
    RunFolderError,
    RunFolderLock,
    check_new_run_folder,
    make_run_folder,
    mark_run_folder,
    remove_unstarted_run_folder,
)
from qdtraj_maniskill.tasks import ActivationTask
from qdtraj_maniskill.uses.view.families import SUMMARY_KEY as FAMILIES_KEY
from qdtraj_maniskill.uses.view.families import task_families

RUN_OUTPUT_FILES = (
    CONFIG_FILE,
    CHECKPOINT_FILE,
    HISTORY_FILE,
    ARCHIVE_FILE,
    SUMMARY_FILE,
    ARCHIVE_PLOT_FILE,
    FILLING_PLOT_FILE,
)
"""Every file a run writes: none of them may be a symbolic link when the run starts."""
WORKERS_PER_CORE_BOUND = 4
"""A local run refuses more evaluator workers than this many per core: past one per core they
only share the cores, and each worker is a process holding its own simulator."""
RESULT_COPIES = 4
"""Copies of one generation's evaluation results held at once at the peak (the workers' arrays,
the messages that carry them, the tensors rebuilt from them, their concatenation in batch order)."""
MEMORY_ROBOT_DOF = 9
"""Robot joints the memory estimate assumes before an evaluator exists: the panda's 7 arm and 2
finger joints, the most of the supported robots."""

EvaluatorFactory = Callable[[RunConfig], EvaluatorLike]


def make_evaluator(config: RunConfig, *, backend: str = "local", ray_address: str | None = None) -> EvaluatorLike:
    """The simulation evaluator for ``config`` (ManiSkill loads when its envs are built).

    ``backend``/``ray_address`` choose where it evaluates (``Evaluator``); they are not part of
    the config because they do not change any result (``qdtraj run --ray``).

    Raises:
        ConfigError: an unknown robot, interaction or backend, or ``physx_cuda`` without CUDA.
        TaskError, URDFError: the task (with ``config.partnet_dir``) does not resolve
            (``tasks.load_task``).
    """
    check_evaluator_settings(config)
    task = config.load_task()
    return Evaluator(
        task,
        robot=config.robot,
        num_workers=config.num_workers,
        sim_backend=config.sim_backend,
        seed=config.seed,
        interaction=evaluated_interaction(task, config.interaction),
        backend=backend,
        ray_address=ray_address,
    )


DIAGNOSIS_EVALUATIONS = 128
"""Random evaluations of the diagnosis a run without useful grasps ends with."""


def config_fingerprint(config: RunConfig, task: ActivationTask | None = None) -> dict:
    """The task fingerprint the simulation evaluator of ``config`` gives (:func:`run_fingerprint`),
    without building it: what a study or suite compares a finished or checkpointed run with.

    Args:
        config: the run's settings.
        task: ``config.task`` already resolved (a suite builds its tasks once); ``None``: resolved
            here (``tasks.load_task`` with ``config.partnet_dir``).
    """
    if task is None:
        task = config.load_task()
    interaction = evaluated_interaction(task, config.interaction)
    return task_fingerprint(task, robot=config.robot, interaction=interaction, sim_backend=config.sim_backend)


def _check_task_moves(config: RunConfig) -> None:
    """:func:`make_evaluator`'s preflight: the task loads and its joint moves under the drive alone.

    Raises:
        ConfigError: see :func:`check_evaluator_settings`.
        TaskError, URDFError: the task does not resolve.
        JointBlockedError: the object drive cannot move the joint (no search could succeed).
    """
    from qdtraj_maniskill.uses.diagnosis import check_joint_moves

    check_evaluator_settings(config)  # the settings first: the check builds an env with the robot
    task = config.load_task()
    if evaluated_interaction(task, config.interaction) == "press" and task.joint_type != "prismatic":
        raise ConfigError(
            f"interaction: press pushes a sliding part; task {config.task}'s joint '{task.joint}' is {task.joint_type}"
        )
    check_joint_moves(task, robot=config.robot)


def _diagnose_run(config: RunConfig, search: dict | None = None) -> str:
    """:func:`make_evaluator`'s diagnosis of a run that ended without a success: the verdict line
    (random evaluations drawn by the run's own sampler; ``search``: the run's final archive
    counts, so that the verdict speaks of what the search found)."""
    from qdtraj_maniskill.uses.diagnosis import diagnose_task

    return diagnose_task(
        config.load_task(), robot=config.robot, evaluations=DIAGNOSIS_EVALUATIONS, seed=config.seed,
        sampler=config.sampler, search=search,
    ).verdict  # fmt: skip


# run_qd calls a factory's optional ``preflight(config)`` before writing anything and its optional
# ``diagnose(config) -> str`` after a run with no grasp or only zero-fitness grasps (the verdict
# goes into summary.json); a study or suite compares existing runs with its optional
# ``fingerprint(config, task)`` (experiments.batch). Only the simulation factory has them all.
make_evaluator.preflight = _check_task_moves
make_evaluator.diagnose = _diagnose_run
make_evaluator.fingerprint = config_fingerprint


def simulation_evaluator_factory(**options) -> Callable[[RunConfig], EvaluatorLike]:
    """:func:`make_evaluator` with fixed keyword options (e.g. ``backend="ray"``), keeping its
    preflight and diagnosis (a bare ``functools.partial`` would drop them, and the run would
    then start a search on a task whose joint cannot move)."""
    factory = partial(make_evaluator, **options)
    factory.preflight = _check_task_moves
    factory.diagnose = _diagnose_run
    factory.fingerprint = config_fingerprint
    return factory


def check_evaluator_settings(config: RunConfig) -> None:
    """Checks what the simulation evaluator would otherwise reject in its worker processes.

    Raises:
        ConfigError: an unknown robot, interaction or backend, or ``physx_cuda`` without CUDA.
    """
    import torch

    from qdtraj_maniskill.core.interactions import SEARCH_INTERACTIONS
    from qdtraj_maniskill.robots import robot_description

    try:
        robot_description(config.robot)
        check_choice(config.interaction, SEARCH_INTERACTIONS, name="interaction")
        check_choice(config.sim_backend, SIM_BACKENDS, name="sim_backend")
    except QDInputError as error:
        raise ConfigError(str(error)) from None
    if config.sim_backend == "physx_cuda" and not torch.cuda.is_available():
        raise ConfigError("sim_backend 'physx_cuda' needs a CUDA device, and torch sees none here: use physx_cpu")


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_qd` produced.

    Attributes:
        out_dir: the output folder.
        archive: the final archive.
        history: metrics of every generation of the run (resumed ones included).
        stats: ``archive.stats()``.
        summary: the content of ``summary.json``.
        resumed_from: generations done by the checkpoint the run resumed from, ``None`` if fresh.
    """

    out_dir: Path
    archive: GridArchive
    history: list[GenerationMetrics]
    stats: ArchiveStats
    summary: dict
    resumed_from: int | None


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C (``SIGINT``); still a ``KeyboardInterrupt`` for callers that catch one.

    Attributes:
        out: the run folder.
        generation: the generation in progress when the interrupt came (1-based).
        checkpointed: generations of the checkpoint a resume continues from; ``None``: none yet.
    """

    def __init__(self, out: Path, generation: int, checkpointed: int | None) -> None:
        super().__init__(str(out))
        self.out, self.generation, self.checkpointed = out, generation, checkpointed

    def describe(self) -> str:
        """The one line ``qdtraj run`` prints."""
        if self.checkpointed is None:
            return (
                f"interrupted at generation {self.generation}, before the first checkpoint: nothing to resume; "
                f"run it again to start over in {self.out}"
            )
        return (
            f"interrupted at generation {self.generation}; `qdtraj run --resume {self.out}` continues "
            f"(from its checkpoint after generation {self.checkpointed})"
        )


def _generation_in_progress(algorithm: MapElites | None, checkpoint: Checkpoint | None) -> int:
    done = algorithm.generation if algorithm is not None else checkpoint.generation if checkpoint is not None else 0
    return done + 1


def _checkpointed_generation(out: Path) -> int | None:
    try:
        return load_checkpoint(out / CHECKPOINT_FILE).generation
    except (OSError, ValueError):  # none written yet (MissingFileError), or unreadable
        return None


def _disk_full(
    out: Path, error: BaseException, algorithm: MapElites | None, checkpoint: Checkpoint | None
) -> DiskFullError:
    """The one-line error of a run stopped by a full disk: what failed, and what a resume starts from."""
    cause = disk_full_cause(error)
    what = str(error) if isinstance(error, DiskFullError) else f"disk full: cannot write in {out} ({cause.strerror})"
    checkpointed = _checkpointed_generation(out)
    kept = (
        f"its checkpoint after generation {checkpointed} is intact: "
        f"free space, then `qdtraj run --resume {out}` continues"
        if checkpointed is not None
        else "no checkpoint was written yet: free space and run it again"
    )
    generation = _generation_in_progress(algorithm, checkpoint)
    full = DiskFullError(f"{what}; the run stopped at generation {generation}, {kept}")
    full.errno = cause.errno
    return full


def batch_memory_bytes(batch_size: int, layout: FieldLayout) -> int:
    """Bytes one generation of ``batch_size`` evaluations holds at its peak: what one evaluation
    result stores (``layout``, :meth:`EvaluationResult.layout`) times :data:`RESULT_COPIES`."""
    row = sum(math.prod(shape) * torch.empty((), dtype=dtype).element_size() for shape, dtype in layout.values())
    return batch_size * row * RESULT_COPIES


def machine_memory_bytes() -> tuple[int, int]:
    """``(available, total)`` bytes of this machine's memory (``/proc/meminfo``; total elsewhere)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            values = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in meminfo if line.split()[1:2]}
        return values.get("MemAvailable", values["MemTotal"]), values["MemTotal"]
    except (OSError, KeyError, ValueError):
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        return total, total


def check_run_fits_machine(config: RunConfig, *, local_workers: bool = True) -> None:
    """Checks, before anything starts, that ``config`` can run on this machine: its batch's results
    fit in the available memory (:func:`batch_memory_bytes`) and, with ``local_workers``, its
    ``num_workers`` processes stay within :data:`WORKERS_PER_CORE_BOUND` per core.

    Raises:
        ConfigError: the estimate and the machine's memory, or the workers and its cores.
    """
    cores = os.cpu_count() or 1
    if local_workers and config.num_workers is not None and config.num_workers > WORKERS_PER_CORE_BOUND * cores:
        raise ConfigError(
            f"num_workers={config.num_workers} would start {config.num_workers} worker processes on a machine "
            f"with {cores} cores (at most {WORKERS_PER_CORE_BOUND * cores}; one per core is the fastest)"
        )
    needed = batch_memory_bytes(config.batch_size, EvaluationResult.layout(MAX_EPISODE_STEPS, MEMORY_ROBOT_DOF))
    available, total = machine_memory_bytes()
    if needed > available:
        raise ConfigError(
            f"batch_size={config.batch_size} needs about {needed / 1e9:,.1f} GB of memory for one generation's "
            f"evaluation results, more than the {available / 1e9:,.1f} GB available on this machine "
            f"({total / 1e9:,.1f} GB in all): use a smaller batch"
        )


def load_run_config(out_dir: str | os.PathLike) -> RunConfig:
    """The configuration stored in the checkpoint of the run in ``out_dir``.

    Raises:
        MissingFileError: ``out_dir`` holds no checkpoint (a ``FileNotFoundError``).
        CorruptFileError: the checkpoint cannot be read.
        ConfigError: the stored configuration is invalid.
    """
    path = Path(out_dir) / CHECKPOINT_FILE
    if not path.exists():
        raise MissingFileError(f"{out_dir} holds no {CHECKPOINT_FILE}: nothing to resume")
    return RunConfig.from_stored(load_checkpoint(path).config)


def run_qd(
    config: RunConfig,
    *,
    evaluator_factory: EvaluatorFactory | None = None,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    accept_version_change: bool = False,
    resume_run: bool = False,
) -> RunResult:
    """Runs (or resumes) QDTraj with ``config`` and writes the output folder (module docstring).

    Nothing is written before the run is known to start: the settings, the folder's state and
    (on resume) the checkpoint and task fingerprint are checked and the evaluator is built
    first. The run holds the folder's lock (:class:`~qdtraj_maniskill.runs.lock.RunFolderLock`)
    from before its first write to its end, so a second writer is refused.

    Args:
        config: the run's settings; ``config.out`` is the output folder.
        evaluator_factory: builds the evaluator from ``config`` (tests inject a fake one); it is
            closed when the run ends, also on error. ``None``: the simulation evaluator
            (:func:`make_evaluator`) on ``backend``.
        progress: show a tqdm bar (stderr) with live grasp, success and coverage counts.
        backend, ray_address: where the simulation evaluator evaluates: ``"local"`` (worker
            processes here) or ``"ray"`` (``config.num_workers`` Ray actors on the cluster at
            ``ray_address``); an ``evaluator_factory`` decides that itself, so it takes
            ``"local"`` only. The same keywords as ``run_study`` / ``run_suite``, where they
            say where each run goes.
        accept_version_change: resume although package versions in the fingerprint differ
            (nothing else may).
        resume_run: continue the run whose checkpoint is in ``config.out``; ``config`` may differ
            from the stored one only in :data:`RESUME_MUTABLE_FIELDS`, and the task fingerprint
            (:mod:`qdtraj_maniskill.runs.fingerprint`) must be the checkpoint's.

    Returns:
        A :class:`RunResult`.

    Raises:
        RunExistsError: a fresh run in a folder that already holds a run (a ``FileExistsError``).
        MissingFileError: ``resume_run`` without a checkpoint in ``config.out``.
        CorruptFileError: the checkpoint cannot be read.
        RunLockedError: another process is writing the folder (its pid and host are named).
        RunFolderError: the folder cannot be created or written.
        FingerprintMismatchError: the task or evaluation settings changed since the checkpoint.
        ConfigError: the config does not match the checkpoint, or asks for fewer generations
            than it already holds; ``backend`` is not ``"local"`` or ``"ray"``, or is ``"ray"``
            with an ``evaluator_factory``.
    """
    evaluator_factory = _evaluator_factory(evaluator_factory, backend, ray_address)
    session_start = time.perf_counter()
    out = Path(config.out)
    check_run_fits_machine(config, local_workers=backend == "local")
    lock = RunFolderLock(out, purpose="qdtraj run")
    if not resume_run:
        # A user's folder is refused before the lock is written into it; a run's, once the lock
        # is held (a live writer is named first).
        check_new_run_folder(out, run_files=(CHECKPOINT_FILE, ARCHIVE_FILE))
    if out.exists():
        if not out.is_dir():
            raise RunFolderError(f"{out} exists and is not a folder")
        lock.acquire()
    created = False
    checkpoint = algorithm = None
    try:
        checkpoint = _check_folder(out, config, resume_run)
        preflight = getattr(evaluator_factory, "preflight", None)
        if preflight is not None and not resume_run:
            preflight(config)  # before anything is written: a task that cannot load, or whose joint cannot move
        evaluator = evaluator_factory(config)
        try:
            if isinstance(getattr(evaluator, "task", None), ActivationTask):
                announce_remedies(evaluator.task, label=config.task)
            _check_sampler_support(config, evaluator)
            fingerprint = run_fingerprint(config, evaluator)
            if checkpoint is not None:
                check_resume_fingerprint(
                    checkpoint.fingerprint, fingerprint, where=str(out), accept_version_change=accept_version_change
                )
            if not lock.held:
                created = make_run_folder(out)
                lock.acquire()
                checkpoint = _check_folder(out, config, resume_run)
            for name in RUN_OUTPUT_FILES:
                refuse_link(out / name, "run output")
            mark_run_folder(out)
            atomic_write_text(out / CONFIG_FILE, config.to_yaml())
            created = False  # the run has started: its folder stays, whatever happens next
            algorithm = _build_algorithm(config, evaluator)
            if checkpoint is not None:
                resume(algorithm, checkpoint)
            summary = _search(config, algorithm, evaluator, checkpoint, fingerprint, out, progress, session_start)
        finally:
            evaluator.close()
        diagnose = getattr(evaluator_factory, "diagnose", None)
        stats = algorithm.archive.stats()
        if diagnose is not None and config.interaction == "adaptive" and stats.num_successes == 0:
            # No success (no grasp, zero-fitness or only partial grasps): say why
            # (qdtraj_maniskill.uses.diagnosis), once.
            found = {
                "evaluations": algorithm.evaluations,
                "grasps": stats.num_grasps,
                "successes": stats.num_successes,
                "best_fitness": stats.obj_max,
            }
            summary["verdict"] = _call_diagnose(diagnose, config, found)
            atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2, default=str) + "\n")
    except KeyboardInterrupt:
        if created:
            remove_unstarted_run_folder(out)
        generation = _generation_in_progress(algorithm, checkpoint)
        raise RunInterrupted(out, generation, _checkpointed_generation(out)) from None
    except BaseException as error:
        if created:
            remove_unstarted_run_folder(out)
        if disk_full_cause(error) is not None:
            raise _disk_full(out, error, algorithm, checkpoint) from None
        raise
    finally:
        lock.release()
    return RunResult(
        out_dir=out,
        archive=algorithm.archive,
        history=list(algorithm.history),
        stats=algorithm.archive.stats(),
        summary=summary,
        resumed_from=checkpoint.generation if checkpoint is not None else None,
    )


def _call_diagnose(diagnose: Callable, config: RunConfig, found: dict) -> str:
    """A factory's ``diagnose(config, search)``; one taking only ``config`` (a test's) gets that."""
    import inspect

    return diagnose(config, found) if len(inspect.signature(diagnose).parameters) > 1 else diagnose(config)


_REMEDIES_OFF = {"": "the fixed base and hulls", "interaction": "QDTraj's grasp, which cannot hold the part"}
"""What ``--remedies off`` gives instead of each remedy, for the line that announces it."""


def announce_remedies(task: ActivationTask, *, label: str | None = None, to=None) -> None:
    """Prints one line per setting the loader chose itself (``task.remedies``), on stderr, each starting
    with ``label`` (the task as the user named it; default ``task.ref``)."""
    import sys

    for name, line in task.remedies:
        print(
            f"{label or task.ref}: {line} (--remedies off: {_REMEDIES_OFF.get(name, _REMEDIES_OFF[''])})",
            file=to or sys.stderr,
            flush=True,
        )


def _evaluator_factory(
    evaluator_factory: EvaluatorFactory | None, backend: str, ray_address: str | None
) -> EvaluatorFactory:
    try:
        check_choice(backend, BACKENDS, name="backend")
    except QDInputError as error:
        raise ConfigError(str(error)) from None
    if evaluator_factory is None:
        return (
            make_evaluator
            if backend == "local" and ray_address is None
            else simulation_evaluator_factory(backend=backend, ray_address=ray_address)
        )
    if backend != "local" or ray_address is not None:
        raise ConfigError(
            "backend and ray_address choose where the simulation evaluator runs: an evaluator_factory decides that "
            "itself"
        )
    return evaluator_factory


def _check_folder(out: Path, config: RunConfig, resume_run: bool) -> Checkpoint | None:
    """The checkpoint to resume from (``None`` for a fresh run), after checking the folder's state."""
    if resume_run:
        saved = load_run_config(out)
        checkpoint = load_checkpoint(out / CHECKPOINT_FILE)
        # A checkpoint with a task fingerprint is matched by the task's content (checked against
        # the evaluator's fingerprint before the search), so a run moved to another checkout or
        # dataset folder resumes; one without is matched by where its task came from.
        task_by_content = bool(checkpoint.fingerprint)
        differ = [
            f"{name} ({before!r} -> {after!r})"
            for name, before, after in saved.fixed_settings_differing_from(config, task_by_content=task_by_content)
        ]
        if differ:
            raise ConfigError(f"cannot resume {out} with different {', '.join(differ)}")
        if checkpoint.generation > config.generations:
            raise ConfigError(
                f"{out} already holds {checkpoint.generation} generations, more than generations={config.generations}"
            )
        return checkpoint
    _check_new_folder(out)
    return None


def _check_new_folder(out: Path) -> None:
    """A fresh run's folder: not one holding a run, nor one holding a user's files."""
    if any((out / name).exists() for name in (CHECKPOINT_FILE, ARCHIVE_FILE)):
        raise RunExistsError(f"{out} already holds a run: resume it or choose another output folder")
    check_new_run_folder(out)


def run_fingerprint(config: RunConfig, evaluator: EvaluatorLike) -> dict:
    """The task fingerprint of ``config`` evaluated by ``evaluator``
    (:func:`~qdtraj_maniskill.runs.fingerprint.task_fingerprint`)."""
    return task_fingerprint(
        evaluator.task,
        robot=config.robot,
        interaction=evaluated_interaction(evaluator.task, config.interaction),
        sim_backend=config.sim_backend,
        schedule=getattr(evaluator, "env_kwargs", {}).get("schedule"),
    )


def _search(
    config: RunConfig,
    algorithm: MapElites,
    evaluator: EvaluatorLike,
    checkpoint: Checkpoint | None,
    fingerprint: dict,
    out: Path,
    progress: bool,
    session_start: float,
) -> dict:
    checkpoint_path = out / CHECKPOINT_FILE
    search_start = time.perf_counter()
    checkpointer = PeriodicCheckpoint(
        path=checkpoint_path, every=config.checkpoint_every, config=config.to_dict(), fingerprint=fingerprint
    )
    # history.csv may run ahead of the last checkpoint; a resumed run rewrites it here.
    history_csv = HistoryCsv(out / HISTORY_FILE, algorithm.history)
    with tqdm(
        total=config.generations, initial=algorithm.generation, disable=not progress, desc=config.task, unit="gen"
    ) as bar:

        def after_generation(algo: MapElites, metrics: GenerationMetrics) -> None:
            checkpointer(algo, metrics)
            history_csv.append(metrics)
            bar.update(1)
            stats = metrics.archive
            bar.set_postfix(
                grasps=stats.num_grasps, successes=stats.num_successes, coverage=f"{stats.coverage_percent:.2f}%"
            )

        algorithm.run(config.generations - algorithm.generation, callback=after_generation)
    if algorithm.generation % config.checkpoint_every:
        # The schedule missed the last generations: checkpoint the final state too.
        save_checkpoint(checkpoint_path, algorithm=algorithm, config=config.to_dict(), fingerprint=fingerprint)
    return _write_outputs(out, config, algorithm, evaluator, checkpoint, fingerprint, session_start, search_start)


def _check_sampler_support(config: RunConfig, evaluator: EvaluatorLike) -> None:
    if config.sampler == "surface" and not callable(getattr(evaluator, "grasp_candidates", None)):
        raise ConfigError(
            f"sampler 'surface' needs an evaluator with grasp_candidates(); {type(evaluator).__name__} has none"
        )


def make_sampler(
    config: RunConfig, evaluator: EvaluatorLike, low: torch.Tensor, high: torch.Tensor
) -> UniformSampler | SurfaceSampler:
    """The genotype sampler ``config.sampler`` names, over the region ``[low, high)``.

    ``surface`` draws from ``evaluator.grasp_candidates()`` with the run's mutation scales; a
    moving link with no candidate (nothing thin or free enough to straddle) falls back to the
    uniform sampler, which the run's summary then names as the sampler used.
    """
    if config.sampler == "surface":
        candidates = evaluator.grasp_candidates()
        if candidates.shape[0]:
            return SurfaceSampler(
                candidates=candidates,
                low=low,
                high=high,
                position_step=config.position_step,
                max_rotation_deg=config.max_rotation_deg,
            )
    return UniformSampler(low=low, high=high, orientation=config.orientation)


def _build_algorithm(config: RunConfig, evaluator: EvaluatorLike) -> MapElites:
    low, high = (corner.detach().to("cpu") for corner in evaluator.search_region())
    sampler = make_sampler(config, evaluator, low, high)
    selection = make_selection(
        config.selection,
        low=low,
        high=high,
        orientation=config.orientation,
        parent_fraction=config.parent_fraction,
        sampler=sampler,
    )
    return MapElites(
        evaluator=evaluator,
        archive=archive_for(evaluator, cell_size=config.cell_size),
        selection=selection,
        mutation=Mutation(
            low=low, high=high, position_step=config.position_step, max_rotation_deg=config.max_rotation_deg
        ),
        batch_size=config.batch_size,
        seed=config.seed,
        open_cell_retries=config.open_cell_retries,
    )


def _write_outputs(
    out: Path,
    config: RunConfig,
    algorithm: MapElites,
    evaluator: EvaluatorLike,
    checkpoint: Checkpoint | None,
    fingerprint: dict,
    session_start: float,
    search_start: float,
) -> dict:
    archive = algorithm.archive
    archive.save(out / ARCHIVE_FILE)
    archive_sha256 = file_sha256(out / ARCHIVE_FILE)
    elites = archive.elites
    columns = (elites.cell_index, elites.genotype[:, :3], elites.fitness, elites.success)
    families = task_families(evaluator.task, *(values.cpu().numpy() for values in columns))
    title = f"{config.task} ({config.robot}, {config.selection}, seed {config.seed})"
    plot_archive_3d(archive, out / ARCHIVE_PLOT_FILE, title=title, task=evaluator.task, families=families)
    plot_filling_curve(algorithm.history, out / FILLING_PLOT_FILE, title=title)
    wall_time = algorithm.history[-1].wall_time_s if algorithm.history else 0.0
    first_generation = checkpoint.generation if checkpoint is not None else 0
    session_evaluation_time = sum(m.evaluation_time_s for m in algorithm.history[first_generation:])
    search_wall_time = time.perf_counter() - search_start  # this session, evaluator start-up excluded
    session_wall_time = time.perf_counter() - session_start
    summary = {
        "task": config.task,
        "task_info": evaluator.task.to_dict(),
        "remedies": dict(getattr(evaluator.task, "remedies", ())),
        "robot": config.robot,
        "selection": config.selection,
        "sampler_used": algorithm.selection.sampler.name,
        "seed": config.seed,
        "generations": algorithm.generation,
        "evaluations": algorithm.evaluations,
        "wall_time_s": wall_time,
        "evaluations_per_second": algorithm.evaluations / wall_time if wall_time > 0 else None,
        "session_wall_time_s": session_wall_time,
        "evaluation_time_s": sum(m.evaluation_time_s for m in algorithm.history),
        # Everything but evaluation (selection, mutation, archive, checkpoints, CSV, plots) as a
        # share of this session's search time (evaluator start-up excluded).
        "driver_share": 1.0 - session_evaluation_time / search_wall_time if search_wall_time > 0 else None,
        "resumed_from_generation": checkpoint.generation if checkpoint is not None else None,
        "final": archive.stats().to_dict(),
        "grid": {
            "low": archive.low.tolist(),
            "high": archive.high.tolist(),
            "cell_size": archive.cell_size,
            "dims": list(archive.dims),
        },
        FAMILIES_KEY: families.to_summary(),
        "config": config.to_dict(),
        "fingerprint": fingerprint,
        # What every command that reads the run checks archive.pt against (fingerprint.check_run_record).
        ARCHIVE_DIGEST_KEY: archive_sha256,
    }
    if getattr(evaluator, "backend", "local") == "ray":
        # This session's shards re-run after their Ray actor died (none lost, none counted twice).
        summary["ray_recoveries"] = [recovery.to_dict() for recovery in evaluator.recoveries]
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2, default=str) + "\n")
    return summary
