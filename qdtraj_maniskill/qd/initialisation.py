"""Fresh random genotypes: the first population, and the random part of every later one."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import torch

from qdtraj_maniskill.core.genotypes import random_genotypes
from qdtraj_maniskill.core.validation import check_int, check_region
from qdtraj_maniskill.qd.settings import DEFAULT_SAMPLER, ORIENTATIONS, SAMPLERS, check_orientation, check_sampler

__all__ = [
    "DEFAULT_SAMPLER",
    "ORIENTATIONS",
    "SAMPLERS",
    "GenotypeSampler",
    "UniformSampler",
    "check_orientation",
    "check_sampler",
    "initial_population",
]
"""The sampler names and their check live in :mod:`qdtraj_maniskill.qd.settings` (no torch); here too."""


class GenotypeSampler(Protocol):
    """Draws fresh genotypes (the first population, and the random part of every later one)."""

    name: str

    def sample(self, n: int, *, generator: torch.Generator) -> torch.Tensor:
        """``[n, 7]`` float32 genotypes inside the search region; randomness only from ``generator``."""
        ...


def initial_population(
    n: int,
    *,
    low: torch.Tensor,
    high: torch.Tensor,
    generator: torch.Generator,
    orientation: str = "uniform",
) -> torch.Tensor:
    """``n`` genotypes with positions uniform in the region and random orientations.

    Positions are drawn in ``[low, high)``, so every one of them falls inside a ``GridArchive``
    built on the same region.

    Args:
        n: number of genotypes, ``>= 0``.
        low, high: ``[3]`` corners of the search region (object frame, metres).
        generator: the source of randomness (CPU generator for CPU corners).
        orientation: one of :data:`ORIENTATIONS`.

    Returns:
        ``[n, 7]`` float32 genotypes (x, y, z, qw, qx, qy, qz), unit quaternions with ``qw >= 0``
        for ``"uniform"``.

    Raises:
        QDInputError: ``n < 0``, invalid region or orientation.
    """
    check_int(n, name="n", minimum=0)
    low, high = check_region(low, high, device=generator.device)
    genotypes = random_genotypes(n, low, high, generator=generator, orientation=check_orientation(orientation))
    # torch.rand is in [0, 1), but low + (high - low) * u can round up to high in float32.
    genotypes[:, :3] = torch.minimum(genotypes[:, :3], torch.nextafter(high, low))
    return genotypes


@dataclass(frozen=True, kw_only=True)
class UniformSampler:
    """The paper's sampler: :func:`initial_population` in ``[low, high)``.

    Raises:
        QDInputError: invalid region or orientation (at construction).
    """

    name: ClassVar[str] = "uniform"

    low: torch.Tensor
    high: torch.Tensor
    orientation: str = "uniform"

    def __post_init__(self) -> None:
        low, high = check_region(self.low, self.high)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        check_orientation(self.orientation)

    def sample(self, n: int, *, generator: torch.Generator) -> torch.Tensor:
        """See :func:`initial_population`."""
        return initial_population(n, low=self.low, high=self.high, generator=generator, orientation=self.orientation)
