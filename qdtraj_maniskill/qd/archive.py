"""A sparse MAP-Elites grid over the 3-D gripper start position (the paper's behavioural descriptor).

The paper's archive is a grid of 1 cm cubes over the start position (x, y, z) of each genotype
in the object frame; each cell keeps one elite, chosen by local competition. Most of a search
region stays empty (a 60 cm cube has 216,000 cells, a run fills a few thousand), so storage is
sparse: a sorted index of filled cell ids plus per-elite tensors that grow by doubling.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import pandas as pd
import torch

from qdtraj_maniskill.evaluation.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.genotypes import GENOTYPE_DIM, validate_genotypes
from qdtraj_maniskill.qd.atomic import atomic_torch_save
from qdtraj_maniskill.qd.validation import QDInputError, check_int, check_number, check_region, check_tensor

ARCHIVE_FORMAT = "qdtraj_maniskill.GridArchive"
ARCHIVE_FORMAT_VERSION = 1
MIN_CAPACITY = 16
"""Per-elite storage starts at this many rows and doubles whenever it is full."""
_SLIVER = 1e-4
"""A last cell narrower than this fraction of ``cell_size`` (float rounding of the region) is dropped."""
_CORE_COLUMNS = (
    "cell_x", "cell_y", "cell_z", "cell_id", "x", "y", "z", "qw", "qx", "qy", "qz",
    "fitness", "grasp", "success", "generation",
)  # fmt: skip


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


class GridArchive:
    """A MAP-Elites grid over the start position with sparse per-elite storage.

    Cells are half-open cubes ``[low + i * cell_size, low + (i + 1) * cell_size)`` per axis; the
    grid has ``ceil((high - low) / cell_size)`` cells per axis (a float-rounding sliver below
    1e-4 of a cell is not a cell of its own), the last one clipped at ``high``. An individual
    whose position is outside ``[low, high)`` on any axis is not added.

    Local competition, inside a batch and against the cell's current elite: a grasp beats no
    grasp, then the higher fitness wins. A newcomer must be strictly better to replace an elite;
    inside one batch, ties go to the lowest batch index. Results therefore depend only on the
    sequence of batches, never on hardware or timing.

    What an elite stores beyond the genotype, fitness, grasp flag and generation (its trajectory
    and named extra tensors) is fixed by the first ``add_batch`` call; every later call must
    pass the same trajectory shape and the same extras (names, trailing shapes, dtypes).

    Args:
        low, high: ``[3]`` corners of the region (object frame, metres), ``low < high``.
        cell_size: side of a cell in metres (the paper: 1 cm).
        device: where all tensors of the archive live; inputs are moved here.
        trajectory_shape: the shape of one elite's trajectory, e.g. ``(T + 1, 7)``, to require
            trajectories from the first batch on; ``None`` lets the first batch decide.
        require_grasp: refuse individuals that did not grasp (status ``NOT_ADDED``), so the
            archive holds trajectories only. The paper keeps them (default ``False``).

    Raises:
        QDInputError: invalid region, cell size or trajectory shape.
    """

    def __init__(
        self,
        *,
        low: torch.Tensor | Sequence[float],
        high: torch.Tensor | Sequence[float],
        cell_size: float = 0.01,
        device: torch.device | str = "cpu",
        trajectory_shape: Sequence[int] | None = None,
        require_grasp: bool = False,
    ) -> None:
        self._device = torch.device(device)
        self._low, self._high = check_region(low, high, device=self._device)
        self._cell_size = check_number(cell_size, name="cell_size", minimum=0.0, open_minimum=True)
        widths = (self._high.double() - self._low.double()) / self._cell_size
        self._dims = tuple(max(1, math.ceil(float(w) - _SLIVER)) for w in widths)
        self._dims_tensor = torch.tensor(self._dims, dtype=torch.int64, device=self._device)
        if trajectory_shape is not None:
            trajectory_shape = tuple(check_int(size, name="trajectory_shape entries", minimum=1) for size in trajectory_shape)
        self._trajectory_shape: tuple[int, ...] | None = trajectory_shape
        self._require_grasp = bool(require_grasp)
        self._schema_fixed = False
        self._has_trajectory = trajectory_shape is not None
        self._extra_schema: dict[str, tuple[tuple[int, ...], torch.dtype]] = {}
        self._size = 0
        self._capacity = 0
        self._data: dict[str, torch.Tensor] = {}
        self._extra: dict[str, torch.Tensor] = {}
        self._sorted_ids = torch.empty(0, dtype=torch.int64, device=self._device)
        self._sorted_slots = torch.empty(0, dtype=torch.int64, device=self._device)
        self._allocate(0, force=True)

    # ------------------------------------------------------------------ properties

    @property
    def low(self) -> torch.Tensor:
        """``[3]`` float32 lower corner of the region."""
        return self._low.clone()

    @property
    def high(self) -> torch.Tensor:
        """``[3]`` float32 upper corner of the region (excluded)."""
        return self._high.clone()

    @property
    def cell_size(self) -> float:
        return self._cell_size

    @property
    def dims(self) -> tuple[int, int, int]:
        """Cells per axis."""
        return self._dims  # type: ignore[return-value]

    @property
    def num_cells(self) -> int:
        return math.prod(self._dims)

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def require_grasp(self) -> bool:
        return self._require_grasp

    @property
    def trajectory_shape(self) -> tuple[int, ...] | None:
        """Shape of one stored trajectory, ``None`` if none are stored (or not decided yet)."""
        return self._trajectory_shape

    @property
    def capacity(self) -> int:
        """Rows allocated per elite tensor (``num_elites`` rounded up to a power of two, >= 16)."""
        return self._capacity

    @property
    def storage_bytes(self) -> int:
        """Bytes held by the archive's tensors (per-elite storage and cell index)."""
        tensors = [*self._data.values(), *self._extra.values(), self._sorted_ids, self._sorted_slots]
        return sum(t.numel() * t.element_size() for t in tensors)

    @property
    def num_elites(self) -> int:
        """Filled cells."""
        return self._size

    def __len__(self) -> int:
        return self._size

    @property
    def cell_indices(self) -> torch.Tensor:
        """``[num_elites, 3]`` int64 grid indices of the filled cells, by ascending cell id."""
        return self._unravel(self._sorted_ids)

    @property
    def elites(self) -> Elites:
        """All elites (fresh tensors), rows by ascending cell id."""
        return self._gather(self._sorted_slots)

    # ------------------------------------------------------------------ cells

    def cell_index(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Grid cell of each position.

        Args:
            positions: ``[N, 3]`` float positions (object frame).

        Returns:
            ``(index, in_bounds)``: ``[N, 3]`` int64 cell indices (clamped into the grid, only
            meaningful where in bounds) and ``[N]`` bool, ``low <= p < high`` on every axis.

        Raises:
            QDInputError: wrong shape, dtype or non-finite values.
        """
        positions = check_tensor(positions, name="positions", shape=(None, 3), kind="float", device=self._device)
        ids, in_bounds = self._cell_ids(positions)
        return self._unravel(ids), in_bounds

    def _cell_ids(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # float64 so that the cell of a float32 position never depends on rounding of (p - low).
        pos = positions.double()
        low = self._low.double()
        in_bounds = ((pos >= low) & (pos < self._high.double())).all(dim=1)
        index = ((pos - low) / self._cell_size).floor().clamp(min=0).long()
        index = torch.minimum(index, self._dims_tensor - 1)
        ids = (index[:, 0] * self._dims[1] + index[:, 1]) * self._dims[2] + index[:, 2]
        return ids, in_bounds

    def _unravel(self, ids: torch.Tensor) -> torch.Tensor:
        dy, dz = self._dims[1], self._dims[2]
        return torch.stack([ids // (dy * dz), (ids // dz) % dy, ids % dz], dim=1)

    # ------------------------------------------------------------------ insertion

    def add_batch(
        self,
        genotypes: torch.Tensor,
        fitness: torch.Tensor,
        grasp_success: torch.Tensor,
        trajectories: torch.Tensor | None = None,
        generation: int = 0,
        extra: Mapping[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Inserts a batch with local competition (see the class docstring).

        Args:
            genotypes: ``[N, 7]`` float (x, y, z, qw, qx, qy, qz); quaternions are normalised.
            fitness: ``[N]`` float, finite.
            grasp_success: ``[N]`` bool.
            trajectories: ``[N, *trajectory_shape]`` float (NaN allowed: unstable physics), or
                ``None`` for an archive that stores no trajectories.
            generation: the generation these individuals belong to, ``>= 0``.
            extra: per-individual tensors to keep with each elite, ``[N, ...]`` each, by name
                (not one of the data-frame column names).

        Returns:
            ``[N]`` int8 tensor of :class:`AddStatus` values, on the archive's device.

        Raises:
            GenotypeError: invalid genotypes.
            QDInputError: any other argument has the wrong shape, dtype or value, or the batch
                does not match the archive's trajectory shape or extras.
        """
        genotypes = validate_genotypes(_as_tensor(genotypes, "genotypes").to(self._device))
        n = genotypes.shape[0]
        fitness = check_tensor(fitness, name="fitness", shape=(n,), kind="float", device=self._device).float()
        grasp = check_tensor(grasp_success, name="grasp_success", shape=(n,), kind="bool", device=self._device)
        check_int(generation, name="generation", minimum=0)
        trajectories, extra = self._check_payload(n, trajectories, extra)

        status = torch.zeros(n, dtype=torch.int8, device=self._device)
        ids, eligible = self._cell_ids(genotypes[:, :3])
        if self._require_grasp:
            eligible &= grasp
        candidates = eligible.nonzero().flatten()
        if candidates.numel() == 0:
            return status

        # Lexicographic winner per cell with two stable sorts: first by fitness (descending),
        # then by (cell id, no-grasp flag). Stability keeps the batch order for exact ties.
        cand_ids, cand_grasp = ids[candidates], grasp[candidates]
        order = torch.argsort(-fitness[candidates], stable=True)
        key = cand_ids * 2 + (~cand_grasp).long()
        order = order[torch.argsort(key[order], stable=True)]
        sorted_ids = cand_ids[order]
        first = torch.ones_like(sorted_ids, dtype=torch.bool)
        first[1:] = sorted_ids[1:] != sorted_ids[:-1]
        winners = candidates[order[first]]
        winner_ids = sorted_ids[first]  # ascending

        position = torch.searchsorted(self._sorted_ids, winner_ids)
        if self._size > 0:
            clamped = position.clamp(max=self._size - 1)
            exists = self._sorted_ids[clamped] == winner_ids
        else:
            clamped = position
            exists = torch.zeros_like(winner_ids, dtype=torch.bool)

        old_slots = self._sorted_slots[clamped[exists]]
        challengers = winners[exists]
        new_grasp, old_grasp = grasp[challengers], self._data["grasp"][old_slots]
        better = (new_grasp & ~old_grasp) | ((new_grasp == old_grasp) & (fitness[challengers] > self._data["fitness"][old_slots]))
        improved_rows, improved_slots = challengers[better], old_slots[better]

        new_rows, new_ids = winners[~exists], winner_ids[~exists]
        num_new = new_rows.numel()
        new_slots = torch.arange(self._size, self._size + num_new, device=self._device)
        self._allocate(self._size + num_new)

        rows = torch.cat([improved_rows, new_rows])
        slots = torch.cat([improved_slots, new_slots])
        self._data["genotype"][slots] = genotypes[rows]
        self._data["fitness"][slots] = fitness[rows]
        self._data["grasp"][slots] = grasp[rows]
        self._data["generation"][slots] = generation
        self._data["cell_id"][new_slots] = new_ids
        if trajectories is not None:
            self._data["trajectory"][slots] = trajectories[rows].to(torch.float32)
        for name, values in extra.items():
            self._extra[name][slots] = values[rows]

        if num_new:
            self._merge_index(new_ids, new_slots, position[~exists])
        status[improved_rows] = AddStatus.IMPROVED
        status[new_rows] = AddStatus.NEW
        return status

    def _check_payload(
        self, n: int, trajectories: torch.Tensor | None, extra: Mapping[str, torch.Tensor] | None
    ) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """Validates trajectories and extras against the schema, fixing it on the first call."""
        if trajectories is not None:
            trajectories = self._check_rows(trajectories, name="trajectories", n=n, kind="float")
        checked = {}
        for name, values in (extra or {}).items():
            if not isinstance(name, str) or name in _CORE_COLUMNS or name == "trajectory":
                raise QDInputError(f"extra names must be strings other than {_CORE_COLUMNS + ('trajectory',)}, got {name!r}")
            checked[name] = self._check_rows(values, name=f"extra[{name!r}]", n=n)
        extra = checked

        if not self._schema_fixed:
            if trajectories is not None:
                shape = tuple(trajectories.shape[1:])
                if self._trajectory_shape is not None and shape != self._trajectory_shape:
                    raise self._trajectory_shape_error(trajectories)
                self._trajectory_shape = shape
            elif self._trajectory_shape is not None:
                raise QDInputError(f"this archive stores trajectories of shape {list(self._trajectory_shape)}: pass them")
            self._has_trajectory = trajectories is not None
            self._extra_schema = {name: (tuple(v.shape[1:]), v.dtype) for name, v in extra.items()}
            self._schema_fixed = True
            self._allocate(self._capacity, force=True)
            return trajectories, extra

        if self._has_trajectory != (trajectories is not None):
            want = f"trajectories of shape {list(self._trajectory_shape or ())}" if self._has_trajectory else "no trajectories"
            raise QDInputError(f"this archive stores {want}; every add_batch must do the same")
        if trajectories is not None and tuple(trajectories.shape[1:]) != self._trajectory_shape:
            raise self._trajectory_shape_error(trajectories)
        got = {name: (tuple(v.shape[1:]), v.dtype) for name, v in extra.items()}
        if got != self._extra_schema:
            raise QDInputError(f"extra must match the first batch's (name: (shape, dtype)) {self._extra_schema}, got {got}")
        return trajectories, extra

    def _trajectory_shape_error(self, trajectories: torch.Tensor) -> QDInputError:
        want = ", ".join(map(str, self._trajectory_shape or ()))
        return QDInputError(f"trajectories must have shape [N, {want}], got {list(trajectories.shape)}")

    def _check_rows(self, value: object, *, name: str, n: int, kind: str | None = None) -> torch.Tensor:
        """Checks a ``[n, ...]`` per-individual tensor (NaN allowed) and moves it to the archive's device."""
        value = _as_tensor(value, name)
        if kind is None:
            kind = "float" if torch.is_floating_point(value) else "bool" if value.dtype == torch.bool else "int"
        shape = (n, *([None] * max(value.ndim - 1, 0)))
        return check_tensor(value, name=name, shape=shape, kind=kind, device=self._device, finite=False)

    def _allocate(self, needed: int, *, force: bool = False) -> None:
        """Grows per-elite storage to at least ``needed`` rows by doubling (or rebuilds it, ``force``)."""
        if needed <= self._capacity and not force:
            return
        capacity = self._capacity
        if needed > capacity:
            capacity = max(MIN_CAPACITY, capacity)
            while capacity < needed:
                capacity *= 2
        specs: dict[str, tuple[tuple[int, ...], torch.dtype]] = {
            "cell_id": ((), torch.int64),
            "genotype": ((GENOTYPE_DIM,), torch.float32),
            "fitness": ((), torch.float32),
            "grasp": ((), torch.bool),
            "generation": ((), torch.int64),
        }
        if self._has_trajectory and self._trajectory_shape is not None:
            specs["trajectory"] = (self._trajectory_shape, torch.float32)
        self._data = {name: self._grown(self._data.get(name), shape, dtype, capacity) for name, (shape, dtype) in specs.items()}
        self._extra = {name: self._grown(self._extra.get(name), shape, dtype, capacity) for name, (shape, dtype) in self._extra_schema.items()}
        self._capacity = capacity

    def _grown(self, old: torch.Tensor | None, shape: tuple[int, ...], dtype: torch.dtype, capacity: int) -> torch.Tensor:
        # Rows past num_elites are never read, so they need no initialisation.
        new = torch.empty((capacity, *shape), dtype=dtype, device=self._device)
        if old is not None and self._size:
            new[: self._size] = old[: self._size]
        return new

    def _merge_index(self, new_ids: torch.Tensor, new_slots: torch.Tensor, insert_at: torch.Tensor) -> None:
        """Merges sorted ``new_ids`` (absent from the index) into the sorted index in O(n + k)."""
        total = self._size + new_ids.numel()
        # insert_at[j] counts old ids below new_ids[j]; j new ids precede it as well.
        final = insert_at + torch.arange(new_ids.numel(), device=self._device)
        is_new = torch.zeros(total, dtype=torch.bool, device=self._device)
        is_new[final] = True
        ids = torch.empty(total, dtype=torch.int64, device=self._device)
        slots = torch.empty(total, dtype=torch.int64, device=self._device)
        ids[final], slots[final] = new_ids, new_slots
        ids[~is_new], slots[~is_new] = self._sorted_ids, self._sorted_slots
        self._sorted_ids, self._sorted_slots = ids, slots
        self._size = total

    # ------------------------------------------------------------------ queries

    def _gather(self, slots: torch.Tensor) -> Elites:
        fitness = self._data["fitness"][slots]
        grasp = self._data["grasp"][slots]
        cell_id = self._data["cell_id"][slots]
        return Elites(
            cell_index=self._unravel(cell_id),
            cell_id=cell_id,
            genotype=self._data["genotype"][slots],
            fitness=fitness,
            grasp=grasp,
            success=grasp & (fitness >= SUCCESS_THRESHOLD),
            generation=self._data["generation"][slots],
            trajectory=self._data["trajectory"][slots] if "trajectory" in self._data else None,
            extra={name: values[slots] for name, values in self._extra.items()},
        )

    def sample_elites(self, n: int, generator: torch.Generator) -> Elites:
        """``n`` elites drawn uniformly with replacement.

        Args:
            n: how many, ``>= 0``.
            generator: the source of randomness.

        Returns:
            :class:`Elites` with ``n`` rows.

        Raises:
            QDInputError: ``n < 0`` or the archive is empty.
        """
        check_int(n, name="n", minimum=0)
        if self._size == 0:
            raise QDInputError("cannot sample elites from an empty archive")
        rows = torch.randint(self._size, (n,), generator=generator, device=generator.device).to(self._device)
        return self._gather(self._sorted_slots[rows])

    def ranking(self) -> torch.Tensor:
        """``[num_elites]`` int64 rows of :attr:`elites`, best first.

        Grasping elites first, then by fitness (descending), then by cell id (ascending).
        """
        fitness = self._data["fitness"][self._sorted_slots]
        grasp = self._data["grasp"][self._sorted_slots]
        order = torch.argsort(-fitness, stable=True)
        return order[torch.argsort((~grasp[order]).to(torch.uint8), stable=True)]

    def best(self, k: int) -> Elites:
        """The ``min(k, num_elites)`` best elites in :meth:`ranking` order.

        Raises:
            QDInputError: ``k < 0``.
        """
        check_int(k, name="k", minimum=0)
        return self._gather(self._sorted_slots[self.ranking()[:k]])

    def stats(self) -> ArchiveStats:
        """Statistics of the current elites (see :class:`ArchiveStats` for what counts)."""
        fitness = self._data["fitness"][: self._size]
        grasp = self._data["grasp"][: self._size]
        grasp_fitness = fitness[grasp]
        num_grasps = int(grasp_fitness.numel())
        coverage = num_grasps / self.num_cells
        return ArchiveStats(
            num_cells=self.num_cells,
            num_elites=self._size,
            num_grasps=num_grasps,
            num_successes=int((grasp_fitness >= SUCCESS_THRESHOLD).sum()),
            coverage=coverage,
            coverage_percent=100.0 * coverage,
            qd_score=float(grasp_fitness.double().sum()),
            obj_max=float(grasp_fitness.max()) if num_grasps else 0.0,
            obj_mean=float(grasp_fitness.double().mean()) if num_grasps else 0.0,
        )

    def as_dataframe(self) -> pd.DataFrame:
        """One row per elite, by ascending cell id.

        Columns: ``cell_x, cell_y, cell_z, cell_id, x, y, z, qw, qx, qy, qz, fitness, grasp,
        success, generation``, then one column per extra of one value per elite (e.g.
        ``detach_step``). Trajectories and multi-valued extras are left out.
        """
        elites = self.elites
        genotype = elites.genotype.cpu().numpy()
        index = elites.cell_index.cpu().numpy()
        columns: dict[str, object] = {"cell_x": index[:, 0], "cell_y": index[:, 1], "cell_z": index[:, 2], "cell_id": elites.cell_id.cpu().numpy()}
        columns.update({name: genotype[:, i] for i, name in enumerate(("x", "y", "z", "qw", "qx", "qy", "qz"))})
        columns.update(
            fitness=elites.fitness.cpu().numpy(),
            grasp=elites.grasp.cpu().numpy(),
            success=elites.success.cpu().numpy(),
            generation=elites.generation.cpu().numpy(),
        )
        columns.update({name: values.cpu().numpy() for name, values in elites.extra.items() if values.ndim == 1})
        return pd.DataFrame(columns)

    # ------------------------------------------------------------------ persistence

    def state_dict(self) -> dict:
        """Everything needed to rebuild the archive exactly, as plain CPU tensors and numbers.

        Format (``format == ARCHIVE_FORMAT``, ``version == ARCHIVE_FORMAT_VERSION``):
        ``low``/``high`` ``[3]`` float32, ``cell_size`` float, ``dims`` list of 3 ints,
        ``require_grasp`` bool, ``schema_fixed`` bool, ``has_trajectory`` bool,
        ``trajectory_shape`` list of ints or ``None``, and ``elites``: ``cell_id [n]`` int64,
        ``genotype [n, 7]`` float32, ``fitness [n]`` float32, ``grasp [n]`` bool,
        ``generation [n]`` int64, ``trajectory [n, *trajectory_shape]`` float32 (if stored) and
        ``extra`` {name: ``[n, ...]``}, rows in storage order (that of first filling; zero-row
        tensors still carry the extras' shapes and dtypes).
        """
        n = self._size
        return {
            "format": ARCHIVE_FORMAT,
            "version": ARCHIVE_FORMAT_VERSION,
            "low": self._low.cpu().clone(),
            "high": self._high.cpu().clone(),
            "cell_size": self._cell_size,
            "dims": list(self._dims),
            "require_grasp": self._require_grasp,
            "schema_fixed": self._schema_fixed,
            "has_trajectory": self._has_trajectory,
            "trajectory_shape": list(self._trajectory_shape) if self._trajectory_shape is not None else None,
            "elites": {
                **{name: values[:n].cpu().clone() for name, values in self._data.items()},
                "extra": {name: values[:n].cpu().clone() for name, values in self._extra.items()},
            },
        }

    @classmethod
    def from_state_dict(cls, state: Mapping, *, device: torch.device | str = "cpu") -> GridArchive:
        """Rebuilds an archive from :meth:`state_dict` output.

        Raises:
            QDInputError: not an archive state of a supported version, or inconsistent content.
        """
        if not isinstance(state, Mapping) or state.get("format") != ARCHIVE_FORMAT:
            raise QDInputError(f"not a {ARCHIVE_FORMAT} state")
        if state.get("version") != ARCHIVE_FORMAT_VERSION:
            raise QDInputError(f"unsupported archive format version {state.get('version')!r} (this code reads {ARCHIVE_FORMAT_VERSION})")
        archive = cls(
            low=state["low"], high=state["high"], cell_size=state["cell_size"], device=device,
            trajectory_shape=state["trajectory_shape"], require_grasp=state["require_grasp"],
        )  # fmt: skip
        if list(archive.dims) != list(state["dims"]):
            raise QDInputError(f"archive dims {list(archive.dims)} differ from the saved {state['dims']}")
        elites = state["elites"]
        archive._schema_fixed = bool(state["schema_fixed"])
        archive._has_trajectory = bool(state["has_trajectory"])
        archive._extra_schema = {name: (tuple(v.shape[1:]), v.dtype) for name, v in elites["extra"].items()}
        n = int(elites["cell_id"].shape[0])
        archive._allocate(n, force=True)
        for name in archive._data:
            archive._data[name][:n] = elites[name].to(archive._device)
        for name in archive._extra:
            archive._extra[name][:n] = elites["extra"][name].to(archive._device)
        archive._size = n
        ids = archive._data["cell_id"][:n]
        archive._sorted_ids, archive._sorted_slots = torch.sort(ids)
        if n > 1 and not bool((archive._sorted_ids[1:] != archive._sorted_ids[:-1]).all()):
            raise QDInputError("saved archive holds two elites in one cell")
        return archive

    def save(self, path: str | os.PathLike) -> None:
        """Writes :meth:`state_dict` to one ``.pt`` file (``torch.save``), atomically."""
        atomic_torch_save(self.state_dict(), path)

    @classmethod
    def load(cls, path: str | os.PathLike, *, device: torch.device | str = "cpu") -> GridArchive:
        """Reads an archive written by :meth:`save` (tensors only: ``weights_only`` loading).

        Raises:
            MissingFileError: no file at ``path``.
            CorruptFileError: a directory, an empty, truncated or foreign file, or an archive
                state that lacks a field or is inconsistent (the message names the file).
        """
        from qdtraj_maniskill.safe_load import CorruptFileError, load_torch_file

        state = load_torch_file(path, what="qdtraj archive")
        try:
            return cls.from_state_dict(state, device=device)
        except KeyError as error:
            raise CorruptFileError(f"{path}: not a complete qdtraj archive: missing field {error}") from None
        except (QDInputError, TypeError, ValueError) as error:
            raise CorruptFileError(f"{path}: not a valid qdtraj archive: {error}") from None


def _as_tensor(value: object, name: str) -> torch.Tensor:
    if not isinstance(value, torch.Tensor):
        raise QDInputError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    return value
