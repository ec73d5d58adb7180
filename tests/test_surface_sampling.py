"""The surface genotype sampler and the link-surface geometry it draws from (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from fake_evaluator import FakeEvaluator

from qdtraj_maniskill.envs.link_surface import EXPOSURE_PROBE, exposed_surface, hull_surface_samples, inside_any
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.initialisation import SAMPLERS, UniformSampler, check_sampler, initial_population
from qdtraj_maniskill.qd.selection import ExploreSelection, RandomSelection, make_selection
from qdtraj_maniskill.qd.surface_sampling import SurfaceSampler, z_axis_to
from qdtraj_maniskill.validation import QDInputError

LOW, HIGH = torch.full((3,), -0.2), torch.full((3,), 0.2)


def cube(half: float = 0.05, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    return corners * half + np.asarray(center)


def cube_surface(count: int = 512) -> tuple[torch.Tensor, torch.Tensor]:
    points, normals = hull_surface_samples([cube()], count, np.random.default_rng(0))
    return torch.from_numpy(points).float(), torch.from_numpy(normals).float()


def approach_axes(genotypes: torch.Tensor) -> torch.Tensor:
    """``[N, 3]``: each genotype's rotated z axis (the gripper's approach direction)."""
    w, x, y, z = genotypes[:, 3:].unbind(1)
    return torch.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], dim=1)


def nearest_rows(genotypes: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    return torch.cdist(genotypes[:, :3], points).argmin(dim=1)


# ------------------------------------------------------------------ geometry


def test_hull_samples_lie_on_the_surface_spread_by_area_with_outward_normals():
    points, normals = hull_surface_samples([cube(0.05), cube(0.05, center=(0.3, 0, 0))], 6000, np.random.default_rng(1))
    assert points.shape == normals.shape == (6000, 3)
    local = np.where(points[:, :1] > 0.15, points - [0.3, 0, 0], points)
    assert np.allclose(np.abs(local).max(axis=1), 0.05, atol=1e-9)  # on a face of one of the cubes
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert (np.sum(local * normals, axis=1) > 0).all()  # outward
    # 12 faces of equal area: each holds about 1/12 of the points.
    faces = np.round(normals).astype(int) @ [1, 3, 9] + 100 * (points[:, 0] > 0.15)
    counts = np.unique(faces, return_counts=True)[1]
    assert len(counts) == 12 and counts.min() > 6000 / 12 * 0.75


def test_faces_against_another_piece_are_not_exposed():
    left, right = cube(0.05, center=(-0.05, 0, 0)), cube(0.05, center=(0.05, 0, 0))  # share the face x = 0
    points, normals = exposed_surface([left, right], [left, right], count=2000, seed=0)
    assert points.shape == (2000, 3) and points.dtype == np.float32
    on_shared_face = (np.abs(points[:, 0]) < 1e-6) & (np.abs(points[:, 1:]).max(axis=1) < 0.049)
    assert not on_shared_face.any()  # the shared face is gone (but for its rim, within the tolerance)
    assert not inside_any(points + EXPOSURE_PROBE * normals, [left, right]).any()
    # Both outer ends are kept.
    assert (points[:, 0] < -0.099).any() and (points[:, 0] > 0.099).any()


def test_a_swallowed_link_keeps_its_whole_surface_and_the_draw_is_seeded():
    inner, body = cube(0.02), cube(0.2)
    points, _ = exposed_surface([inner], [inner, body], count=300, seed=3)
    assert points.shape == (300, 3) and np.allclose(np.abs(points).max(axis=1), 0.02, atol=1e-6)
    again, _ = exposed_surface([inner], [inner, body], count=300, seed=3)
    other, _ = exposed_surface([inner], [inner, body], count=300, seed=4)
    assert np.array_equal(points, again) and not np.array_equal(points, other)


def test_flat_and_degenerate_shapes():
    flat = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], dtype=np.float64)
    points, normals = hull_surface_samples([flat], 100, np.random.default_rng(0))
    assert points.shape == (100, 3) and np.allclose(points[:, 2], 0, atol=1e-6)
    line = np.array([[0, 0, 0], [0.1, 0, 0]], dtype=np.float64)
    points, _ = exposed_surface([line], [line], count=10)
    assert points.shape == (0, 3)


# ------------------------------------------------------------------ sampler


def test_z_axis_to_takes_z_to_the_direction_including_the_opposite_one():
    directions = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.6, 0.0, -0.8], [0.0, 0.0, -1.0 + 1e-7]])
    directions = directions / directions.norm(dim=1, keepdim=True)
    genotypes = torch.cat([torch.zeros(len(directions), 3), z_axis_to(directions)], dim=1)
    assert torch.allclose(approach_axes(genotypes), directions, atol=1e-5)


def test_samples_have_the_genotype_shape_and_stay_in_the_region():
    points, normals = cube_surface()
    sampler = SurfaceSampler(points=points, normals=normals, low=LOW, high=torch.full((3,), 0.06))
    genotypes = sampler.sample(500, generator=torch.Generator().manual_seed(0))
    assert genotypes.shape == (500, 7) and genotypes.dtype == torch.float32
    assert torch.allclose(genotypes[:, 3:].norm(dim=1), torch.ones(500), atol=1e-6) and (genotypes[:, 3] >= 0).all()
    assert ((genotypes[:, :3] >= LOW) & (genotypes[:, :3] < 0.06)).all()  # clipped into [low, high)
    assert sampler.sample(0, generator=torch.Generator()).shape == (0, 7)


def test_zero_offset_and_tilt_put_the_tcp_on_the_surface_facing_it():
    points, normals = cube_surface()
    sampler = SurfaceSampler(points=points, normals=normals, low=LOW, high=HIGH, min_offset=0.0, max_offset=0.0, max_tilt_deg=0.0)
    genotypes = sampler.sample(300, generator=torch.Generator().manual_seed(1))
    rows = nearest_rows(genotypes, points)
    assert torch.allclose(genotypes[:, :3], points[rows], atol=1e-6)
    assert torch.allclose(approach_axes(genotypes), -normals[rows], atol=1e-5)


def test_offsets_and_tilts_stay_in_their_ranges_and_rolls_vary():
    points, normals = cube_surface()
    sampler = SurfaceSampler(points=points, normals=normals, low=LOW, high=HIGH, min_offset=-0.02, max_offset=0.01, max_tilt_deg=25.0)
    genotypes = sampler.sample(2000, generator=torch.Generator().manual_seed(2))
    # The first draw picks the rows (the documented order): each genotype is its point moved
    # along its normal, by an offset in range.
    rows = torch.randint(len(points), (2000,), generator=torch.Generator().manual_seed(2))
    position = genotypes[:, :3]
    offset = ((position - points[rows]) * normals[rows]).sum(dim=1)
    assert torch.allclose(position, points[rows] + offset[:, None] * normals[rows], atol=1e-6)
    assert offset.min() >= -0.02 - 1e-6 and offset.max() <= 0.01 + 1e-6
    assert offset.min() < -0.015 and offset.max() > 0.005
    tilt = torch.rad2deg(torch.acos((approach_axes(genotypes) * -normals[rows]).sum(dim=1).clamp(-1, 1)))
    assert tilt.max() <= 25.0 + 1e-2 and tilt.max() > 20.0
    # Roll: the finger-closing (y) axes of genotypes at one face point every way around the normal.
    w, x, y, z = genotypes[:, 3:].unbind(1)
    closing = torch.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], dim=1)
    top = normals[rows, 2] > 0.99
    angles = torch.atan2(closing[top, 1], closing[top, 0])
    assert torch.histc(angles, bins=8, min=-math.pi, max=math.pi).min() > 0


def test_the_same_seed_gives_the_same_genotypes():
    points, normals = cube_surface()
    sampler = SurfaceSampler(points=points, normals=normals, low=LOW, high=HIGH)
    first = sampler.sample(64, generator=torch.Generator().manual_seed(7))
    assert torch.equal(first, sampler.sample(64, generator=torch.Generator().manual_seed(7)))
    assert not torch.equal(first, sampler.sample(64, generator=torch.Generator().manual_seed(8)))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"points": torch.zeros(4, 2)}, "points must be a floating"),
        ({"points": [[0.0, 0.0, 0.0]]}, "points must be a torch.Tensor"),
        ({"points": torch.zeros(0, 3), "normals": torch.zeros(0, 3)}, "same P >= 1"),
        ({"normals": torch.ones(3, 3)}, "same P"),
        ({"normals": torch.zeros(4, 3)}, "zero-length rows"),
        ({"points": torch.full((4, 3), math.nan)}, "NaN"),
        ({"min_offset": 0.02, "max_offset": 0.01}, "must not exceed"),
        ({"max_offset": 2.0}, "max_offset must be a finite number"),
        ({"max_tilt_deg": 91.0}, "max_tilt_deg must be a finite number"),
        ({"low": HIGH, "high": LOW}, ""),
    ],
)
def test_invalid_settings_are_refused(changes, message):
    settings = {"points": torch.zeros(4, 3), "normals": torch.tensor([[1.0, 0.0, 0.0]]).repeat(4, 1), "low": LOW, "high": HIGH, **changes}
    with pytest.raises(QDInputError, match=message):
        SurfaceSampler(**settings)


def test_a_negative_count_is_refused():
    points, normals = cube_surface(8)
    with pytest.raises(QDInputError, match="n must be"):
        SurfaceSampler(points=points, normals=normals, low=LOW, high=HIGH).sample(-1, generator=torch.Generator())


# ------------------------------------------------------------------ selection


def test_the_default_sampler_draws_the_papers_uniform_genotypes_unchanged():
    selection = ExploreSelection(low=LOW, high=HIGH).select(GridArchive(low=LOW, high=HIGH), 32, generator=torch.Generator().manual_seed(3))
    expected = initial_population(32, low=LOW, high=HIGH, generator=torch.Generator().manual_seed(3))
    assert torch.equal(selection.genotypes, expected)
    assert check_sampler("surface") == "surface" and SAMPLERS == ("uniform", "surface")
    with pytest.raises(QDInputError, match="sampler must be one of"):
        check_sampler("sphere")
    with pytest.raises(QDInputError, match="sample"):
        RandomSelection(low=LOW, high=HIGH, sampler=object())


def test_surface_sampling_grasps_far_more_often_on_the_fake_handle():
    evaluator = FakeEvaluator()
    low, high = evaluator.search_region()
    points, normals = evaluator.moving_link_surface()
    rates = {}
    for name, sampler in {
        "uniform": UniformSampler(low=low, high=high),
        "surface": SurfaceSampler(points=points, normals=normals, low=low, high=high),
    }.items():
        selection = make_selection("random", low=low, high=high, sampler=sampler)
        genotypes = selection.select(GridArchive(low=low, high=high), 512, generator=torch.Generator().manual_seed(0)).genotypes
        rates[name] = float(evaluator.evaluate(genotypes).grasp_success.float().mean())
    assert rates["surface"] > 0.9 and rates["uniform"] < 0.2, rates
