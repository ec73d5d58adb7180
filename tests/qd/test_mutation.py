"""Mutation: bounded position and rotation steps, children inside the region, unit quaternions."""

from __future__ import annotations

import pytest
import torch

from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.initialisation import initial_population
from qdtraj_maniskill.qd.mutation import Mutation, rotation_angle_deg

LOW, HIGH = torch.tensor([-0.1, -0.2, 0.0]), torch.tensor([0.1, 0.2, 0.3])


def parents(n: int = 4000, seed: int = 0) -> torch.Tensor:
    population = initial_population(n, low=LOW, high=HIGH, generator=torch.Generator().manual_seed(seed))
    # A quarter exactly on the region's faces, where clipping matters.
    population[: n // 8, :3] = LOW
    population[n // 8 : n // 4, :3] = torch.nextafter(HIGH, LOW)
    return population


def test_children_stay_in_the_region_and_in_the_archive():
    children = Mutation(low=LOW, high=HIGH, position_step=0.05).mutate(
        parents(), generator=torch.Generator().manual_seed(1)
    )
    assert ((children[:, :3] >= LOW) & (children[:, :3] < HIGH)).all()
    _, inside = GridArchive(low=LOW, high=HIGH).cell_index(children[:, :3])
    assert inside.all()


def test_children_have_unit_quaternions_with_positive_w():
    children = Mutation(low=LOW, high=HIGH).mutate(parents(), generator=torch.Generator().manual_seed(1))
    assert torch.allclose(children[:, 3:].norm(dim=1), torch.ones(len(children)), atol=1e-6)
    assert (children[:, 3] >= 0).all()


@pytest.mark.parametrize("max_rotation_deg", [5.0, 15.0, 90.0])
def test_rotation_and_position_steps_are_bounded(max_rotation_deg):
    mutation = Mutation(low=LOW, high=HIGH, position_step=0.01, max_rotation_deg=max_rotation_deg)
    p = parents()
    children = mutation.mutate(p, generator=torch.Generator().manual_seed(2))
    angles = rotation_angle_deg(p[:, 3:], children[:, 3:])
    assert angles.max() <= max_rotation_deg + 1e-2
    assert angles.max() >= 0.9 * max_rotation_deg  # the bound is reached, not just respected
    steps = (children[:, :3] - p[:, :3]).abs()
    assert steps.max() <= 0.01 + 1e-6
    assert steps.max() >= 0.009


def test_zero_scales_leave_genotypes_unchanged():
    p = parents(100)
    children = Mutation(low=LOW, high=HIGH, position_step=0.0, max_rotation_deg=0.0).mutate(
        p, generator=torch.Generator()
    )
    assert torch.equal(children[:, :3], p[:, :3])
    assert rotation_angle_deg(p[:, 3:], children[:, 3:]).max() < 0.05


def test_mutation_is_reproducible_from_the_generator():
    mutation, p = Mutation(low=LOW, high=HIGH), parents(50)
    a = mutation.mutate(p, generator=torch.Generator().manual_seed(7))
    b = mutation.mutate(p, generator=torch.Generator().manual_seed(7))
    c = mutation.mutate(p, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_invalid_settings_are_rejected():
    with pytest.raises(QDInputError, match="position_step"):
        Mutation(low=LOW, high=HIGH, position_step=-0.01)
    with pytest.raises(QDInputError, match="max_rotation_deg"):
        Mutation(low=LOW, high=HIGH, max_rotation_deg=200.0)
    with pytest.raises(QDInputError, match="low"):
        Mutation(low=HIGH, high=LOW)
