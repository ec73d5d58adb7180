"""Local competition between elites as a declared key: a lexicographic order over stored fields."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class RankingKey:
    """A lexicographic order over stored per-elite fields, each compared larger-is-better.

    One elite beats another when it is larger on the first field, or equal on it and larger on
    the second, and so on; fully equal elites keep their earlier order (a newcomer must be
    strictly better to replace an elite; inside a batch the lowest index wins).

    Attributes:
        fields: names of scalar fields of the archive (``"grasp"``, ``"fitness"``), most
            significant first.
    """

    fields: tuple[str, ...]

    def order(self, values: Mapping[str, torch.Tensor], start: torch.Tensor) -> torch.Tensor:
        """Reorders the row indices ``start`` best first; ties keep their order in ``start``.

        Args:
            values: ``[n]`` tensors by field name.
            start: ``[k]`` int64 rows into ``values``.
        """
        order = start
        for name in reversed(self.fields):
            key = values[name][order]
            order = order[
                torch.argsort(key.to(torch.uint8) if key.dtype == torch.bool else key, descending=True, stable=True)
            ]
        return order

    def beats(self, new: Mapping[str, torch.Tensor], old: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``[k]`` bool: row ``i`` of ``new`` is strictly better than row ``i`` of ``old``."""
        better: torch.Tensor | None = None
        tied: torch.Tensor | None = None
        for name in self.fields:
            a, b = new[name], old[name]
            if a.dtype == torch.bool:
                a, b = a.to(torch.uint8), b.to(torch.uint8)
            wins = a > b if tied is None else tied & (a > b)
            better = wins if better is None else better | wins
            tied = (a == b) if tied is None else tied & (a == b)
        return better


GRASP_THEN_FITNESS = RankingKey(("grasp", "fitness"))
"""The paper's local competition: a grasp beats no grasp, then the higher fitness wins."""
