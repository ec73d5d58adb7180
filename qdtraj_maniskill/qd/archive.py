"""A sparse MAP-Elites grid over the 3-D gripper start position (the paper's behavioural descriptor).

The paper's archive is a grid of 1 cm cubes over the start position (x, y, z) of each genotype
in the object frame; each cell keeps one elite, chosen by local competition under a declared
:class:`RankingKey` (the paper's: a grasp beats no grasp, then the higher fitness). Like pyribs'
``GridArchive``, the measures are passed with every batch and the stored fields are declared
at construction; rows live in a :class:`~qdtraj_maniskill.qd.storage.CellStorage`. (Over 500
lines: one class, most of it the docstrings of its public methods.)
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import pandas as pd
import torch

from qdtraj_maniskill.core.atomic import atomic_torch_save
from qdtraj_maniskill.core.genotypes import GENOTYPE_DIM, GENOTYPE_QUATERNION_NORM_TOLERANCE, validate_genotypes
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.core.validation import QDInputError, check_int, check_number, check_region, check_tensor
from qdtraj_maniskill.qd.elites import AddStatus, ArchiveStats, Elites
from qdtraj_maniskill.qd.ranking import GRASP_THEN_FITNESS, RankingKey
from qdtraj_maniskill.qd.storage import MIN_CAPACITY, CellStorage, FieldSpec

__all__ = ["GRASP_THEN_FITNESS", "MIN_CAPACITY", "AddStatus", "ArchiveStats", "Elites", "GridArchive", "RankingKey"]

ARCHIVE_FORMAT = "qdtraj_maniskill.GridArchive"
ARCHIVE_FORMAT_VERSION = 1
_SLIVER = 1e-4
"""A last cell narrower than this fraction of ``cell_size`` (float rounding of the region) is dropped."""
_CORE_FIELDS: dict[str, FieldSpec] = {
    "genotype": ((GENOTYPE_DIM,), torch.float32),
    "fitness": ((), torch.float32),
    "grasp": ((), torch.bool),
    "generation": ((), torch.int64),
}
_CORE_COLUMNS = (
    "cell_x", "cell_y", "cell_z", "cell_id", "x", "y", "z", "qw", "qx", "qy", "qz",
    "fitness", "grasp", "success", "generation",
)  # fmt: skip
_RESERVED_NAMES = frozenset(_CORE_COLUMNS) | {"trajectory", "genotype"}


class GridArchive:
    """A MAP-Elites grid over the start position with sparse per-elite storage.

    Cells are half-open cubes ``[low + i * cell_size, low + (i + 1) * cell_size)`` per axis; the
    grid has ``ceil((high - low) / cell_size)`` cells per axis (a float-rounding sliver below
    1e-4 of a cell is not a cell of its own), the last one clipped at ``high``. An individual
    whose measures are outside ``[low, high)`` on any axis is not added.

    Local competition, inside a batch and against the cell's current elite, follows
    ``ranking`` (by default :data:`GRASP_THEN_FITNESS`). A newcomer must be strictly better to
    replace an elite; inside one batch, ties go to the lowest batch index. Results therefore
    depend only on the sequence of batches, never on hardware or timing.

    Every elite stores its genotype, fitness, grasp flag and generation, plus what is declared
    here: a trajectory of ``trajectory_shape`` and the ``extra_fields``; every ``add_batch``
    must pass exactly those.

    Args:
        low, high: ``[3]`` corners of the region (object frame, metres), ``low < high``.
        cell_size: side of a cell in metres (the paper: 1 cm).
        device: where all tensors of the archive live; inputs are moved here.
        trajectory_shape: the shape of one elite's trajectory, e.g. ``(T + 1, 7)``; ``None``
            stores no trajectories.
        extra_fields: other per-elite tensors, name -> (per-row shape, dtype), e.g.
            ``{"joint_pos": ((T + 1,), torch.float32)}``; names other than the data-frame columns.
        ranking: the order of local competition, over ``"grasp"`` and ``"fitness"``.
        require_grasp: refuse individuals that did not grasp (status ``NOT_ADDED``), so the
            archive holds trajectories only. The paper keeps them (default ``False``).

    Raises:
        QDInputError: invalid region, cell size, trajectory shape, extra fields or ranking.
    """

    def __init__(
        self,
        *,
        low: torch.Tensor | Sequence[float],
        high: torch.Tensor | Sequence[float],
        cell_size: float = 0.01,
        device: torch.device | str = "cpu",
        trajectory_shape: Sequence[int] | None = None,
        extra_fields: Mapping[str, FieldSpec] | None = None,
        ranking: RankingKey = GRASP_THEN_FITNESS,
        require_grasp: bool = False,
    ) -> None:
        self._device = torch.device(device)
        self._low, self._high = check_region(low, high, device=self._device)
        self._cell_size = check_number(cell_size, name="cell_size", minimum=0.0, open_minimum=True)
        widths = (self._high.double() - self._low.double()) / self._cell_size
        self._dims = tuple(max(1, math.ceil(float(w) - _SLIVER)) for w in widths)
        self._dims_tensor = torch.tensor(self._dims, dtype=torch.int64, device=self._device)
        if trajectory_shape is not None:
            trajectory_shape = tuple(
                check_int(size, name="trajectory_shape entries", minimum=1) for size in trajectory_shape
            )
        self._trajectory_shape: tuple[int, ...] | None = trajectory_shape
        self._extra_fields = _check_extra_fields(extra_fields or {})
        if not isinstance(ranking, RankingKey) or not ranking.fields or not set(ranking.fields) <= {"grasp", "fitness"}:
            raise QDInputError(f"ranking must be a RankingKey over 'grasp' and 'fitness', got {ranking!r}")
        self._ranking = ranking
        self._require_grasp = bool(require_grasp)
        fields = dict(_CORE_FIELDS)
        if trajectory_shape is not None:
            fields["trajectory"] = (trajectory_shape, torch.float32)
        fields.update(self._extra_fields)
        self._storage = CellStorage(fields, device=self._device)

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
    def ranking_key(self) -> RankingKey:
        return self._ranking

    @property
    def trajectory_shape(self) -> tuple[int, ...] | None:
        """Shape of one stored trajectory, ``None`` if none are stored."""
        return self._trajectory_shape

    @property
    def extra_fields(self) -> dict[str, FieldSpec]:
        """The declared extra fields, name -> (per-row shape, dtype)."""
        return dict(self._extra_fields)

    @property
    def capacity(self) -> int:
        """Rows allocated per elite tensor (``num_elites`` rounded up to a power of two, >= 16)."""
        return self._storage.capacity

    @property
    def storage_bytes(self) -> int:
        """Bytes held by the archive's tensors (per-elite storage and cell index)."""
        return self._storage.storage_bytes

    @property
    def num_elites(self) -> int:
        """Filled cells."""
        return len(self._storage)

    def __len__(self) -> int:
        return len(self._storage)

    @property
    def cell_indices(self) -> torch.Tensor:
        """``[num_elites, 3]`` int64 grid indices of the filled cells, by ascending cell id."""
        return self._unravel(self._storage.sorted_ids)

    @property
    def solved_cell_ids(self) -> torch.Tensor:
        """``[k]`` int64 flat ids, ascending, of the cells whose elite is a success (the
        ``success`` rows of :attr:`elites`' ``cell_id``, read without gathering the elites)."""
        slots = self._storage.sorted_slots
        fitness, grasp = self._storage.column("fitness")[slots], self._storage.column("grasp")[slots]
        return self._storage.sorted_ids[grasp & (fitness >= SUCCESS_THRESHOLD)]

    @property
    def elites(self) -> Elites:
        """All elites (fresh tensors), rows by ascending cell id."""
        return self._gather(self._storage.sorted_slots)

    # ------------------------------------------------------------------ cells

    def cell_index(self, measures: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Grid cell of each measure vector.

        Args:
            measures: ``[N, 3]`` float start positions (object frame).

        Returns:
            ``(index, in_bounds)``: ``[N, 3]`` int64 cell indices (clamped into the grid, only
            meaningful where in bounds) and ``[N]`` bool, ``low <= m < high`` on every axis.

        Raises:
            QDInputError: wrong shape, dtype or non-finite values.
        """
        ids, in_bounds = self._cell_ids(self._check_measures(measures, None))
        return self._unravel(ids), in_bounds

    def cell_ids(self, measures: torch.Tensor) -> torch.Tensor:
        """``[N]`` int64 flat cell id (``Elites.cell_id``'s numbering) of each ``[N, 3]`` measure
        vector, clamped into the grid as :meth:`cell_index`'s indices are.

        Raises:
            QDInputError: wrong shape, dtype or non-finite values.
        """
        ids, _ = self._cell_ids(self._check_measures(measures, None))
        return ids

    def _check_measures(self, measures: object, n: int | None) -> torch.Tensor:
        return check_tensor(
            _as_tensor(measures, "measures"), name="measures", shape=(n, 3), kind="float", device=self._device
        )

    def _cell_ids(self, measures: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # float64 so that the cell of a float32 position never depends on rounding of (m - low).
        pos = measures.double()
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
        measures: torch.Tensor,
        fitness: torch.Tensor,
        grasp_success: torch.Tensor,
        *,
        trajectories: torch.Tensor | None = None,
        generation: int = 0,
        extra: Mapping[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Inserts a batch with local competition (see the class docstring).

        Args:
            genotypes: ``[N, 7]`` float (x, y, z, qw, qx, qy, qz); quaternions are normalised.
            measures: ``[N, 3]`` float, where each individual goes in the grid (QDTraj: the
                start position, ``genotypes[:, :3]``).
            fitness: ``[N]`` float in [0, 1].
            grasp_success: ``[N]`` bool.
            trajectories: ``[N, *trajectory_shape]`` float (NaN allowed: unstable physics);
                required exactly when the archive stores trajectories.
            generation: the generation these individuals belong to, ``>= 0``.
            extra: the declared extra fields, ``[N, *shape]`` each, by name.

        Returns:
            ``[N]`` int8 tensor of :class:`AddStatus` values, on the archive's device.

        Raises:
            GenotypeError: invalid genotypes.
            QDInputError: any other argument has the wrong shape, dtype or value, or the batch
                does not carry exactly the declared trajectory and extra fields.
        """
        genotypes = validate_genotypes(_as_tensor(genotypes, "genotypes").to(self._device))
        n = genotypes.shape[0]
        measures = self._check_measures(measures, n)
        fitness = check_tensor(fitness, name="fitness", shape=(n,), kind="float", device=self._device).float()
        if not bool(((fitness >= 0) & (fitness <= 1)).all()):
            bad = fitness[~((fitness >= 0) & (fitness <= 1))][:5].tolist()
            raise QDInputError(f"fitness must lie in [0, 1] (a fraction of the joint's travel), got {bad}")
        grasp = check_tensor(grasp_success, name="grasp_success", shape=(n,), kind="bool", device=self._device)
        check_int(generation, name="generation", minimum=0)
        payload = self._check_payload(n, trajectories, extra)

        status = torch.zeros(n, dtype=torch.int8, device=self._device)
        ids, eligible = self._cell_ids(measures)
        if self._require_grasp:
            eligible &= grasp
        candidates = eligible.nonzero().flatten()
        if candidates.numel() == 0:
            return status

        # The winner of each cell: rank the candidates, then a stable sort by cell id keeps the
        # best first within each cell (and the batch order for exact ties).
        key = {"grasp": grasp, "fitness": fitness}
        ranked = self._ranking.order(key, candidates)
        ranked = ranked[torch.argsort(ids[ranked], stable=True)]
        sorted_ids = ids[ranked]
        first = torch.ones_like(sorted_ids, dtype=torch.bool)
        first[1:] = sorted_ids[1:] != sorted_ids[:-1]
        winners = ranked[first]
        winner_ids = sorted_ids[first]  # ascending

        storage = self._storage
        exists, found_slots, insert_at = storage.find(winner_ids)
        challengers, old_slots = winners[exists], found_slots[exists]
        incumbents = {"grasp": storage.column("grasp")[old_slots], "fitness": storage.column("fitness")[old_slots]}
        better = self._ranking.beats({"grasp": grasp[challengers], "fitness": fitness[challengers]}, incumbents)
        improved_rows, improved_slots = challengers[better], old_slots[better]

        new_rows, new_ids = winners[~exists], winner_ids[~exists]
        new_slots = storage.reserve(new_rows.numel())
        rows = torch.cat([improved_rows, new_rows])
        slots = torch.cat([improved_slots, new_slots])
        values: dict[str, torch.Tensor | int] = {
            "genotype": genotypes[rows], "fitness": fitness[rows], "grasp": grasp[rows], "generation": generation,
        }  # fmt: skip
        values.update({name: tensor[rows] for name, tensor in payload.items()})
        storage.write(slots, values)
        if new_rows.numel():
            storage.index_new(new_ids, new_slots, insert_at[~exists])
        status[improved_rows] = AddStatus.IMPROVED
        status[new_rows] = AddStatus.NEW
        return status

    def _check_payload(
        self, n: int, trajectories: torch.Tensor | None, extra: Mapping[str, torch.Tensor] | None
    ) -> dict[str, torch.Tensor]:
        """Checks the trajectories and extras against the declared fields; returns them by field name."""
        payload = {}
        if self._trajectory_shape is None:
            if trajectories is not None:
                raise QDInputError("this archive stores no trajectories (trajectory_shape=None): pass none")
        else:
            if trajectories is None:
                raise QDInputError(
                    f"this archive stores trajectories of shape {list(self._trajectory_shape)}: pass them"
                )
            trajectories = self._check_rows(trajectories, name="trajectories", n=n, kind="float")
            if tuple(trajectories.shape[1:]) != self._trajectory_shape:
                want = ", ".join(map(str, self._trajectory_shape))
                raise QDInputError(f"trajectories must have shape [N, {want}], got {list(trajectories.shape)}")
            payload["trajectory"] = trajectories.to(torch.float32)
        extra = dict(extra or {})
        if set(extra) != set(self._extra_fields):
            raise QDInputError(
                f"extra must hold exactly the declared fields {sorted(self._extra_fields)}, got {sorted(extra)}"
            )
        for name, (shape, dtype) in self._extra_fields.items():
            values = self._check_rows(extra[name], name=f"extra[{name!r}]", n=n)
            if tuple(values.shape[1:]) != shape or values.dtype != dtype:
                raise QDInputError(
                    f"extra[{name!r}] must be [N, {', '.join(map(str, shape))}] {dtype}, got {list(values.shape)} "
                    f"{values.dtype}"
                )
            payload[name] = values
        return payload

    def _check_rows(self, value: object, *, name: str, n: int, kind: str | None = None) -> torch.Tensor:
        """Checks a ``[n, ...]`` per-individual tensor (NaN allowed) and moves it to the archive's device."""
        value = _as_tensor(value, name)
        if kind is None:
            kind = "float" if torch.is_floating_point(value) else "bool" if value.dtype == torch.bool else "int"
        shape = (n, *([None] * max(value.ndim - 1, 0)))
        return check_tensor(value, name=name, shape=shape, kind=kind, device=self._device, finite=False)

    # ------------------------------------------------------------------ queries

    def _gather(self, slots: torch.Tensor) -> Elites:
        rows = self._storage.gather(slots)
        fitness, grasp, cell_id = rows["fitness"], rows["grasp"], rows["cell_id"]
        return Elites(
            cell_index=self._unravel(cell_id),
            cell_id=cell_id,
            genotype=rows["genotype"],
            fitness=fitness,
            grasp=grasp,
            success=grasp & (fitness >= SUCCESS_THRESHOLD),
            generation=rows["generation"],
            trajectory=rows.get("trajectory"),
            extra={name: rows[name] for name in self._extra_fields},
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
        if self.num_elites == 0:
            raise QDInputError("cannot sample elites from an empty archive")
        rows = torch.randint(self.num_elites, (n,), generator=generator, device=generator.device).to(self._device)
        return self._gather(self._storage.sorted_slots[rows])

    def ranking(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """``[num_elites]`` int64 rows of :attr:`elites`, best first by the ranking key.

        Equal elites are in ascending cell id order, or, with ``generator``, in a random order
        drawn from it (so that ties do not always favour the same region of the grid).
        """
        slots = self._storage.sorted_slots
        key = {"grasp": self._storage.column("grasp")[slots], "fitness": self._storage.column("fitness")[slots]}
        if generator is None:
            start = torch.arange(slots.numel(), device=self._device)
        else:
            start = torch.randperm(slots.numel(), generator=generator, device=generator.device).to(self._device)
        return self._ranking.order(key, start)

    def best(self, k: int) -> Elites:
        """The ``min(k, num_elites)`` best elites in :meth:`ranking` order.

        Raises:
            QDInputError: ``k < 0``.
        """
        check_int(k, name="k", minimum=0)
        return self._gather(self._storage.sorted_slots[self.ranking()[:k]])

    def stats(self) -> ArchiveStats:
        """Statistics of the current elites (see :class:`ArchiveStats` for what counts)."""
        fitness = self._storage.column("fitness")
        grasp_fitness = fitness[self._storage.column("grasp")]
        num_grasps = int(grasp_fitness.numel())
        coverage = num_grasps / self.num_cells
        return ArchiveStats(
            num_cells=self.num_cells,
            num_elites=self.num_elites,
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
        columns: dict[str, object] = {
            "cell_x": index[:, 0],
            "cell_y": index[:, 1],
            "cell_z": index[:, 2],
            "cell_id": elites.cell_id.cpu().numpy(),
        }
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
        ``require_grasp`` bool, ``ranking`` list of field names, ``schema_fixed`` (always True),
        ``has_trajectory`` bool, ``trajectory_shape`` list of ints or ``None``, and ``elites``:
        ``cell_id [n]`` int64, ``genotype [n, 7]`` float32, ``fitness [n]`` float32, ``grasp [n]``
        bool, ``generation [n]`` int64, ``trajectory [n, *trajectory_shape]`` float32 (if
        stored) and ``extra`` {name: ``[n, ...]``}, rows in storage order (that of first
        filling; zero-row tensors still carry the extras' shapes and dtypes).
        """
        rows = self._storage.rows()
        return {
            "format": ARCHIVE_FORMAT,
            "version": ARCHIVE_FORMAT_VERSION,
            "low": self._low.cpu().clone(),
            "high": self._high.cpu().clone(),
            "cell_size": self._cell_size,
            "dims": list(self._dims),
            "require_grasp": self._require_grasp,
            "ranking": list(self._ranking.fields),
            "schema_fixed": True,
            "has_trajectory": self._trajectory_shape is not None,
            "trajectory_shape": list(self._trajectory_shape) if self._trajectory_shape is not None else None,
            "elites": {
                **{name: rows[name] for name in ("cell_id", *_CORE_FIELDS)},
                **({"trajectory": rows["trajectory"]} if "trajectory" in rows else {}),
                "extra": {name: rows[name] for name in self._extra_fields},
            },
        }

    @classmethod
    def from_state_dict(cls, state: Mapping, *, device: torch.device | str = "cpu") -> GridArchive:
        """Rebuilds an archive from :meth:`state_dict` output (also of archives saved before the
        fields were declared at construction, whose first batch fixed them), checking that its
        content could come from evaluations (:func:`_check_saved_rows`).

        Raises:
            QDInputError: not an archive state of a supported version, or inconsistent content
                (the message names the field and the first bad row).
        """
        if not isinstance(state, Mapping) or state.get("format") != ARCHIVE_FORMAT:
            raise QDInputError(f"not a {ARCHIVE_FORMAT} state")
        if state.get("version") != ARCHIVE_FORMAT_VERSION:
            raise QDInputError(
                f"unsupported archive format version {state.get('version')!r} (this code reads "
                f"{ARCHIVE_FORMAT_VERSION})"
            )
        elites = state["elites"]
        archive = cls(
            low=state["low"], high=state["high"], cell_size=state["cell_size"], device=device,
            trajectory_shape=state["trajectory_shape"] if state["has_trajectory"] else None,
            extra_fields={name: (tuple(v.shape[1:]), v.dtype) for name, v in elites["extra"].items()},
            ranking=RankingKey(tuple(state.get("ranking", GRASP_THEN_FITNESS.fields))),
            require_grasp=state["require_grasp"],
        )  # fmt: skip
        if list(archive.dims) != list(state["dims"]):
            raise QDInputError(f"archive dims {list(archive.dims)} differ from the saved {state['dims']}")
        rows = {name: value for name, value in elites.items() if name != "extra"}
        rows.update(elites["extra"])
        try:
            archive._storage.load_rows(rows)
        except ValueError as e:
            raise QDInputError(f"saved archive: {e}") from e
        _check_saved_rows(rows, archive.num_cells)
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
                state that lacks a field, is inconsistent or holds values no evaluation gives
                (the message names the file and the field).
        """
        from qdtraj_maniskill.core.safe_load import CorruptFileError, load_torch_file

        state = load_torch_file(path, what="qdtraj archive")
        try:
            return cls.from_state_dict(state, device=device)
        except KeyError as error:
            raise CorruptFileError(f"{path}: not a complete qdtraj archive: missing field {error}") from None
        except (QDInputError, TypeError, ValueError) as error:
            raise CorruptFileError(f"{path}: not a valid qdtraj archive: {error}") from None


def _check_saved_rows(rows: Mapping[str, torch.Tensor], num_cells: int) -> None:
    """Checks that saved elites could come from evaluations: finite genotypes with unit
    quaternions, fitness in [0, 1] and 0 without a grasp (what an evaluation gives), cells inside
    the grid, generations >= 0. Shapes and dtypes are the storage's to check.

    Raises:
        QDInputError: ``elites.<field>: row <i> ...`` for the first bad row of the first bad field.
    """
    genotype, fitness, grasp = rows["genotype"], rows["fitness"], rows["grasp"]

    def refuse(field: str, bad: torch.Tensor, what: str) -> None:
        if bool(bad.any()):
            row = int(bad.nonzero()[0])
            count = int(bad.sum())
            more = f" ({count} such rows)" if count > 1 else ""
            raise QDInputError(f"elites.{field}: row {row} {what(row)}{more}")

    refuse("genotype", ~torch.isfinite(genotype).all(dim=1), lambda row: "is not finite")
    norms = genotype[:, 3:].double().norm(dim=1)
    off_unit = (norms - 1).abs() > GENOTYPE_QUATERNION_NORM_TOLERANCE
    refuse("genotype", off_unit, lambda row: f"has a quaternion of norm {float(norms[row]):.4g}, not 1")
    refuse("fitness", ~((fitness >= 0) & (fitness <= 1)), lambda row: f"is {float(fitness[row])!r}, outside [0, 1]")
    without_grasp = ~grasp & (fitness > 0)
    explained = "without a grasp (an evaluation without one scores 0)"
    refuse("grasp", without_grasp, lambda row: f"has fitness {float(fitness[row]):.3g} {explained}")
    cell_id = rows["cell_id"]
    outside = (cell_id < 0) | (cell_id >= num_cells)
    refuse("cell_id", outside, lambda row: f"is {int(cell_id[row])}, outside the grid's {num_cells} cells")
    generation = rows["generation"]
    refuse("generation", generation < 0, lambda row: f"is {int(generation[row])}, below 0")


def _check_extra_fields(extra_fields: Mapping[str, FieldSpec]) -> dict[str, FieldSpec]:
    checked = {}
    for name, spec in extra_fields.items():
        if not isinstance(name, str) or name in _RESERVED_NAMES:
            raise QDInputError(f"extra field names must be strings other than {sorted(_RESERVED_NAMES)}, got {name!r}")
        try:
            shape, dtype = spec
            shape = tuple(check_int(size, name=f"extra_fields[{name!r}] shape entries", minimum=0) for size in shape)
        except (TypeError, ValueError):
            raise QDInputError(f"extra_fields[{name!r}] must be (shape, torch.dtype), got {spec!r}") from None
        if not isinstance(dtype, torch.dtype):
            raise QDInputError(f"extra_fields[{name!r}] must be (shape, torch.dtype), got {spec!r}")
        checked[name] = (shape, dtype)
    return checked


def _as_tensor(value: object, name: str) -> torch.Tensor:
    if not isinstance(value, torch.Tensor):
        raise QDInputError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
    return value
