"""The convex-shape inside tests that the grasp and press candidates are built on."""

from __future__ import annotations

import numpy as np
import pytest

from qdtraj_maniskill.envs.link_surface import ConvexSet


@pytest.mark.parametrize("tolerance", [0.002, 0.0, -0.003])
def test_any_inside_answers_as_the_point_test_does_group_by_group(tolerance):
    rng = np.random.default_rng(7)
    shapes = [
        rng.normal(size=(30, 3)) * rng.uniform(0.01, 0.05, size=3) + rng.uniform(-0.1, 0.1, size=3) for _ in range(25)
    ]
    solids = ConvexSet(shapes)
    # Groups the size of a candidate's probes, some far from every shape, some straddling them.
    groups = rng.uniform(-0.12, 0.12, size=(400, 1, 3)) + rng.normal(size=(400, 40, 3)) * 0.02
    expected = solids.inside(groups.reshape(-1, 3), tolerance).reshape(400, 40).any(axis=1)
    assert 0 < expected.sum() < 400, "the case should mix groups inside and outside"
    assert np.array_equal(solids.any_inside(groups, tolerance), expected)
    assert not solids.any_inside(groups[:0], tolerance).size and not solids.any_inside(groups[:, :0], tolerance).any()
