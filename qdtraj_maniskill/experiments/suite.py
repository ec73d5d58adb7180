"""QDTraj on every task of a task suite, then a per-task table and a bar chart per object (what
``qdtraj suite`` does): the paper's second protocol (its PartNet-Mobility bar chart of the
successful trajectories per task, about 704 per task after 50 generations), on any suite::

    qdtraj suite partnet_tasks/partnet_sample.yaml --partnet-dir ../shared/partnet-mobility \\
        --generations 10 --out runs/suite_partnet_sample

Each task of the suite (or of ``--tasks``) is one QDTraj run (:func:`~qdtraj_maniskill.experiments.run.run_qd`,
selection ``explore``, interaction ``adaptive``), all with the same generations, batch size and
seed; the robot is each task's own unless one is given. The defaults
(:data:`DEFAULT_SUITE_GENERATIONS` x :data:`DEFAULT_SUITE_BATCH_SIZE`) are a CPU budget, not the
paper's 50 generations of 10,000.

Tasks are built (URDF read, values checked) before anything runs. A task that fails to build, for
example because its object is missing from the dataset folder, is reported in the table as an
error and the others run; so is a run that fails. Runs go as in ``qdtraj study``
(:mod:`.batch`): up to ``jobs`` at once on ``physx_cpu``, each in its own spawned process that
evaluates in-process, and resumable, so an interrupted suite is continued by running the same
command again (finished runs are skipped, interrupted ones resumed from their checkpoint, failed
or missing ones started; an existing run made with other settings stops the suite before
anything runs). The PartNet dataset folder reaches every run, in this process or a spawned one,
as its config's ``partnet_dir`` (absolute).

Layout of ``out/`` (every file written atomically)::

    out/
      suite_config.yaml      the SuiteConfig of the last invocation
      suite_results.csv      one row per task (SUITE_RESULT_COLUMNS)
      suite_table.md         the per-task table, with the summary lines
      suite_bars.png         per object a group of bars, one per task: grasps and successes
      <task>/                one run_qd output folder (qdtraj_maniskill.experiments.run)

The summary (:func:`summary_lines`): the number of tasks with at least one successful
trajectory (fitness >= ``SUCCESS_THRESHOLD``) and the mean number of successful trajectories
per task, both over the tasks that ran; tasks with errors are counted apart.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from qdtraj_maniskill.core.atomic import atomic_write_bytes, atomic_write_text
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int, check_list, check_text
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
    DEFAULT_SAMPLER,
    LEGACY_SAMPLER,
    EvaluatorFactory,
    RunConfig,
    check_run_fits_machine,
)
from qdtraj_maniskill.experiments.settings import DEFAULT_SUITE_BATCH_SIZE, DEFAULT_SUITE_GENERATIONS
from qdtraj_maniskill.qd.initialisation import check_sampler
from qdtraj_maniskill.runs.config import REMEDY_MODES
from qdtraj_maniskill.runs.fingerprint import evaluated_interaction
from qdtraj_maniskill.tasks import ActivationTask, TaskError, TaskSuite, URDFError
from qdtraj_maniskill.uses.view.families import MIN_FAMILY_CELLS
from qdtraj_maniskill.uses.view.families import SUMMARY_KEY as FAMILIES_KEY

SUITE_SELECTION = "explore"
SUITE_INTERACTION = "adaptive"
"""QDTraj's own selection and interaction: the suite measures the method, not the baselines."""

SUITE_CONFIG_FILE = "suite_config.yaml"
SUITE_RESULTS_FILE = "suite_results.csv"
SUITE_TABLE_FILE = "suite_table.md"
SUITE_BARS_FILE = "suite_bars.png"

STATUS_OK = "ok"
STATUS_BUILD_ERROR = "build_error"
STATUS_RUN_ERROR = "run_error"
STATUS_OUT_OF_REACH = "out_of_reach"
"""A task whose part the run's robot cannot reach from its base: not run, its verdict says why."""

SUITE_RESULT_COLUMNS = (
    "task",
    "object",
    "category",
    "joint",
    "joint_type",
    "moving_link",
    "moving_link_label",
    "robot",
    "sampler_used",
    "interaction",
    "status",
    "generations",
    "evaluations",
    "num_grasps",
    "num_successes",
    "num_families",
    "coverage_percent",
    "qd_score",
    "wall_time_s",
    "run_dir",
    "error",
    "verdict",
)
"""Columns of ``suite_results.csv``. ``object`` is the task's ``object_name`` (a PartNet object's
id unless the suite names it), ``category`` and ``moving_link_label`` come from ``meta.json`` and
``semantics.txt`` (empty for other URDFs); ``status`` is ``ok``, ``build_error`` (the task did not
build: no run, no task fields) or ``run_error`` (its run failed), ``error`` the message. The
archive numbers are the run's ``summary.json`` ``final`` (empty unless ``ok``), ``wall_time_s`` its
summed generation time and ``run_dir`` its folder relative to ``out``. ``num_families`` is the number of
its grasp families (``summary.json``'s ``grasp_families``, :mod:`qdtraj_maniskill.uses.view.families`;
empty for a run made before they were written). ``sampler_used`` is the
sampler the run drew fresh genotypes with (its ``summary.json``'s; ``uniform`` where the suite's
``surface`` found no grasp candidate on the moving link, or for a run made before the setting). ``interaction``
is the one the run evaluates the task with (``runs.fingerprint.evaluated_interaction``): the task's
own in place of ``adaptive`` (``press`` for a part too shallow to pinch, the loader's remedy), else
the run's. ``verdict`` is the
``qdtraj inspect`` verdict line (:mod:`qdtraj_maniskill.uses.diagnosis`) of a run that ended without a
successful trajectory (its ``summary.json`` ``verdict``), empty otherwise."""


class SuiteError(QDTrajError, ValueError):
    """A suite configuration is invalid, its file does not load, or it does not match the runs
    already in its folder."""


@dataclass(frozen=True, kw_only=True)
class SuiteConfig(BatchConfigMixin):
    """Everything that defines a suite run; lists are stored as tuples.

    Attributes:
        suite: the suite: a ``.yaml`` path or the name of a packaged suite (``tasks.load_suite``).
        partnet_dir: the PartNet-Mobility dataset folder; ``None``: the suite's
            ``defaults.partnet_dir``, else ``QDTRAJ_PARTNET_DIR``.
        tasks: the tasks to run, by name; ``None``: every task of the suite. They run, and are
            tabled, in the suite's order.
        generations: generations of every run.
        batch_size: genotypes per generation of every run.
        sampler: fresh genotypes of every run (``RunConfig.sampler``).
        robot: the robot of every run; ``None``: each task's own.
        seed: the seed of every run, ``>= 0``.
        out: the output folder (module docstring); ``None``: ``runs/suite_<suite file stem>``.
        jobs: runs at once (``physx_cpu``); ``None``: one per core on ``physx_cpu``, 1 on
            ``physx_cuda`` (which allows no other value).
        checkpoint_every: generations between a run's checkpoints.
        sim_backend: ``physx_cpu`` or ``physx_cuda``.
        remedies: every run's ``RunConfig.remedies``: ``auto`` (the loader chooses the placement,
            collision decomposition and press interaction a task leaves to it) or ``off``.

    Raises:
        SuiteError: an empty string or task list, a repeated task, or an invalid number.
    """

    suite: str
    partnet_dir: str | None = None
    tasks: tuple[str, ...] | None = None
    generations: int = DEFAULT_SUITE_GENERATIONS
    batch_size: int = DEFAULT_SUITE_BATCH_SIZE
    sampler: str = DEFAULT_SAMPLER
    robot: str | None = None
    seed: int = 0
    out: str | None = None
    jobs: int | None = None
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    sim_backend: str = "physx_cpu"
    remedies: str = "auto"

    def __post_init__(self) -> None:
        try:
            check_choice(self.remedies, REMEDY_MODES, name="remedies")
            for name in ("suite", "partnet_dir", "robot", "out"):
                check_text(getattr(self, name), name=name, optional=name != "suite")
            if self.tasks is not None:
                object.__setattr__(
                    self, "tasks", check_list(self.tasks, name="tasks", empty_hint="None runs every task of the suite")
                )
            for name, minimum in (("generations", 1), ("batch_size", 1), ("seed", 0), ("checkpoint_every", 1)):
                check_int(getattr(self, name), name=name, minimum=minimum)
            check_jobs(self.jobs, self.sim_backend)
            check_sampler(self.sampler)
        except QDInputError as error:
            raise SuiteError(str(error)) from None

    @property
    def out_dir(self) -> Path:
        """``out``, with ``None`` resolved (see the attribute)."""
        return Path(self.out) if self.out is not None else Path("runs") / f"suite_{Path(self.suite).stem}"

    def run_config(self, suite_path: Path, task: ActivationTask) -> RunConfig:
        """The :class:`RunConfig` of ``task``'s run, in ``out/<task name>``.

        Its task reference is ``<absolute suite path>:<name>`` and its ``partnet_dir`` absolute,
        so the run resolves the same task from any working directory and process.
        """
        partnet_dir = None if self.partnet_dir is None else str(Path(self.partnet_dir).expanduser().resolve())
        return batch_run_config(
            self,
            task=f"{suite_path}:{task.name}",
            selection=SUITE_SELECTION,
            robot=self.robot or task.robot,
            seed=self.seed,
            # Task names are letters, digits, '_' and '-' (tasks/), so each is a folder name.
            out=str(self.out_dir / task.name),
            interaction=SUITE_INTERACTION,
            partnet_dir=partnet_dir,
            remedies=self.remedies,
        )


@dataclass(frozen=True)
class SuiteEntry:
    """One task of a suite run.

    Attributes:
        name: the task's name in the suite.
        task: the built task; ``None`` when it failed to build.
        run: its run and what the suite does with it; ``None`` when the task failed to build.
        build_error: ``"ErrorType: message"`` when the task failed to build, else ``""``.
        out_of_reach: why the run's robot cannot reach the part from the task's base (its run is
            not started; the table's verdict says so), else ``""``.
    """

    name: str
    task: ActivationTask | None
    run: PlannedRun | None
    build_error: str = ""
    out_of_reach: str = ""


@dataclass(frozen=True)
class SuiteResult:
    """What :func:`run_suite` produced.

    Attributes:
        out_dir: the output folder.
        entries: every task, in the suite's order.
        results: the content of ``suite_results.csv`` (:data:`SUITE_RESULT_COLUMNS`).
    """

    out_dir: Path
    entries: tuple[SuiteEntry, ...]
    results: pd.DataFrame

    @property
    def executed(self) -> tuple[PlannedRun, ...]:
        """The runs this call resumed or started (failed ones included)."""
        return tuple(e.run for e in self.entries if e.run is not None and e.run.action != "skip" and not e.out_of_reach)

    @property
    def errors(self) -> pd.DataFrame:
        """The rows of the tasks that failed to build or whose run failed."""
        return self.results[self.results.status != STATUS_OK]


def plan_suite(
    config: SuiteConfig, *, evaluator_factory: EvaluatorFactory | None = None, accept_version_change: bool = False
) -> tuple[SuiteEntry, ...]:
    """Builds every task of ``config`` and decides, for each that builds, whether its run is
    skipped, resumed or started (module docstring).

    Args:
        config: the suite run's settings.
        evaluator_factory: as in :func:`run_suite`; it decides how existing runs' task
            fingerprints are checked (``batch.factory_fingerprint``).
        accept_version_change: existing runs whose task fingerprints differ from today's only in
            package versions are reused or resumed (``batch.plan_action``).

    Raises:
        SuiteError: the suite file does not load, ``config.tasks`` names a task it lacks, or an
            existing run was made with other settings or another definition of its task (an
            edited suite YAML, URDF or mesh; ``batch.plan_action``).
    """
    try:
        check_batch_folder(config.out_dir, "suite")
    except RunPlanError as error:
        raise SuiteError(str(error)) from None
    try:
        # One broken task (an object missing from the dataset) must not hide the others. Each
        # task is built once here; its run resolves "<suite path>:<name>" again.
        suite = TaskSuite(config.suite, config.partnet_dir, remedies=config.remedies == "auto")
        names = suite.names()
    except (TaskError, URDFError) as error:
        raise SuiteError(str(error)) from None
    unknown = [name for name in config.tasks or () if name not in names]
    if unknown:
        raise SuiteError(f"{suite.path.name} has no task {unknown}; its tasks: {names}")
    fingerprint_of = factory_fingerprint(evaluator_factory)
    entries = []
    for name in names:
        if config.tasks is not None and name not in config.tasks:
            continue
        try:
            task = suite.task(name, config.robot)
        except (TaskError, URDFError) as error:
            entries.append(SuiteEntry(name=name, task=None, run=None, build_error=f"{type(error).__name__}: {error}"))
            continue
        run = config.run_config(suite.path, task)
        check_run_fits_machine(run, local_workers=False)
        try:
            action = plan_action(
                run,
                owner="suite",
                fingerprint_of=fingerprint_of,
                task=task,
                accept_version_change=accept_version_change,
            )
        except RunPlanError as error:
            raise SuiteError(str(error)) from None
        planned = PlannedRun(config=run, action=action, label=name, accept_version_change=accept_version_change)
        entries.append(SuiteEntry(name=name, task=task, run=planned, out_of_reach=_out_of_reach(task, run.robot)))
    return tuple(entries)


def run_suite(
    config: SuiteConfig,
    *,
    evaluator_factory: EvaluatorFactory | None = None,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    accept_version_change: bool = False,
) -> SuiteResult:
    """Runs (or continues) every task of the suite and writes the table, the CSV and the chart.

    Args:
        config: the suite run's settings.
        evaluator_factory, progress, backend, ray_address: how the runs are executed
            (:func:`~qdtraj_maniskill.experiments.batch.start_batch`).
        accept_version_change: reuse or resume existing runs made with other package versions
            (nothing else may differ; :func:`plan_suite`).

    Returns:
        A :class:`SuiteResult`; tasks that failed to build or run are rows with an error status.

    Raises:
        SuiteError: see :func:`plan_suite`.
    """
    out = config.out_dir
    entries = plan_suite(config, evaluator_factory=evaluator_factory, accept_version_change=accept_version_change)
    runs = [entry.run for entry in entries if entry.run is not None and not entry.out_of_reach]
    failures = start_batch(
        config,
        runs,
        out / SUITE_CONFIG_FILE,
        name=f"suite {out}",
        evaluator_factory=evaluator_factory,
        progress=progress,
        backend=backend,
        ray_address=ray_address,
    )
    run_errors = {run.label: message for run, message in failures}
    results = _collect_results(entries, run_errors, out)
    atomic_write_text(out / SUITE_RESULTS_FILE, results.to_csv(index=False))
    atomic_write_text(out / SUITE_TABLE_FILE, markdown_table(results, config, Path(config.suite).stem))
    plot_suite_bars(results, out / SUITE_BARS_FILE, title=f"{Path(config.suite).stem}: {_budget(config)}")
    return SuiteResult(out_dir=out, entries=entries, results=results)


def _out_of_reach(task: ActivationTask, robot: str) -> str:
    """``robot_placement.out_of_reach`` for the task's base ("" where the arm reaches, or the
    geometry cannot be read: the run then tells)."""
    from qdtraj_maniskill.partnet import describe_object
    from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, out_of_reach

    try:
        motion = ObjectMotion(
            describe_object(task.urdf_path), task.scale, task.object_pose, task.joint, task.s_init, task.s_target,
            dict(task.hold),
        )  # fmt: skip
        return out_of_reach(motion, task.robot_pose, robot) or ""
    except (URDFError, ValueError):
        return ""


def _collect_results(entries: Sequence[SuiteEntry], run_errors: dict[str, str], out: Path) -> pd.DataFrame:
    rows = []
    for entry in entries:
        row: dict = {"task": entry.name}
        if entry.task is None:
            rows.append({**row, "status": STATUS_BUILD_ERROR, "error": entry.build_error})
            continue
        task, run = entry.task, entry.run
        row.update(
            object=task.object_name,
            category=task.category,
            joint=task.joint,
            joint_type=task.joint_type,
            moving_link=task.moving_link,
            moving_link_label=task.moving_link_label,
            robot=run.config.robot,
            interaction=evaluated_interaction(task, run.config.interaction),
            run_dir=run.run_dir.relative_to(out).as_posix(),
        )
        if entry.name in run_errors:
            rows.append({**row, "status": STATUS_RUN_ERROR, "error": run_errors[entry.name]})
            continue
        if entry.out_of_reach:
            rows.append({**row, "status": STATUS_OUT_OF_REACH, "error": "", "verdict": entry.out_of_reach})
            continue
        summary = read_summary(run.run_dir)
        final = summary["final"]
        row.update(
            status=STATUS_OK,
            generations=summary["generations"],
            evaluations=summary["evaluations"],
            num_grasps=final["num_grasps"],
            num_successes=final["num_successes"],
            num_families=len(summary[FAMILIES_KEY]["families"]) if FAMILIES_KEY in summary else None,
            coverage_percent=final["coverage_percent"],
            qd_score=final["qd_score"],
            wall_time_s=summary["wall_time_s"],
            error="",
            verdict=summary.get("verdict", ""),
            sampler_used=summary.get("sampler_used", LEGACY_SAMPLER),
        )
        rows.append(row)
    frame = pd.DataFrame(rows, columns=list(SUITE_RESULT_COLUMNS))
    # Text columns of error rows are "" rather than NaN, so the CSV and the table show them empty.
    counts = ("generations", "evaluations", "num_grasps", "num_successes", "num_families")
    text = [c for c in SUITE_RESULT_COLUMNS if c not in (*counts, "coverage_percent", "qd_score", "wall_time_s")]
    frame[text] = frame[text].astype(object).fillna("")
    # Counts stay integers where known (pandas would make the column float once one is missing).
    for column in counts:
        frame[column] = frame[column].astype("Int64")
    return frame


def summary_lines(results: pd.DataFrame) -> list[str]:
    """The suite's summary (module docstring) as sentences, from ``suite_results.csv`` rows."""
    ran = results[results.status == STATUS_OK]
    errors = len(results) - len(ran)
    error_note = f"; {errors} task(s) with errors, not counted" if errors else ""
    if ran.empty:
        return [f"No task ran to the end ({errors} task(s) with errors)."]
    with_success = int((ran.num_successes > 0).sum())
    mean = float(ran.num_successes.astype(float).mean())
    return [
        f"Tasks with at least one successful trajectory: {with_success} of {len(ran)}{error_note}.",
        f"Mean successful trajectories per task: {mean:.1f} (over {len(ran)} task(s)).",
    ]


def _budget(config: SuiteConfig) -> str:
    return (
        f"{config.generations} generations x {config.batch_size} evaluations per task, seed {config.seed}, "
        f"sampler {config.sampler}"
    )


def markdown_table(results: pd.DataFrame, config: SuiteConfig, suite_name: str) -> str:
    """The per-task table as a markdown document: caption, summary lines, one row per task."""

    def cell(text: object) -> str:
        return str(text).replace("|", "\\|").replace("\n", " ")

    robots = ", ".join(sorted({r for r in results.robot if r}))
    fallback = [
        row.task
        for row in results.itertuples(index=False)
        if row.status == STATUS_OK and row.sampler_used != config.sampler
    ]
    # Only surface falls back (to uniform, on a moving link with no grasp candidate).
    fallback_note = f" (uniform on {', '.join(fallback)}: no grasp candidate on the moving link)" if fallback else ""
    header = [
        "task", "object", "category", "joint", "moving link", "interaction", "traj", "families", "grasps",
        "evaluations", "wall time (s)", "error", "verdict",
    ]  # fmt: skip
    lines = [
        f"# QDTraj on the task suite `{suite_name}`",
        "",
        f"{_budget(config)}{fallback_note}, selection {SUITE_SELECTION}, interaction {SUITE_INTERACTION} (a task's "
        "own in its place: press for a part too shallow to pinch, as each run's remedies say), robot "
        f"{robots or '-'}, "
        f"{config.sim_backend}. traj: the final archive's successful elites (fitness >= {SUCCESS_THRESHOLD}); "
        f"families: its grasp families (regions of at least {MIN_FAMILY_CELLS} successful cells sharing faces, "
        "on one link); "
        "grasps: its grasping elites; wall time: the run's summed generation time.",
        "",
        *(f"**{line}**" for line in summary_lines(results)),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join([":---"] * 6 + ["---:"] * 5 + [":---"] * 2) + "|",
    ]
    for row in results.itertuples(index=False):
        joint = f"{row.joint} ({row.joint_type})" if row.joint else ""
        link = f"{row.moving_link_label} ({row.moving_link})" if row.moving_link_label else row.moving_link
        if row.status == STATUS_OK:
            families = "-" if pd.isna(row.num_families) else str(row.num_families)
            counts = [row.num_successes, families, row.num_grasps, row.evaluations]
            numbers = [*map(str, counts), f"{row.wall_time_s:.1f}"]
        else:
            numbers = ["-"] * 5
        error = "" if row.status == STATUS_OK else row.status if not row.error else f"{row.status}: {row.error}"
        lines.append(
            "| "
            + " | ".join(
                cell(v)
                for v in [
                    row.task,
                    row.object,
                    row.category,
                    joint,
                    link,
                    row.interaction,
                    *numbers,
                    error,
                    row.verdict,
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"


def plot_suite_bars(results: pd.DataFrame, path: str | os.PathLike, *, title: str) -> Path:
    """Per object a group of bars, one per task that ran: its grasping elites (light) with its
    successful trajectories over them (dark); written atomically. Tasks with errors are left
    out and counted in the title.

    Returns:
        ``path`` as a ``Path``.
    """
    ran = results[results.status == STATUS_OK]
    objects = list(dict.fromkeys(ran.object))  # first appearance: the suite's order
    # One slot per task, one empty slot between objects.
    positions, group_spans = [], []
    x = 0
    for name in objects:
        count = int((ran.object == name).sum())
        positions += range(x, x + count)
        group_spans.append((name, x, x + count - 1))
        x += count + 1
    ordered = pd.concat([ran[ran.object == name] for name in objects]) if objects else ran
    figure = Figure(figsize=(max(6.0, 0.32 * max(x, 1) + 2.0), 5.0), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    if objects:
        axes.bar(positions, ordered.num_grasps.astype(float), width=0.8, color="#9ecae1", label="grasps")
        successes = axes.bar(
            positions,
            ordered.num_successes.astype(float),
            width=0.8,
            color="#08519c",
            label=f"successful trajectories (f >= {SUCCESS_THRESHOLD})",
        )
        axes.bar_label(successes, fontsize=6, padding=1)
        axes.set_xticks(positions)
        axes.set_xticklabels(ordered.task, rotation=60, ha="right", fontsize=7)
        labels = dict(zip(ordered.object, ordered.category))
        top = blended_transform_factory(axes.transData, axes.transAxes)
        for k, (name, first, last) in enumerate(group_spans):
            if k % 2:
                axes.axvspan(first - 0.5, last + 0.5, color="0.93", zorder=0)
            label = f"{name}\n{labels[name]}" if labels[name] else name
            axes.text((first + last) / 2, 0.98, label, transform=top, ha="center", va="top", fontsize=7)
        axes.set_xlim(-0.7, x - 1.3)
        # Headroom for the object labels above the tallest bar.
        axes.set_ylim(0, max(1.0, float(ordered.num_grasps.max())) * 1.25)
        axes.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=2, frameon=False)
    else:
        axes.text(0.5, 0.5, "no task ran", transform=axes.transAxes, ha="center", va="center")
        axes.set_xticks([])
    axes.set_ylabel("final archive elites")
    axes.grid(axis="y", alpha=0.3)
    errors = len(results) - len(ran)
    figure.suptitle(title + (f" ({errors} task(s) with errors not shown)" if errors else ""), fontsize=9)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return atomic_write_bytes(path, buffer.getvalue())
