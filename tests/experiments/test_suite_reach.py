"""A suite that asks a small arm for a part beyond its reach: the table says so (an out_of_reach
verdict) and the run is not started. The reach map is a stand-in (every orientation reached up
to 30 cm from the base), so the test does not depend on the measured one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qdtraj_maniskill import robots
from qdtraj_maniskill.experiments.suite import STATUS_OUT_OF_REACH, SUITE_RESULTS_FILE, SuiteConfig, run_suite
from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, out_of_reach
from support.fake_evaluator import fake_factory


@pytest.fixture
def reaching_so100(monkeypatch):
    """SO-100 with a stand-in reach map: everything within 30 cm across the floor."""
    reach = robots.ROBOTS["so100"].reach
    distances = np.linspace(*reach.distances)
    table = np.broadcast_to((distances <= 0.30).astype(float), (len(reach.azimuths), reach.heights[2], len(distances)))
    stand_in = dataclasses.replace(reach, table=tuple(tuple(tuple(row) for row in block) for block in table.tolist()))
    monkeypatch.setitem(robots.ROBOTS, "so100", dataclasses.replace(robots.ROBOTS["so100"], reach=stand_in))


def _motion(task):
    return ObjectMotion(
        describe_object(task.urdf_path), task.scale, task.object_pose, task.joint, task.s_init, task.s_target,
        dict(task.hold),
    )  # fmt: skip


def test_the_small_box_is_in_reach_and_the_full_size_drawer_is_not(reaching_so100):
    small = load_task("experimental_box_small:hinge_close")
    assert out_of_reach(_motion(small), small.robot_pose, "so100") is None
    full = load_task("experimental_box:slider_open")  # the drawer's front, 60 cm from the base
    reason = out_of_reach(_motion(full), full.robot_pose, "so100")
    assert reason is not None and "beyond the so100's reach" in reason and " m across the floor" in reason
    assert out_of_reach(_motion(full), full.robot_pose, "panda") is None


def test_a_suite_reports_out_of_reach_instead_of_running(reaching_so100, tmp_path):
    config = SuiteConfig(
        suite="experimental_box", tasks=("slider_open",), robot="so100", generations=1, batch_size=2,
        out=str(tmp_path / "suite"),
    )  # fmt: skip
    result = run_suite(config, evaluator_factory=fake_factory, progress=False)
    assert result.executed == ()
    rows = pd.read_csv(Path(config.out) / SUITE_RESULTS_FILE, dtype=str, keep_default_na=False)
    assert list(rows.status) == [STATUS_OUT_OF_REACH]
    assert "beyond the so100's reach" in rows.verdict[0]
