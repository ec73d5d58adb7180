"""Hand-placed reference start poses on the experimental box's handles, one per task.

Each is a genotype (x, y, z, qw, qx, qy, qz) in the object frame with the TCP at the centre of
the task's handle bar and the fingers closing across it. They reach fitness 1.0 with both the
panda and the floating gripper; tests and benchmarks sample around them.

- Door handle (vertical bar): shut at (-0.26, -0.17, 0.35), approached along +x; wide open at
  (-0.60, 0.27, 0.35), approached from its outer side along -y.
- Drawer handle (horizontal bar at z = 0.70): shut at x = -0.26, 20 cm out at x = -0.46,
  approached along +x with the fingers closing vertically.
"""

from __future__ import annotations

import torch

_DOOR_SHUT_APPROACH_X = (0.7071068, 0.0, 0.7071068, 0.0)  # TCP z = +x, fingers along y
_DOOR_OPEN_APPROACH_MINUS_Y = (0.5, 0.5, 0.5, -0.5)  # TCP z = -y, fingers along x
_DRAWER_APPROACH_X = (0.5, 0.5, 0.5, 0.5)  # TCP z = +x, fingers along z

HANDLE_GENOTYPES: dict[str, tuple[float, ...]] = {
    "hinge_close": (-0.60, 0.27, 0.35, *_DOOR_OPEN_APPROACH_MINUS_Y),
    "hinge_open": (-0.26, -0.17, 0.35, *_DOOR_SHUT_APPROACH_X),
    "slider_open": (-0.26, 0.0, 0.70, *_DRAWER_APPROACH_X),
    "slider_close": (-0.46, 0.0, 0.70, *_DRAWER_APPROACH_X),
}
"""Task name in ``experimental_box.yaml`` -> handle-centred genotype."""


def handle_genotype(task_name: str) -> torch.Tensor:
    """``[1, 7]`` float32 handle-centred genotype of a box task (e.g. ``"hinge_close"``)."""
    if task_name not in HANDLE_GENOTYPES:
        raise KeyError(f"no reference handle pose for box task {task_name!r}; known: {sorted(HANDLE_GENOTYPES)}")
    return torch.tensor([HANDLE_GENOTYPES[task_name]], dtype=torch.float32)


def genotypes_around_handle(task_name: str, n: int, seed: int, half_width: float = 0.05) -> torch.Tensor:
    """``[n, 7]``: positions uniform within +-``half_width`` of the handle centre, uniform orientations."""
    from qdtraj_maniskill.core.genotypes import random_genotypes

    centre = handle_genotype(task_name)[0, :3]
    return random_genotypes(n, centre - half_width, centre + half_width, generator=torch.Generator().manual_seed(seed))
