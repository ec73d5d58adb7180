"""How each generation's population is formed from the archive: the paper's grasp strategies
(its three, with two readings of one).

The paper (Sec. III-B step 3, Sec. IV-B) and how each strategy here reads it:

* ``explore`` (QDTraj, "MAP-Elites Explore"): "we fill the new population of individuals by
  selecting half of the genotypes from the highest performing MAP-Elites cells, and half
  randomly", and the ablation credits its lead to "cloning and evolving successful individuals
  across multiple parallel environments". Parents are the grasping elites ranked by fitness
  (so successful elites come first), the best ``n_parents`` of them; when the archive holds
  fewer grasping elites than ``n_parents``, the ranked list is cycled, so each elite is cloned
  about ``n_parents / n_grasping`` times and the best ones get the extra copies. With the
  paper's 10,000 environments per generation the archive never holds 5,000 grasps, so cloning
  is the regime the paper ran in.
* ``success`` and ``success_unsolved`` are two readings of "MAP-Elites Success": "similar to
  MAP-Elites Explore, but without cloning successful individuals". The sentence does not say
  which parents replace the cloned successes, so both readings are here, each selectable:

  - ``success`` (reading "no success is cloned more than once"): each successful elite
    (``fitness >= SUCCESS_THRESHOLD``) is a parent at most once, best first, up to
    ``n_parents``; the rest of the population is random. Grasping elites that are not
    successes are not parents (QD-Grasp's "ME-scs").
  - ``success_unsolved`` (reading "successful individuals are not cloned at all"): parents are
    the grasping elites that are *not* successes, ranked by fitness and cycled to
    ``n_parents`` exactly as ``explore``'s; successful elites are never parents. The strategy
    keeps trying to turn partial grasps into successes and never exploits the successful
    region, which the paper's ablation credits for Explore's lead.
* ``random`` ("Random Search": "individuals are randomly sampled at each generation, without
  selection or mutation"): the whole population is random; the archive is not read.

``n_parents = floor(batch_size * parent_fraction)`` (three quarters by default, the paper's half in
``qdtraj study``). Elites of equal fitness
(many successes reach 1.0) are ranked in a random order drawn from the generator, so that ties
do not always favour the same region of the grid. An empty archive, or one with no eligible
elite (grasping for ``explore``, successful for ``success``, grasping but not successful for
``success_unsolved``), gives an all-random population: the first generation is the paper's
uniform initialisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol

import torch

from qdtraj_maniskill.core.validation import QDInputError, check_choice, check_int, check_number, check_region
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.initialisation import GenotypeSampler, UniformSampler
from qdtraj_maniskill.qd.settings import DEFAULT_PARENT_FRACTION, SELECTIONS, check_orientation


@dataclass(frozen=True)
class Selection:
    """A new population before mutation, parents first.

    Attributes:
        genotypes: ``[B, 7]`` float32; parent rows are copies of elites, the others fresh samples.
        is_parent: ``[B]`` bool, rows to mutate (copies of elites).
        parent_cell_id: ``[B]`` int64 flat cell id of each row's parent, ``-1`` for fresh rows.
    """

    genotypes: torch.Tensor
    is_parent: torch.Tensor
    parent_cell_id: torch.Tensor

    @property
    def num_parents(self) -> int:
        return int(self.is_parent.sum())


class SelectionStrategy(Protocol):
    """Forms a population of ``batch_size`` genotypes from an archive."""

    name: str

    def select(self, archive: GridArchive, batch_size: int, *, generator: torch.Generator) -> Selection:
        """Returns the new population; randomness only from ``generator``."""
        ...


@dataclass(frozen=True, kw_only=True)
class _RegionSampling:
    """Shared settings: where fresh genotypes are drawn. ``sampler`` draws them when given;
    otherwise they are uniform in ``[low, high)`` with ``orientation`` (the paper's
    :class:`~qdtraj_maniskill.qd.initialisation.UniformSampler`)."""

    low: torch.Tensor
    high: torch.Tensor
    orientation: str = "uniform"
    sampler: GenotypeSampler | None = None

    def __post_init__(self) -> None:
        low, high = check_region(self.low, self.high)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        check_orientation(self.orientation)
        if self.sampler is None:
            object.__setattr__(self, "sampler", UniformSampler(low=low, high=high, orientation=self.orientation))
        elif not callable(getattr(self.sampler, "sample", None)):
            raise QDInputError(
                f"sampler must have a sample(n, generator=...) method, got {type(self.sampler).__name__}"
            )

    def _compose(
        self, parents: torch.Tensor, parent_cell_id: torch.Tensor, batch_size: int, generator: torch.Generator
    ) -> Selection:
        device = generator.device
        fresh = self.sampler.sample(batch_size - parents.shape[0], generator=generator)
        is_parent = torch.zeros(batch_size, dtype=torch.bool, device=device)
        is_parent[: parents.shape[0]] = True
        cell_id = torch.full((batch_size,), -1, dtype=torch.int64, device=device)
        cell_id[: parents.shape[0]] = parent_cell_id.to(device)
        return Selection(genotypes=torch.cat([parents.to(device), fresh]), is_parent=is_parent, parent_cell_id=cell_id)


@dataclass(frozen=True, kw_only=True)
class _ArchiveSampling(_RegionSampling):
    parent_fraction: float = DEFAULT_PARENT_FRACTION

    def __post_init__(self) -> None:
        super().__post_init__()
        fraction = check_number(self.parent_fraction, name="parent_fraction", minimum=0.0, maximum=1.0)
        object.__setattr__(self, "parent_fraction", fraction)

    def _num_parents(self, batch_size: int) -> int:
        return math.floor(batch_size * self.parent_fraction)


@dataclass(frozen=True, kw_only=True)
class ExploreSelection(_ArchiveSampling):
    """QDTraj's selection: the best grasping elites, cloned as often as needed (module docstring)."""

    name: ClassVar[str] = "explore"

    def select(self, archive: GridArchive, batch_size: int, *, generator: torch.Generator) -> Selection:
        """See :class:`SelectionStrategy`; the module docstring says how parents are chosen.

        Raises:
            QDInputError: ``batch_size < 1``.
        """
        _check_batch_size(batch_size)
        elites = archive.elites
        rows = _cycled(_ranked(archive, elites.grasp, generator), self._num_parents(batch_size))
        return self._compose(elites.genotype[rows], elites.cell_id[rows], batch_size, generator)


@dataclass(frozen=True, kw_only=True)
class SuccessSelection(_ArchiveSampling):
    """The "MAP-Elites Success" ablation: each successful elite at most once (module docstring)."""

    name: ClassVar[str] = "success"

    def select(self, archive: GridArchive, batch_size: int, *, generator: torch.Generator) -> Selection:
        """See :class:`SelectionStrategy`; the module docstring says how parents are chosen.

        Raises:
            QDInputError: ``batch_size < 1``.
        """
        _check_batch_size(batch_size)
        elites = archive.elites
        rows = _ranked(archive, elites.success, generator)[: self._num_parents(batch_size)]
        return self._compose(elites.genotype[rows], elites.cell_id[rows], batch_size, generator)


@dataclass(frozen=True, kw_only=True)
class SuccessUnsolvedSelection(_ArchiveSampling):
    """ "MAP-Elites Success" read as "successful individuals are never parents": the best grasping
    elites that are not successes, cycled like explore's (module docstring)."""

    name: ClassVar[str] = "success_unsolved"

    def select(self, archive: GridArchive, batch_size: int, *, generator: torch.Generator) -> Selection:
        """See :class:`SelectionStrategy`; the module docstring says how parents are chosen.

        Raises:
            QDInputError: ``batch_size < 1``.
        """
        _check_batch_size(batch_size)
        elites = archive.elites
        rows = _cycled(_ranked(archive, elites.grasp & ~elites.success, generator), self._num_parents(batch_size))
        return self._compose(elites.genotype[rows], elites.cell_id[rows], batch_size, generator)


@dataclass(frozen=True, kw_only=True)
class RandomSelection(_RegionSampling):
    """The "Random Search" baseline: fresh genotypes only; the archive is ignored."""

    name: ClassVar[str] = "random"

    def select(self, archive: GridArchive, batch_size: int, *, generator: torch.Generator) -> Selection:
        """See :class:`SelectionStrategy`; ``archive`` is not read.

        Raises:
            QDInputError: ``batch_size < 1``.
        """
        _check_batch_size(batch_size)
        device = generator.device
        return self._compose(
            torch.empty(0, 7, device=device), torch.empty(0, dtype=torch.int64, device=device), batch_size, generator
        )


def make_selection(
    name: str,
    *,
    low: torch.Tensor,
    high: torch.Tensor,
    orientation: str = "uniform",
    parent_fraction: float = DEFAULT_PARENT_FRACTION,
    sampler: GenotypeSampler | None = None,
) -> SelectionStrategy:
    """The strategy called ``name`` (one of :data:`SELECTIONS`).

    Args:
        name: ``"explore"``, ``"success"``, ``"success_unsolved"`` or ``"random"``.
        low, high: ``[3]`` corners of the search region, for fresh samples.
        orientation: how fresh orientations are drawn (``"uniform"`` or ``"box"``) by the
            default uniform sampler.
        parent_fraction: share of the population taken from the archive (ignored by ``random``).
        sampler: draws the fresh genotypes (e.g. a ``SurfaceSampler``); ``None``: uniform in
            the region with ``orientation``.

    Raises:
        QDInputError: unknown name or invalid settings.
    """
    check_choice(name, SELECTIONS, name="selection")
    shared = {"low": low, "high": high, "orientation": orientation, "sampler": sampler}
    if name == "random":
        return RandomSelection(**shared)
    strategies = {
        "explore": ExploreSelection,
        "success": SuccessSelection,
        "success_unsolved": SuccessUnsolvedSelection,
    }
    return strategies[name](**shared, parent_fraction=parent_fraction)


def _ranked(archive: GridArchive, eligible: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Rows of ``archive.elites`` where ``eligible``, best first by the archive's ranking key,
    equal elites in a random order drawn from ``generator``."""
    ranking = archive.ranking(generator)
    return ranking[eligible[ranking]]


def _cycled(pool: torch.Tensor, num_parents: int) -> torch.Tensor:
    """``num_parents`` rows of ``pool`` in its order, repeated from the start as often as needed;
    none when ``pool`` is empty."""
    count = num_parents if pool.numel() else 0
    return pool[torch.arange(count, device=pool.device) % max(pool.numel(), 1)]


def _check_batch_size(batch_size: object) -> None:
    check_int(batch_size, name="batch_size", minimum=1)
