"""Many resumable :func:`~qdtraj_maniskill.experiments.run.run_qd` runs in one call: what ``qdtraj
study`` (:mod:`.study`) and ``qdtraj suite`` (:mod:`.suite`) share.

Planning (:func:`plan_action`): a run whose ``summary.json`` reports the requested generations is
finished and skipped; a run with a ``checkpoint.pt`` (killed mid-way, or finished with fewer
generations than now requested) is resumed from it; any other run is started. An existing run
must have been made with the requested settings (all of
:class:`~qdtraj_maniskill.experiments.run.RunConfig` but
:data:`~qdtraj_maniskill.experiments.run.RESUME_MUTABLE_FIELDS`),
so one table never mixes runs made with different settings.

Execution (:func:`execute_runs`): on ``physx_cpu``, up to ``jobs`` runs go at once, each in its
own (spawned) process that evaluates in-process (``num_workers=0``), so ``jobs`` processes keep
``jobs`` cores busy; ``jobs=1``, or an injected ``evaluator_factory`` (a factory cannot reliably
cross a process boundary), runs them one after the other in this process. ``physx_cuda`` allows
one job only (:func:`check_jobs`): several runs' PhysX GPU scenes on one device would compete
for its memory and would not run faster. A run that fails does not stop the others. With
``backend="ray"`` each run is a Ray task on a cluster instead, retried from its checkpoint when
its node is lost (:mod:`.ray_batch`).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import yaml
from tqdm import tqdm

from qdtraj_maniskill.core.atomic import atomic_write_text
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int
from qdtraj_maniskill.evaluation.evaluator import BACKENDS
from qdtraj_maniskill.experiments.run import (
    CHECKPOINT_FILE,
    SUMMARY_FILE,
    EvaluatorFactory,
    RunConfig,
    config_fingerprint,
    make_evaluator,
    run_qd,
)
from qdtraj_maniskill.qd.checkpoint import load_checkpoint
from qdtraj_maniskill.runs.config import SIM_BACKENDS
from qdtraj_maniskill.runs.fingerprint import FingerprintMismatchError, check_resume_fingerprint
from qdtraj_maniskill.tasks import ActivationTask


class BatchConfigMixin:
    """What a batch's settings (``StudyConfig``, ``SuiteConfig``: frozen dataclasses of plain
    values with ``jobs`` and ``sim_backend``) share: their YAML form (tuples written as lists)
    and the runs at once."""

    def to_dict(self) -> dict:
        return {
            name: list(value) if isinstance(value, tuple) else value for name, value in dataclasses.asdict(self).items()
        }

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @property
    def resolved_jobs(self) -> int:
        """``jobs``, with ``None`` resolved (:func:`resolve_jobs`)."""
        return resolve_jobs(self.jobs, self.sim_backend)


RUN_ACTIONS = ("skip", "resume", "start")
FingerprintFunction = Callable[[RunConfig, "ActivationTask | None"], dict]
"""``(run, resolved task or None) -> task fingerprint`` (``run.config_fingerprint``'s signature)."""


class RunPlanError(QDTrajError, ValueError):
    """An existing run cannot be continued with the requested settings."""


@dataclass(frozen=True)
class PlannedRun:
    """One run of a batch and what the batch does with it.

    Attributes:
        config: the run's settings; ``config.out`` is its folder.
        action: ``skip`` (finished), ``resume`` (from its checkpoint) or ``start``.
        label: how progress lines and failure messages name the run.
        accept_version_change: the run was planned accepting that only package versions differ
            from those its fingerprint records, and resumes so (``run_qd``'s flag).
    """

    config: RunConfig
    action: str
    label: str
    accept_version_change: bool = False

    @property
    def run_dir(self) -> Path:
        return Path(self.config.out)


def batch_run_config(batch: object, **per_run: object) -> RunConfig:
    """The :class:`RunConfig` of one run of a batch (a study's or a suite's config).

    The batch gives the settings every run shares (``generations``, ``batch_size``,
    ``sampler``, ``checkpoint_every``, ``sim_backend``); each run evaluates in its own process, with no
    evaluator workers of its own; ``per_run`` gives the rest (task, selection, seed, out...).

    Raises:
        ConfigError: an invalid setting.
    """
    shared = {
        name: getattr(batch, name)
        for name in ("generations", "batch_size", "sampler", "checkpoint_every", "sim_backend")
    }
    return RunConfig(**shared, num_workers=0, **per_run)


def check_jobs(jobs: int | None, sim_backend: str) -> None:
    """Checks a batch's ``jobs`` (``None`` or ``>= 1``) against its ``sim_backend``.

    Raises:
        QDInputError: an unknown backend, ``jobs < 1``, or ``jobs > 1`` on ``physx_cuda``.
    """
    if jobs is not None:
        check_int(jobs, name="jobs", minimum=1)
    check_choice(sim_backend, SIM_BACKENDS, name="sim_backend")
    if sim_backend == "physx_cuda" and jobs not in (None, 1):
        raise QDInputError(f"physx_cuda runs share one GPU and go one at a time: jobs must be 1, got {jobs}")


def resolve_jobs(jobs: int | None, sim_backend: str) -> int:
    """``jobs``, or for ``None``: one per core on ``physx_cpu``, 1 on ``physx_cuda``."""
    if jobs is not None:
        return jobs
    return 1 if sim_backend == "physx_cuda" else os.cpu_count() or 1


def plan_action(
    run: RunConfig,
    *,
    owner: str,
    fingerprint_of: FingerprintFunction | None = None,
    task: ActivationTask | None = None,
    accept_version_change: bool = False,
) -> str:
    """What to do with the run in ``run.out`` (module docstring): ``skip``, ``resume`` or ``start``.

    With ``fingerprint_of``, an existing run is also checked against the task fingerprint of the
    requested settings: a task edited since the run was made (its YAML fields, URDF or meshes)
    is refused for a finished run as for a resumed one, so a table never mixes two tasks. Where
    the fingerprints are compared, the task's location (``task`` reference, ``partnet_dir``) may
    differ from the one the run recorded: a suite resumed from another checkout, or a moved
    dataset, finds the same content there.

    Args:
        run: the requested settings of the run.
        owner: the batch's kind (``"study"``, ``"suite"``), for error messages.
        fingerprint_of: ``(run, task) -> fingerprint`` of the evaluator that would run it
            (:func:`factory_fingerprint`); ``None``: fingerprints are not compared here (a
            resume still compares them in ``run_qd``).
        task: ``run.task`` already resolved, passed to ``fingerprint_of``; ``None``: it resolves it.
        accept_version_change: let runs whose fingerprints differ only in package versions pass.

    Raises:
        RunPlanError: the existing run was made with other settings or another task definition,
            holds more generations than requested, or holds a result without a checkpoint to
            extend.
    """
    out = Path(run.out)
    summary_path, checkpoint_path = out / SUMMARY_FILE, out / CHECKPOINT_FILE
    if summary_path.exists():
        summary = read_summary(out)
        by_content = fingerprint_of is not None and summary.get("fingerprint") is not None
        _check_same_settings(RunConfig.from_stored(summary["config"]), run, owner, task_by_content=by_content)
        done = summary["generations"]
        if done == run.generations:
            _check_fingerprint(
                summary.get("fingerprint"),
                run,
                fingerprint_of,
                task,
                accept_version_change,
                action="reuse the finished run",
            )
            return "skip"
        if done > run.generations:
            raise RunPlanError(
                f"{out} holds {done} generations, more than the requested {run.generations}: ask for {done} or use "
                f"another {owner} folder"
            )
        if not checkpoint_path.exists():
            raise RunPlanError(
                f"{out} holds a finished run of {done} generations but no {CHECKPOINT_FILE} to extend it"
            )
    if checkpoint_path.exists():
        checkpoint = load_checkpoint(checkpoint_path)
        by_content = fingerprint_of is not None and checkpoint.fingerprint is not None
        _check_same_settings(RunConfig.from_stored(checkpoint.config), run, owner, task_by_content=by_content)
        if checkpoint.generation > run.generations:
            raise RunPlanError(
                f"{out} holds {checkpoint.generation} generations, more than the requested {run.generations}: "
                f"ask for more or use another {owner} folder"
            )
        _check_fingerprint(checkpoint.fingerprint, run, fingerprint_of, task, accept_version_change, action="resume")
        return "resume"
    return "start"


def factory_fingerprint(evaluator_factory: EvaluatorFactory | None) -> FingerprintFunction | None:
    """How a batch run by ``evaluator_factory`` fingerprints a run without building its evaluator.

    ``None`` (the simulation evaluator): ``run.config_fingerprint``. An injected factory may offer
    the same as its optional ``fingerprint(run, task)`` attribute; without one, ``None``.
    """
    if evaluator_factory is None:
        return config_fingerprint
    return getattr(evaluator_factory, "fingerprint", None)


def _check_fingerprint(
    stored: dict | None,
    run: RunConfig,
    fingerprint_of: FingerprintFunction | None,
    task: ActivationTask | None,
    accept_version_change: bool,
    *,
    action: str,
) -> None:
    if stored is None or fingerprint_of is None:
        return  # a run written before fingerprints existed, or an evaluator that cannot tell
    try:
        current = fingerprint_of(run, task)
        check_resume_fingerprint(
            stored, current, where=str(run.out), accept_version_change=accept_version_change, action=action
        )
    except FingerprintMismatchError as error:
        raise RunPlanError(str(error)) from None


def _check_same_settings(saved: RunConfig, wanted: RunConfig, owner: str, *, task_by_content: bool) -> None:
    differ = [
        f"{name} {before!r} ({owner}: {after!r})"
        for name, before, after in saved.fixed_settings_differing_from(wanted, task_by_content=task_by_content)
    ]
    if differ:
        raise RunPlanError(
            f"{wanted.out} holds a run with other settings: {', '.join(differ)}; use another {owner} folder"
        )


def check_batch_folder(out: Path, owner: str) -> None:
    """Checks, before anything is planned or written, that the batch folder ``out`` is absent or a
    folder (a file or a dangling link in its place is named).

    Raises:
        RunPlanError: ``out`` is a file, or a symbolic link to nothing.
    """
    if out.is_symlink() and not out.exists():
        raise RunPlanError(
            f"{out} is a symbolic link to {os.readlink(out)}, which does not exist: "
            f"create that folder or choose another {owner} folder"
        )
    if out.exists() and not out.is_dir():
        raise RunPlanError(f"{out} exists and is not a folder: choose another {owner} folder")


def read_summary(run_dir: str | os.PathLike) -> dict:
    """The ``summary.json`` of the finished run in ``run_dir``."""
    return json.loads((Path(run_dir) / SUMMARY_FILE).read_text(encoding="utf-8"))


def execute_runs(
    runs: Sequence[PlannedRun],
    *,
    jobs: int,
    evaluator_factory: EvaluatorFactory | None,
    progress: bool,
    name: str,
    backend: str = "local",
    ray_address: str | None = None,
) -> list[tuple[PlannedRun, str]]:
    """Resumes or starts every run of ``runs`` that is not skipped (module docstring).

    Args:
        runs: the planned runs, in the order they are started; ``skip`` ones are left alone.
        jobs: runs at once, at most; one when ``evaluator_factory`` is given.
        evaluator_factory: builds each run's evaluator in this process; ``None``: the simulation
            evaluator (``run.make_evaluator``), in up to ``jobs`` spawned processes.
        progress: a header line, a tqdm bar over the runs (and, when runs go one at a time, each
            run's own) and one line per finished run, on stderr.
        name: what the header and the bar call the batch (``"study runs/study"``).
        backend: ``"local"`` (this machine) or ``"ray"``: one Ray task per run, ``jobs`` in
            flight at most (``None``: as many as the cluster holds), ``evaluator_factory``
            pickled into each (:mod:`.ray_batch`).
        ray_address: the cluster of ``backend="ray"`` (``ray_backend.connect``).

    Returns:
        ``(run, "ErrorType: message")`` of every run that failed.
    """
    todo = [run for run in runs if run.action != "skip"]
    check_choice(backend, BACKENDS, name="backend")
    if backend == "ray":
        return _run_on_ray(runs, todo, jobs, evaluator_factory, progress, name, ray_address)
    jobs = 1 if evaluator_factory is not None else min(jobs, max(len(todo), 1))
    if progress:
        counts = ", ".join(f"{sum(r.action == action for r in runs)} to {action}" for action in RUN_ACTIONS)
        print(f"{name}: {len(runs)} runs ({counts}), {jobs} at a time", file=sys.stderr)
    with tqdm(total=len(todo), disable=not progress, desc=name, unit="run") as bar:
        if jobs == 1:
            return _run_in_process(todo, evaluator_factory or make_evaluator, progress, bar)
        return _run_in_processes(todo, jobs, bar)


def start_batch(
    config: BatchConfigMixin,
    runs: Sequence[PlannedRun],
    settings_path: Path,
    *,
    name: str,
    evaluator_factory: EvaluatorFactory | None,
    progress: bool,
    backend: str,
    ray_address: str | None,
) -> list[tuple[PlannedRun, str]]:
    """Writes ``config`` to ``settings_path`` (YAML, its folder created), then :func:`execute_runs`
    with the batch's jobs: what ``run_study`` and ``run_suite`` do with their runs.

    Args:
        config, runs: the batch's settings and its planned runs.
        settings_path: where the settings' YAML goes (``study.yaml``, ``suite.yaml``).
        name: what the progress output calls the batch.
        evaluator_factory: builds each run's evaluator; ``None``: the simulation evaluator
            (``run.make_evaluator``), in ``jobs`` parallel processes. A factory given here runs
            every run in this process (tests inject a fake one).
        progress: a tqdm bar over the runs (and, when runs go one at a time, each run's own),
            one line per finished run, on stderr.
        backend: ``"local"``, or ``"ray"``: each run a Ray task on the cluster at ``ray_address``,
            resumed from its checkpoint on another node if its node is lost (:func:`execute_runs`);
            ``config.jobs`` then caps the runs in flight (``None``: as many as the cluster holds).
        ray_address: see ``ray_backend.connect``.

    Returns:
        ``(run, "ErrorType: message")`` of every run that failed.
    """
    settings_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(settings_path, config.to_yaml())
    jobs = config.jobs if backend == "ray" else config.resolved_jobs
    return execute_runs(
        runs,
        jobs=jobs,
        evaluator_factory=evaluator_factory,
        progress=progress,
        name=name,
        backend=backend,
        ray_address=ray_address,
    )


def _run_on_ray(runs, todo, jobs, evaluator_factory, progress, name, ray_address) -> list[tuple[PlannedRun, str]]:
    from qdtraj_maniskill.experiments.ray_batch import execute_on_ray

    if progress:
        counts = ", ".join(f"{sum(r.action == action for r in runs)} to {action}" for action in RUN_ACTIONS)
        print(
            f"{name}: {len(runs)} runs ({counts}), as Ray tasks, {jobs or 'as many as the cluster holds'} at a time",
            file=sys.stderr,
        )
    with tqdm(total=len(todo), disable=not progress, desc=name, unit="run") as bar:
        return execute_on_ray(
            todo,
            ray_address=ray_address,
            jobs=jobs,
            evaluator_factory=evaluator_factory,
            on_finished=lambda run, failures: _report(bar, run, failures),
        )


def _run_in_process(
    todo: Sequence[PlannedRun], factory: EvaluatorFactory, progress: bool, bar: tqdm
) -> list[tuple[PlannedRun, str]]:
    failures = []
    for run in todo:
        try:
            run_qd(
                run.config,
                evaluator_factory=factory,
                resume_run=run.action == "resume",
                progress=progress,
                accept_version_change=run.accept_version_change,
            )
        except Exception as error:  # noqa: BLE001  (reported with the other failures at the end)
            failures.append((run, f"{type(error).__name__}: {error}"))
        _report(bar, run, failures)
    return failures


def _run_in_processes(todo: Sequence[PlannedRun], jobs: int, bar: tqdm) -> list[tuple[PlannedRun, str]]:
    # spawn: forking a process that has loaded torch/PhysX is unsafe (the evaluator does the same).
    context = multiprocessing.get_context("spawn")
    failures = []
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_init_worker) as pool:
        # The whole RunConfig crosses as a dict, so a worker sees every setting (partnet_dir
        # included) without relying on this process's environment.
        futures = {
            pool.submit(_run_worker, run.config.to_dict(), run.action == "resume", run.accept_version_change): run
            for run in todo
        }
        for future in as_completed(futures):
            run = futures[future]
            try:
                future.result()
            except Exception as error:  # noqa: BLE001  (a crashed worker breaks the pool: every pending run lands here)
                failures.append((run, f"{type(error).__name__}: {error}"))
            _report(bar, run, failures)
    return failures


def _init_worker() -> None:
    import torch

    # One run per core: torch's intra-op threads would otherwise compete with the other jobs.
    torch.set_num_threads(1)


def _run_worker(config: dict, resume_run: bool, accept_version_change: bool) -> None:
    run_qd(
        RunConfig.from_dict(config), resume_run=resume_run, progress=False, accept_version_change=accept_version_change
    )


def _report(bar: tqdm, run: PlannedRun, failures: Sequence[tuple[PlannedRun, str]]) -> None:
    bar.update(1)
    if bar.disable:
        return
    if failures and failures[-1][0] is run:
        bar.write(f"{run.label}: FAILED ({failures[-1][1]})", file=sys.stderr)
        return
    final = read_summary(run.run_dir)["final"]
    bar.write(f"{run.label}: {final['num_grasps']} grasps, {final['num_successes']} successes", file=sys.stderr)


def parse_names(text: str) -> tuple[str, ...]:
    """A comma list, surrounding spaces and empty items dropped: ``"a, b,"`` -> ``("a", "b")``."""
    return tuple(item.strip() for item in text.split(",") if item.strip())
