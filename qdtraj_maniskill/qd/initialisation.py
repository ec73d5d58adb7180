"""Fresh random genotypes: the first population, and the random part of every later one."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import torch

from qdtraj_maniskill.genotypes import random_genotypes
from qdtraj_maniskill.validation import check_choice, check_int, check_region

ORIENTATIONS = ("uniform", "box")
"""``uniform``: uniform on SO(3). ``box``: the paper's genotype, uniform in [-1, 1]^4 then normalised
(not uniform on SO(3): it over-samples orientations near the cube's diagonals)."""


SAMPLERS = ("uniform", "surface")
"""Where fresh genotypes come from. ``uniform``: the paper's, positions uniform in the search
region (:class:`UniformSampler`). ``surface``: grasp candidates that straddle the moving link's
collision surface, varied by the mutation (:class:`~qdtraj_maniskill.qd.surface_sampling.SurfaceSampler`)."""
DEFAULT_SAMPLER = "surface"
"""What ``qdtraj run``, ``suite`` and ``inspect`` draw fresh genotypes with: on the box's door
(Gamma_1) it finds 1,044 successful trajectories in 6,400 evaluations against the paper's
``uniform`` 290, and more on the PartNet suites (README, "Where the search looks"). ``qdtraj
study`` keeps ``uniform`` to compare with the paper's Table I."""


class GenotypeSampler(Protocol):
    """Draws fresh genotypes (the first population, and the random part of every later one)."""

    name: str

    def sample(self, n: int, *, generator: torch.Generator) -> torch.Tensor:
        """``[n, 7]`` float32 genotypes inside the search region; randomness only from ``generator``."""
        ...


def check_sampler(sampler: object) -> str:
    """Returns ``sampler`` if it names one of :data:`SAMPLERS`.

    Raises:
        QDInputError: any other value.
    """
    return check_choice(sampler, SAMPLERS, name="sampler")


def check_orientation(orientation: object) -> str:
    """Returns ``orientation`` if it names a sampling of :data:`ORIENTATIONS`.

    Raises:
        QDInputError: any other value.
    """
    return check_choice(orientation, ORIENTATIONS, name="orientation")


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
