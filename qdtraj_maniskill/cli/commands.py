"""The ``qdtraj`` command line.

Subcommands live in ``SUBCOMMANDS``: each entry is a function that adds one subparser and sets
its ``handler`` default, a function ``handler(args, context) -> exit status``. To add a command,
write ``_add_<name>_command``, list it there and give it its help in ``help_texts.COMMANDS``
(``_subparser`` makes its parser from it). Building the parser loads neither torch nor the
simulator: they are imported inside the handlers; ``--help`` takes the commands' choices and
defaults from the modules they configure (``qdtraj run``'s flags from ``runs.config.RunConfig``),
the shared flag groups from ``cli.options``, and the texts people read from ``cli.help_texts``.
"""

from __future__ import annotations

import argparse
import ast
import sys
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qdtraj_maniskill.cli.help_texts import COMMANDS, PROGRAM


@dataclass(frozen=True)
class CommandContext:
    """What ``main``'s caller injects into handlers.

    Attributes:
        evaluator_factory: ``RunConfig -> evaluator``; ``None`` builds the simulation evaluator
            (``qdtraj_maniskill.experiments.run.make_evaluator``). Tests pass a fake one.
    """

    evaluator_factory: Callable[[Any], Any] | None = None


Handler = Callable[[argparse.Namespace, CommandContext], int]
READER_VERSION_HELP = (
    "{action} a run although the package versions recorded in its task fingerprint differ (nothing else may)"
)
INTERRUPTED_STATUS = 130
"""The exit status after Ctrl-C (128 + SIGINT), as shells report it."""


class _HelpFormatter(argparse.HelpFormatter):
    """Fills each paragraph of a description or epilog to the terminal's width, and keeps a block
    with indented lines (a list, the examples) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        blocks = []
        for block in text.strip("\n").split("\n\n"):
            lines = block.splitlines()
            if any(line.startswith(" ") for line in lines):
                blocks.append("\n".join(indent + line for line in lines))
            else:
                blocks.append(textwrap.fill(" ".join(lines), width, initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(blocks)


def _subparser(subparsers: argparse._SubParsersAction, name: str) -> argparse.ArgumentParser:
    """The parser of command ``name`` with its help from ``help_texts.COMMANDS``: the summary in
    ``qdtraj --help`` and as the first line of its own help, then the details and the examples."""
    text = COMMANDS[name]
    return subparsers.add_parser(
        name, help=text.summary, description=text.description(), epilog=text.epilog(), formatter_class=_HelpFormatter
    )


def _module_source(*path: str) -> ast.Module:
    """The parsed source of the package module at ``path``, for a constant ``--help`` shows from a
    module that loads torch or the simulator, which ``--help`` does not need."""
    return ast.parse(Path(__file__).parents[1].joinpath(*path).read_text(encoding="utf-8"))


def _module_constant(*path: str, name: str) -> object:
    """The literal value of the module-level constant ``name`` of the package module at ``path``,
    read without importing it."""
    for node in _module_source(*path).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise LookupError(f"{'/'.join(path)} assigns no literal {name}")


def _add_run_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_accept_version_change, add_no_progress, add_ray
    from qdtraj_maniskill.qd.settings import ORIENTATIONS, SAMPLERS, SELECTIONS
    from qdtraj_maniskill.runs.config import RunConfig, run_config_fields

    defaults = RunConfig()
    parser = _subparser(subparsers, "run")
    # SUPPRESS: only flags given on the command line reach the namespace, so they can override
    # a --config file or be checked against a resumed run's settings.
    choices = {"selection": SELECTIONS, "orientation": ORIENTATIONS, "sampler": SAMPLERS}
    for name, (kind, description) in run_config_fields().items():
        default = getattr(defaults, name)
        shown = "one per core" if name == "num_workers" and default is None else "none" if default is None else default
        shown = "the task's robot" if name == "robot" else shown
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=kind, choices=choices.get(name), default=argparse.SUPPRESS,
            help=f"{description} (default: {shown})",
        )  # fmt: skip
    parser.add_argument("--config", metavar="YAML", help="start from this run config (a config.yaml of an earlier run)")
    parser.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run in DIR from its checkpoint (other flags may only raise --generations or set "
        "--num-workers)",
    )
    add_accept_version_change(
        parser,
        "with --resume: continue although the package versions recorded in the checkpoint's task fingerprint differ "
        "(nothing else may)",
    )
    add_no_progress(parser)
    add_ray(parser, "evaluate through --num-workers Ray actors (default: one per CPU of the cluster)")
    parser.set_defaults(handler=_run_command)


def _run_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.cli.options import execution_options
    from qdtraj_maniskill.experiments.run import ConfigError, RunConfig, load_run_config, run_config_fields, run_qd
    from qdtraj_maniskill.uses.view.families import SUMMARY_KEY as FAMILIES_KEY
    from qdtraj_maniskill.uses.view.families import family_lines

    overrides = {name: value for name, value in vars(args).items() if name in run_config_fields()}
    if args.resume:
        if args.config:
            raise ConfigError("--resume takes the run's settings from its checkpoint: drop --config")
        if "out" in overrides and Path(overrides["out"]).resolve() != Path(args.resume).resolve():
            raise ConfigError("--out and --resume name different folders")
        config = load_run_config(args.resume).replace(**{**overrides, "out": args.resume})
    else:
        base = RunConfig.load_yaml(args.config) if args.config else RunConfig()
        config = base.replace(**overrides)
        if "robot" not in overrides and not args.config:
            config = config.replace(robot=_task_robot(config))
    result = run_qd(config, resume_run=bool(args.resume), **execution_options(args, context.evaluator_factory))
    stats = result.stats
    print(
        f"{config.task}: {result.summary['generations']} generations, {result.summary['evaluations']} evaluations; "
        f"{stats.num_grasps} grasps, {stats.num_successes} successes, coverage {stats.coverage_percent:.2f}% "
        f"-> {result.out_dir}"
    )
    if FAMILIES_KEY in result.summary:
        print("\n".join(family_lines(result.summary[FAMILIES_KEY])))
    if result.summary.get("verdict"):
        print(f"verdict: {result.summary['verdict']}")
    return 0


def _task_robot(config) -> str:
    """The robot a run takes without --robot: its task's ``robot:`` (the panda for the box's
    tasks); a task that does not load keeps the default, and the run's checks report the task."""
    from qdtraj_maniskill.core.errors import QDTrajError
    from qdtraj_maniskill.tasks import load_task

    try:
        return load_task(config.task, partnet_dir=config.partnet_dir, remedies=config.remedies == "auto").robot
    except QDTrajError:
        return config.robot


def _add_bench_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_bench_arguments

    parser = _subparser(subparsers, "bench")
    add_bench_arguments(parser)
    parser.set_defaults(handler=_bench_command)


def _bench_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.experiments import bench

    bench.run(args)
    return 0


def _add_study_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli import options
    from qdtraj_maniskill.core.interactions import PAPER_INTERACTIONS
    from qdtraj_maniskill.experiments import settings

    parser = _subparser(subparsers, "study")
    parser.add_argument(
        "--tasks",
        default=",".join(settings.DEFAULT_STUDY_TASKS),
        help="comma list of task references (default: %(default)s)",
    )
    parser.add_argument(
        "--selections",
        default=",".join(settings.DEFAULT_STUDY_SELECTIONS),
        help="comma list of grasp selections (default: %(default)s)",
    )
    parser.add_argument(
        "--interactions",
        default=",".join(PAPER_INTERACTIONS),
        help="comma list of interaction action spaces (default: %(default)s; press is also one)",
    )
    parser.add_argument(
        "--seeds",
        default=",".join(map(str, settings.DEFAULT_STUDY_SEEDS)),
        help="comma list of seeds, ranges allowed: 0-9 (default: %(default)s)",
    )
    options.add_batch_options(
        parser, generations=settings.DEFAULT_STUDY_GENERATIONS, batch_size=settings.DEFAULT_STUDY_BATCH_SIZE,
        robot="panda", robot_help="robot of every run (default: %(default)s)",
        out=settings.DEFAULT_STUDY_OUT, out_help="study folder (default: %(default)s)",
        sampler=settings.DEFAULT_STUDY_SAMPLER,
    )  # fmt: skip
    parser.set_defaults(handler=_study_command)


def _study_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.cli.options import batch_settings, execution_options
    from qdtraj_maniskill.experiments.batch import parse_names
    from qdtraj_maniskill.experiments.study import TABLE_MD_FILE, StudyConfig, StudyRunError, parse_seeds, run_study

    config = StudyConfig(
        tasks=parse_names(args.tasks),
        selections=parse_names(args.selections),
        interactions=parse_names(args.interactions),
        seeds=parse_seeds(args.seeds),
        **batch_settings(args),
    )
    try:
        result = run_study(config, **execution_options(args, context.evaluator_factory))
    except StudyRunError as error:
        # The study's outcome, not a usage error: its table is written all the same.
        print(f"qdtraj study: {error}", file=sys.stderr)
        return 1
    table = result.out_dir / TABLE_MD_FILE
    print(table.read_text(encoding="utf-8"))
    print(f"{len(result.runs)} runs ({len(result.executed)} run now) -> {result.out_dir}")
    return 0


def _add_suite_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli import options
    from qdtraj_maniskill.experiments import settings
    from qdtraj_maniskill.runs.config import DEFAULT_SAMPLER

    parser = _subparser(subparsers, "suite")
    parser.add_argument("suite", metavar="SUITE", help="task suite: a .yaml file or the name of a packaged suite")
    options.add_partnet_dir(parser, default="the suite's defaults.partnet_dir")
    parser.add_argument("--tasks", default=None, help="comma list of the suite's tasks to run (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every run (default: %(default)s)")
    options.add_remedies(parser)
    options.add_batch_options(
        parser, generations=settings.DEFAULT_SUITE_GENERATIONS, batch_size=settings.DEFAULT_SUITE_BATCH_SIZE,
        robot=None, robot_help="robot of every run (default: each task's own)",
        out=None, out_help="output folder (default: runs/suite_<suite file stem>)",
        sampler=DEFAULT_SAMPLER,
    )  # fmt: skip
    parser.set_defaults(handler=_suite_command)


def _suite_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.cli.options import batch_settings, execution_options
    from qdtraj_maniskill.experiments.batch import parse_names
    from qdtraj_maniskill.experiments.suite import SUITE_TABLE_FILE, SuiteConfig, run_suite

    config = SuiteConfig(
        suite=args.suite,
        partnet_dir=args.partnet_dir,
        tasks=parse_names(args.tasks) if args.tasks is not None else None,
        seed=args.seed,
        remedies=args.remedies,
        **batch_settings(args),
    )
    result = run_suite(config, **execution_options(args, context.evaluator_factory))
    print((result.out_dir / SUITE_TABLE_FILE).read_text(encoding="utf-8"))
    print(f"{len(result.entries)} tasks ({len(result.executed)} run now) -> {result.out_dir}")
    errors = result.errors
    if not errors.empty:
        print(
            f"qdtraj suite: {len(errors)} task(s) with errors (see the table); run the suite again to retry them",
            file=sys.stderr,
        )
        return 1
    return 0


def _add_replay_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_accept_version_change, add_run_folder_options
    from qdtraj_maniskill.uses.settings import DEFAULT_SHOWN_EPISODES, REPLAY_VARIANTS

    parser = _subparser(subparsers, "replay")
    add_run_folder_options(parser, limit_help="replay only the K best successful elites (default: all)")
    parser.add_argument(
        "--variant",
        choices=tuple(REPLAY_VARIANTS),
        default="joint",
        help="joint: the recorded joint path in pd_joint_pos; ee: the recorded TCP poses in pd_ee_delta_pose "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--video",
        action="store_true",
        help=f"also film the first {DEFAULT_SHOWN_EPISODES} replays (render device) or draw them (matplotlib figure, "
        "without one)",
    )
    add_accept_version_change(parser, READER_VERSION_HELP.format(action="replay"))
    parser.set_defaults(handler=_replay_command)


def _replay_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
    from qdtraj_maniskill.uses.replay import replay_run

    report = replay_run(
        args.run_dir,
        variant=args.variant,
        limit=args.limit,
        video=args.video,
        progress=not args.no_progress,
        accept_version_change=args.accept_version_change,
    )
    print(
        f"{report.task} ({report.robot}, {report.variant} replay in {report.control_mode}): "
        f"{report.replay_successes}/{report.replayed} "
        f"successful trajectories replay to fitness >= {SUCCESS_THRESHOLD} ({100 * report.replay_success_rate:.1f}%), "
        f"mean replay fitness {report.mean_replay_fitness:.3f} -> {args.run_dir}/summary.json"
    )
    if report.shown is not None:
        print(f"replays shown in {report.shown}")
    return 0


def _add_export_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_accept_version_change, add_run_folder_options
    from qdtraj_maniskill.uses.settings import (
        DEFAULT_CONTROL_MODE,
        DEFAULT_OBS_MODE,
        SUPPORTED_CONTROL_MODES,
        SUPPORTED_OBS_MODES,
    )

    parser = _subparser(subparsers, "export")
    success_threshold = _module_constant("core", "result.py", name="SUCCESS_THRESHOLD")
    add_run_folder_options(parser, limit_help="export only the K best successful elites (default: all)")
    parser.add_argument("--out", required=True, metavar="DIR", help="the dataset folder to create (absent or empty)")
    parser.add_argument(
        "--control-mode",
        choices=SUPPORTED_CONTROL_MODES,
        default=DEFAULT_CONTROL_MODE,
        help="control mode of the actions (default: %(default)s)",
    )
    parser.add_argument(
        "--obs-mode",
        choices=SUPPORTED_OBS_MODES,
        default=DEFAULT_OBS_MODE,
        help="observations recorded (default: %(default)s, which convert_to_lerobot reads)",
    )
    parser.add_argument(
        "--only-replay-successes",
        action="store_true",
        help=f"export only the elites whose replay reaches fitness >= {success_threshold}",
    )
    add_accept_version_change(parser, READER_VERSION_HELP.format(action="export"))
    parser.set_defaults(handler=_export_command)


def _export_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
    from qdtraj_maniskill.uses.export import export_run

    report = export_run(
        args.run_dir,
        args.out,
        control_mode=args.control_mode,
        obs_mode=args.obs_mode,
        only_replay_successes=args.only_replay_successes,
        limit=args.limit,
        progress=not args.no_progress,
        accept_version_change=args.accept_version_change,
    )
    print(
        f"{report.exported} episodes ({report.replay_successes}/{report.replayed} replays reach fitness >= "
        f"{SUCCESS_THRESHOLD}), "
        f"{report.control_mode} actions, {report.obs_mode} observations -> {report.trajectory_path}"
    )
    return 0


def _add_dataset_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_accept_version_change, add_no_progress
    from qdtraj_maniskill.uses.settings import (
        DATASET_FORMATS,
        DATASET_MANISKILL_LAYOUTS,
        DATASET_OBS_MODES,
        DEFAULT_CONTROL_MODE,
        DEFAULT_DATASET_OBS_MODE,
        SUPPORTED_CONTROL_MODES,
    )

    parser = _subparser(subparsers, "dataset")
    success_threshold = _module_constant("core", "result.py", name="SUCCESS_THRESHOLD")
    parser.add_argument("sources", nargs="+", metavar="SOURCE", help="qdtraj run folders and qdtraj suite folders")
    parser.add_argument(
        "--out", required=True, metavar="DIR",
        help="the dataset folder: absent or empty, or a dataset of the same settings, whose build continues",
    )  # fmt: skip
    parser.add_argument(
        "--format", dest="formats", action="append", choices=DATASET_FORMATS, default=None,
        help=f"a format to write, repeatable (default: {' and '.join(DATASET_FORMATS)})",
    )  # fmt: skip
    parser.add_argument(
        "--maniskill-layout", choices=DATASET_MANISKILL_LAYOUTS, default=DATASET_MANISKILL_LAYOUTS[0],
        help="ManiSkill files: one h5 + json per task, or one for all tasks (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--control-mode", choices=SUPPORTED_CONTROL_MODES, default=DEFAULT_CONTROL_MODE,
        help="control mode of the actions (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--obs-mode", choices=DATASET_OBS_MODES, default=DEFAULT_DATASET_OBS_MODE,
        help="observations recorded (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--min-fitness", type=float, default=None, metavar="F",
        help=f"take only elites at or above this archive fitness (default: every successful one, >= "
        f"{success_threshold})",
    )  # fmt: skip
    parser.add_argument(
        "--per-task", type=int, default=None, metavar="K",
        help="at most K episodes per task, chosen spread over the start poses (default: no cap)",
    )  # fmt: skip
    parser.add_argument(
        "--keep-failed-replays", action="store_true",
        help=f"also keep episodes whose replay stays below fitness {success_threshold} (their success flags say so)",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    add_accept_version_change(parser, READER_VERSION_HELP.format(action="read"))
    add_no_progress(parser)
    parser.set_defaults(handler=_dataset_command)


def _dataset_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.uses.dataset import build_dataset

    report = build_dataset(
        args.sources,
        args.out,
        formats=tuple(dict.fromkeys(args.formats)) if args.formats else ("maniskill", "lerobot"),
        maniskill_layout=args.maniskill_layout,
        control_mode=args.control_mode,
        obs_mode=args.obs_mode,
        min_fitness=args.min_fitness,
        per_task=args.per_task,
        only_replay_successes=not args.keep_failed_replays,
        jobs=args.jobs,
        progress=not args.no_progress,
        accept_version_change=args.accept_version_change,
    )
    resumed = f", {report.resumed_parts} found already replayed" if report.resumed_parts else ""
    print(
        f"{report.episodes} episodes ({report.frames} steps) over {report.tasks} tasks; "
        f"{report.replay_successes}/{report.replayed} replays reach fitness >= the success threshold{resumed}; "
        f"{report.seconds:.1f} s -> {report.out_dir}"
    )
    return 0


def _add_inspect_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_partnet_dir, add_remedies
    from qdtraj_maniskill.qd.settings import DEFAULT_SAMPLER, SAMPLERS
    from qdtraj_maniskill.uses.settings import (
        DEFAULT_INSPECT_ENOUGH_SUCCESSES,
        DEFAULT_INSPECT_EVALUATIONS,
        INSPECT_FIRST_ROUND,
    )

    parser = _subparser(subparsers, "inspect")
    parser.add_argument("task", metavar="TASK", help="activation task reference (suite:name or file.yaml:name)")
    add_partnet_dir(parser, default="the suite's")
    parser.add_argument("--robot", default=None, help="robot (default: the task's)")
    parser.add_argument(
        "--evaluations",
        type=int,
        default=DEFAULT_INSPECT_EVALUATIONS,
        help="random evaluations at most (default: %(default)s)",
    )
    parser.add_argument(
        "--enough-successes", type=int, default=DEFAULT_INSPECT_ENOUGH_SUCCESSES, metavar="K",
        help=f"after the first {INSPECT_FIRST_ROUND} evaluations, stop at the one that brings the successes to K; "
        "0: run them all (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    parser.add_argument(
        "--sampler", choices=SAMPLERS, default=DEFAULT_SAMPLER,
        help="what draws the random evaluations, as a run's --sampler (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--num-workers", type=int, default=None, metavar="N",
        help="worker processes that take the last random evaluations while this process evaluates the first ones; "
        "0: this process alone (default: one fewer than the cores)",
    )  # fmt: skip
    add_remedies(parser)
    parser.add_argument(
        "--picture", default=None, help="PNG to write (default: runs/inspect/<task>.png; 'none' for no picture)"
    )
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the diagnosis as JSON")
    parser.set_defaults(handler=_inspect_command)


def _inspect_command(args: argparse.Namespace, context: CommandContext) -> int:
    import json

    from qdtraj_maniskill.core.errors import PathExistsError, PathNotFoundError
    from qdtraj_maniskill.evaluation.warm_workers import start_warm_workers, workers_beside_this_process

    picture = args.picture
    if picture is None:
        picture = str(Path("runs") / "inspect" / (args.task.replace(":", "__").replace("/", "_") + ".png"))
    elif picture.lower() == "none":
        picture = None
    for flag, path in (("--json", args.json), ("--picture", picture)):
        # Checked before the diagnosis runs, not when its result is written.
        if path is not None and (Path(path).is_dir() or Path(path).is_symlink()):
            raise PathExistsError(f"{flag} {path} is a folder or a link: name the file to write")
    if args.json is not None and not Path(args.json).parent.is_dir():
        raise PathNotFoundError(f"--json {args.json}: its folder {Path(args.json).parent} does not exist")
    try:
        # The workers start before this process imports torch and the simulator, and import them meanwhile.
        warm_workers = start_warm_workers(workers_beside_this_process(args.num_workers))
        from qdtraj_maniskill.uses.diagnosis import diagnose_task

        result = diagnose_task(
            args.task, robot=args.robot, partnet_dir=args.partnet_dir, evaluations=args.evaluations, seed=args.seed,
            picture=picture, sampler=args.sampler, enough_successes=args.enough_successes,
            remedies=args.remedies == "auto", warm_workers=warm_workers,
        )  # fmt: skip
    except ValueError as error:
        # The env's own argument checks raise plain ValueErrors; QDTrajErrors reach main().
        print(f"qdtraj inspect: error: {error}", file=sys.stderr)
        return 2
    print(result.report())
    print(f"({result.seconds:.1f} s)")
    if args.json:
        from qdtraj_maniskill.core.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(result.to_dict(), indent=2))
    return 0


def _add_deploy_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_accept_version_change, add_run_dir
    from qdtraj_maniskill.uses.settings import (
        DEFAULT_MIN_FITNESS,
        DEFAULT_PENETRATION_TOLERANCE,
        DEFAULT_TOP,
        DEPLOY_ROBOTS,
    )

    parser = _subparser(subparsers, "deploy")
    add_run_dir(parser)
    parser.add_argument(
        "--robot-base", type=float, nargs=7, metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"), default=None,
        help="the robot base pose in the object frame (default: the run task's own base)",
    )  # fmt: skip
    parser.add_argument("--robot", choices=DEPLOY_ROBOTS, default="panda", help="the arm (default: %(default)s)")
    parser.add_argument(
        "--obstacles",
        metavar="FILE",
        default=None,
        help="obstacle boxes (YAML: frame: object|base, boxes: [{name, center, half_size, quat}])",
    )
    parser.add_argument(
        "--top", type=int, default=DEFAULT_TOP, metavar="K", help="trajectories to select (default: %(default)s)"
    )
    parser.add_argument(
        "--min-fitness", type=float, default=DEFAULT_MIN_FITNESS, metavar="F",
        help="select among the feasible trajectories with at least this fitness first "
        "(0: no preference; default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--out", metavar="DIR", default=None, help="output folder, absent or empty (default: RUN_DIR/deploy)"
    )
    parser.add_argument(
        "--penetration-tolerance",
        type=float,
        default=DEFAULT_PENETRATION_TOLERANCE,
        metavar="M",
        help="metres of interpenetration not counted as a collision (default: %(default)s)",
    )
    parser.add_argument(
        "--ignore-moving-part",
        action="store_true",
        help="do not reject paths where the arm outside the gripper interpenetrates the moving part",
    )
    parser.add_argument("--no-verify", action="store_true", help="do not replay the selected trajectories")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_accept_version_change(parser, READER_VERSION_HELP.format(action="deploy"))
    parser.set_defaults(handler=_deploy_command)


def _deploy_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
    from qdtraj_maniskill.uses.deploy import deploy_run

    report = deploy_run(
        args.run_dir,
        robot_base=args.robot_base,
        robot=args.robot,
        obstacles=args.obstacles,
        top=args.top,
        min_fitness=args.min_fitness,
        out=args.out,
        verify=not args.no_verify,
        penetration_tolerance=args.penetration_tolerance,
        check_moving_part=not args.ignore_moving_part,
        progress=not args.no_progress,
        accept_version_change=args.accept_version_change,
    )
    causes = ", ".join(f"{cause} {count}" for cause, count in report.infeasible_causes.items()) or "none"
    print(
        f"{report.feasible}/{report.successful_elites} successful trajectories feasible for the {report.robot} "
        f"({100 * report.feasible_share:.1f}%; infeasible: {causes}); {report.selected} selected"
    )
    if report.replay_success_rate is not None:
        print(
            f"replay of the selected at the base: {report.replay_successes}/{report.selected} reach fitness >= "
            f"{SUCCESS_THRESHOLD} ({100 * report.replay_success_rate:.1f}%)"
        )
    print(f"{report.seconds:.1f} s -> {report.out_dir}/trajectories.json, trajectories.npz, deployment.png")
    return 0


def _add_view_command(subparsers: argparse._SubParsersAction) -> None:
    from qdtraj_maniskill.cli.options import add_partnet_dir
    from qdtraj_maniskill.uses.view.app import DEFAULT_HOST, DEFAULT_PORT

    parser = _subparser(subparsers, "view")
    parser.add_argument("path", metavar="RUN_DIR", help="a qdtraj run output folder, or a qdtraj suite output folder")
    parser.add_argument(
        "--host", default=DEFAULT_HOST, help="the address to listen on (default: %(default)s, loopback)"
    )
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="the port to listen on (default: %(default)s)")
    add_partnet_dir(parser, default="where the run found its objects")
    parser.set_defaults(handler=_view_command)


def _view_command(args: argparse.Namespace, context: CommandContext) -> int:
    from qdtraj_maniskill.uses.view.app import serve

    serve(args.path, host=args.host, port=args.port, partnet_dir=args.partnet_dir)
    return 0


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_run_command,
    _add_bench_command,
    _add_study_command,
    _add_suite_command,
    _add_replay_command,
    _add_export_command,
    _add_dataset_command,
    _add_inspect_command,
    _add_deploy_command,
    _add_view_command,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``qdtraj`` parser with every command of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="qdtraj", description=PROGRAM.description(), epilog=PROGRAM.epilog(), formatter_class=_HelpFormatter
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add_command in SUBCOMMANDS:
        add_command(subparsers)
    return parser


def main(argv: Sequence[str] | None = None, *, evaluator_factory: Callable[[Any], Any] | None = None) -> int:
    """Runs ``qdtraj`` with ``argv`` (default: ``sys.argv[1:]``).

    Args:
        argv: the arguments, without the program name.
        evaluator_factory: see :class:`CommandContext`.

    Returns:
        The exit status: 0 on success, 1 when runs of a study failed or tasks of a suite failed
        to build or run (its table is written all the same), 2 on a usage error, any
        :class:`~qdtraj_maniskill.core.errors.QDTrajError` (a bad setting, task, file or run folder)
        or a file the system refuses (permissions, a full disk), reported as one line
        ``qdtraj <command>: error: <message>`` on stderr; 130 after Ctrl-C, with one line that
        says how to continue.
    """
    from qdtraj_maniskill.core.errors import QDTrajError

    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return handler(args, CommandContext(evaluator_factory=evaluator_factory))
    except QDTrajError as error:
        print(f"qdtraj {args.command}: error: {_capped(error)}", file=sys.stderr)
        return 2
    except OSError as error:
        # What the system refuses outside the package's own checks: said as the system says it.
        where = f"{error.filename}: " if error.filename else ""
        print(f"qdtraj {args.command}: error: {where}{error.strerror or error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:
        # A run says where it stopped; a study, suite or replay continues by being run again.
        describe = getattr(interrupt, "describe", None) if args.command == "run" else None
        said = describe() if describe else "interrupted; run the same command again to continue"
        print(f"qdtraj {args.command}: {said}", file=sys.stderr)
        return INTERRUPTED_STATUS


MESSAGE_LIMIT = 2000
"""Characters of an error message printed at most: messages name values, they do not dump them."""


def _capped(error: Exception) -> str:
    """The error's message cut at :data:`MESSAGE_LIMIT` characters."""
    text = str(error)
    return text if len(text) <= MESSAGE_LIMIT else text[: MESSAGE_LIMIT - 30] + f"... ({len(text):,} characters)"


if __name__ == "__main__":
    sys.exit(main())
