"""GridArchive: local competition, statuses, bounds, sparse storage, statistics and persistence."""

from __future__ import annotations

import os

import pandas as pd
import pytest
import torch

from qdtraj_maniskill.core.genotypes import random_genotypes, validate_genotypes
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.qd.archive import GRASP_THEN_FITNESS, MIN_CAPACITY, AddStatus, GridArchive, RankingKey

LOW, HIGH = (0.0, 0.0, 0.0), (0.1, 0.1, 0.1)
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def genotypes_at(*positions: tuple[float, float, float]) -> torch.Tensor:
    return torch.tensor([[*p, *IDENTITY] for p in positions], dtype=torch.float32)


def small_archive(**kwargs) -> GridArchive:
    return GridArchive(low=LOW, high=HIGH, cell_size=0.01, **kwargs)


def add(
    archive: GridArchive, genotypes: torch.Tensor, fitness: torch.Tensor, grasp: torch.Tensor, **kwargs
) -> torch.Tensor:
    """``add_batch`` with QDTraj's measures: the start positions."""
    return archive.add_batch(genotypes, genotypes[:, :3], fitness, grasp, **kwargs)


def test_grid_geometry_and_cell_index():
    archive = small_archive()
    assert archive.dims == (10, 10, 10) and archive.num_cells == 1000
    index, inside = archive.cell_index(
        torch.tensor([[0.0, 0.0, 0.0], [0.0999, 0.015, 0.05], [0.1, 0.05, 0.05], [-1e-6, 0.05, 0.05]])
    )
    assert inside.tolist() == [True, True, False, False]
    assert index[:2].tolist() == [[0, 0, 0], [9, 1, 5]]


def test_competition_inside_one_batch_keeps_the_best():
    archive = small_archive()
    g = genotypes_at((0.011, 0.011, 0.011), (0.012, 0.013, 0.014), (0.019, 0.015, 0.011), (0.05, 0.05, 0.05))
    status = add(archive, g, torch.tensor([0.2, 0.9, 0.5, 0.1]), torch.tensor([True, True, True, True]))
    assert status.tolist() == [AddStatus.NOT_ADDED, AddStatus.NEW, AddStatus.NOT_ADDED, AddStatus.NEW]
    assert archive.num_elites == 2
    elites = archive.elites
    assert torch.equal(elites.genotype[0], g[1]) and elites.fitness[0] == pytest.approx(0.9)


def test_ties_inside_a_batch_go_to_the_lowest_index():
    archive = small_archive()
    g = genotypes_at((0.011, 0.011, 0.011), (0.012, 0.012, 0.012), (0.013, 0.013, 0.013))
    status = add(archive, g, torch.tensor([0.5, 0.7, 0.7]), torch.ones(3, dtype=torch.bool))
    assert status.tolist() == [0, 2, 0]
    assert torch.equal(archive.elites.genotype[0], g[1])


def test_grasp_beats_no_grasp_inside_a_batch_and_across_batches():
    archive = small_archive()
    g = genotypes_at((0.011, 0.011, 0.011), (0.012, 0.012, 0.012))
    status = add(archive, g, torch.tensor([0.9, 0.1]), torch.tensor([False, True]))
    assert status.tolist() == [0, 2]
    assert archive.elites.grasp.tolist() == [True]

    # A no-grasp never replaces a grasp, even with a higher fitness ...
    status = add(archive, genotypes_at((0.013, 0.013, 0.013)), torch.tensor([0.95]), torch.tensor([False]))
    assert status.tolist() == [AddStatus.NOT_ADDED]
    # ... and a grasp always replaces a no-grasp.
    other = small_archive()
    add(other, genotypes_at((0.011, 0.011, 0.011)), torch.tensor([0.5]), torch.tensor([False]))
    status = add(other, genotypes_at((0.012, 0.012, 0.012)), torch.tensor([0.0]), torch.tensor([True]))
    assert status.tolist() == [AddStatus.IMPROVED]
    assert other.elites.grasp.tolist() == [True]


def test_competition_across_batches_needs_strictly_better():
    archive = small_archive()
    add(archive, genotypes_at((0.011, 0.011, 0.011)), torch.tensor([0.5]), torch.tensor([True]), generation=0)
    g = genotypes_at((0.012, 0.012, 0.012))
    assert add(archive, g, torch.tensor([0.5]), torch.tensor([True]), generation=1).tolist() == [0]
    assert add(archive, g, torch.tensor([0.4]), torch.tensor([True]), generation=2).tolist() == [0]
    assert add(archive, g, torch.tensor([0.6]), torch.tensor([True]), generation=3).tolist() == [1]
    elites = archive.elites
    assert elites.generation.tolist() == [3] and torch.equal(elites.genotype[0], g[0])
    assert archive.num_elites == 1


def test_mixed_batch_statuses_against_existing_elites():
    archive = small_archive()
    add(
        archive,
        genotypes_at((0.011, 0.011, 0.011), (0.031, 0.031, 0.031)),
        torch.tensor([0.5, 0.5]),
        torch.ones(2, dtype=torch.bool),
    )
    g = genotypes_at((0.012, 0.012, 0.012), (0.032, 0.032, 0.032), (0.071, 0.071, 0.071), (0.072, 0.072, 0.072))
    status = add(archive, g, torch.tensor([0.8, 0.2, 0.3, 0.4]), torch.ones(4, dtype=torch.bool))
    assert status.tolist() == [AddStatus.IMPROVED, AddStatus.NOT_ADDED, AddStatus.NOT_ADDED, AddStatus.NEW]
    assert archive.num_elites == 3


def test_individuals_outside_the_region_are_not_added():
    archive = small_archive()
    g = genotypes_at(
        (-0.001, 0.05, 0.05), (0.1, 0.05, 0.05), (0.05, 0.05, 0.2), (0.0999, 0.0999, 0.0999), (0.0, 0.0, 0.0)
    )
    status = add(archive, g, torch.full((5,), 0.9), torch.ones(5, dtype=torch.bool))
    assert status.tolist() == [0, 0, 0, 2, 2]
    assert archive.cell_indices.tolist() == [[0, 0, 0], [9, 9, 9]]


def test_require_grasp_refuses_non_grasping_individuals():
    archive = small_archive(require_grasp=True)
    status = add(
        archive,
        genotypes_at((0.011, 0.011, 0.011), (0.05, 0.05, 0.05)),
        torch.tensor([0.0, 0.3]),
        torch.tensor([False, True]),
    )
    assert status.tolist() == [0, 2] and archive.num_elites == 1


def reference_archive(batches):
    """A plain-Python MAP-Elites with the same rules, one individual at a time."""
    cells: dict[tuple, tuple] = {}
    statuses = []
    for genotypes, fitness_t, grasp_t in batches:
        fitness, grasp = fitness_t.tolist(), grasp_t.tolist()
        best_in_batch: dict[tuple, int] = {}
        for i in range(len(fitness)):
            p = genotypes[i, :3].double()
            if not (((p >= 0) & (p < 0.1)).all()):
                continue
            key = tuple(min(int(v), 9) for v in (p / 0.01).floor().tolist())
            j = best_in_batch.get(key)
            if j is None or (grasp[i], fitness[i]) > (grasp[j], fitness[j]):
                best_in_batch[key] = i
        status = [0] * len(fitness)
        for key, i in best_in_batch.items():
            old = cells.get(key)
            if old is None:
                status[i] = 2
            elif (grasp[i], fitness[i]) > (old[2], old[1]):
                status[i] = 1
            else:
                continue
            cells[key] = (genotypes[i].tolist(), fitness[i], grasp[i])
        statuses.append(status)
    return cells, statuses


def test_vectorised_insertion_matches_a_python_reference():
    generator = torch.Generator().manual_seed(3)
    archive = small_archive()
    batches = []
    for _ in range(4):
        # Slightly wider than the region, so some fall outside; 3000 into 1000 cells: many collisions.
        g = random_genotypes(3000, torch.full((3,), -0.01), torch.full((3,), 0.11), generator=generator)
        # Few distinct fitness values, to exercise ties.
        fitness = (torch.rand(3000, generator=generator) * 5).floor() / 4
        grasp = torch.rand(3000, generator=generator) < 0.5
        batches.append((g, fitness, grasp))
    # The archive stores genotypes as validate_genotypes returns them (quaternions renormalised).
    expected_cells, expected_statuses = reference_archive([(validate_genotypes(g), f, gr) for g, f, gr in batches])
    for (g, fitness, grasp), expected in zip(batches, expected_statuses):
        assert add(archive, g, fitness, grasp).tolist() == expected
    elites = archive.elites
    got = {
        tuple(c): (gen.tolist(), float(f), bool(gr))
        for c, gen, f, gr in zip(elites.cell_index.tolist(), elites.genotype, elites.fitness, elites.grasp)
    }
    assert got == expected_cells


def test_storage_is_sparse():
    archive = GridArchive(low=(-0.3, -0.3, -0.3), high=(0.3, 0.3, 0.3), trajectory_shape=(49, 7))
    assert archive.num_cells == 216_000
    assert archive.capacity == 0
    # 100 elites in 100 distinct cells: a 10 x 10 patch of cell centres.
    i = torch.arange(100)
    positions = torch.stack([i % 10, i // 10, torch.zeros(100, dtype=torch.int64)], dim=1) * 0.01 - 0.295
    g = torch.cat([positions.float(), torch.tensor(IDENTITY).repeat(100, 1)], dim=1)
    status = add(archive, g, torch.rand(100), torch.ones(100, dtype=torch.bool), trajectories=torch.zeros(100, 49, 7))
    assert (status == AddStatus.NEW).all() and archive.num_elites == 100
    assert 100 <= archive.capacity <= 128
    per_elite = 8 + 7 * 4 + 4 + 1 + 8 + 49 * 7 * 4  # cell id, genotype, fitness, grasp, generation, trajectory
    assert archive.storage_bytes <= 128 * per_elite + 100 * 16  # + sorted index (ids and slots)


def test_storage_grows_by_doubling():
    archive = small_archive()
    capacities = []
    for i in range(40):
        add(
            archive,
            genotypes_at((0.005 + 0.01 * (i % 10), 0.005 + 0.01 * (i // 10), 0.005)),
            torch.tensor([0.5]),
            torch.tensor([True]),
        )
        capacities.append(archive.capacity)
    assert sorted(set(capacities)) == [MIN_CAPACITY, 2 * MIN_CAPACITY, 4 * MIN_CAPACITY]


def test_stats_count_grasping_elites_only():
    archive = small_archive()
    positions = [(0.005 + 0.01 * i, 0.005, 0.005) for i in range(10)]
    fitness = torch.tensor([0.9, 0.65, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    grasp = torch.tensor([True, True, True, True, False, False, False, False, False, False])
    add(archive, genotypes_at(*positions), fitness, grasp)
    stats = archive.stats()
    assert stats.num_elites == 10
    assert stats.num_grasps == 4
    assert stats.num_successes == 2  # 0.65 is SUCCESS_THRESHOLD, included
    assert SUCCESS_THRESHOLD == 0.65
    assert stats.coverage == pytest.approx(4 / 1000) and stats.coverage_percent == pytest.approx(0.4)
    assert stats.qd_score == pytest.approx(1.85)
    assert stats.obj_max == pytest.approx(0.9) and stats.obj_mean == pytest.approx(1.85 / 4)


def test_solved_cell_ids_are_the_successful_elites_cells_and_the_cell_ids_of_measures():
    archive = small_archive()
    assert archive.solved_cell_ids.numel() == 0
    # Added out of cell order; a success without a grasp is not one (fitness 0.9 at the fifth).
    positions = [(0.075, 0.005, 0.005), (0.005, 0.035, 0.005), (0.045, 0.005, 0.095), (0.005, 0.005, 0.005),
                 (0.015, 0.005, 0.005)]  # fmt: skip
    fitness = torch.tensor([0.7, 0.65, 0.64, 1.0, 0.9])
    grasp = torch.tensor([True, True, True, True, False])
    add(archive, genotypes_at(*positions), fitness, grasp)
    elites = archive.elites
    assert torch.equal(archive.solved_cell_ids, elites.cell_id[elites.success])
    assert archive.solved_cell_ids.tolist() == sorted(
        archive.cell_ids(genotypes_at(*positions)[[0, 1, 3], :3]).tolist()
    )


def test_stats_of_an_archive_without_grasps():
    archive = small_archive()
    add(archive, genotypes_at((0.05, 0.05, 0.05)), torch.tensor([0.0]), torch.tensor([False]))
    stats = archive.stats()
    assert (
        stats.num_elites,
        stats.num_grasps,
        stats.num_successes,
        stats.coverage,
        stats.qd_score,
        stats.obj_max,
        stats.obj_mean,
    ) == (1, 0, 0, 0.0, 0.0, 0.0, 0.0)


EXTRA_FIELDS = {"detach_step": ((), torch.int64), "joint_pos": ((5,), torch.float32)}


def filled_archive(seed: int = 0, trajectories: bool = True) -> GridArchive:
    generator = torch.Generator().manual_seed(seed)
    archive = small_archive(trajectory_shape=(5, 7) if trajectories else None, extra_fields=EXTRA_FIELDS)
    for generation in range(3):
        g = random_genotypes(200, torch.tensor(LOW), torch.tensor(HIGH), generator=generator)
        grasp = torch.rand(200, generator=generator) < 0.5
        fitness = torch.where(grasp, torch.rand(200, generator=generator), torch.zeros(200))
        add(
            archive, g, fitness, grasp,
            trajectories=torch.rand(200, 5, 7, generator=generator) if trajectories else None,
            generation=generation,
            extra={"detach_step": torch.randint(0, 5, (200,), generator=generator),
                   "joint_pos": torch.rand(200, 5, generator=generator)},
        )  # fmt: skip
    return archive


def test_best_and_sample_elites():
    archive = filled_archive()
    best = archive.best(10)
    assert len(best) == 10 and best.grasp.all()
    assert (best.fitness[:-1] >= best.fitness[1:]).all()
    assert best.fitness[0] == archive.elites.fitness[archive.elites.grasp].max()
    assert len(archive.best(10_000)) == archive.num_elites

    a = archive.sample_elites(50, torch.Generator().manual_seed(1))
    b = archive.sample_elites(50, torch.Generator().manual_seed(1))
    assert torch.equal(a.cell_id, b.cell_id) and len(a) == 50
    assert set(a.cell_id.tolist()) <= set(archive.elites.cell_id.tolist())
    with pytest.raises(QDInputError):
        small_archive().sample_elites(1, torch.Generator())


def test_save_load_round_trip(tmp_path):
    archive = filled_archive()
    path = tmp_path / "archive.pt"
    archive.save(path)
    assert os.listdir(tmp_path) == ["archive.pt"]  # no temporary file left behind
    loaded = GridArchive.load(path)
    assert loaded.dims == archive.dims and loaded.num_elites == archive.num_elites
    assert_same_elites(loaded, archive)
    # Both continue identically.
    generator = torch.Generator().manual_seed(9)
    g = random_genotypes(100, torch.tensor(LOW), torch.tensor(HIGH), generator=generator)
    f, grasp = torch.rand(100, generator=generator), torch.rand(100, generator=generator) < 0.5
    traj, extra = (
        torch.rand(100, 5, 7),
        {"detach_step": torch.zeros(100, dtype=torch.int64), "joint_pos": torch.rand(100, 5)},
    )
    kwargs = dict(trajectories=traj, generation=3, extra=extra)
    assert torch.equal(add(archive, g, f, grasp, **kwargs), add(loaded, g, f, grasp, **kwargs))
    assert_same_elites(loaded, archive)


def test_round_trip_of_an_empty_archive(tmp_path):
    archive = small_archive(trajectory_shape=(4, 7))
    archive.save(tmp_path / "a.pt")
    loaded = GridArchive.load(tmp_path / "a.pt")
    assert loaded.num_elites == 0 and loaded.trajectory_shape == (4, 7)


def assert_same_elites(a: GridArchive, b: GridArchive) -> None:
    ea, eb = a.elites, b.elites
    for name in ("cell_index", "cell_id", "genotype", "fitness", "grasp", "success", "generation", "trajectory"):
        assert torch.equal(getattr(ea, name), getattr(eb, name)), name
    assert ea.extra.keys() == eb.extra.keys()
    for name in ea.extra:
        assert torch.equal(ea.extra[name], eb.extra[name]), name


def test_as_dataframe():
    archive = filled_archive()
    frame = archive.as_dataframe()
    assert isinstance(frame, pd.DataFrame) and len(frame) == archive.num_elites
    assert list(frame.columns) == [
        "cell_x", "cell_y", "cell_z", "cell_id", "x", "y", "z", "qw", "qx", "qy", "qz",
        "fitness", "grasp", "success", "generation", "detach_step",
    ]  # fmt: skip
    elites = archive.elites
    assert frame["cell_x"].tolist() == elites.cell_index[:, 0].tolist()
    assert frame["fitness"].tolist() == elites.fitness.tolist()
    assert frame["success"].sum() == archive.stats().num_successes
    assert ((frame["x"] - LOW[0]) // 0.01).astype(int).clip(upper=9).tolist() == frame["cell_x"].tolist()


def test_payload_must_match_the_declared_fields():
    archive = small_archive(trajectory_shape=(4, 7), extra_fields={"joint_pos": ((4,), torch.float32)})
    g, f, grasp = genotypes_at((0.05, 0.05, 0.05)), torch.tensor([0.5]), torch.tensor([True])
    add(archive, g, f, grasp, trajectories=torch.zeros(1, 4, 7), extra={"joint_pos": torch.zeros(1, 4)})
    with pytest.raises(QDInputError, match="extra"):
        add(
            archive,
            g,
            f,
            grasp,
            trajectories=torch.zeros(1, 4, 7),
            extra={"joint_pos": torch.zeros(1, 4, dtype=torch.float64)},
        )
    with pytest.raises(QDInputError, match="no trajectories"):
        add(small_archive(), g, f, grasp, trajectories=torch.zeros(1, 4, 7))
    with pytest.raises(QDInputError, match="trajectories"):
        add(archive, g, f, grasp, extra={"joint_pos": torch.zeros(1, 4)})
    with pytest.raises(QDInputError, match="trajectories"):
        add(archive, g, f, grasp, trajectories=torch.zeros(1, 5, 7), extra={"joint_pos": torch.zeros(1, 4)})
    with pytest.raises(QDInputError, match="extra"):
        add(archive, g, f, grasp, trajectories=torch.zeros(1, 4, 7))
    with pytest.raises(QDInputError, match="trajectories"):
        add(small_archive(trajectory_shape=(4, 7)), g, f, grasp)


def test_invalid_inputs_are_rejected():
    archive = small_archive()
    g = genotypes_at((0.05, 0.05, 0.05))
    with pytest.raises(QDInputError, match="fitness"):
        add(archive, g, torch.tensor([float("nan")]), torch.tensor([True]))
    with pytest.raises(QDInputError, match="grasp_success"):
        add(archive, g, torch.tensor([0.5]), torch.tensor([1]))
    with pytest.raises(QDInputError, match="fitness"):
        add(archive, g, torch.tensor([0.5, 0.5]), torch.tensor([True]))
    with pytest.raises(ValueError, match="genotypes"):
        add(archive, torch.zeros(1, 6), torch.tensor([0.5]), torch.tensor([True]))
    with pytest.raises(QDInputError, match="extra"):
        add(archive, g, torch.tensor([0.5]), torch.tensor([True]), extra={"fitness": torch.zeros(1)})
    with pytest.raises(QDInputError, match="measures"):
        archive.add_batch(g, g[:, :2], torch.tensor([0.5]), torch.tensor([True]))
    with pytest.raises(QDInputError, match="extra field names"):
        small_archive(extra_fields={"fitness": ((), torch.float32)})
    with pytest.raises(QDInputError, match="ranking"):
        small_archive(ranking=RankingKey(("success",)))
    with pytest.raises(QDInputError, match="low"):
        GridArchive(low=(0, 0, 0), high=(0.1, 0.0, 0.1))
    with pytest.raises(QDInputError, match="cell_size"):
        GridArchive(low=LOW, high=HIGH, cell_size=0)


def test_the_ranking_key_decides_local_competition():
    g = genotypes_at((0.011, 0.011, 0.011), (0.012, 0.012, 0.012))
    fitness, grasp = torch.tensor([0.9, 0.1]), torch.tensor([False, True])
    paper = small_archive()
    assert paper.ranking_key == GRASP_THEN_FITNESS
    assert add(paper, g, fitness, grasp).tolist() == [AddStatus.NOT_ADDED, AddStatus.NEW]
    fitness_only = small_archive(ranking=RankingKey(("fitness",)))
    assert add(fitness_only, g, fitness, grasp).tolist() == [AddStatus.NEW, AddStatus.NOT_ADDED]
    assert add(fitness_only, g[1:], torch.tensor([0.95]), torch.tensor([False])).tolist() == [AddStatus.IMPROVED]


def test_measures_place_individuals_not_genotypes():
    archive = small_archive()
    g = genotypes_at((0.011, 0.011, 0.011), (0.5, 0.5, 0.5))  # the second genotype is outside the region
    measures = torch.tensor([[0.095, 0.005, 0.005], [0.005, 0.095, 0.005]])
    status = archive.add_batch(g, measures, torch.tensor([0.5, 0.5]), torch.tensor([True, True]))
    assert status.tolist() == [AddStatus.NEW, AddStatus.NEW]
    assert archive.cell_indices.tolist() == [[0, 9, 0], [9, 0, 0]]
    assert torch.equal(archive.elites.genotype[1], g[0])


def test_random_tie_break_ranking_is_drawn_from_the_generator():
    archive = small_archive()
    add(
        archive,
        genotypes_at(*[(0.005 + 0.01 * i, 0.005, 0.005) for i in range(8)]),
        torch.tensor([1.0] * 6 + [0.5, 0.0]),
        torch.tensor([True] * 7 + [False]),
    )
    assert archive.ranking().tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
    shuffled = archive.ranking(torch.Generator().manual_seed(3))
    assert sorted(shuffled[:6].tolist()) == [0, 1, 2, 3, 4, 5] and shuffled[6:].tolist() == [6, 7]
    assert torch.equal(shuffled, archive.ranking(torch.Generator().manual_seed(3)))
