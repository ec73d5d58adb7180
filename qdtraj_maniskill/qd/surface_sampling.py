"""Fresh genotypes that straddle the moving link's surface: grasp candidates, varied.

The paper draws start positions uniformly in the moving link's box (plus a margin) with random
orientations, so most fresh genotypes start in the air, in collision, or facing away from the
part, and rarely grasp. :class:`SurfaceSampler`
draws them from the evaluator's ``grasp_candidates()`` instead: poses computed from the link's
collision geometry with the open fingers on both sides of a thin part of it (an edge, a rim, a
handle, a panel) and no part of the gripper inside the object; each drawn candidate is varied by
the search's own bounded mutation (:class:`~qdtraj_maniskill.qd.mutation.Mutation`), so fresh
genotypes cover the neighbourhood of the candidates rather than repeat them. Many more of such
genotypes grasp and succeed than uniform ones (docs/results/design_measurements.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from qdtraj_maniskill.core.genotypes import GenotypeError, validate_genotypes
from qdtraj_maniskill.core.validation import QDInputError, check_int
from qdtraj_maniskill.qd.mutation import DEFAULT_MAX_ROTATION_DEG, DEFAULT_POSITION_STEP, Mutation


@dataclass(frozen=True, kw_only=True)
class SurfaceSampler:
    """Genotypes drawn uniformly from grasp candidates, then mutated (module docstring).

    Attributes:
        candidates: ``[G, 7]`` start poses (object frame), ``G >= 1``, unit quaternions.
        low, high: ``[3]`` corners of the search region; positions end in ``[low, high)``
            (the mutation clips them), so every genotype falls inside the archive's grid.
        position_step: metres, the mutation's per-axis position noise half-width.
        max_rotation_deg: degrees, the mutation's largest rotation.

    Raises:
        QDInputError: no candidate, candidates that are not valid genotypes, an invalid region
            or mutation scale (at construction).
    """

    name: ClassVar[str] = "surface"

    candidates: torch.Tensor
    low: torch.Tensor
    high: torch.Tensor
    position_step: float = DEFAULT_POSITION_STEP
    max_rotation_deg: float = DEFAULT_MAX_ROTATION_DEG

    def __post_init__(self) -> None:
        # The mutation checks the region and the scales; the sampler keeps its checked corners.
        mutation = Mutation(
            low=self.low, high=self.high, position_step=self.position_step, max_rotation_deg=self.max_rotation_deg
        )
        low = mutation.low
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", mutation.high)
        if not isinstance(self.candidates, torch.Tensor):
            raise QDInputError(
                f"candidates must be a torch.Tensor of shape [G, 7], got {type(self.candidates).__name__}"
            )
        try:
            candidates = validate_genotypes(self.candidates.detach().cpu(), name="candidates")
        except GenotypeError as error:
            raise QDInputError(str(error)) from None
        if candidates.shape[0] == 0:
            raise QDInputError(
                "candidates is empty: the moving link offers no grasp candidate, use the uniform sampler"
            )
        object.__setattr__(self, "candidates", candidates.to(low.device))
        object.__setattr__(self, "_mutation", mutation)

    def sample(self, n: int, *, generator: torch.Generator) -> torch.Tensor:
        """``n`` genotypes.

        Args:
            n: number of genotypes, ``>= 0``.
            generator: the source of randomness; draws, in order: ``[n]`` candidate rows, then
                the mutation's (:meth:`Mutation.mutate`).

        Returns:
            ``[n, 7]`` float32 genotypes on the generator's device, positions in
            ``[low, high)``, unit quaternions with ``qw >= 0``.

        Raises:
            QDInputError: ``n`` is not an int ``>= 0``.
        """
        check_int(n, name="n", minimum=0)
        device = generator.device
        rows = torch.randint(self.candidates.shape[0], (n,), generator=generator, device=device)
        if n == 0:
            return torch.zeros(0, 7, device=device)
        return self._mutation.mutate(self.candidates.to(device)[rows], generator=generator, checked=True)
