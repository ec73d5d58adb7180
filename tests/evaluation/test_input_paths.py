"""The simulator side of reliable runs: uncookable collision meshes, Evaluator inputs, quiet start-up."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.genotypes import GenotypeError
from qdtraj_maniskill.envs.collision_cooking import MeshCookingError
from qdtraj_maniskill.evaluation.evaluator import Evaluator
from support.paths import REPO

BOX_MESH = REPO / "qdtraj_maniskill" / "assets" / "experimental_box" / "meshes" / "door.obj"


def hinge_urdf(folder: Path, collision_mesh: str) -> Path:
    """A two-link hinge whose door collides with ``collision_mesh`` and shows the box's door mesh."""
    (folder / "door_visual.obj").write_bytes(BOX_MESH.read_bytes())
    (folder / "base.obj").write_bytes(BOX_MESH.read_bytes())
    path = folder / "hinge.urdf"
    path.write_text(
        '<robot name="hinge"><link name="base"><collision><geometry><mesh '
        'filename="base.obj"/></geometry></collision></link>'
        '<link name="door"><visual><geometry><mesh filename="door_visual.obj"/></geometry></visual>'
        f'<collision><geometry><mesh filename="{collision_mesh}"/></geometry></collision></link>'
        '<joint name="hinge" type="revolute"><parent link="base"/><child link="door"/><origin xyz="0 0.5 0"/><axis '
        'xyz="0 0 1"/>'
        '<limit lower="0" upper="1.5"/></joint></robot>'
    )
    return path


def test_an_uncookable_collision_mesh_is_an_error_naming_it_or_an_explicit_fallback(tmp_path, caplog):
    (tmp_path / "broken.obj").write_text("this is not a mesh\n")
    task = {"urdf": str(hinge_urdf(tmp_path, "broken.obj")), "joint": "hinge", "s_init": 0.0, "s_target": 1.0}
    with pytest.raises(
        MeshCookingError, match=r"link 'door': collision mesh .*broken\.obj: PhysX cannot cook it"
    ) as caught:
        gym.make("ArticulationActivation-v0", task=task, robot_uids="floating_panda_gripper", render_backend="none")
    assert isinstance(caught.value, QDTrajError)
    with caplog.at_level(logging.WARNING, logger="qdtraj_maniskill"):
        env = gym.make(
            "ArticulationActivation-v0",
            task={**task, "cook_failure": "fallback_hull"},
            robot_uids="floating_panda_gripper",
            render_backend="none",
        )
    try:
        assert any(
            "broken.obj" in record.getMessage() and "convex hull" in record.getMessage() for record in caplog.records
        )
        door = next(link for link in env.unwrapped.object.links if link.name == "door")
        shapes = door._objs[0].get_collision_shapes()
        assert len(shapes) == 1, "the door keeps a collision shape"
        extent = np.ptp(shapes[0].get_vertices(), axis=0)
        visual = np.array(
            [
                [float(v) for v in line.split()[1:4]]
                for line in BOX_MESH.read_text().splitlines()
                if line.startswith("v ")
            ]
        )
        np.testing.assert_allclose(extent, np.ptp(visual, axis=0), rtol=1e-4)
    finally:
        env.close()


def test_evaluator_takes_numpy_and_lists_and_names_bad_input():
    evaluator = Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", num_workers=0)
    try:
        genotypes = handle_genotype("slider_open").repeat(2, 1)
        genotypes[1, 0] -= 0.05
        reference = evaluator.evaluate(genotypes)
        for given in (genotypes.numpy(), genotypes.numpy().astype(np.float64), genotypes.tolist()):
            result = evaluator.evaluate(given)
            assert torch.equal(result.fitness, reference.fitness) and torch.equal(
                result.trajectory, reference.trajectory
            )
        with pytest.raises(GenotypeError, match="0 rows"):
            evaluator.evaluate(np.zeros((0, 7), dtype=np.float32))
        with pytest.raises(GenotypeError, match="0 rows"):
            evaluator.evaluate(torch.zeros(0, 7))
        with pytest.raises(GenotypeError, match=r"rectangular \[N, 7\] list"):
            evaluator.evaluate([[0.0] * 7, [0.0] * 6])
        with pytest.raises(GenotypeError, match=r"shape \[N, 7\]"):
            evaluator.evaluate(np.zeros((2, 6)))
        with pytest.raises(GenotypeError, match="got str"):
            evaluator.evaluate("genotypes")
    finally:
        evaluator.close()


@pytest.mark.slow  # CI: test_reliability's workers_stay_quiet[sigint] asserts a run with workers prints one line
def test_sapien_vulkan_warning_is_not_printed_by_the_package_or_its_workers():
    code = (
        "from qdtraj_maniskill.evaluation.evaluator import Evaluator\n"
        "e = Evaluator('experimental_box:hinge_close', robot='floating_panda_gripper', num_workers=1)\n"
        "e.close()\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "libvulkan" not in out.stderr, out.stderr
