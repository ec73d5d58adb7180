"""End-effector paths of the robot-driven interactions: the paper's baselines Where2Act-AS and
VAT-Mart-AS, and the straight push of the ``press`` interaction (:func:`straight_paths`).

The baselines keep QDTraj's genotype (the start pose) and inject their own interaction after the
grasp, as the paper's comparison does. What the baseline adds per individual (Where2Act: which
of its six primitives; VAT-Mart: its random residual waypoints) is drawn from a generator seeded
by the genotype's bytes and the env seed, so an evaluation still depends only on its genotype and
seed, and a mutated child draws afresh.

Where2Act-AS directions are in the end-effector frame at the grasp: x along the approach (the
TCP's z axis), y along the fingers' closing axis (TCP y), z = x cross y. The paper's six:
push (+x), pull (-x), right (+y), left (-y), up (+z), down (-z). Where2Act's own released code
names a different six (pushing, pushing-up, pushing-left, pulling, pulling-up, pulling-left).
"""

from __future__ import annotations

import hashlib

import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

from qdtraj_maniskill.core.genotypes import axis_angle_to_quaternion, quaternion_multiply

WHERE2ACT_PRIMITIVES = ("push", "pull", "right", "left", "up", "down")
_PRIMITIVE_AXES = torch.tensor(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float32
)


def individual_generators(genotypes: torch.Tensor, seed: int) -> list[torch.Generator]:
    """One CPU generator per genotype row, seeded by the row's float32 bytes and ``seed``."""
    rows = genotypes.detach().to("cpu", torch.float32).contiguous().numpy()
    generators = []
    for row in rows:
        digest = hashlib.blake2b(row.tobytes() + int(seed).to_bytes(8, "little", signed=True), digest_size=8).digest()
        generators.append(torch.Generator().manual_seed(int.from_bytes(digest, "little") & (2**63 - 1)))
    return generators


def where2act_primitives(genotypes: torch.Tensor, seed: int) -> torch.Tensor:
    """``[N]`` int64 index into ``WHERE2ACT_PRIMITIVES`` per genotype."""
    return torch.tensor([int(torch.randint(6, (1,), generator=g)) for g in individual_generators(genotypes, seed)])


def _end_effector_axes(tcp_quat: torch.Tensor) -> torch.Tensor:
    """``[N, 3, 3]``: columns are the Where2Act frame's x (approach), y (closing), z axes in the world."""
    rot = quaternion_to_matrix(tcp_quat)
    approach, closing = rot[..., :, 2], rot[..., :, 1]
    return torch.stack([approach, closing, torch.linalg.cross(approach, closing)], dim=-1)


def where2act_paths(start: torch.Tensor, primitives: torch.Tensor, length: float, steps: int) -> torch.Tensor:
    """Straight TCP paths of ``length`` metres along each primitive's direction, orientation kept.

    Args:
        start: ``[N, 7]`` TCP poses (world) at the grasp.
        primitives: ``[N]`` indices into ``WHERE2ACT_PRIMITIVES``.
        length: metres travelled over the path.
        steps: number of targets; target ``i`` is at fraction ``(i + 1) / steps``.

    Returns:
        ``[N, steps, 7]`` world TCP targets.
    """
    axes = _end_effector_axes(start[:, 3:])
    direction = (axes @ _PRIMITIVE_AXES.to(start.device)[primitives][:, :, None]).squeeze(-1)
    return straight_paths(start, direction, length, steps)


def straight_paths(start: torch.Tensor, direction: torch.Tensor, length: float, steps: int) -> torch.Tensor:
    """Straight TCP paths of ``length`` metres from ``start`` along unit ``direction``, orientation kept.

    Args:
        start: ``[N, 7]`` TCP poses (world).
        direction: ``[N, 3]`` unit directions (world).
        length: metres travelled over the path.
        steps: number of targets; target ``i`` is at fraction ``(i + 1) / steps``.

    Returns:
        ``[N, steps, 7]`` world TCP targets.
    """
    fractions = torch.arange(1, steps + 1, device=start.device, dtype=start.dtype) / steps
    positions = start[:, None, :3] + length * fractions[None, :, None] * direction[:, None, :]
    return torch.cat([positions, start[:, None, 3:].expand(-1, steps, -1)], dim=-1)


def vatmart_paths(
    start: torch.Tensor,
    generators: list[torch.Generator],
    *,
    num_waypoints: int,
    position_step: float,
    rotation_step_deg: float,
    steps: int,
) -> torch.Tensor:
    """Paths through ``num_waypoints`` random residual waypoints, followed step by step.

    Waypoint ``j`` is waypoint ``j - 1`` (the grasp pose for ``j = 0``) moved by a residual drawn
    per individual: a translation uniform in ``[-position_step, position_step]^3`` (metres) and
    a rotation about a uniform random axis by an angle uniform in ``[0, rotation_step_deg]``,
    applied in the previous waypoint's frame. Between waypoints the targets interpolate linearly
    in position and normalised-linearly in orientation, ``steps`` targets in all.

    Returns:
        ``[N, steps, 7]`` world TCP targets.
    """
    n = start.shape[0]
    waypoints = torch.empty(n, num_waypoints + 1, 7)
    waypoints[:, 0] = start.cpu()
    for i, g in enumerate(generators):
        for j in range(1, num_waypoints + 1):
            prev = waypoints[i, j - 1]
            local_step = (torch.rand(3, generator=g) * 2 - 1) * position_step
            axis = torch.randn(3, generator=g)
            axis = axis / axis.norm().clamp_min(1e-9)
            angle = torch.rand(1, generator=g) * torch.deg2rad(torch.tensor(rotation_step_deg))
            rot_prev = quaternion_to_matrix(prev[3:])
            waypoints[i, j, :3] = prev[:3] + rot_prev @ local_step
            q = quaternion_multiply(prev[3:], axis_angle_to_quaternion(axis * angle))
            waypoints[i, j, 3:] = q / q.norm()
    # steps targets spread over num_waypoints segments
    t = torch.arange(1, steps + 1, dtype=torch.float32) / steps * num_waypoints
    segment = t.ceil().clamp(1, num_waypoints).long() - 1
    alpha = (t - segment.float())[None, :, None]
    a, b = waypoints[:, segment], waypoints[:, segment + 1]
    positions = a[..., :3] + alpha * (b[..., :3] - a[..., :3])
    qa, qb = a[..., 3:], b[..., 3:]
    qb = torch.where((qa * qb).sum(-1, keepdim=True) < 0, -qb, qb)
    quats = qa + alpha * (qb - qa)
    quats = quats / quats.norm(dim=-1, keepdim=True)
    return torch.cat([positions, quats], dim=-1).to(start.device)


__all__ = [
    "WHERE2ACT_PRIMITIVES",
    "individual_generators",
    "where2act_primitives",
    "where2act_paths",
    "straight_paths",
    "vatmart_paths",
]
