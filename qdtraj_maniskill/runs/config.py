"""A run's settings (:class:`RunConfig`: its defaults, checks and YAML form), importable without
torch or the simulator: the command line's parser builds ``qdtraj run``'s flags from it
(:func:`run_config_fields`). :mod:`qdtraj_maniskill.experiments.run` runs them."""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

import yaml

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.safe_load import CorruptFileError, load_yaml_file, parse_yaml_text
from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int, check_number, check_text
from qdtraj_maniskill.qd.settings import (
    DEFAULT_MAX_ROTATION_DEG,
    DEFAULT_OPEN_CELL_RETRIES,
    DEFAULT_PARENT_FRACTION,
    DEFAULT_POSITION_STEP,
    DEFAULT_SAMPLER,
    SELECTIONS,
    check_orientation,
    check_sampler,
)
from qdtraj_maniskill.tasks import DEFAULT_TASK, ActivationTask, load_task

DEFAULT_GENERATIONS = 100
DEFAULT_BATCH_SIZE = 64
"""100 x 64 = 6,400 evaluations: on hinge_close (panda, explore, the default ``surface`` sampler
and open-cell retries) about 1,700 successful trajectories in minutes on a few CPU cores
(docs/results/search.md)."""
DEFAULT_CHECKPOINT_EVERY = 5
LEGACY_SAMPLER = "uniform"
"""The sampler of every run whose stored config predates the ``sampler`` setting."""
LEGACY_OPEN_CELL_RETRIES = 0
"""The ``open_cell_retries`` of every run whose stored config predates that setting."""
DEFAULT_OUT = "runs/qdtraj"

SIM_BACKENDS = ("physx_cpu", "physx_cuda")
RESUME_MUTABLE_FIELDS = ("generations", "num_workers", "out")
"""Settings a resumed run may change: they do not change what the generations already done compute."""
TASK_LOCATION_FIELDS = ("task", "partnet_dir")
"""Settings that say where the task's files are, not what they hold: a run whose task fingerprint
is compared may find them elsewhere (a suite resumed from another checkout, a moved dataset)."""


REMEDY_MODES = ("auto", "off")
"""``RunConfig.remedies``: the loader's own choices on (the default) or off."""


class ConfigError(QDTrajError, ValueError):
    """A run configuration is invalid, or does not match the checkpoint it should resume."""


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything that defines a run; ``to_dict``/``from_dict`` and YAML round-trip exactly.

    Attributes:
        task: the activation task reference passed to the evaluator (e.g. ``experimental_box:hinge_close``).
        generations: total generations of the run (a resumed run continues up to it).
        batch_size: genotypes evaluated per generation.
        selection: ``explore`` (QDTraj), ``success``, ``success_unsolved`` or ``random``
            (``qd.selection``).
        robot: robot passed to the evaluator, one of ``qdtraj_maniskill.robots.ROBOTS`` (qdtraj run without it:
            the task's own robot).
        seed: seeds the QD generator and the evaluator.
        out: output folder.
        checkpoint_every: generations between checkpoints.
        position_step: metres, half-width of the uniform position mutation.
        max_rotation_deg: degrees, largest orientation mutation.
        orientation: ``uniform`` (on SO(3)) or ``box`` (the paper's [-1, 1]^4) for fresh samples of the uniform sampler.
        sampler: where fresh genotypes come from: ``uniform`` (the paper's: positions uniform in
            the search region) or ``surface`` (varied grasp candidates that straddle the moving
            link's collision surface; ``qd.surface_sampling``). A run folder made before this
            setting existed counts as ``uniform``.
        parent_fraction: share of each population taken from the archive (paper: half).
        open_cell_retries: how often a mutated child that lands in a solved cell, or in one a
            sibling took, is drawn again a step wider (``MapElites``; paper: 0).
        cell_size: metres, side of an archive cell (paper: 1 cm).
        num_workers: evaluator worker processes, ``None`` for its default (one per core), ``0``
            to evaluate in this process.
        sim_backend: evaluator simulation backend (``physx_cpu`` or ``physx_cuda``).
        interaction: evaluator interaction policy (adaptive is QDTraj's; a task's own, press for a
            push button, replaces adaptive).
        partnet_dir: the PartNet-Mobility dataset folder for a task whose object is
            ``partnet: <id>`` (``tasks.load_task``'s ``partnet_dir``); ``None``: the suite's
            ``defaults.partnet_dir``, else the ``QDTRAJ_PARTNET_DIR`` environment variable. A
            field rather than that variable, so the run records it and a run in a spawned
            process gets it with its config.
        remedies: ``auto`` (the loader chooses what the task leaves to it: the robot base placed
            from the geometry, pieces decomposed where a hull swallows the part, the press
            interaction for a part too shallow to pinch; the run says so and records it) or
            ``off`` (the fixed base, convex hulls and ``interaction``). A task's own settings
            are never overridden.

    Raises:
        ConfigError: a field has the wrong type or value.
    """

    task: str = DEFAULT_TASK
    generations: int = DEFAULT_GENERATIONS
    batch_size: int = DEFAULT_BATCH_SIZE
    selection: str = "explore"
    robot: str = "panda"
    seed: int = 0
    out: str = DEFAULT_OUT
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    position_step: float = DEFAULT_POSITION_STEP
    max_rotation_deg: float = DEFAULT_MAX_ROTATION_DEG
    orientation: str = "uniform"
    sampler: str = DEFAULT_SAMPLER
    parent_fraction: float = DEFAULT_PARENT_FRACTION
    open_cell_retries: int = DEFAULT_OPEN_CELL_RETRIES
    cell_size: float = 0.01
    num_workers: int | None = None
    sim_backend: str = "physx_cpu"
    interaction: str = "adaptive"
    partnet_dir: str | None = None
    remedies: str = "auto"

    def __post_init__(self) -> None:
        try:
            for name in ("task", "robot", "out", "sim_backend", "interaction"):
                check_text(getattr(self, name), name=name)
            for name, minimum in (
                ("generations", 1),
                ("batch_size", 1),
                ("seed", 0),
                ("checkpoint_every", 1),
                ("open_cell_retries", 0),
            ):
                check_int(getattr(self, name), name=name, minimum=minimum)
            if self.num_workers is not None:
                check_int(self.num_workers, name="num_workers", minimum=0)
            check_text(self.partnet_dir, name="partnet_dir", optional=True)
            check_choice(self.selection, SELECTIONS, name="selection")
            check_choice(self.remedies, REMEDY_MODES, name="remedies")
            check_orientation(self.orientation)
            check_sampler(self.sampler)
            # float(): YAML writes 1 and 1.0 differently, and round trips must compare equal.
            numbers = {
                "position_step": check_number(self.position_step, name="position_step", minimum=0.0),
                "max_rotation_deg": check_number(
                    self.max_rotation_deg, name="max_rotation_deg", minimum=0.0, maximum=180.0
                ),
                "parent_fraction": check_number(self.parent_fraction, name="parent_fraction", minimum=0.0, maximum=1.0),
                "cell_size": check_number(self.cell_size, name="cell_size", minimum=0.0, open_minimum=True),
            }
        except QDInputError as error:
            raise ConfigError(str(error)) from None
        for name, value in numbers.items():
            object.__setattr__(self, name, value)

    def fixed_settings_differing_from(
        self, other: RunConfig, *, task_by_content: bool = False
    ) -> list[tuple[str, object, object]]:
        """``(field, self's value, other's value)`` for each field a resumed run may not change
        (all but :data:`RESUME_MUTABLE_FIELDS`) whose values differ.

        Args:
            other: the settings to compare with.
            task_by_content: the caller compares the two runs' task fingerprints (task fields
                and file contents), so :data:`TASK_LOCATION_FIELDS` are left out here.
        """
        ignored = RESUME_MUTABLE_FIELDS + (TASK_LOCATION_FIELDS if task_by_content else ())
        return [
            (f.name, getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(RunConfig)
            if f.name not in ignored and getattr(self, f.name) != getattr(other, f.name)
        ]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping) -> RunConfig:
        """Builds a config from plain data; missing keys take their defaults.

        Raises:
            ConfigError: unknown keys or invalid values.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ConfigError(f"unknown run settings {unknown}; known: {sorted(names)}")
        return cls(**dict(values))

    @classmethod
    def from_stored(cls, values: Mapping) -> RunConfig:
        """The config a run folder recorded (its checkpoint's or ``summary.json``'s): a setting
        added since the run was made takes the value such runs had (``sampler``:
        :data:`LEGACY_SAMPLER`, ``open_cell_retries``: :data:`LEGACY_OPEN_CELL_RETRIES`), not
        today's default, so an old run is never taken for a new one.

        Raises:
            ConfigError: unknown keys or invalid values.
        """
        return cls.from_dict({"sampler": LEGACY_SAMPLER, "open_cell_retries": LEGACY_OPEN_CELL_RETRIES, **values})

    def load_task(self) -> ActivationTask:
        """The task this run evaluates: ``task`` resolved (``tasks.load_task``) with the run's
        ``partnet_dir``, ``remedies`` and ``robot``.

        Raises:
            TaskError, URDFError: as ``tasks.load_task``.
        """
        return load_task(self.task, partnet_dir=self.partnet_dir, remedies=self.remedies == "auto", robot=self.robot)

    def replace(self, **changes: object) -> RunConfig:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str) -> RunConfig:
        """Parses :meth:`to_yaml` output (or any mapping of settings).

        Raises:
            ConfigError: not a mapping, unknown keys or invalid values.
        """
        try:
            values = parse_yaml_text(text, source="<run config text>", what="run config")
        except CorruptFileError as error:
            raise ConfigError(str(error)) from None
        if not isinstance(values, Mapping):
            raise ConfigError(f"a run config must be a YAML mapping, got {type(values).__name__}")
        return cls.from_dict(values)

    @classmethod
    def load_yaml(cls, path: str | os.PathLike) -> RunConfig:
        """Reads a ``config.yaml``.

        Raises:
            MissingFileError: no such file.
            CorruptFileError: not a readable YAML file (the message names it, with the line of a
                syntax error).
            ConfigError: not a mapping, unknown keys or invalid values (the message names the file).
        """
        values = load_yaml_file(path, what="run config")
        if not isinstance(values, Mapping):
            raise ConfigError(f"{path}: a run config must be a YAML mapping, got {type(values).__name__}")
        try:
            return cls.from_dict(values)
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from None


def run_config_fields() -> dict[str, tuple[type, str]]:
    """Each :class:`RunConfig` field's value type and description, read from the class (its
    annotations and its docstring's ``Attributes:``), so that command-line flags follow the
    config instead of copying it.

    Returns:
        ``{name: (int | float | str, first sentence of its docstring entry)}``, in field order.
    """
    doc = RunConfig.__doc__.split("Attributes:", 1)[1].split("Raises:", 1)[0]
    entries = re.findall(r"^ {8}(\w+): (.*?)(?=^ {8}\w+: |\Z)", doc, flags=re.MULTILINE | re.DOTALL)
    descriptions = {name: " ".join(text.split()) for name, text in entries}
    kinds = {"int": int, "float": float, "str": str}
    fields = {}
    for f in dataclasses.fields(RunConfig):
        description = descriptions[f.name].replace("``", "")
        first = re.split(r"\.\s+(?=[A-Z])", description, maxsplit=1)[0].rstrip(".")
        fields[f.name] = (kinds[str(f.type).split("|")[0].strip()], first)
    return fields
