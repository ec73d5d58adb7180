"""Fresh genotypes near the moving link's surface, approaching it along its normal.

The paper draws start positions uniformly in the moving link's box (plus a margin) with random
orientations, so most fresh genotypes start in the air or face away from the part and never
grasp. :class:`SurfaceSampler` draws them where a grasp can happen: at a point of the link's
exposed collision surface (the evaluator's ``moving_link_surface()``), moved along the outward
normal by an offset, with the gripper's approach axis (its TCP z axis) pointing into the surface,
tilted by a bounded angle, at a random roll about it. A negative offset puts the TCP (the point
between the fingertips) inside the part's outline: on an edge, a handle or a thin panel the
fingers then straddle it; on a broad face they start in collision and the evaluation ends at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch

from qdtraj_maniskill.genotypes import quaternion_multiply
from qdtraj_maniskill.validation import QDInputError, check_number, check_region

DEFAULT_MIN_OFFSET = -0.03
DEFAULT_MAX_OFFSET = 0.01
"""Metres along the outward normal: the TCP from 3 cm inside the surface (the panda's pads reach
about that far past the TCP's depth onto an edge) to 1 cm outside it."""
MAX_ABS_OFFSET = 0.5
"""Metres: the largest offset accepted (further from the part than any gripper reaches)."""
DEFAULT_MAX_TILT_DEG = 30.0
"""Degrees: the largest angle between the approach axis and the inward normal."""


@dataclass(frozen=True, kw_only=True)
class SurfaceSampler:
    """Genotypes at offset surface points, approaching along the inward normal (module docstring).

    Attributes:
        points: ``[P, 3]`` surface points (object frame, metres), ``P >= 1``; drawn uniformly,
            so they should be spread by area (``moving_link_surface()`` is).
        normals: ``[P, 3]`` outward normals at ``points`` (normalised here).
        low, high: ``[3]`` corners of the search region; positions are clipped into
            ``[low, high)`` so every genotype falls inside the archive's grid.
        min_offset, max_offset: metres, the range of the offset along the normal
            (``-MAX_ABS_OFFSET <= min_offset <= max_offset <= MAX_ABS_OFFSET``).
        max_tilt_deg: degrees in ``[0, 90]``, the approach axis's largest angle from the inward
            normal (directions uniform in that cone).

    Raises:
        QDInputError: points or normals not ``[P, 3]`` finite numbers of one length, a zero
            normal, an invalid region, offsets or tilt (at construction).
    """

    name: ClassVar[str] = "surface"

    points: torch.Tensor
    normals: torch.Tensor
    low: torch.Tensor
    high: torch.Tensor
    min_offset: float = DEFAULT_MIN_OFFSET
    max_offset: float = DEFAULT_MAX_OFFSET
    max_tilt_deg: float = DEFAULT_MAX_TILT_DEG

    def __post_init__(self) -> None:
        low, high = check_region(self.low, self.high)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        points = _check_points(self.points, "points")
        normals = _check_points(self.normals, "normals")
        if points.shape[0] == 0 or points.shape != normals.shape:
            raise QDInputError(
                f"points and normals must be two [P, 3] tensors with the same P >= 1, got {list(points.shape)} and {list(normals.shape)}"
            )
        lengths = normals.norm(dim=1)
        if bool((lengths < 1e-6).any()):
            raise QDInputError(f"normals has zero-length rows {(lengths < 1e-6).nonzero().flatten()[:5].tolist()}")
        object.__setattr__(self, "points", points.to(low.device))
        object.__setattr__(self, "normals", (normals / lengths[:, None]).to(low.device))
        min_offset = check_number(self.min_offset, name="min_offset", minimum=-MAX_ABS_OFFSET, maximum=MAX_ABS_OFFSET)
        max_offset = check_number(self.max_offset, name="max_offset", minimum=-MAX_ABS_OFFSET, maximum=MAX_ABS_OFFSET)
        if min_offset > max_offset:
            raise QDInputError(f"min_offset ({min_offset}) must not exceed max_offset ({max_offset})")
        object.__setattr__(self, "min_offset", min_offset)
        object.__setattr__(self, "max_offset", max_offset)
        object.__setattr__(self, "max_tilt_deg", check_number(self.max_tilt_deg, name="max_tilt_deg", minimum=0.0, maximum=90.0))

    def sample(self, n: int, *, generator: torch.Generator) -> torch.Tensor:
        """``n`` genotypes.

        Args:
            n: number of genotypes, ``>= 0``.
            generator: the source of randomness; draws, in order: ``[n]`` point rows, ``[n]``
                offsets, ``[n, 3]`` tilt directions, ``[n]`` tilt angles, ``[n]`` roll angles.

        Returns:
            ``[n, 7]`` float32 genotypes on the generator's device, positions in
            ``[low, high)``, unit quaternions with ``qw >= 0``.

        Raises:
            QDInputError: ``n`` is not an integer ``>= 0``.
        """
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise QDInputError(f"n must be an integer >= 0, got {n!r}")
        device = generator.device
        points, normals = self.points.to(device), self.normals.to(device)
        low, high = self.low.to(device), self.high.to(device)
        rows = torch.randint(points.shape[0], (n,), generator=generator, device=device)
        offset = self.min_offset + (self.max_offset - self.min_offset) * torch.rand(n, generator=generator, device=device)
        normal = normals[rows]
        position = points[rows] + offset[:, None] * normal
        position = torch.maximum(torch.minimum(position, torch.nextafter(high, low)), low)

        inward = -normal
        tilt_direction = torch.randn(n, 3, generator=generator, device=device)
        tilt_direction = tilt_direction - (tilt_direction * inward).sum(dim=1, keepdim=True) * inward
        tilt_direction = tilt_direction / tilt_direction.norm(dim=1, keepdim=True).clamp_min(1e-12)
        # Uniform in the cone: cos(tilt) uniform in [cos(max_tilt), 1].
        cos_tilt = 1 - torch.rand(n, generator=generator, device=device) * (1 - math.cos(math.radians(self.max_tilt_deg)))
        sin_tilt = (1 - cos_tilt**2).clamp_min(0).sqrt()
        approach = cos_tilt[:, None] * inward + sin_tilt[:, None] * tilt_direction
        approach = approach / approach.norm(dim=1, keepdim=True)

        roll = torch.rand(n, generator=generator, device=device) * (2 * math.pi)
        twist = torch.stack([torch.cos(roll / 2), torch.zeros_like(roll), torch.zeros_like(roll), torch.sin(roll / 2)], dim=1)
        quaternion = quaternion_multiply(z_axis_to(approach), twist)
        quaternion = quaternion / quaternion.norm(dim=1, keepdim=True)
        quaternion = torch.where(quaternion[:, :1] < 0, -quaternion, quaternion)
        return torch.cat([position, quaternion], dim=1)


def z_axis_to(direction: torch.Tensor) -> torch.Tensor:
    """``[N, 4]`` wxyz quaternions of the shortest rotations taking the z axis to the ``[N, 3]``
    unit ``direction`` (a half turn about x for ``-z``)."""
    x, y, z = direction.unbind(-1)
    w = 1 + z
    quaternion = torch.stack([w, -y, x, torch.zeros_like(w)], dim=-1)
    opposite = w < 1e-6
    half_turn = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=direction.dtype, device=direction.device)
    quaternion = torch.where(opposite[:, None], half_turn, quaternion)
    return quaternion / quaternion.norm(dim=-1, keepdim=True)


def _check_points(values: object, name: str) -> torch.Tensor:
    if not isinstance(values, torch.Tensor):
        raise QDInputError(f"{name} must be a torch.Tensor of shape [P, 3], got {type(values).__name__}")
    if values.ndim != 2 or values.shape[1] != 3 or not torch.is_floating_point(values):
        raise QDInputError(f"{name} must be a floating [P, 3] tensor, got {values.dtype} {list(values.shape)}")
    if not bool(torch.isfinite(values).all()):
        raise QDInputError(f"{name} holds NaN or infinite values")
    return values.detach().to(torch.float32)
