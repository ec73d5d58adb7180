"""What an archive hands out: insertion statuses, sets of elites and summary statistics."""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field

import torch


class AddStatus(enum.IntEnum):
    """What ``GridArchive.add_batch`` did with one individual (pyribs' statuses)."""

    NOT_ADDED = 0
    """Outside the grid, beaten inside its batch, not better than the cell's elite, or (with
    ``require_grasp``) no grasp."""
    IMPROVED = 1
    """Replaced the elite of an already filled cell."""
    NEW = 2
    """Filled an empty cell."""


@dataclass(frozen=True)
class Elites:
    """A set of elites, one row each, all tensors on the archive's device.

    Attributes:
        cell_index: ``[n, 3]`` int64 grid index (ix, iy, iz) of each elite's cell.
        cell_id: ``[n]`` int64 flat cell id, ``(ix * dims[1] + iy) * dims[2] + iz``.
        genotype: ``[n, 7]`` float32 start pose (x, y, z, qw, qx, qy, qz), unit quaternion.
        fitness: ``[n]`` float32.
        grasp: ``[n]`` bool, the gripper grasped the moving part.
        success: ``[n]`` bool, ``grasp & (fitness >= SUCCESS_THRESHOLD)``.
        generation: ``[n]`` int64, the generation that found this elite.
        trajectory: ``[n, *trajectory_shape]`` float32, or ``None`` if the archive stores none.
        extra: per-elite extra tensors (``[n, ...]`` each) by name, e.g. ``joint_pos``.
    """

    cell_index: torch.Tensor
    cell_id: torch.Tensor
    genotype: torch.Tensor
    fitness: torch.Tensor
    grasp: torch.Tensor
    success: torch.Tensor
    generation: torch.Tensor
    trajectory: torch.Tensor | None
    extra: dict[str, torch.Tensor] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.cell_id.shape[0]


@dataclass(frozen=True)
class ArchiveStats:
    """Summary of an archive.

    Every statistic except ``num_elites`` counts GRASPING elites only: a cell whose elite never
    grasped (fitness 0 with the real evaluator) records that the region was tried, but it is not
    a trajectory, so it adds nothing to grasps, successes, coverage, QD score or the objective.

    Attributes:
        num_cells: cells in the grid.
        num_elites: filled cells, grasping or not.
        num_grasps: elites that grasped (the paper's "nbr grasps").
        num_successes: grasping elites with ``fitness >= SUCCESS_THRESHOLD`` (the paper's "nbr traj").
        coverage: ``num_grasps / num_cells``, a fraction in [0, 1].
        coverage_percent: ``100 * coverage``.
        qd_score: sum of the fitness of grasping elites (fitness is in [0, 1], so no offset).
        obj_max: highest fitness of a grasping elite, 0.0 when there is none.
        obj_mean: mean fitness of grasping elites, 0.0 when there is none.
    """

    num_cells: int
    num_elites: int
    num_grasps: int
    num_successes: int
    coverage: float
    coverage_percent: float
    qd_score: float
    obj_max: float
    obj_mean: float

    def to_dict(self) -> dict[str, int | float]:
        return asdict(self)
