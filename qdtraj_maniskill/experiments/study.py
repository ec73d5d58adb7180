"""The paper's comparison study (Table I) in one call: every grasp selection x interaction action
space x task x seed, each a resumable :func:`~qdtraj_maniskill.experiments.run.run_qd` run (what ``qdtraj
study`` does).

The protocol (paper Sec. IV-A): tasks Gamma_1 (``experimental_box:hinge_close``, the front door
from 90 deg to 0 deg) and Gamma_2 (``experimental_box:slider_open``, the upper drawer from 0 to
20 cm); selections ``explore`` (QDTraj), ``success`` and ``random`` (:mod:`.selection`, which
also has ``success_unsolved``, the other reading of the paper's "MAP-Elites Success");
interactions ``adaptive`` (QDTraj), ``where2act`` and ``vatmart``
(``envs/articulation_activation.py``); 175 generations; 10 seeds. The defaults here are a CPU
budget (:data:`DEFAULT_STUDY_GENERATIONS` x :data:`DEFAULT_STUDY_BATCH_SIZE`, 3 seeds, 54 runs)
for a machine of a few cores::

    qdtraj study --out runs/study

The full paper protocol, on one GPU (batch 10,000 as the paper's parallel environments; the GPU
env of each run holds one batch, so runs go one after the other)::

    qdtraj study --generations 175 --seeds 0,1,2,3,4,5,6,7,8,9 --batch-size 10000 \\
        --sim-backend physx_cuda --jobs 1 --out runs/study_paper

Execution (:mod:`.batch`): runs are started in the order task, selection, interaction, seed.
On ``physx_cpu``, up to ``jobs`` runs go at once, each in its own (spawned) process that
evaluates in-process (``num_workers=0``), so ``jobs`` processes keep ``jobs`` cores busy;
``jobs=1``, or an injected ``evaluator_factory`` (a factory cannot reliably cross a process
boundary), runs them one after the other in this process. ``physx_cuda`` always uses one
process: several runs' PhysX GPU scenes on one device would compete for its memory and would
not run faster. Each run is resumable, so an interrupted study is continued by running the same
command again:

* a run whose ``summary.json`` reports the requested generations is finished and skipped;
* a run with a ``checkpoint.pt`` (killed mid-way, or finished with fewer generations than now
  requested) is resumed from it (``run_qd(..., resume_run=True)``);
* any other run is started.

Before anything runs, every existing run is checked against the requested settings (all of
:class:`~qdtraj_maniskill.experiments.run.RunConfig` but ``generations``, ``num_workers`` and ``out``):
a study never mixes runs made with different settings in one table. A run that fails does not
stop the others; the study then raises :class:`StudyRunError` and writes no tables, and running
it again retries only what is not finished.

Layout of ``out/`` (every file written atomically)::

    out/
      study.yaml                      the StudyConfig of the last invocation
      results.csv                     one row per run (RESULT_COLUMNS), final archive numbers
      table.md                        Table I as markdown
      table.tex                       Table I as a LaTeX tabular (needs booktabs)
      filling_curves.png              successful trajectories per generation, per task
      <task>/<selection>-<interaction>/seed<k>/
                                      one run_qd output folder (qdtraj_maniskill.experiments.run):
                                      config.yaml, checkpoint.pt, history.csv, archive.pt,
                                      summary.json, archive_3d.png, filling_curve.png

where ``<task>`` is the task reference with every character outside ``[A-Za-z0-9._-]`` replaced
by ``_`` (``experimental_box:hinge_close`` -> ``experimental_box_hinge_close``).

The tables and the figure (drawn by :mod:`.study_tables`): for each task, selection (row) and
interaction (column pair), the mean +- std over seeds of the final archive's number of grasping
elites ("nbr grasps") and of successful ones, fitness >= ``SUCCESS_THRESHOLD`` ("nbr traj"). std
is the population standard deviation (ddof 0, so one seed gives 0). The marginals are computed as
the paper's Table I's are (its column means reproduce this way to the unit): a row mean (per task
and selection, over interactions) and a column mean (per interaction, over tasks and selections)
are the means of the cells' means +- the means of the cells' stds; the bottom-right cell is the
mean over all cells. In each task block the largest "nbr traj" cell and row mean are bold, and so
is the largest "nbr traj" column mean.

The figure: one subplot per task, the number of successful elites after each generation (from
each run's ``history.csv``), mean over seeds with a +- std band, one line per interaction, for
the ``explore`` selection (the paper's filling-curve figure; the study's first selection if it
does not include ``explore``). A study of one interaction draws one line per selection instead
(the selection ablation's curves).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from qdtraj_maniskill.core.atomic import atomic_write_text
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.interactions import PAPER_INTERACTIONS, SEARCH_INTERACTIONS
from qdtraj_maniskill.core.validation import QDInputError, check_int, check_list, check_text
from qdtraj_maniskill.experiments.batch import (
    BatchConfigMixin,
    PlannedRun,
    RunPlanError,
    batch_run_config,
    check_batch_folder,
    check_jobs,
    factory_fingerprint,
    plan_action,
    read_summary,
    start_batch,
)
from qdtraj_maniskill.experiments.run import (
    DEFAULT_CHECKPOINT_EVERY,
    EvaluatorFactory,
    RunConfig,
    check_run_fits_machine,
)
from qdtraj_maniskill.experiments.settings import (
    DEFAULT_STUDY_BATCH_SIZE,
    DEFAULT_STUDY_GENERATIONS,
    DEFAULT_STUDY_OUT,
    DEFAULT_STUDY_SAMPLER,
    DEFAULT_STUDY_SEEDS,
    DEFAULT_STUDY_SELECTIONS,
    DEFAULT_STUDY_TASKS,
)
from qdtraj_maniskill.experiments.study_tables import aggregate_cells, latex_table, markdown_table, plot_filling_curves
from qdtraj_maniskill.partnet import URDFError
from qdtraj_maniskill.qd.initialisation import check_sampler
from qdtraj_maniskill.qd.selection import SELECTIONS
from qdtraj_maniskill.qd.settings import PAPER_PARENT_FRACTION
from qdtraj_maniskill.tasks import ActivationTask, TaskError, load_task

STUDY_FILE = "study.yaml"
RESULTS_FILE = "results.csv"
TABLE_MD_FILE = "table.md"
TABLE_TEX_FILE = "table.tex"
FILLING_CURVES_FILE = "filling_curves.png"

RESULT_COLUMNS = (
    "task",
    "selection",
    "interaction",
    "seed",
    "generations",
    "evaluations",
    "num_grasps",
    "num_successes",
    "coverage_percent",
    "qd_score",
    "obj_max",
    "wall_time_s",
    "run_dir",
)
"""Columns of ``results.csv``; ``run_dir`` is relative to the study folder, the archive numbers
are ``summary.json``'s ``final`` and ``wall_time_s`` is the run's summed generation time."""


class StudyError(QDTrajError, ValueError):
    """A study configuration is invalid, or does not match the runs already in its folder."""


class StudyRunError(QDTrajError, RuntimeError):
    """Some runs of a study failed (the others finished); no tables were written.

    Attributes:
        failures: ``(run, error message)`` of each failed run.
    """

    def __init__(self, failures: Sequence[tuple[PlannedRun, str]]) -> None:
        self.failures = tuple(failures)
        lines = [f"  {run.label}: {message}" for run, message in self.failures]
        super().__init__(f"{len(self.failures)} run(s) failed; run the study again to retry them:\n" + "\n".join(lines))


@dataclass(frozen=True, kw_only=True)
class StudyConfig(BatchConfigMixin):
    """Everything that defines a study; lists are stored as tuples.

    Attributes:
        tasks: activation task references (distinct after folder-name sanitising).
        selections: grasp selections, from :data:`~qdtraj_maniskill.qd.selection.SELECTIONS`.
        interactions: interaction action spaces, from ``SEARCH_INTERACTIONS``.
        seeds: run seeds, ``>= 0``; every combination is run with each.
        generations: generations of every run.
        batch_size: genotypes per generation of every run.
        sampler: fresh genotypes of every run (``RunConfig.sampler``); ``uniform`` by default,
            the paper's, so the table compares with its Table I.
        robot: the robot of every run.
        out: the study folder (module docstring).
        jobs: runs at once (``physx_cpu``); ``None``: one per core on ``physx_cpu``, 1 on
            ``physx_cuda`` (which allows no other value).
        checkpoint_every: generations between a run's checkpoints.
        sim_backend: ``physx_cpu`` or ``physx_cuda``.

    Raises:
        StudyError: an empty or repeated list entry, an unknown name, or an invalid number.
    """

    tasks: tuple[str, ...] = DEFAULT_STUDY_TASKS
    selections: tuple[str, ...] = DEFAULT_STUDY_SELECTIONS
    interactions: tuple[str, ...] = PAPER_INTERACTIONS
    seeds: tuple[int, ...] = DEFAULT_STUDY_SEEDS
    generations: int = DEFAULT_STUDY_GENERATIONS
    batch_size: int = DEFAULT_STUDY_BATCH_SIZE
    sampler: str = DEFAULT_STUDY_SAMPLER
    robot: str = "panda"
    out: str = DEFAULT_STUDY_OUT
    jobs: int | None = None
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    sim_backend: str = "physx_cpu"

    def __post_init__(self) -> None:
        try:
            for name, known in (
                ("tasks", None),
                ("selections", SELECTIONS),
                ("interactions", SEARCH_INTERACTIONS),
                ("seeds", None),
            ):
                object.__setattr__(self, name, check_list(getattr(self, name), name=name, choices=known))
            for task in self.tasks:
                check_text(task, name="a task")
            for seed in self.seeds:
                check_int(seed, name="a seed", minimum=0)
            for name in ("generations", "batch_size", "checkpoint_every"):
                check_int(getattr(self, name), name=name, minimum=1)
            check_jobs(self.jobs, self.sim_backend)
            check_sampler(self.sampler)
        except QDInputError as error:
            raise StudyError(str(error)) from None
        folders = [task_folder_name(task) for task in self.tasks]
        if len(set(folders)) != len(folders):
            raise StudyError(f"tasks {list(self.tasks)} share a folder name ({folders}): rename one")
        for name in ("robot", "out"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise StudyError(f"{name} must be a non-empty string, got {getattr(self, name)!r}")

    def run_config(self, task: str, selection: str, interaction: str, seed: int) -> RunConfig:
        """The :class:`RunConfig` of one run of the study, in its folder under ``out``."""
        out = Path(self.out) / task_folder_name(task) / f"{selection}-{interaction}" / f"seed{seed}"
        # The paper's mutation and share of parents: a study compares with its Table I.
        return batch_run_config(
            self,
            task=task,
            selection=selection,
            robot=self.robot,
            seed=seed,
            out=str(out),
            interaction=interaction,
            open_cell_retries=0,
            parent_fraction=PAPER_PARENT_FRACTION,
        )


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` produced.

    Attributes:
        out_dir: the study folder.
        runs: every run, in the order runs are started, with the action the study took.
        results: the content of ``results.csv`` (:data:`RESULT_COLUMNS`).
        cells: one row per task, selection and interaction: ``num_seeds``, ``grasps_mean``,
            ``grasps_std``, ``successes_mean``, ``successes_std`` (Table I's cells).
    """

    out_dir: Path
    runs: tuple[PlannedRun, ...]
    results: pd.DataFrame
    cells: pd.DataFrame

    @property
    def executed(self) -> tuple[PlannedRun, ...]:
        """The runs this call resumed or started."""
        return tuple(run for run in self.runs if run.action != "skip")


def task_folder_name(task: str) -> str:
    """The folder of ``task``'s runs: the reference with characters outside ``[A-Za-z0-9._-]`` as ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", task)


def plan_study(
    config: StudyConfig, *, evaluator_factory: EvaluatorFactory | None = None, accept_version_change: bool = False
) -> tuple[PlannedRun, ...]:
    """Every run of ``config`` and whether it is skipped, resumed or started (module docstring).

    Args:
        config: the study's settings.
        evaluator_factory: as in :func:`run_study`; it decides how existing runs' task
            fingerprints are checked (``batch.factory_fingerprint``).
        accept_version_change: existing runs whose task fingerprints differ from today's only in
            package versions are reused or resumed (``batch.plan_action``).

    Raises:
        StudyError: ``config.out`` is a file, a task does not resolve (simulation evaluator), an
            existing run was made with other settings or another task definition, holds more
            generations than requested, or holds a result without a checkpoint to extend.
        ConfigError: a run's batch would not fit in this machine's memory.
    """
    try:
        check_batch_folder(Path(config.out), "study")
    except RunPlanError as error:
        raise StudyError(str(error)) from None
    fingerprint_of = factory_fingerprint(evaluator_factory)
    # The simulation evaluator's tasks resolve here, once each, before anything runs (an injected
    # evaluator factory knows its own tasks).
    resolved = {task: _resolve_task(task, config.robot) for task in config.tasks} if evaluator_factory is None else {}
    first = config.run_config(config.tasks[0], config.selections[0], config.interactions[0], config.seeds[0])
    check_run_fits_machine(first, local_workers=False)  # every run has the same batch
    runs = []
    for task in config.tasks:
        for selection in config.selections:
            for interaction in config.interactions:
                for seed in config.seeds:
                    run = config.run_config(task, selection, interaction, seed)
                    try:
                        action = plan_action(
                            run,
                            owner="study",
                            fingerprint_of=fingerprint_of,
                            task=resolved.get(task),
                            accept_version_change=accept_version_change,
                        )
                    except RunPlanError as error:
                        raise StudyError(str(error)) from None
                    label = f"{task} {selection}-{interaction} seed{seed}"
                    runs.append(
                        PlannedRun(config=run, action=action, label=label, accept_version_change=accept_version_change)
                    )
    return tuple(runs)


def _resolve_task(task: str, robot: str) -> ActivationTask:
    try:
        return load_task(task, robot=robot)
    except (TaskError, URDFError) as error:
        raise StudyError(f"task {task!r}: {error}") from None


def run_study(
    config: StudyConfig,
    *,
    evaluator_factory: EvaluatorFactory | None = None,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    accept_version_change: bool = False,
) -> StudyResult:
    """Runs (or continues) the study and writes its tables and figure (module docstring).

    Args:
        config: the study's settings.
        evaluator_factory, progress, backend, ray_address: how the runs are executed
            (:func:`~qdtraj_maniskill.experiments.batch.start_batch`).
        accept_version_change: reuse or resume existing runs made with other package versions
            (nothing else may differ; :func:`plan_study`).

    Returns:
        A :class:`StudyResult`.

    Raises:
        StudyError: see :func:`plan_study`.
        StudyRunError: some runs failed; the others are finished, no tables were written.
    """
    out = Path(config.out)
    runs = plan_study(config, evaluator_factory=evaluator_factory, accept_version_change=accept_version_change)
    failures = start_batch(
        config,
        runs,
        out / STUDY_FILE,
        name=f"study {out}",
        evaluator_factory=evaluator_factory,
        progress=progress,
        backend=backend,
        ray_address=ray_address,
    )
    if failures:
        raise StudyRunError(failures)

    results = _collect_results(runs, out)
    cells = aggregate_cells(results, config)
    atomic_write_text(out / RESULTS_FILE, results.to_csv(index=False))
    atomic_write_text(out / TABLE_MD_FILE, markdown_table(cells, config))
    atomic_write_text(out / TABLE_TEX_FILE, latex_table(cells, config))
    plot_filling_curves(runs, config, out / FILLING_CURVES_FILE)
    return StudyResult(out_dir=out, runs=runs, results=results, cells=cells)


def _collect_results(runs: Sequence[PlannedRun], out: Path) -> pd.DataFrame:
    rows = []
    for run in runs:
        summary = read_summary(run.run_dir)
        final, c = summary["final"], run.config
        rows.append(
            {
                "task": c.task,
                "selection": c.selection,
                "interaction": c.interaction,
                "seed": c.seed,
                "generations": summary["generations"],
                "evaluations": summary["evaluations"],
                "num_grasps": final["num_grasps"],
                "num_successes": final["num_successes"],
                "coverage_percent": final["coverage_percent"],
                "qd_score": final["qd_score"],
                "obj_max": final["obj_max"],
                "wall_time_s": summary["wall_time_s"],
                "run_dir": run.run_dir.relative_to(out).as_posix(),
            }
        )
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` or ranges ``"0-9"`` (inclusive), mixed: ``"0-2,5"`` -> ``(0, 1, 2, 5)``.

    Raises:
        StudyError: an item is not a non-negative int or an ``a-b`` range with ``a <= b``.
    """
    seeds: list[int] = []
    for item in text.split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", item)
        if match is None or (match[2] is not None and int(match[2]) < int(match[1])):
            raise StudyError(f"seeds must be comma-separated ints or ranges like 0-9, got {text!r}")
        first = int(match[1])
        seeds.extend(range(first, int(match[2] or first) + 1))
    return tuple(seeds)
