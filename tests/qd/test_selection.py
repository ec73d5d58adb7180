"""Selection strategies: how many rows are cloned elites, how many fresh, and from which elites."""

from __future__ import annotations

from collections import Counter

import pytest
import torch

from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.initialisation import initial_population
from qdtraj_maniskill.qd.selection import (
    SELECTIONS,
    ExploreSelection,
    RandomSelection,
    SuccessSelection,
    SuccessUnsolvedSelection,
    make_selection,
)
from qdtraj_maniskill.qd.settings import PAPER_PARENT_FRACTION

LOW, HIGH = torch.zeros(3), torch.full((3,), 0.1)
PAPER = dict(low=LOW, high=HIGH, parent_fraction=PAPER_PARENT_FRACTION)
"""The paper's selection settings: half of each population from the archive."""


def archive_with(fitness: list[float], grasp: list[bool]) -> GridArchive:
    """One elite per cell along x (cell i holds fitness[i])."""
    archive = GridArchive(low=LOW, high=HIGH)
    n = len(fitness)
    positions = torch.stack([torch.arange(n) * 0.01 + 0.005, torch.full((n,), 0.005), torch.full((n,), 0.005)], dim=1)
    quats = initial_population(n, low=LOW, high=HIGH, generator=torch.Generator().manual_seed(5))[:, 3:]
    archive.add_batch(torch.cat([positions, quats], dim=1), positions, torch.tensor(fitness), torch.tensor(grasp))
    return archive


def cells(selection) -> list[int]:
    return selection.parent_cell_id[selection.is_parent].tolist()


def check_fresh_rows(selection) -> None:
    fresh = selection.genotypes[~selection.is_parent]
    assert ((fresh[:, :3] >= LOW) & (fresh[:, :3] < HIGH)).all()
    assert torch.allclose(fresh[:, 3:].norm(dim=1), torch.ones(len(fresh)))
    assert (selection.parent_cell_id[~selection.is_parent] == -1).all()


@pytest.mark.parametrize("strategy", [ExploreSelection, SuccessSelection, SuccessUnsolvedSelection, RandomSelection])
def test_an_empty_archive_gives_a_random_population(strategy):
    selection = strategy(low=LOW, high=HIGH).select(
        GridArchive(low=LOW, high=HIGH), 16, generator=torch.Generator().manual_seed(0)
    )
    assert selection.genotypes.shape == (16, 7) and selection.num_parents == 0
    check_fresh_rows(selection)


def test_explore_clones_few_elites_to_fill_half_the_population():
    # cells 0..4: a success, two grasps, two non-grasps.
    archive = archive_with([0.9, 0.3, 0.1, 0.0, 0.0], [True, True, True, False, False])
    ids = archive.elites.cell_id.tolist()
    selection = ExploreSelection(**PAPER).select(archive, 16, generator=torch.Generator().manual_seed(0))
    assert selection.num_parents == 8 and selection.is_parent[:8].all()
    # Ranked best first, cycled: success, grasp 0.3, grasp 0.1, success, ...
    assert cells(selection) == [ids[0], ids[1], ids[2]] * 2 + [ids[0], ids[1]]
    assert Counter(cells(selection)) == {ids[0]: 3, ids[1]: 3, ids[2]: 2}
    elites = archive.elites
    assert torch.equal(selection.genotypes[0], elites.genotype[0]) and torch.equal(
        selection.genotypes[3], elites.genotype[0]
    )
    check_fresh_rows(selection)


def test_explore_takes_the_best_grasping_elites_without_cloning_when_there_are_enough():
    fitness = [0.1 * i for i in range(10)]
    archive = archive_with(fitness, [True] * 10)
    selection = ExploreSelection(**PAPER).select(archive, 8, generator=torch.Generator().manual_seed(0))
    assert selection.num_parents == 4
    ids = archive.elites.cell_id.tolist()
    assert cells(selection) == [ids[9], ids[8], ids[7], ids[6]]


def test_explore_breaks_fitness_ties_at_random_but_reproducibly():
    archive = archive_with([1.0] * 10, [True] * 10)
    explore = ExploreSelection(**PAPER)
    first = [cells(explore.select(archive, 8, generator=torch.Generator().manual_seed(s))) for s in range(6)]
    assert all(len(set(c)) == 4 for c in first)
    assert len({tuple(c) for c in first}) > 1
    assert first[0] == cells(explore.select(archive, 8, generator=torch.Generator().manual_seed(0)))


def test_success_selects_each_successful_elite_once_and_fills_randomly():
    archive = archive_with([0.9, 0.7, 0.5, 0.3, 0.0], [True, True, True, True, False])
    ids = archive.elites.cell_id.tolist()
    selection = SuccessSelection(**PAPER).select(archive, 16, generator=torch.Generator().manual_seed(0))
    assert selection.num_parents == 2
    assert cells(selection) == [ids[0], ids[1]]  # 0.5 and 0.3 grasped but are not successes
    check_fresh_rows(selection)


def test_success_with_more_successes_than_half_takes_the_best_once_each():
    fitness = [0.65 + 0.03 * i for i in range(10)]
    archive = archive_with(fitness, [True] * 10)
    selection = SuccessSelection(**PAPER).select(archive, 8, generator=torch.Generator().manual_seed(0))
    ids = archive.elites.cell_id.tolist()
    assert cells(selection) == [ids[9], ids[8], ids[7], ids[6]]


def test_success_unsolved_clones_the_best_grasps_that_are_not_successes():
    # cells 0..5: two successes, three grasps below the threshold, one non-grasp.
    archive = archive_with([1.0, 0.8, 0.6, 0.4, 0.2, 0.0], [True, True, True, True, True, False])
    ids = archive.elites.cell_id.tolist()
    selection = SuccessUnsolvedSelection(**PAPER).select(archive, 16, generator=torch.Generator().manual_seed(0))
    assert selection.num_parents == 8 and selection.is_parent[:8].all()
    # Ranked best first and cycled as explore's, but the two successes are never parents.
    assert cells(selection) == [ids[2], ids[3], ids[4]] * 2 + [ids[2], ids[3]]
    elites = archive.elites
    assert torch.equal(selection.genotypes[0], elites.genotype[2]) and torch.equal(
        selection.genotypes[3], elites.genotype[2]
    )
    check_fresh_rows(selection)


def test_success_unsolved_with_enough_unsolved_grasps_takes_the_best_once_each():
    fitness = [0.05 * i for i in range(10)] + [0.9, 0.95]  # 0.0 .. 0.45, then two successes
    archive = archive_with(fitness, [True] * 12)
    ids = archive.elites.cell_id.tolist()
    selection = SuccessUnsolvedSelection(**PAPER).select(archive, 8, generator=torch.Generator().manual_seed(0))
    assert cells(selection) == [ids[9], ids[8], ids[7], ids[6]]


def test_success_unsolved_with_only_successes_is_random():
    archive = archive_with([0.7, 0.8, 1.0], [True, True, True])
    selection = SuccessUnsolvedSelection(**PAPER).select(archive, 16, generator=torch.Generator().manual_seed(3))
    assert selection.num_parents == 0
    check_fresh_rows(selection)


def test_the_two_success_readings_take_disjoint_parents():
    archive = archive_with([1.0, 0.9, 0.7, 0.5, 0.3, 0.1, 0.0], [True] * 6 + [False])
    success, unsolved = (
        set(cells(cls(low=LOW, high=HIGH).select(archive, 32, generator=torch.Generator().manual_seed(1))))
        for cls in (SuccessSelection, SuccessUnsolvedSelection)
    )
    ids = archive.elites.cell_id.tolist()
    assert success == set(ids[:3]) and unsolved == set(ids[3:6])
    explore = set(cells(ExploreSelection(**PAPER).select(archive, 32, generator=torch.Generator().manual_seed(1))))
    assert explore == success | unsolved


def test_random_ignores_the_archive():
    random = RandomSelection(low=LOW, high=HIGH)
    empty = random.select(GridArchive(low=LOW, high=HIGH), 32, generator=torch.Generator().manual_seed(4))
    full = random.select(archive_with([0.9] * 10, [True] * 10), 32, generator=torch.Generator().manual_seed(4))
    assert torch.equal(empty.genotypes, full.genotypes)
    assert full.num_parents == 0
    check_fresh_rows(full)


def test_parent_fraction_and_odd_batch_sizes():
    archive = archive_with([0.9] * 10, [True] * 10)
    assert ExploreSelection(**PAPER).select(archive, 7, generator=torch.Generator()).num_parents == 3
    assert (
        ExploreSelection(low=LOW, high=HIGH, parent_fraction=0.75)
        .select(archive, 8, generator=torch.Generator())
        .num_parents
        == 6
    )
    assert (
        ExploreSelection(low=LOW, high=HIGH, parent_fraction=0.0)
        .select(archive, 8, generator=torch.Generator())
        .num_parents
        == 0
    )


def test_box_orientation_sampling():
    selection = make_selection("random", low=LOW, high=HIGH, orientation="box").select(
        GridArchive(low=LOW, high=HIGH), 64, generator=torch.Generator().manual_seed(0)
    )
    assert torch.allclose(selection.genotypes[:, 3:].norm(dim=1), torch.ones(64))
    assert (selection.genotypes[:, 3] < 0).any()  # box sampling keeps both signs of qw


def test_make_selection_and_invalid_settings():
    classes = (ExploreSelection, SuccessSelection, SuccessUnsolvedSelection, RandomSelection)
    assert tuple(cls.name for cls in classes) == SELECTIONS
    for cls in classes:
        strategy = make_selection(cls.name, low=LOW, high=HIGH)
        assert isinstance(strategy, cls) and strategy.name == cls.name
    with pytest.raises(QDInputError, match="selection"):
        make_selection("greedy", low=LOW, high=HIGH)
    with pytest.raises(QDInputError, match="orientation"):
        make_selection("explore", low=LOW, high=HIGH, orientation="euler")
    with pytest.raises(QDInputError, match="parent_fraction"):
        ExploreSelection(low=LOW, high=HIGH, parent_fraction=1.5)
    with pytest.raises(QDInputError, match="batch_size"):
        ExploreSelection(**PAPER).select(GridArchive(low=LOW, high=HIGH), 0, generator=torch.Generator())
