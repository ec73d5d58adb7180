"""The dev suite's push buttons, too shallow to pinch, are pressed: a tiny run on a coffee machine's
button finds successful presses, and its elites export as robot-driven replays."""

from __future__ import annotations

import json

import h5py
import pytest

from support.paths import SAMPLE_DIR, needs_dev


@needs_dev
@pytest.mark.slow
def test_a_tiny_run_presses_a_coffee_machine_button_and_exports_it(tmp_path):
    from qdtraj_maniskill.experiments.run import RunConfig, run_qd
    from qdtraj_maniskill.uses.export import export_run

    config = RunConfig(
        task="partnet_dev:coffee_103127_button0_press",
        partnet_dir=str(SAMPLE_DIR),
        generations=1,
        batch_size=16,
        num_workers=0,
        out=str(tmp_path / "run"),
    )
    result = run_qd(config, progress=False)
    assert "interaction" in result.summary["remedies"]
    assert result.summary["fingerprint"]["fields"]["interaction"] == "press"
    assert result.summary["final"]["num_successes"] > 0, "the closed gripper presses the button in"
    export_run(tmp_path / "run", tmp_path / "export", limit=1, progress=False)
    dataset = json.loads((tmp_path / "export" / "trajectory.json").read_text())
    assert len(dataset["episodes"]) == 1
    with h5py.File(tmp_path / "export" / "trajectory.h5", "r") as episodes:
        gripper = episodes["traj_0"]["actions"][:, -1]
    assert gripper.min() == gripper.max() == -1.0, "the gripper stays closed, a pusher, all along"
