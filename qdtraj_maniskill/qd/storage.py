"""Sparse storage of an archive's elites: one row per filled cell, keyed by its flat cell id.

A grid of 1 cm cells over a 60 cm cube has 216,000 cells and a run fills a few thousand, so
rows are kept densely, one per filled cell, in order of first filling (a row never moves),
and a sorted index of the filled cell ids finds them. Every field is one tensor of
``[capacity, *shape]`` rows that doubles when full.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

MIN_CAPACITY = 16
"""Rows allocated at first; the capacity doubles whenever it is full."""

FieldSpec = tuple[tuple[int, ...], torch.dtype]
"""A stored field's per-row shape and dtype, e.g. ``((49, 7), torch.float32)``."""


class CellStorage:
    """Rows of named tensors, at most one row per cell id.

    Args:
        fields: the stored fields, name -> :data:`FieldSpec`, declared once; ``cell_id`` is
            added (``[]`` int64).
        device: where every tensor lives.
    """

    def __init__(self, fields: Mapping[str, FieldSpec], *, device: torch.device | str = "cpu") -> None:
        self._device = torch.device(device)
        self._fields: dict[str, FieldSpec] = {
            "cell_id": ((), torch.int64),
            **{n: (tuple(s), d) for n, (s, d) in fields.items()},
        }
        self._size = 0
        self._capacity = 0
        self._columns: dict[str, torch.Tensor] = {}
        self._sorted_ids = torch.empty(0, dtype=torch.int64, device=self._device)
        self._sorted_slots = torch.empty(0, dtype=torch.int64, device=self._device)
        self._grow(0)

    @property
    def fields(self) -> dict[str, FieldSpec]:
        """Every stored field (``cell_id`` included) by name."""
        return dict(self._fields)

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def capacity(self) -> int:
        """Rows allocated per field (the row count rounded up to a power of two, >= 16)."""
        return self._capacity

    @property
    def storage_bytes(self) -> int:
        """Bytes held by the field tensors and the index."""
        tensors = [*self._columns.values(), self._sorted_ids, self._sorted_slots]
        return sum(t.numel() * t.element_size() for t in tensors)

    def __len__(self) -> int:
        return self._size

    @property
    def sorted_ids(self) -> torch.Tensor:
        """``[n]`` int64 filled cell ids, ascending (a view: do not modify)."""
        return self._sorted_ids

    @property
    def sorted_slots(self) -> torch.Tensor:
        """``[n]`` int64 row of each id of :attr:`sorted_ids` (a view: do not modify)."""
        return self._sorted_slots

    def column(self, name: str) -> torch.Tensor:
        """``[n, *shape]`` the field's filled rows, in row order (a view: do not modify)."""
        return self._columns[name][: self._size]

    def find(self, cell_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Looks up ascending, distinct cell ids.

        Returns:
            ``(exists, slots, insert_at)``, each ``[k]``: whether the cell is filled, its row
            (meaningful where it exists), and where it would go in :attr:`sorted_ids`.
        """
        insert_at = torch.searchsorted(self._sorted_ids, cell_ids)
        if self._size == 0:
            return torch.zeros_like(cell_ids, dtype=torch.bool), insert_at, insert_at
        clamped = insert_at.clamp(max=self._size - 1)
        return self._sorted_ids[clamped] == cell_ids, self._sorted_slots[clamped], insert_at

    def reserve(self, count: int) -> torch.Tensor:
        """Grows the storage for ``count`` new rows and returns their slots (filled by :meth:`write`
        and :meth:`index_new`)."""
        slots = torch.arange(self._size, self._size + count, device=self._device)
        self._grow(self._size + count)
        return slots

    def write(self, slots: torch.Tensor, values: Mapping[str, torch.Tensor | int | float]) -> None:
        """Writes ``values[name]`` (``[k, *shape]`` or a scalar) into rows ``slots`` of each named field."""
        for name, value in values.items():
            self._columns[name][slots] = value

    def index_new(self, cell_ids: torch.Tensor, slots: torch.Tensor, insert_at: torch.Tensor) -> None:
        """Adds ascending cell ids absent from the index (``insert_at`` from :meth:`find`) whose
        rows ``slots`` came from :meth:`reserve`, merging in O(n + k)."""
        self._columns["cell_id"][slots] = cell_ids
        total = self._size + cell_ids.numel()
        # insert_at[j] counts old ids below cell_ids[j]; j new ids precede it as well.
        final = insert_at + torch.arange(cell_ids.numel(), device=self._device)
        is_new = torch.zeros(total, dtype=torch.bool, device=self._device)
        is_new[final] = True
        ids = torch.empty(total, dtype=torch.int64, device=self._device)
        order = torch.empty(total, dtype=torch.int64, device=self._device)
        ids[final], order[final] = cell_ids, slots
        ids[~is_new], order[~is_new] = self._sorted_ids, self._sorted_slots
        self._sorted_ids, self._sorted_slots = ids, order
        self._size = total

    def gather(self, slots: torch.Tensor) -> dict[str, torch.Tensor]:
        """Fresh ``[k, *shape]`` tensors of every field at rows ``slots``."""
        return {name: column[slots] for name, column in self._columns.items()}

    def rows(self) -> dict[str, torch.Tensor]:
        """Every field's filled rows as CPU copies, in row order (for saving)."""
        return {name: column[: self._size].cpu().clone() for name, column in self._columns.items()}

    def load_rows(self, rows: Mapping[str, torch.Tensor]) -> None:
        """Replaces the content with saved :meth:`rows` (every field, ``[n, *shape]`` each).

        Raises:
            ValueError: a field is missing, has the wrong shape or dtype, or two rows share a cell.
        """
        n = int(rows["cell_id"].shape[0]) if "cell_id" in rows else 0
        for name, (shape, dtype) in self._fields.items():
            if name not in rows or tuple(rows[name].shape) != (n, *shape) or rows[name].dtype != dtype:
                got = (list(rows[name].shape), rows[name].dtype) if name in rows else "nothing"
                raise ValueError(f"saved field {name!r} must be [{n}, {', '.join(map(str, shape))}] {dtype}, got {got}")
        self._size = 0
        self._grow(n)
        for name in self._fields:
            self._columns[name][:n] = rows[name].to(self._device)
        self._size = n
        self._sorted_ids, self._sorted_slots = torch.sort(self._columns["cell_id"][:n])
        if n > 1 and not bool((self._sorted_ids[1:] != self._sorted_ids[:-1]).all()):
            raise ValueError("two saved rows hold the same cell")

    def _grow(self, needed: int) -> None:
        if needed <= self._capacity and self._columns:
            return
        capacity = self._capacity
        if needed > capacity:
            capacity = max(MIN_CAPACITY, capacity)
            while capacity < needed:
                capacity *= 2
        columns = {}
        for name, (shape, dtype) in self._fields.items():
            # Rows past the size are never read, so they need no initialisation.
            column = torch.empty((capacity, *shape), dtype=dtype, device=self._device)
            if name in self._columns and self._size:
                column[: self._size] = self._columns[name][: self._size]
            columns[name] = column
        self._columns, self._capacity = columns, capacity
