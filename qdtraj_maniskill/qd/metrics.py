"""Per-generation metrics of a MAP-Elites run (the rows of ``history.csv``)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import pandas as pd
import torch

from qdtraj_maniskill.core.atomic import atomic_write_text, open_no_follow
from qdtraj_maniskill.core.result import EvaluationResult
from qdtraj_maniskill.qd.archive import AddStatus, ArchiveStats


@dataclass(frozen=True)
class GenerationMetrics:
    """The state of a run after one generation.

    Attributes:
        generation: index of the generation just done, from 0.
        evaluations: genotypes evaluated since the start of the run, this generation included.
        archive: the archive's statistics after this generation (:class:`ArchiveStats`:
            grasping elites only, except ``num_elites``).
        batch_size: genotypes evaluated in this generation.
        batch_parents: of which mutated copies of elites (the rest are fresh random samples).
        batch_grasp_rate: fraction of this batch that grasped.
        batch_success_rate: fraction of this batch with ``success`` (fitness >= threshold).
        batch_new_cells: individuals of this batch that filled an empty cell.
        batch_improved_cells: individuals of this batch that replaced a cell's elite.
        generation_time_s: wall time of this generation (selection to metrics), seconds.
        evaluation_time_s: of which inside ``evaluator.evaluate`` (the rest is the driver's own).
        wall_time_s: summed ``generation_time_s`` of the run so far (time spent killed, or
            starting the evaluator, is not counted).
    """

    generation: int
    evaluations: int
    archive: ArchiveStats
    batch_size: int
    batch_parents: int
    batch_grasp_rate: float
    batch_success_rate: float
    batch_new_cells: int
    batch_improved_cells: int
    generation_time_s: float
    evaluation_time_s: float
    wall_time_s: float

    def to_dict(self) -> dict[str, int | float]:
        """One flat row: :data:`HISTORY_COLUMNS`, the archive's statistics under their own names."""
        # A flat copy: dataclasses.asdict deep-copies recursively, once per generation.
        row: dict[str, int | float] = {"generation": self.generation, "evaluations": self.evaluations}
        row.update({name: getattr(self.archive, name) for name in _ARCHIVE_COLUMNS})
        row.update({name: getattr(self, name) for name in _OWN_COLUMNS})
        return row

    @classmethod
    def from_dict(cls, values: Mapping[str, int | float], *, num_cells: int) -> GenerationMetrics:
        """Inverse of :meth:`to_dict` for an archive of ``num_cells`` cells; raises ``KeyError``
        on a missing column. Rows written before the columns took the archive's names
        (``max_fitness``, ``mean_fitness``) are read too."""
        values = {_LEGACY_COLUMNS.get(name, name): value for name, value in values.items()}
        archive = ArchiveStats(num_cells=num_cells, **{name: values[name] for name in _ARCHIVE_COLUMNS})
        return cls(
            generation=values["generation"],
            evaluations=values["evaluations"],
            archive=archive,
            **{name: values[name] for name in _OWN_COLUMNS},
        )


_ARCHIVE_COLUMNS = tuple(f.name for f in fields(ArchiveStats) if f.name != "num_cells")
"""The archive's statistics in a history row; the grid's size is the run's, in ``summary.json``."""
_OWN_COLUMNS = tuple(
    f.name for f in fields(GenerationMetrics) if f.name not in ("generation", "evaluations", "archive")
)
_LEGACY_COLUMNS = {"max_fitness": "obj_max", "mean_fitness": "obj_mean"}
HISTORY_COLUMNS = ("generation", "evaluations", *_ARCHIVE_COLUMNS, *_OWN_COLUMNS)
"""The columns of ``history.csv``, in order."""


def generation_metrics(
    *,
    generation: int,
    evaluations: int,
    archive_stats: ArchiveStats,
    result: EvaluationResult,
    status: torch.Tensor,
    num_parents: int,
    generation_time_s: float,
    evaluation_time_s: float,
    wall_time_s: float,
) -> GenerationMetrics:
    """Builds the metrics of one generation.

    Args:
        generation: index of the generation, from 0.
        evaluations: evaluations so far, this batch included.
        archive_stats: ``archive.stats()`` after adding the batch.
        result: the batch's evaluation (``grasp_success`` and ``success`` are read).
        status: ``[N]`` :class:`AddStatus` values returned by ``add_batch``.
        num_parents: rows of the batch that were mutated elites.
        generation_time_s: wall time of this generation.
        evaluation_time_s: of which inside the evaluator.
        wall_time_s: cumulative wall time, this generation included.
    """
    n = len(result)
    return GenerationMetrics(
        generation=generation,
        evaluations=evaluations,
        archive=archive_stats,
        batch_size=n,
        batch_parents=num_parents,
        batch_grasp_rate=float(result.grasp_success.float().mean()) if n else 0.0,
        batch_success_rate=float(result.success.float().mean()) if n else 0.0,
        batch_new_cells=int((status == AddStatus.NEW).sum()),
        batch_improved_cells=int((status == AddStatus.IMPROVED).sum()),
        generation_time_s=generation_time_s,
        evaluation_time_s=evaluation_time_s,
        wall_time_s=wall_time_s,
    )


def history_dataframe(history: Sequence[GenerationMetrics]) -> pd.DataFrame:
    """One row per generation, columns :data:`HISTORY_COLUMNS` (also for an empty history)."""
    return pd.DataFrame([m.to_dict() for m in history], columns=list(HISTORY_COLUMNS))


class HistoryCsv:
    """A run's ``history.csv``, one row per generation, kept current during the run.

    Opening writes the given history whole (atomically: a resumed run's file is replaced by its
    checkpoint's history); :meth:`append` then adds one row per generation, so a crash loses at
    most the row being written, and a resume rewrites the file anyway.

    Args:
        path: the CSV file; its directory must exist.
        history: the generations already run.
    """

    def __init__(self, path: str | os.PathLike, history: Sequence[GenerationMetrics]) -> None:
        self.path = Path(path)
        atomic_write_text(self.path, history_dataframe(history).to_csv(index=False))

    def append(self, metrics: GenerationMetrics) -> None:
        """Adds ``metrics`` as the last row (the same formatting as :func:`history_dataframe`'s CSV)."""
        with open_no_follow(self.path, "a", what="history") as handle:
            handle.write(history_dataframe([metrics]).to_csv(index=False, header=False))
