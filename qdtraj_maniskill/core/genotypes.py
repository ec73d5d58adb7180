"""Genotypes: gripper start poses (x, y, z, qw, qx, qy, qz) in the object frame.

Quaternions follow SAPIEN's scalar-first (w, x, y, z) convention. The pose is that of the
robot's TCP (the point between the fingertips, ``panda_hand_tcp``): its z axis is the approach
direction and the fingers close along its y axis.
"""

from __future__ import annotations

import numpy as np
import torch

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.validation import QDInputError

GENOTYPE_DIM = 7
GENOTYPE_QUATERNION_NORM_TOLERANCE = 1e-2
"""Genotype quaternions whose norm differs from 1 by at most this are normalised silently; others are
rejected (a search's mutated float32 genotypes drift by far less)."""


class GenotypeError(QDTrajError, ValueError):
    """A genotype batch has the wrong shape, dtype, device, or holds NaN / invalid quaternions."""


def as_genotype_tensor(genotypes: object, *, name: str = "genotypes", sequences: bool = True) -> torch.Tensor:
    """A genotype batch given as a tensor, a numpy array or (``sequences``) a nested list, as a
    tensor for :func:`validate_genotypes`: numpy arrays keep their dtype, lists become float32.

    Raises:
        GenotypeError: a list that is not rectangular numbers, or another type.
    """
    if isinstance(genotypes, torch.Tensor):
        return genotypes
    if isinstance(genotypes, np.ndarray):
        if genotypes.dtype == object:
            raise GenotypeError(f"{name} must be an array of numbers, got dtype object")
        return torch.from_numpy(genotypes)
    if sequences and isinstance(genotypes, (list, tuple)):
        try:
            return torch.tensor(genotypes, dtype=torch.float32)
        except (TypeError, ValueError) as error:
            raise GenotypeError(f"{name} must be a rectangular [N, 7] list of numbers: {error}") from None
    kinds = "a torch.Tensor, numpy array or [N, 7] list" if sequences else "a torch.Tensor or numpy array"
    raise GenotypeError(f"{name} must be {kinds} of shape [N, 7], got {type(genotypes).__name__}")


def validate_genotypes(
    genotypes: torch.Tensor,
    *,
    batch_size: int | None = None,
    device: torch.device | str | None = None,
    name: str = "genotypes",
) -> torch.Tensor:
    """Checks a genotype batch and returns it as float32 with unit quaternions
    (:func:`unit_quaternions`).

    The checks run where genotypes are handed in (``Evaluator.evaluate``, the env's reset, an
    archive's add, ``Mutation.mutate``); what receives checked genotypes from them (the env from
    the Evaluator, the mutation from the search loop) takes :func:`unit_quaternions` alone.

    Args:
        genotypes: ``[N, 7]`` tensor (x, y, z, qw, qx, qy, qz).
        batch_size: the required ``N``, if any.
        device: the required device, if any.
        name: how errors refer to the batch.

    Returns:
        A new ``[N, 7]`` float32 tensor with each quaternion normalised, detached from any
        autograd graph (the simulation gives no gradients: genotypes that require grad are
        evaluated as their values).

    Raises:
        GenotypeError: not a floating tensor, wrong shape, wrong device, NaN or infinite entries,
            a quaternion of (near) zero norm, or one whose norm is off 1 by more than
            ``GENOTYPE_QUATERNION_NORM_TOLERANCE``.
    """
    if not isinstance(genotypes, torch.Tensor):
        raise GenotypeError(f"{name} must be a torch.Tensor of shape [N, 7], got {type(genotypes).__name__}")
    if not torch.is_floating_point(genotypes):
        raise GenotypeError(f"{name} must be a floating point tensor, got dtype {genotypes.dtype}")
    genotypes = genotypes.detach()
    if genotypes.ndim != 2 or genotypes.shape[1] != GENOTYPE_DIM:
        raise GenotypeError(f"{name} must have shape [N, 7] (x, y, z, qw, qx, qy, qz), got {list(genotypes.shape)}")
    if batch_size is not None and genotypes.shape[0] != batch_size:
        raise GenotypeError(f"{name} must have {batch_size} rows (one per sub-scene reset), got {genotypes.shape[0]}")
    if device is not None and torch.device(device) != genotypes.device:
        want = torch.device(device)
        # "cuda" and "cuda:0" name the same device.
        if not (want.type == genotypes.device.type and (want.index is None or genotypes.device.index is None)):
            raise GenotypeError(f"{name} must be on device {want}, got {genotypes.device}")
    bad_rows = (~torch.isfinite(genotypes)).any(dim=1)
    if bad_rows.any():
        rows = bad_rows.nonzero().flatten()[:5].tolist()
        raise GenotypeError(f"{name} contains NaN or infinite values in rows {rows}")
    norms = genotypes.to(torch.float32)[:, 3:].norm(dim=1)
    zero = norms < 1e-6
    if zero.any():
        raise GenotypeError(f"{name} has zero-norm quaternions in rows {zero.nonzero().flatten()[:5].tolist()}")
    off = (norms - 1).abs() > GENOTYPE_QUATERNION_NORM_TOLERANCE
    if off.any():
        rows = off.nonzero().flatten()[:5].tolist()
        raise GenotypeError(
            f"{name} has non-unit quaternions in rows {rows} (norms {norms[off][:5].tolist()}); "
            f"normalise them first, only norms within {GENOTYPE_QUATERNION_NORM_TOLERANCE} of 1 are accepted"
        )
    return unit_quaternions(genotypes)


def unit_quaternions(genotypes: torch.Tensor) -> torch.Tensor:
    """A new float32 ``[N, 7]`` tensor: ``genotypes`` with each quaternion divided by its norm.

    ``genotypes`` must have passed :func:`validate_genotypes`' checks (nothing is checked here).
    The division is not idempotent in float32 (a unit quaternion may move by an ulp), so the
    steps that take it (the Evaluator, then the env; the archive; the mutation) are each part of
    how a genotype's evaluated and stored values are defined.
    """
    genotypes = genotypes.to(torch.float32)
    out = genotypes.clone()
    out[:, 3:] = genotypes[:, 3:] / genotypes[:, 3:].norm(dim=1)[:, None]
    return out


def random_unit_quaternions(
    n: int, generator: torch.Generator | None = None, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """``[n, 4]`` quaternions uniform on SO(3) (normalised 4-D Gaussians), w >= 0."""
    q = torch.randn(n, 4, generator=generator, device=device)
    q = q / q.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[:, :1] < 0, -q, q)


def random_box_quaternions(
    n: int, generator: torch.Generator | None = None, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """``[n, 4]`` quaternions drawn uniformly in [-1, 1]^4 then normalised, as the paper writes its genotype.

    Not uniform on SO(3): it favours orientations near the cube's diagonals.
    """
    q = torch.rand(n, 4, generator=generator, device=device) * 2 - 1
    norms = q.norm(dim=1, keepdim=True)
    # Redraw the (measure-zero in practice) near-zero vectors rather than divide by ~0.
    while bool((norms < 1e-3).any()):
        redo = (norms < 1e-3).flatten()
        q[redo] = torch.rand(int(redo.sum()), 4, generator=generator, device=device) * 2 - 1
        norms = q.norm(dim=1, keepdim=True)
    return q / norms


def random_genotypes(
    n: int,
    low: torch.Tensor,
    high: torch.Tensor,
    *,
    generator: torch.Generator | None = None,
    orientation: str = "uniform",
) -> torch.Tensor:
    """``[n, 7]`` genotypes with positions uniform in the box [low, high] and random orientations.

    Args:
        n: number of genotypes.
        low, high: ``[3]`` corners of the position region (object frame, metres).
        generator: torch generator for reproducible draws.
        orientation: ``"uniform"`` (uniform on SO(3)) or ``"box"`` (the paper's [-1, 1]^4, normalised).
    """
    device = low.device
    pos = low + (high - low) * torch.rand(n, 3, generator=generator, device=device)
    if orientation == "uniform":
        quat = random_unit_quaternions(n, generator, device)
    elif orientation == "box":
        quat = random_box_quaternions(n, generator, device)
    else:
        raise QDInputError(f"orientation must be 'uniform' or 'box', got {orientation!r}")
    return torch.cat([pos, quat], dim=1)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of ``[..., 4]`` wxyz quaternions."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def axis_angle_to_quaternion(rotvec: torch.Tensor) -> torch.Tensor:
    """``[..., 3]`` rotation vectors (axis * angle, radians) to ``[..., 4]`` wxyz quaternions."""
    angle = rotvec.norm(dim=-1, keepdim=True)
    half = angle / 2
    # sin(x/2)/x -> 1/2 as x -> 0
    scale = torch.where(angle > 1e-8, torch.sin(half) / angle.clamp_min(1e-8), torch.full_like(angle, 0.5))
    return torch.cat([torch.cos(half), rotvec * scale], dim=-1)
