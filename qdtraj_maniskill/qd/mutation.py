"""The paper's mutation: bounded noise on the start position and on the start orientation."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from qdtraj_maniskill.core.genotypes import (
    axis_angle_to_quaternion,
    quaternion_multiply,
    unit_quaternions,
    validate_genotypes,
)
from qdtraj_maniskill.core.validation import check_number, check_region
from qdtraj_maniskill.qd.settings import DEFAULT_MAX_ROTATION_DEG, DEFAULT_POSITION_STEP


@dataclass(frozen=True, kw_only=True)
class Mutation:
    """Bounded mutation of genotypes, clipped into the search region.

    Position: each coordinate moves by ``U(-position_step, position_step)``. Uniform noise is
    bounded by construction (the paper asks for bounded noise), and a step of one cell moves a
    child out of its parent's cell with probability 7/8 (1/2 per axis for a parent uniform in
    its cell) while keeping it within one cell of it: most children compete for a neighbouring
    cell, and a child of an elite on a 2 cm handle bar usually still touches the bar.

    Orientation: the parent quaternion is composed (in the gripper's own frame, ``q * dq``) with
    a rotation about an axis uniform on the sphere by an angle uniform in
    ``[0, max_rotation_deg]``. Noise added to raw quaternion components would rotate by an
    amount that depends on the quaternion itself and need renormalising; a composed rotation is
    bounded exactly (the child is at most ``max_rotation_deg`` from its parent).

    Attributes:
        low, high: ``[3]`` corners of the search region; children are clipped into
            ``[low, high)`` (the archive's half-open grid), so none is lost as out of bounds.
        position_step: metres, ``>= 0``.
        max_rotation_deg: degrees, in ``[0, 180]``.

    Raises:
        QDInputError: invalid region or scales (at construction).
    """

    low: torch.Tensor
    high: torch.Tensor
    position_step: float = DEFAULT_POSITION_STEP
    max_rotation_deg: float = DEFAULT_MAX_ROTATION_DEG

    def __post_init__(self) -> None:
        low, high = check_region(self.low, self.high)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "position_step", check_number(self.position_step, name="position_step", minimum=0.0))
        max_rotation = check_number(self.max_rotation_deg, name="max_rotation_deg", minimum=0.0, maximum=180.0)
        object.__setattr__(self, "max_rotation_deg", max_rotation)

    def widened(self, factor: float) -> Mutation:
        """The same mutation with ``factor`` times the position step (``factor >= 1``)."""
        factor = check_number(factor, name="factor", minimum=1.0)
        return dataclasses.replace(self, position_step=self.position_step * factor)

    def mutate(self, parents: torch.Tensor, *, generator: torch.Generator, checked: bool = False) -> torch.Tensor:
        """One child per parent.

        Args:
            parents: ``[N, 7]`` genotypes (x, y, z, qw, qx, qy, qz).
            generator: the source of randomness; draws, in order: ``[N, 3]`` position noise,
                ``[N, 3]`` rotation axes, ``[N]`` rotation angles.
            checked: ``parents`` are ``validate_genotypes``' output (an archive's elites, a
                sampler's candidates): only their quaternions are normalised (``unit_quaternions``).

        Returns:
            ``[N, 7]`` float32 children on the generator's device: positions in ``[low, high)``,
            unit quaternions with ``qw >= 0``.

        Raises:
            GenotypeError: invalid parents.
        """
        device = generator.device
        parents = (unit_quaternions(parents) if checked else validate_genotypes(parents)).to(device)
        n = parents.shape[0]
        low, high = self.low.to(device), self.high.to(device)

        step = (torch.rand(n, 3, generator=generator, device=device) * 2 - 1) * self.position_step
        position = torch.maximum(torch.minimum(parents[:, :3] + step, torch.nextafter(high, low)), low)

        axis = torch.randn(n, 3, generator=generator, device=device)
        axis = axis / axis.norm(dim=1, keepdim=True).clamp_min(1e-12)
        angle = torch.rand(n, 1, generator=generator, device=device) * math.radians(self.max_rotation_deg)
        quaternion = quaternion_multiply(parents[:, 3:], axis_angle_to_quaternion(axis * angle))
        quaternion = quaternion / quaternion.norm(dim=1, keepdim=True)
        # q and -q are the same rotation; one sign keeps genotypes comparable.
        quaternion = torch.where(quaternion[:, :1] < 0, -quaternion, quaternion)
        return torch.cat([position, quaternion], dim=1)


def rotation_angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``[N]`` angle in degrees of the rotation between ``[N, 4]`` unit wxyz quaternions ``a`` and ``b``."""
    conjugate = a * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=a.dtype, device=a.device)
    relative = quaternion_multiply(conjugate, b)
    # atan2 stays accurate near 0 degrees, where acos of a float32 dot product is off by ~0.05 deg.
    return torch.rad2deg(2 * torch.atan2(relative[..., 1:].norm(dim=-1), relative[..., 0].abs()))
