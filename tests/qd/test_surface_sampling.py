"""The surface genotype sampler and the grasp candidates it draws from (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from qdtraj_maniskill.core.validation import QDInputError
from qdtraj_maniskill.envs.link_surface import (
    GRIPPER_CLEARANCE,
    GRIPPER_PROBES,
    MAX_PINCH,
    PALM_BEYOND_FINGERS,
    PANDA_OPENING,
    ConvexSet,
    grasp_candidates,
    gripper_probes,
    hull_surface_samples,
    surface_shape_points,
)
from qdtraj_maniskill.experiments.run import ConfigError, RunConfig, load_run_config, run_qd
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.initialisation import SAMPLERS, UniformSampler, check_sampler, initial_population
from qdtraj_maniskill.qd.mutation import rotation_angle_deg
from qdtraj_maniskill.qd.selection import ExploreSelection, RandomSelection, make_selection
from qdtraj_maniskill.qd.surface_sampling import SurfaceSampler
from support.fake_evaluator import FakeEvaluator, fake_factory

LOW, HIGH = torch.full((3,), -0.3), torch.full((3,), 0.3)


def box(half, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    half = np.broadcast_to(np.asarray(half, dtype=np.float64), (3,))
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    return corners * half + np.asarray(center)


def cube(half: float = 0.05, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    return box(half, center)


def rotation_matrices(poses: np.ndarray) -> np.ndarray:
    """``[N, 3, 3]`` rotation matrices (columns: the x, y, z axes) of wxyz quaternions."""
    w, x, y, z = poses[:, 3], poses[:, 4], poses[:, 5], poses[:, 6]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=1),
            np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=1),
            np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=2,
    )


PANEL = box((0.2, 0.01, 0.15))
"""A 40 x 2 x 30 cm door panel: thin along y."""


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


def test_thickness_is_the_run_through_the_shape_along_the_inward_normal():
    points, normals, thickness = hull_surface_samples([PANEL], 3000, np.random.default_rng(0), with_thickness=True)
    broad = np.abs(normals[:, 1]) > 0.99
    assert np.allclose(thickness[broad], 0.02, atol=1e-9)
    across_x = np.abs(normals[:, 0]) > 0.99
    assert np.allclose(thickness[across_x], 0.4, atol=1e-9)


def test_shallow_jaws_keep_the_part_s_edge_within_their_depth():
    """A gripper whose jaws leave room 1.5 cm behind the TCP (the Koch's): its candidates hold
    the panel's rim within the reach of its palm probes (that depth, the palm's step beyond it,
    and the probes' 2.5 cm to either side of the approach), which the panda's candidates pass."""
    depth = 0.015
    bound = math.hypot(depth + PALM_BEYOND_FINGERS, 0.025) + GRIPPER_CLEARANCE

    def rim_margin(poses):
        return np.minimum(0.2 - np.abs(poses[:, 0]), 0.15 - np.abs(poses[:, 2]))

    shallow = grasp_candidates([PANEL], [PANEL], count=200, seed=0, opening=0.05, finger_depth=depth)
    assert rim_margin(shallow).max() < bound
    assert rim_margin(grasp_candidates([PANEL], [PANEL], count=200, seed=0, opening=0.05)).max() > bound
    probes, _, _ = gripper_probes(PANDA_OPENING)
    assert np.array_equal(probes, GRIPPER_PROBES)


def test_candidates_straddle_the_thin_panel_from_its_rim_without_touching_it():
    poses = grasp_candidates([PANEL], [PANEL], count=400, seed=0)
    assert poses.shape == (400, 7) and poses.dtype == np.float32
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1, atol=1e-5) and (poses[:, 3] >= 0).all()
    frames = rotation_matrices(poses.astype(np.float64))
    closing, approach = frames[:, :, 1], frames[:, :, 2]
    # The fingers close across the panel's thickness (y), the TCP is midway through it, and
    # the approach runs in the panel's plane.
    assert np.allclose(np.abs(closing[:, 1]), 1, atol=1e-5)
    assert np.allclose(poses[:, 1], 0, atol=1e-6)
    assert np.allclose(approach[:, 1], 0, atol=1e-5)
    # Only near the rim can the palm stay outside: within the fingers' reach (4 cm) of an edge.
    margin = np.minimum(0.2 - np.abs(poses[:, 0]), 0.15 - np.abs(poses[:, 2]))
    assert margin.max() < 0.056
    # No probe of the gripper is inside the panel.
    probes = poses[:, None, :3].astype(np.float64) + GRIPPER_PROBES @ frames.transpose(0, 2, 1)
    assert not ConvexSet([PANEL]).inside(probes.reshape(-1, 3), 0.002).any()
    again = grasp_candidates([PANEL], [PANEL], count=400, seed=0)
    assert np.array_equal(poses, again) and not np.array_equal(
        poses, grasp_candidates([PANEL], [PANEL], count=400, seed=1)
    )


def test_probe_groups_reject_the_candidates_that_all_probes_at_once_reject(monkeypatch):
    from qdtraj_maniskill.envs import link_surface

    groups = np.concatenate(link_surface.PROBE_GROUPS)
    assert sorted(groups.tolist()) == list(range(len(GRIPPER_PROBES)))
    # A handle in front of a panel: most candidates on the handle collide with the panel.
    handle, panel = box((0.01, 0.06, 0.01), (0.0, 0.0, 0.04)), box((0.2, 0.2, 0.01))
    grouped = grasp_candidates([handle], [handle, panel], count=300, seed=2)
    monkeypatch.setattr(link_surface, "PROBE_GROUPS", (np.arange(len(GRIPPER_PROBES)),))
    assert np.array_equal(grouped, grasp_candidates([handle], [handle, panel], count=300, seed=2))


def test_a_handle_link_gets_its_share_of_the_candidates_of_a_part_of_several_links():
    """A door panel and a small lever on it, each a link of the moving part: drawn by area the
    lever gets a few % of the candidates; half the points in equal shares per link give it far
    more. One link (or none named) is the draw by area, pose for pose."""
    panel, lever = box((0.01, 0.25, 0.4)), box((0.012, 0.06, 0.01), center=(-0.04, 0.12, 0.0))
    stem = box((0.02, 0.008, 0.008), center=(-0.02, 0.12, 0.0))
    shapes, links = [panel, lever, stem], [[0], [1, 2]]
    on_lever = lambda poses: float(np.mean(poses[:, 0] < -0.015))  # noqa: E731
    by_area = grasp_candidates(shapes, shapes, count=600, seed=3)
    shared = grasp_candidates(shapes, shapes, count=600, seed=3, links=links)
    assert on_lever(by_area) < 0.05 and on_lever(shared) > 0.25, (on_lever(by_area), on_lever(shared))
    assert np.array_equal(by_area, grasp_candidates(shapes, shapes, count=600, seed=3, links=[[0, 1, 2]]))
    assert np.array_equal(by_area, grasp_candidates(shapes, shapes, count=600, seed=3, links=[[0, 1, 2], []]))


def test_no_candidate_on_a_part_too_thick_to_straddle_or_with_no_room():
    thick = box((0.2, 0.2, 0.2))
    assert 0.4 > MAX_PINCH and grasp_candidates([thick], [thick], count=50).shape == (0, 7)
    # A thin plate sandwiched between two big blocks: every gripper pose collides.
    plate = box((0.1, 0.01, 0.1))
    walls = [box((0.3, 0.05, 0.3), center=(0, 0.065, 0)), box((0.3, 0.05, 0.3), center=(0, -0.065, 0))]
    assert grasp_candidates([plate], [plate, *walls], count=50).shape == (0, 7)


def test_inside_matches_the_full_plane_test_and_each_point_is_judged_alone():
    # Shapes that overlap, share faces and have many facets; points near their faces.
    rng = np.random.default_rng(3)
    shapes = [cube(0.05), box((0.08, 0.02, 0.03), (0.06, 0.0, 0.0)), rng.normal(size=(60, 3)) * 0.04 + [0.0, 0.05, 0.0]]
    solids = ConvexSet(shapes)
    points = np.concatenate(
        [rng.uniform(-0.15, 0.15, size=(3000, 3)), shapes[0] * rng.uniform(0.98, 1.02, size=(8, 1))]
    )
    tolerance = 0.002
    reference = np.zeros(len(points), dtype=bool)
    for planes in solids.planes:  # every plane of every shape, no box or batch
        reference |= (points @ planes[:, :3].T + planes[:, 3] <= -tolerance).all(axis=1)
    inside = solids.inside(points, tolerance)
    assert 0 < inside.sum() < len(points)
    assert np.array_equal(inside, reference)
    # The candidates' probe groups rely on it: a point's verdict does not depend on the others.
    subset = rng.permutation(len(points))[:700]
    assert np.array_equal(solids.inside(points[subset], tolerance), inside[subset])


def test_primitive_shapes_are_drawn_on_their_surface():
    from sapien import physx

    material = physx.PhysxMaterial(0.5, 0.5, 0.0)
    sphere = surface_shape_points(physx.PhysxCollisionShapeSphere(0.03, material))
    assert np.allclose(np.linalg.norm(sphere, axis=1), 0.03, atol=1e-6) and np.ptp(sphere, axis=0).min() > 0.059
    cylinder = surface_shape_points(physx.PhysxCollisionShapeCylinder(0.02, 0.1, material))  # axis along x
    assert np.allclose(np.abs(cylinder[:, 0]), 0.1, atol=1e-6) and np.allclose(
        np.linalg.norm(cylinder[:, 1:], axis=1), 0.02, atol=1e-6
    )
    capsule = surface_shape_points(physx.PhysxCollisionShapeCapsule(0.02, 0.1, material))
    to_axis = np.linalg.norm(capsule - np.clip(capsule[:, :1], -0.1, 0.1) * [1, 0, 0], axis=1)
    assert np.allclose(to_axis, 0.02, atol=1e-6) and np.isclose(np.abs(capsule[:, 0]).max(), 0.12, atol=1e-6)


def test_flat_and_degenerate_shapes():
    flat = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], dtype=np.float64)
    points, normals = hull_surface_samples([flat], 100, np.random.default_rng(0))
    assert points.shape == (100, 3) and np.allclose(points[:, 2], 0, atol=1e-6)
    line = np.array([[0, 0, 0], [0.1, 0, 0]], dtype=np.float64)
    assert grasp_candidates([line], [line], count=10).shape == (0, 7)


# ------------------------------------------------------------------ sampler


def candidates_on_the_panel(count: int = 256) -> torch.Tensor:
    return torch.from_numpy(grasp_candidates([PANEL], [PANEL], count=count, seed=0))


def test_samples_are_candidates_varied_by_the_mutation_and_stay_in_the_region():
    candidates = candidates_on_the_panel()
    high = torch.tensor([0.3, 0.3, 0.14])  # cuts the panel's top rim: clipped into [low, high)
    sampler = SurfaceSampler(candidates=candidates, low=LOW, high=high, position_step=0.01, max_rotation_deg=15.0)
    genotypes = sampler.sample(500, generator=torch.Generator().manual_seed(0))
    assert genotypes.shape == (500, 7) and genotypes.dtype == torch.float32
    assert torch.allclose(genotypes[:, 3:].norm(dim=1), torch.ones(500), atol=1e-6) and (genotypes[:, 3] >= 0).all()
    assert ((genotypes[:, :3] >= LOW) & (genotypes[:, :3] < high)).all()
    # The first draw picks the candidate rows (the documented order); the rest is the mutation.
    parents = candidates[torch.randint(len(candidates), (500,), generator=torch.Generator().manual_seed(0))]
    inside = parents[:, 2] < 0.13
    step = (genotypes[:, :3] - parents[:, :3])[inside].abs()
    assert step.max() <= 0.01 + 1e-6 and step.max() > 0.009
    angle = rotation_angle_deg(parents[:, 3:], genotypes[:, 3:])
    assert angle.max() <= 15.0 + 1e-2 and angle.max() > 12.0
    assert sampler.sample(0, generator=torch.Generator()).shape == (0, 7)


def test_the_same_seed_gives_the_same_genotypes():
    sampler = SurfaceSampler(candidates=candidates_on_the_panel(), low=LOW, high=HIGH)
    first = sampler.sample(64, generator=torch.Generator().manual_seed(7))
    assert torch.equal(first, sampler.sample(64, generator=torch.Generator().manual_seed(7)))
    assert not torch.equal(first, sampler.sample(64, generator=torch.Generator().manual_seed(8)))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"candidates": torch.zeros(4, 6)}, "shape"),
        ({"candidates": [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]}, "candidates must be a torch.Tensor"),
        ({"candidates": torch.zeros(0, 7)}, "no grasp candidate"),
        ({"candidates": torch.zeros(3, 7)}, "zero-norm"),
        ({"candidates": torch.full((3, 7), math.nan)}, "NaN"),
        ({"position_step": -0.01}, "position_step"),
        ({"max_rotation_deg": 200.0}, "max_rotation_deg"),
        ({"low": HIGH, "high": LOW}, None),
    ],
)
def test_invalid_settings_are_refused(changes, message):
    candidates = torch.tensor([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]).repeat(3, 1)
    with pytest.raises(QDInputError, match=message):
        SurfaceSampler(**{"candidates": candidates, "low": LOW, "high": HIGH, **changes})


def test_a_negative_count_is_refused():
    sampler = SurfaceSampler(candidates=candidates_on_the_panel(8), low=LOW, high=HIGH)
    with pytest.raises(QDInputError, match="n must be"):
        sampler.sample(-1, generator=torch.Generator())


# ------------------------------------------------------------------ selection


def test_the_default_sampler_draws_the_papers_uniform_genotypes_unchanged():
    selection = ExploreSelection(low=LOW, high=HIGH).select(
        GridArchive(low=LOW, high=HIGH), 32, generator=torch.Generator().manual_seed(3)
    )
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
    rates = {}
    for name, sampler in {
        "uniform": UniformSampler(low=low, high=high),
        "surface": SurfaceSampler(candidates=evaluator.grasp_candidates(), low=low, high=high),
    }.items():
        selection = make_selection("random", low=low, high=high, sampler=sampler)
        genotypes = selection.select(
            GridArchive(low=low, high=high), 512, generator=torch.Generator().manual_seed(0)
        ).genotypes
        rates[name] = float(evaluator.evaluate(genotypes).grasp_success.float().mean())
    assert rates["surface"] > 0.9 and rates["uniform"] < 0.2, rates


# ------------------------------------------------------------------ runs


class NoCandidates(FakeEvaluator):
    def grasp_candidates(self) -> torch.Tensor:
        return torch.zeros(0, 7)


class NoGeometry(FakeEvaluator):
    grasp_candidates = None


def test_a_surface_run_records_its_sampler_and_cannot_resume_as_another(tmp_path):
    config = RunConfig(
        task="fake:handle", generations=2, batch_size=32, sampler="surface", out=str(tmp_path / "run"), num_workers=0
    )
    result = run_qd(config, evaluator_factory=fake_factory, progress=False)
    assert result.summary["config"]["sampler"] == "surface" and result.summary["sampler_used"] == "surface"
    assert RunConfig.load_yaml(tmp_path / "run" / "config.yaml").sampler == "surface"
    uniform = run_qd(
        config.replace(sampler="uniform", out=str(tmp_path / "uniform")), evaluator_factory=fake_factory, progress=False
    )
    assert result.stats.num_successes > 3 * uniform.stats.num_successes
    with pytest.raises(ConfigError, match="sampler"):
        run_qd(
            config.replace(sampler="uniform", generations=3),
            evaluator_factory=fake_factory,
            resume_run=True,
            progress=False,
        )


def test_a_checkpoint_from_before_the_sampler_setting_resumes_as_uniform(tmp_path):
    out = tmp_path / "old"
    config = RunConfig(task="fake:handle", generations=2, batch_size=16, out=str(out), num_workers=0)
    run_qd(config, evaluator_factory=fake_factory, progress=False)
    checkpoint = torch.load(out / "checkpoint.pt", weights_only=True)
    del checkpoint["config"]["sampler"]
    torch.save(checkpoint, out / "checkpoint.pt")
    assert load_run_config(out).sampler == "uniform"
    assert RunConfig.from_stored({"task": "fake:handle"}).sampler == "uniform"
    with pytest.raises(ConfigError, match="sampler"):
        run_qd(
            config.replace(sampler="surface", generations=3),
            evaluator_factory=fake_factory,
            resume_run=True,
            progress=False,
        )


def test_a_link_without_candidates_falls_back_to_uniform_and_an_evaluator_without_geometry_is_refused(tmp_path):
    config = RunConfig(
        task="fake:handle", generations=1, batch_size=8, sampler="surface", out=str(tmp_path / "a"), num_workers=0
    )
    result = run_qd(config, evaluator_factory=lambda c: NoCandidates(), progress=False)
    assert result.summary["sampler_used"] == "uniform"
    with pytest.raises(ConfigError, match="grasp_candidates"):
        run_qd(config.replace(out=str(tmp_path / "b")), evaluator_factory=lambda c: NoGeometry(), progress=False)
    assert not (tmp_path / "b").exists()
