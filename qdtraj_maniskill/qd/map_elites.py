"""The QDTraj loop: select -> mutate -> evaluate -> add to the archive, one generation per ``step``."""

from __future__ import annotations

import time
from collections.abc import Callable, Container, Iterable, Mapping, Sequence
from dataclasses import fields
from typing import Protocol

import torch

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.result import EvaluationResult, FieldLayout
from qdtraj_maniskill.core.validation import QDInputError, check_int
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.metrics import GenerationMetrics, generation_metrics
from qdtraj_maniskill.qd.mutation import Mutation
from qdtraj_maniskill.qd.selection import SelectionStrategy
from qdtraj_maniskill.qd.settings import DEFAULT_OPEN_CELL_RETRIES

DEFAULT_EXTRA_FIELDS = ("detach_step", "joint_pos", "qpos")
"""``EvaluationResult`` fields kept with each elite besides its trajectory (what replay needs)."""
STATE_FORMAT = "qdtraj_maniskill.MapElites"
STATE_FORMAT_VERSION = 1


class TaskLike(Protocol):
    """What the loop's callers read of the evaluator's task (an ``ActivationTask``)."""

    @property
    def ref(self) -> str: ...

    @property
    def name(self) -> str: ...

    def to_dict(self) -> dict: ...


class EvaluatorLike(Protocol):
    """What the loop needs from an evaluator (``qdtraj_maniskill.evaluation.evaluator.Evaluator``).

    ``evaluate`` must be deterministic per genotype (the same row gives the same result whatever
    was evaluated before) and return rows in the order of its input: resuming a run from a
    checkpoint reproduces the uninterrupted run only then.
    """

    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)``, two ``[3]`` float tensors: the object-frame box to search."""
        ...

    @property
    def result_layout(self) -> FieldLayout:
        """Per-row shape and dtype of each result field (``EvaluationResult.layout``)."""
        ...

    @property
    def device(self) -> torch.device: ...

    @property
    def task(self) -> TaskLike: ...

    def evaluate(self, genotypes: torch.Tensor) -> EvaluationResult:
        """Evaluates ``[N, 7]`` genotypes on :attr:`device`; one result row per genotype."""
        ...

    def close(self) -> None: ...


class EvaluatorContractError(QDTrajError, RuntimeError):
    """The evaluator returned a result that does not match the genotypes it was given."""


def archive_for(
    evaluator: EvaluatorLike,
    *,
    cell_size: float = 0.01,
    store_trajectories: bool = True,
    extra_fields: Sequence[str] = DEFAULT_EXTRA_FIELDS,
    device: torch.device | str = "cpu",
) -> GridArchive:
    """An empty archive over ``evaluator.search_region()`` that stores, per elite, the fields of
    the evaluator's results named here, with the shapes of ``evaluator.result_layout``.

    Raises:
        QDInputError: an extra field is not a result field, or the cell size is invalid.
    """
    layout = evaluator.result_layout
    _check_extra_fields(extra_fields, layout, name="extra_fields")
    low, high = (corner.detach().to("cpu") for corner in evaluator.search_region())
    return GridArchive(
        low=low,
        high=high,
        cell_size=cell_size,
        device=device,
        trajectory_shape=layout["trajectory"][0] if store_trajectories else None,
        extra_fields={name: layout[name] for name in extra_fields},
    )


class MapElites:
    """MAP-Elites over gripper start poses with an explicit, checkpointable state.

    The state is the archive, the generator (the only source of randomness: selection then
    mutation draw from it, in that order, once per generation), the generation counter, the
    evaluation counter and the metrics history. :meth:`state_dict` captures all of it; with a
    deterministic evaluator, a run restored by :meth:`load_state_dict` continues exactly as the
    original would have.

    Args:
        evaluator: see :class:`EvaluatorLike`.
        archive: where elites go; genotypes stay on its device between generations.
        selection: how each population is formed (``make_selection``).
        mutation: how parents are varied.
        batch_size: genotypes per generation, ``>= 1``.
        seed: seeds a new CPU generator; give exactly one of ``seed`` and ``generator``.
        generator: an existing generator, used (and advanced) in place.
        open_cell_retries: how often a child that lands in a solved cell (one whose elite is a
            success) or in a cell an earlier child of the same generation took is drawn again
            from its parent, the ``k``-th time with ``k + 1`` times the position step; 0 gives
            the paper's mutation (:data:`~qdtraj_maniskill.qd.settings.DEFAULT_OPEN_CELL_RETRIES`).

    What each elite keeps of its evaluation is what ``archive`` declares: the ``trajectory``
    when it has a ``trajectory_shape``, and the ``EvaluationResult`` fields named by its
    ``extra_fields`` (:func:`archive_for` builds such an archive).

    Raises:
        QDInputError: invalid batch size or seed/generator combination, or the archive declares
            an extra field that is not an ``EvaluationResult`` field.
    """

    def __init__(
        self,
        *,
        evaluator: EvaluatorLike,
        archive: GridArchive,
        selection: SelectionStrategy,
        mutation: Mutation,
        batch_size: int,
        seed: int | None = None,
        generator: torch.Generator | None = None,
        open_cell_retries: int = DEFAULT_OPEN_CELL_RETRIES,
    ) -> None:
        check_int(batch_size, name="batch_size", minimum=1)
        check_int(open_cell_retries, name="open_cell_retries", minimum=0)
        if (seed is None) == (generator is None):
            raise QDInputError("give exactly one of seed and generator")
        if generator is None:
            generator = torch.Generator().manual_seed(check_int(seed, name="seed"))
        _check_extra_fields(
            archive.extra_fields, {f.name for f in fields(EvaluationResult)}, name="the archive's extra_fields"
        )
        self.evaluator = evaluator
        self.archive = archive
        self.selection = selection
        self.mutation = mutation
        self.batch_size = batch_size
        self.open_cell_retries = open_cell_retries
        self.generator = generator
        self.generation = 0
        """Generations done so far (the index of the next one)."""
        self.evaluations = 0
        self.history: list[GenerationMetrics] = []

    def ask(self) -> tuple[torch.Tensor, int]:
        """The next population: selection, then mutation of the parent rows.

        Returns:
            ``([batch_size, 7] genotypes, number of mutated parent rows)``, genotypes on the
            generator's device.
        """
        selection = self.selection.select(self.archive, self.batch_size, generator=self.generator)
        genotypes = selection.genotypes.clone()
        if selection.num_parents:
            # Parents are the archive's elites, checked when they were added.
            genotypes[selection.is_parent] = self._children(genotypes[selection.is_parent])
        return genotypes, selection.num_parents

    def _children(self, parents: torch.Tensor) -> torch.Tensor:
        """One mutated child per parent, drawn again where it lands in a closed cell
        (``open_cell_retries``). The archive keeps one elite per cell and counts successes per
        cell, so a child in a solved cell can at best raise a fitness, and two children in one
        cell leave one elite: drawn again a step wider, a child tries a cell without a success,
        which is where the search's count grows."""
        children = self.mutation.mutate(parents, generator=self.generator, checked=True)
        if not self.open_cell_retries:
            return children
        solved = self.archive.solved_cell_ids
        for retry in range(1, self.open_cell_retries + 1):
            closed = _closed_cells(self.archive.cell_ids(children[:, :3]), solved).to(children.device)
            if not closed.any():
                break
            wider = self.mutation.widened(retry + 1)
            children[closed] = wider.mutate(parents[closed], generator=self.generator, checked=True)
        return children

    def tell(self, genotypes: torch.Tensor, result: EvaluationResult) -> torch.Tensor:
        """Adds an evaluated population to the archive as generation :attr:`generation`.

        Returns:
            ``[N]`` int8 :class:`AddStatus` values.

        Raises:
            EvaluatorContractError: ``result`` has the wrong length or other genotypes.
        """
        result = result.to(self.archive.device)
        genotypes = genotypes.to(self.archive.device)
        _check_result(result, genotypes)
        return self.archive.add_batch(
            genotypes,
            genotypes[:, :3],
            result.fitness,
            result.grasp_success,
            trajectories=result.trajectory if self.archive.trajectory_shape is not None else None,
            generation=self.generation,
            extra={name: getattr(result, name) for name in self.archive.extra_fields},
        )

    def step(self) -> GenerationMetrics:
        """Runs one generation and appends its metrics to :attr:`history`."""
        start = time.perf_counter()
        genotypes, num_parents = self.ask()
        evaluation_start = time.perf_counter()
        result = self.evaluator.evaluate(genotypes.to(self.evaluator.device))
        evaluation_time = time.perf_counter() - evaluation_start
        status = self.tell(genotypes, result)
        self.evaluations += genotypes.shape[0]
        elapsed = time.perf_counter() - start
        metrics = generation_metrics(
            generation=self.generation,
            evaluations=self.evaluations,
            archive_stats=self.archive.stats(),
            result=result,
            status=status,
            num_parents=num_parents,
            generation_time_s=elapsed,
            evaluation_time_s=evaluation_time,
            wall_time_s=(self.history[-1].wall_time_s if self.history else 0.0) + elapsed,
        )
        self.history.append(metrics)
        self.generation += 1
        return metrics

    def run(
        self, generations: int, *, callback: Callable[[MapElites, GenerationMetrics], None] | None = None
    ) -> list[GenerationMetrics]:
        """Runs ``generations`` more generations, calling ``callback(self, metrics)`` after each.

        Returns:
            The metrics of the generations run by this call.

        Raises:
            QDInputError: ``generations < 0``.
        """
        check_int(generations, name="generations", minimum=0)
        done = []
        for _ in range(generations):
            metrics = self.step()
            done.append(metrics)
            if callback is not None:
                callback(self, metrics)
        return done

    def state_dict(self) -> dict:
        """The run's state as plain tensors, numbers and lists (``torch.load(weights_only=True)`` reads it).

        Keys: ``format``, ``version``, ``archive`` (``GridArchive.state_dict()``),
        ``generator_state`` (``torch.Generator.get_state()``, uint8 tensor), ``generation``,
        ``evaluations``, ``history`` (list of ``GenerationMetrics.to_dict()``).
        """
        return {
            "format": STATE_FORMAT,
            "version": STATE_FORMAT_VERSION,
            "archive": self.archive.state_dict(),
            "generator_state": self.generator.get_state(),
            "generation": self.generation,
            "evaluations": self.evaluations,
            "history": [m.to_dict() for m in self.history],
        }

    def load_state_dict(self, state: Mapping) -> None:
        """Restores a :meth:`state_dict`; the archive must cover the same grid as the current one.

        Raises:
            QDInputError: not a MapElites state of a supported version, or a different grid.
        """
        if not isinstance(state, Mapping) or state.get("format") != STATE_FORMAT:
            raise QDInputError(f"not a {STATE_FORMAT} state")
        if state.get("version") != STATE_FORMAT_VERSION:
            raise QDInputError(f"unsupported MapElites state version {state.get('version')!r}")
        archive = GridArchive.from_state_dict(state["archive"], device=self.archive.device)
        same_grid = (
            archive.dims == self.archive.dims
            and archive.cell_size == self.archive.cell_size
            and torch.equal(archive.low, self.archive.low)
            and torch.equal(archive.high, self.archive.high)
        )
        if not same_grid:
            raise QDInputError(
                f"the saved archive covers [{archive.low.tolist()}, {archive.high.tolist()}) in {archive.cell_size} m "
                "cells, "
                f"this run [{self.archive.low.tolist()}, {self.archive.high.tolist()}) in {self.archive.cell_size} m "
                "cells"
            )
        self.archive = archive
        self.generator.set_state(state["generator_state"])
        self.generation = int(state["generation"])
        self.evaluations = int(state["evaluations"])
        self.history = [GenerationMetrics.from_dict(row, num_cells=archive.num_cells) for row in state["history"]]


def _closed_cells(cell_ids: torch.Tensor, solved: torch.Tensor) -> torch.Tensor:
    """``[N]`` bool: the cell is in ``solved``, or an earlier row of ``cell_ids`` has it."""
    order = torch.sort(cell_ids, stable=True).indices
    ordered = cell_ids[order]
    repeated = torch.zeros_like(cell_ids, dtype=torch.bool)
    repeated[order[1:]] = ordered[1:] == ordered[:-1]
    return torch.isin(cell_ids, solved) | repeated


def _check_result(result: EvaluationResult, genotypes: torch.Tensor) -> None:
    if len(result) != genotypes.shape[0]:
        raise EvaluatorContractError(f"the evaluator returned {len(result)} rows for {genotypes.shape[0]} genotypes")
    same_position = (result.genotypes[:, :3] - genotypes[:, :3]).abs().amax(dim=1) <= 1e-5
    # q and -q are one rotation: compare up to sign.
    same_rotation = (result.genotypes[:, 3:] * genotypes[:, 3:]).sum(dim=1).abs() >= 1 - 1e-5
    mismatch = ~(same_position & same_rotation)
    if bool(mismatch.any()):
        rows = mismatch.nonzero().flatten()[:5].tolist()
        raise EvaluatorContractError(
            f"result.genotypes differ from the genotypes sent in rows {rows}: rows out of order?"
        )


def _check_extra_fields(names: Iterable[str], known: Container[str], *, name: str) -> None:
    """Extra archive fields must be result fields other than the genotype and trajectory (the
    archive stores those itself)."""
    unknown = [field for field in names if field not in known or field in ("genotypes", "trajectory")]
    if unknown:
        raise QDInputError(f"{name} must be EvaluationResult fields other than genotypes/trajectory, got {unknown}")
