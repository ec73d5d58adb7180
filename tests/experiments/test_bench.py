"""The benchmark script's figures are computed from a real run (tiny sizes; the timings themselves are not checked)."""

from __future__ import annotations

import math

import pytest

from qdtraj_maniskill.experiments.bench import bench_case
from support.paths import FULL_TRAVEL_TOLERANCE


def test_bench_case_reports_consistent_figures():
    row = bench_case("slider_open", "panda", n=6, workers=1, seed=0, full_repeats=1)
    assert row["evals_per_s"] > 0 and row["ms_per_eval_per_core"] > 0
    for key in ("physics_share", "ik_share", "full_eval_physics_share"):
        assert 0 < row[key] < 1, key
    assert row["physics_share"] + row["ik_share"] < 1
    for key in ("start_collision_rate", "grasp_rate", "success_rate"):
        assert 0 <= row[key] <= 1 and math.isfinite(row[key])
    # The handle genotype holds the grasp for the whole schedule.
    assert row["full_eval_fitness"] == pytest.approx(1.0, abs=FULL_TRAVEL_TOLERANCE)
