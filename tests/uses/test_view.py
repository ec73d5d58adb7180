"""``qdtraj view``: the scene built from a run folder (no browser), the panel and playback driven
from Python, the grasp families, the bad inputs, and the page in a real headless browser.

The runs are tiny hand-built folders of the experimental box's door handle (``tiny_runs``): a
panda run for the arm's frames and a floating-gripper run for the browser, whose three meshes
keep a software-rendered page quick.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from qdtraj_maniskill.cli import main
from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.uses.view.archive_arrays import ARCHIVE_FORMAT, read_archive_arrays, success_threshold
from qdtraj_maniskill.uses.view.families import (
    MIN_FAMILY_CELLS,
    SUMMARY_KEY,
    family_lines,
    grasp_families,
    grasped_links,
    task_families,
)
from qdtraj_maniskill.uses.view.run_data import ViewInputError, load_view_run
from qdtraj_maniskill.uses.view.scene import GRASP, NO_GRASP, SUCCESS, ViewScene, fitness_colours, pose_matrices
from support.paths import SAMPLE_DIR
from support.tiny_runs import make_run

viser = pytest.importorskip(
    "viser", reason="the viewer needs viser (pip install 'qdtraj-maniskill[view]'; the test extra has it)"
)

from qdtraj_maniskill.uses.view.app import ViewApp, check_port  # noqa: E402
from qdtraj_maniskill.uses.view.server import CONTROL_RATE_HZ, RunPage  # noqa: E402
from qdtraj_maniskill.uses.view.suite_index import SuitePage, is_suite_folder  # noqa: E402

POSE_TOLERANCE = 1e-4
"""Metres: the archive records poses in float32, and the robot's base is recovered through the
forward kinematics of recorded joint positions (PhysX's, read back after each step)."""
HANDLE_OFFSETS = [(2, 0.0), (2, 0.03), (2, -0.03), (2, 0.05), (0, 0.06)]
"""Along the door's vertical handle bar (z), and one 6 cm off it in x (no grasp)."""


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("runs") / "panda", "hinge_close", "panda", HANDLE_OFFSETS)


@pytest.fixture(scope="module")
def gripper_run(tmp_path_factory) -> Path:
    return make_run(
        tmp_path_factory.mktemp("runs") / "gripper", "hinge_close", "floating_panda_gripper", HANDLE_OFFSETS
    )


@pytest.fixture
def server():
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


# ---------------------------------------------------------------------- the run folder, without torch


def test_the_archive_reads_as_numpy_as_the_archive_loads(panda_run, tmp_path):
    from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
    from qdtraj_maniskill.experiments import suite
    from qdtraj_maniskill.qd.archive import ARCHIVE_FORMAT as FORMAT
    from qdtraj_maniskill.qd.archive import GridArchive
    from qdtraj_maniskill.runs import layout
    from qdtraj_maniskill.uses.view import run_data, suite_index

    # The viewer's copies of names whose modules import torch.
    assert (ARCHIVE_FORMAT, success_threshold()) == (FORMAT, SUCCESS_THRESHOLD)
    for name in ("CONFIG_FILE", "ARCHIVE_FILE", "SUMMARY_FILE", "CHECKPOINT_FILE"):
        assert getattr(run_data, name) == getattr(layout, name), name
    for name in ("SUITE_RESULTS_FILE", "SUITE_CONFIG_FILE", "SUITE_BARS_FILE"):
        assert getattr(suite_index, name) == getattr(suite, name), name
    arrays = read_archive_arrays(panda_run / "archive.pt")
    archive = GridArchive.load(panda_run / "archive.pt")
    elites = archive.elites
    for name in ("cell_index", "genotype", "fitness", "grasp", "success", "generation", "trajectory"):
        assert np.array_equal(getattr(arrays, name), getattr(elites, name).numpy()), name
    assert set(arrays.extra) == set(elites.extra)
    for name, values in elites.extra.items():
        assert np.array_equal(arrays.extra[name], values.numpy()), name
    assert arrays.dims == archive.dims and arrays.num_cells == archive.num_cells
    assert np.array_equal(arrays.low, archive.low.numpy()) and arrays.cell_size == archive.cell_size

    broken = tmp_path / "archive.pt"
    broken.write_bytes((panda_run / "archive.pt").read_bytes()[:300])
    with pytest.raises(CorruptFileError, match=str(broken)):
        read_archive_arrays(broken)


def test_the_view_imports_neither_torch_nor_the_simulator(panda_run):
    code = (
        "import sys; from qdtraj_maniskill.uses.view.app import ViewApp; "
        "from qdtraj_maniskill.uses.view.scene import ViewScene; "
        "from qdtraj_maniskill.uses.view.run_data import load_view_run; "
        f"ViewScene(load_view_run({str(panda_run)!r})).frames(0); "
        "print(sorted(m for m in ('torch', 'mani_skill', 'sapien') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# ---------------------------------------------------------------------- the scene


def _triangle_soup(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The triangles as sorted rows of corners, each triangle started at its smallest corner
    (its winding kept), so that two readers' vertex orders do not matter."""
    corners = np.asarray(vertices, dtype=np.float32)[np.asarray(faces)].round(5)
    first = np.array([min(range(3), key=lambda k: tuple(triangle[k])) for triangle in corners], dtype=int)
    rolled = np.stack([np.roll(triangle, -k, axis=0) for triangle, k in zip(corners, first)]).reshape(-1, 9)
    return rolled[np.lexsort(rolled.T[::-1])]


def test_obj_meshes_read_as_trimesh_reads_them(tmp_path):
    import trimesh

    from qdtraj_maniskill.assets.experimental_box import SHIPPED_DIR
    from qdtraj_maniskill.partnet import URDFError
    from qdtraj_maniskill.uses.view.meshes import read_obj

    files = sorted((SHIPPED_DIR / "meshes").glob("*.obj"))
    # The dataset's meshes, where present: "f 1//1 2//2 3//3" faces.
    files += sorted(SAMPLE_DIR.glob("*/textured_objs/*.obj"))[:40]
    polygon = tmp_path / "polygon.obj"
    polygon.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\nf -4 -2 -1\n")
    for path in [*files, polygon]:
        ours = read_obj(path)
        theirs = trimesh.load(path, force="mesh", process=False, skip_materials=True)
        assert np.allclose(
            _triangle_soup(ours.vertices, ours.faces), _triangle_soup(theirs.vertices, theirs.faces), atol=1e-5
        ), path
    broken = tmp_path / "broken.obj"
    broken.write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(URDFError, match="a face names a vertex"):
        read_obj(broken)


def test_the_scene_draws_the_task_object_and_every_elite_as_the_archive_holds_them(panda_run):
    run = load_view_run(panda_run)
    scene = ViewScene(run)
    task, archive = run.task, run.archive
    assert task == load_task("experimental_box:hinge_close")

    # The object: each link's visual boxes, posed at s_init; the box's visuals are its collision boxes.
    poses = scene.object.link_poses()
    description = describe_object(task.urdf_path)
    meshes = {mesh.link: mesh for mesh in scene.object.meshes}
    assert set(meshes) == {"cabinet", "door", "drawer"}
    assert {link for link, mesh in meshes.items() if mesh.moving} == {"door"}
    root = pose_matrices(task.object_pose)
    for link, mesh in meshes.items():
        vertices = mesh.triangles.transformed(poses[link]).vertices
        low, high = description.bounds({task.joint: task.s_init}, task.scale, links=[link])
        world_low, world_high = low + root[:3, 3], high + root[:3, 3]  # the box stands unrotated
        assert np.allclose(vertices.min(axis=0), world_low, atol=1e-5) and np.allclose(
            vertices.max(axis=0), world_high, atol=1e-5
        ), link
        assert mesh.triangles.faces.max() < len(mesh.triangles.vertices)

    # The elites: one point each at its start, coloured by kind; no grasp hidden by default.
    assert np.allclose(scene.starts, archive.genotype[:, :3] @ root[:3, :3].T + root[:3, 3], atol=1e-6)
    kinds = np.where(archive.success, SUCCESS, np.where(archive.grasp, GRASP, NO_GRASP))
    assert np.array_equal(scene.kind, kinds) and (scene.kind == SUCCESS).sum() >= 3 and (scene.kind == NO_GRASP).any()
    success = scene.kind == SUCCESS
    assert np.array_equal(scene.colours[success], fitness_colours(archive.fitness[success], archive.threshold))
    assert not np.array_equal(scene.colours[scene.kind == NO_GRASP][0], scene.colours[success][0])
    assert np.array_equal(scene.shown(), scene.kind != NO_GRASP)
    assert scene.shown(no_grasps=True).all()
    assert np.array_equal(scene.shown(min_fitness=0.99), (scene.kind != NO_GRASP) & (archive.fitness >= 0.99))
    best = scene.best_rows()
    assert archive.fitness[best[0]] == archive.fitness[archive.grasp].max()
    assert set(scene.spread_rows().tolist()) <= set(np.flatnonzero(success).tolist())


def test_a_trajectory_plays_its_recorded_poses(panda_run, gripper_run):
    for folder, base_link in ((panda_run, "panda_link0"), (gripper_run, "root")):
        scene = ViewScene(load_view_run(folder))
        archive, task = scene.archive, scene.task
        row = int(scene.best_rows(1)[0])
        frames = scene.frames(row)
        assert len(frames) == archive.trajectory.shape[1]
        root = pose_matrices(task.object_pose)
        # The TCP is the recorded one in the world, frame by frame.
        assert np.allclose(frames.tcp, root @ pose_matrices(archive.trajectory[row]), atol=1e-9)
        assert np.allclose(frames.robot["panda_hand"][:, :3, 3], frames.tcp[:, :3, 3], atol=0.12)
        # The robot's root stays where the task (panda) or the start (floating gripper) put it:
        # the recorded joint positions, in this viewer's joint order, give the recorded TCP path.
        poses = scene.robot.path_poses(frames.tcp, archive.extra["qpos"][row].astype(np.float64))
        base = poses[base_link]
        assert np.abs(base - base[0]).max() < POSE_TOLERANCE
        if base_link == "panda_link0":
            assert np.allclose(base[0], pose_matrices(task.robot_pose), atol=POSE_TOLERANCE)
            assert frames.whole_arm and {"panda_link0", "panda_link7", "panda_hand"} <= set(frames.robot)
        # The door follows the recorded joint path.
        joint = archive.extra["joint_pos"][row]
        assert np.array_equal(frames.joint_pos, joint.astype(np.float64))
        for t in (0, len(frames) // 2, len(frames) - 1):
            assert np.allclose(frames.moving_part["door"][t], scene.object.link_poses(float(joint[t]))["door"])
        assert abs(joint[-1] - joint[0]) > 0.5  # a successful close swings the door


def test_the_viewer_knows_the_robots_and_the_env_as_maniskill_builds_them(panda_run):
    import gymnasium as gym
    from mani_skill.agents.registration import REGISTERED_AGENTS
    from mani_skill.agents.robots import FloatingPandaGripper, Panda

    from qdtraj_maniskill.robots import ROBOTS
    from qdtraj_maniskill.uses.view.robot import load_robot_model, maniskill_asset_dir

    for uid, robot in ROBOTS.items():
        if robot.urdf is not None:
            assert Path(REGISTERED_AGENTS[uid].agent_cls.urdf_path) == maniskill_asset_dir() / robot.urdf
    for agent in (Panda, FloatingPandaGripper):
        assert ROBOTS[agent.uid].tcp_link == agent.ee_link_name
        env = gym.make(
            "ArticulationActivation-v0",
            task="experimental_box:hinge_close",
            robot_uids=agent.uid,
            render_backend="none",
        ).unwrapped
        try:
            names = [joint.name for joint in env.agent.robot.get_active_joints()]
            assert load_robot_model(agent.uid).joint_names == names
            assert env.control_freq == CONTROL_RATE_HZ
            # The door's pose at a joint value: the simulator's and the viewer's.
            env.reset(seed=0)
            qpos = env.object.get_qpos()
            index = [joint.name for joint in env.object.get_active_joints()].index("door_hinge")
            qpos[:, index] = 0.7
            env.object.set_qpos(qpos)
            door = next(link for link in env.object.get_links() if link.name == "door")
            simulated = door.pose.sp.to_transformation_matrix()
        finally:
            env.close()
        scene = ViewScene(load_view_run(panda_run))
        assert np.allclose(scene.object.link_poses(0.7)["door"], simulated, atol=1e-5)


# ---------------------------------------------------------------------- families


def test_grasp_families_are_regions_of_successful_cells_sharing_faces():
    bar = np.stack([np.full(8, 10), np.full(8, 4), 30 + np.arange(8)], axis=1)  # a vertical strip of 8 cells
    edge = bar[:6] + [1, 1, 0]  # beside it, touching at edges only: another family
    gap = bar[:6] + [0, 0, 9]  # one empty cell above the strip: another family
    small = np.array([[30, 4, 30], [30, 4, 31], [31, 4, 31]])  # too small a region
    failed = bar + [5, 0, 0]  # not successful
    cells = np.concatenate([bar, edge, gap, small, failed])
    positions = (cells + 0.5) * 0.01 + np.linspace(-0.003, 0.003, len(cells))[:, None]
    fitness = np.linspace(0.7, 1.0, len(cells))
    success = np.arange(len(cells)) < len(cells) - len(failed)
    grouping = grasp_families(cells, positions, fitness, success)
    assert [f.count for f in grouping] == [8, 6, 6] and (grouping.scattered_starts, grouping.scattered_regions) == (
        3,
        1,
    )
    first = grouping[0]
    assert first.rows.tolist() == list(range(8)) and first.link == ""
    assert first.extent_cm == pytest.approx((100 * np.ptp(positions[:8], axis=0)).round(1).tolist())
    assert first.fitness_min == pytest.approx(fitness[0]) and first.fitness_max == pytest.approx(fitness[7])
    assert np.allclose(first.centre, positions[:8].mean(axis=0))
    assert grasp_families(cells, positions, fitness, success, min_cells=1).scattered_starts == 0

    # The same strip on two links is two regions.
    links = np.array(["door"] * 4 + ["handle"] * 4 + ["door"] * (len(cells) - 8), dtype=object)
    by_link = grasp_families(cells, positions, fitness, success, links=links, min_cells=4)
    assert sorted((f.link, f.count) for f in by_link if f.rows[0] < 8) == [("door", 4), ("handle", 4)]

    summary = grouping.to_summary()
    assert json.loads(json.dumps(summary)) == summary
    assert summary["families"][0] == first.to_dict() and set(first.to_dict()) == {
        "link",
        "count",
        "centre_m",
        "extent_cm",
        "fitness_min",
        "fitness_max",
    }
    lines = family_lines(summary, shown=2)
    assert lines[0].endswith(f"at least {MIN_FAMILY_CELLS} cells; object frame): 3")
    assert lines[1] == f"  1. {first.describe()}" and " starts around (0.10, 0.04, 0.3" in lines[1]
    assert lines[2:] == [
        "  2. " + grouping[1].describe(),
        "  ... and 1 smaller (6 starts)",
        "  scattered: 3 successful starts in 1 smaller regions",
    ]
    none = grasp_families(cells, positions, fitness, np.zeros(len(cells), dtype=bool)).to_summary()
    assert family_lines(none)[1:] == [] and none["families"] == []


def test_the_grasped_link_is_the_nearest_link_of_the_moving_part(tmp_path):
    """A door with a handle on a child link: starts at the handle grasp the handle."""
    urdf = tmp_path / "door.urdf"
    urdf.write_text(
        """<robot name="door">
  <link name="frame"><collision><origin xyz="0 0 0.5"/><geometry><box size="0.05 0.05 1"/></geometry></collision></link>
  <link name="panel"><collision><origin xyz="0 -0.2 0.5"/><geometry><box size="0.02 0.4 0.8"/></geometry>
    </collision></link>
  <link name="knob"><collision><origin xyz="-0.04 -0.35 0.5"/><geometry><box size="0.02 0.02 0.12"/></geometry>
    </collision></link>
  <joint name="hinge" type="revolute"><parent link="frame"/><child link="panel"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="1.5"/></joint>
  <joint name="knob_mount" type="fixed"><parent link="panel"/><child link="knob"/></joint>
</robot>"""
    )
    task = load_task({"urdf": str(urdf), "joint": "hinge", "s_init": 0.0, "s_target": 1.0})
    starts = np.array([[-0.04, -0.35, 0.505], [-0.04, -0.35, 0.515], [-0.02, -0.1, 0.3], [-0.02, -0.1, 0.7]])
    assert grasped_links(task, starts).tolist() == ["knob", "knob", "panel", "panel"]
    cells = np.floor(starts / 0.01).astype(int)
    grouping = task_families(task, cells, starts, np.full(4, 0.9), np.ones(4, dtype=bool))
    assert grouping.families == [] and (grouping.scattered_starts, grouping.scattered_regions) == (4, 3)


def test_a_run_summary_and_its_output_name_the_families(tmp_path, capsys):
    from support.fake_evaluator import fake_factory

    out = tmp_path / "run"
    assert (
        main(
            ["run", "--out", str(out), "--generations", "3", "--batch-size", "32", "--no-progress"],
            evaluator_factory=fake_factory,
        )
        == 0
    )
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    families = summary[SUMMARY_KEY]["families"]
    assert summary[SUMMARY_KEY]["min_cells"] == MIN_FAMILY_CELLS
    assert (
        sum(f["count"] for f in families) + summary[SUMMARY_KEY]["scattered_starts"]
        == summary["final"]["num_successes"]
        > 0
    )
    assert family_lines(summary[SUMMARY_KEY])[0] in printed
    assert all(line in printed for line in family_lines(summary[SUMMARY_KEY]))
    assert (out / "archive_3d.png").stat().st_size > 10_000


def test_the_archive_picture_draws_the_object_under_the_starts(panda_run, tmp_path):
    from matplotlib.image import imread

    from qdtraj_maniskill.experiments.plots import plot_archive_3d
    from qdtraj_maniskill.qd.archive import GridArchive

    archive = GridArchive.load(panda_run / "archive.pt")
    task = load_task("experimental_box:hinge_close")
    elites = archive.elites
    families = task_families(
        task, *(v.numpy() for v in (elites.cell_index, elites.genotype[:, :3], elites.fitness, elites.success))
    )
    with_object = plot_archive_3d(archive, tmp_path / "object.png", title="t", task=task, families=families)
    bare = plot_archive_3d(archive, tmp_path / "bare.png", title="t")
    red = [
        ((image[..., 0] - image[..., 1] > 0.2) & (image[..., 0] - image[..., 2] > 0.2)).sum()
        for image in map(imread, (with_object, bare))
    ]
    assert red[0] > 1000 and red[1] < 50  # the moving part is drawn, in red, only with the task


# ---------------------------------------------------------------------- the panel and the playback, from Python


def test_the_panel_filters_picks_and_plays(panda_run, server):
    scene = ViewScene(load_view_run(panda_run))
    page = RunPage(server, scene, playback_thread=False)
    try:
        assert page._frames.row == int(scene.best_rows(1)[0])  # the best elite is ready to play
        assert page.shown_count.content.startswith(f"{int(scene.shown().sum())} of {len(scene.kind)}")
        page.show_no_grasps.value = True
        assert page.shown_count.content.startswith(f"{len(scene.kind)} of")
        page.min_fitness.value = 0.99
        assert page.shown_count.content.startswith(f"{int(scene.shown(min_fitness=0.99, no_grasps=True).sum())} of")

        other = next(label for label, row in page._choices.items() if row != page._frames.row)
        page.elite.value = other
        assert page._frames.row == page._choices[other] and int(page.step.value) == 0

        page.step_forward.value = True  # a click
        page.step_forward.value = True
        assert int(page.step.value) == 2
        page.step_back.value = True
        assert int(page.step.value) == 1
        page.play.value = True
        page.speed.value = "2x"
        page.tick()
        assert int(page.step.value) == 3
        page.speed.value = "0.5x"
        page.tick()
        page.tick()
        assert int(page.step.value) == 4
        page.step.value = 10
        door = page._object_nodes["door"]
        expected = scene.frames(page._frames.row).moving_part["door"][10]
        assert np.allclose(door.position, expected[:3, 3], atol=1e-6)
        assert "step 10 (0.50 s)" in page.numbers.content and "fitness" in page.numbers.content

        # A click in the scene picks the shown start nearest the ray.
        target = scene.starts[int(np.flatnonzero(scene.shown(min_fitness=0.99, no_grasps=True))[0])]
        origin = target + np.array([-1.0, 0.0, 0.0])
        assert scene.nearest_to_ray(origin, target - origin, page._shown_mask()) is not None
        assert scene.nearest_to_ray(origin, [0.0, 0.0, 1.0], page._shown_mask()) is None
    finally:
        page.close()


def test_an_archive_without_a_grasp_shows_the_robot_at_rest(panda_run, server):
    import dataclasses

    run = load_view_run(panda_run)
    none = np.zeros(len(run.archive), dtype=bool)
    run = dataclasses.replace(run, archive=dataclasses.replace(run.archive, grasp=none, success=none))
    scene = ViewScene(run)
    page = RunPage(server, scene, playback_thread=False)
    try:
        assert len(scene.families) == 0 and len(scene.best_rows()) == 0 and page._frames is None
        assert page.elite.value == "(no grasp in the archive)" and page.shown_count.content.startswith("0 of")
        base = page._robot_nodes["panda_link0"]
        assert base.visible and np.allclose(base.position, scene.robot_base[:3, 3])
        page.play.value = True
        page.tick()  # nothing to play: no error
    finally:
        page.close()


def test_playback_runs_by_itself(gripper_run, server):
    page = RunPage(server, ViewScene(load_view_run(gripper_run)))
    try:
        page.play.value = True
        time.sleep(1.0)
        page.play.value = False
        shown = len(page.frame_times)
        assert shown > 2 and int(page.step.value) > 0
        print(f"playback: {page.playback_rate():.1f} steps/s (control rate {CONTROL_RATE_HZ} Hz)")
    finally:
        page.close()


def test_a_suite_folder_lists_its_tasks_and_opens_each(panda_run, gripper_run, tmp_path, server):
    suite = tmp_path / "suite"
    suite.mkdir()
    for name, run in (("door_panda", panda_run), ("door_gripper", gripper_run)):
        shutil.copytree(run, suite / name)
    (suite / "suite_results.csv").write_text(
        "task,status,run_dir,error\ndoor_panda,ok,door_panda,\n"
        "broken,build_error,,URDFError: no object\ndoor_gripper,ok,door_gripper,\n"
    )
    assert is_suite_folder(suite) and not is_suite_folder(suite / "door_panda")
    page = SuitePage(server, suite)
    try:
        assert list(page.buttons) == ["door_panda", "broken", "door_gripper"]
        assert page.buttons["broken"].disabled
        page.buttons["door_gripper"].value = True  # a click
        assert page.run_page is not None and page.run_page.scene.run.config.robot == "floating_panda_gripper"
        page.run_page.back.value = True
        assert page.run_page is None and list(page.buttons) == ["door_panda", "broken", "door_gripper"]
    finally:
        page.close()


# ---------------------------------------------------------------------- bad input


def _view(capsys, *args: str) -> tuple[int, str]:
    status = main(["view", *map(str, args)])
    return status, capsys.readouterr().err


def test_bad_inputs_are_one_line_and_exit_2(panda_run, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    for path, message in (
        (tmp_path / "absent", "no such folder"),
        (empty, "not a qdtraj run folder (no archive.pt and config.yaml) nor a suite folder"),
        (panda_run / "archive.pt", "not a folder"),
    ):
        status, err = _view(capsys, path, "--port", "0")
        assert status == 2 and err.count("\n") == 1 and message in err, err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "checkpoint.pt").write_bytes(b"x")
    (unfinished / "config.yaml").write_text((panda_run / "config.yaml").read_text())
    status, err = _view(capsys, unfinished, "--port", "0")
    assert status == 2 and "the run has not finished" in err

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        status, err = _view(capsys, panda_run, "--port", port)
        assert status == 2 and err.count("\n") == 1 and f"port {port} on 127.0.0.1 is in use" in err
        suggested = int(err.rsplit("--port", 1)[1])
        assert suggested > port
        check_port("127.0.0.1", suggested)  # free


def test_a_run_whose_objects_moved_names_the_path_and_opens_with_partnet_dir(panda_run, tmp_path, capsys):
    """A run on a PartNet-style object (the box's URDF in a dataset folder), whose folder moved."""
    from qdtraj_maniskill.assets.experimental_box import SHIPPED_DIR

    dataset = tmp_path / "partnet"
    shutil.copytree(SHIPPED_DIR, dataset / "4242")
    (dataset / "4242" / "experimental_box.urdf").rename(dataset / "4242" / "mobility.urdf")
    suite = tmp_path / "suite.yaml"
    suite.write_text(yaml.safe_dump({
        "defaults": {"partnet_dir": str(dataset)},
        "tasks": {"door": {
            "object": {"partnet": 4242, "scale": 1.0, "pose": [0, 0, 0, 1, 0, 0, 0]},
            "joint": "door_hinge", "s_init": "90deg", "s_target": "0deg",
        }},
    }))  # fmt: skip
    run = tmp_path / "run"
    shutil.copytree(panda_run, run)
    config = yaml.safe_load((run / "config.yaml").read_text())
    (run / "config.yaml").write_text(yaml.safe_dump({**config, "task": f"{suite}:door"}))
    task = load_task(f"{suite}:door")
    (run / "summary.json").write_text(json.dumps({"task_info": task.to_dict(), "final": {}}))
    assert load_view_run(run).task == task

    moved = tmp_path / "moved"
    dataset.rename(moved)
    status, err = _view(capsys, run, "--port", "0")
    assert status == 2 and err.count("\n") == 1
    assert str(dataset / "4242" / "mobility.urdf") in err and "--partnet-dir" in err
    with pytest.raises(ViewInputError, match="--partnet-dir"):
        load_view_run(run)
    reopened = load_view_run(run, partnet_dir=moved)
    assert reopened.task.urdf_path == str(moved / "4242" / "mobility.urdf")
    app = ViewApp(run, port=0, partnet_dir=moved)
    try:
        assert app.url.startswith("http://127.0.0.1:") and len(app.scene.object.meshes) == 3
    finally:
        app.stop()


def test_a_run_without_its_task_record_reloads_the_task_with_its_own_settings(panda_run, tmp_path, monkeypatch):
    """No ``task_info`` in summary.json: the task is resolved from the run's config, its remedies
    setting included (a ``remedies: off`` run is not placed again), only ``--partnet-dir`` overridden."""
    from qdtraj_maniskill.runs.config import RunConfig

    run = tmp_path / "run"
    shutil.copytree(panda_run, run)
    config = yaml.safe_load((run / "config.yaml").read_text())
    (run / "config.yaml").write_text(yaml.safe_dump({**config, "remedies": "off"}))
    (run / "summary.json").write_text(json.dumps({"final": {}}))
    loaded, real = [], RunConfig.load_task
    monkeypatch.setattr(RunConfig, "load_task", lambda self: loaded.append(self) or real(self))
    assert load_view_run(run).task == load_task(config["task"], remedies=False)
    load_view_run(run, partnet_dir=tmp_path)
    assert [(c.remedies, c.partnet_dir) for c in loaded] == [("off", None), ("off", str(tmp_path))]


# ---------------------------------------------------------------------- a real browser

BROWSER_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 960, "height": 600}
PANEL_WIDTH = 330
"""Pixels at the right of the window that the fixed panel takes (its text changes as a path plays)."""


def _browser_or_skip(playwright):
    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if executable is None:
        pytest.skip(
            "no chromium on PATH: the browser test drives the system's Chromium "
            "(Debian: apt-get install chromium; .ci/run installs it)"
        )
    try:
        return playwright.chromium.launch(executable_path=executable, args=BROWSER_ARGS)
    except Exception as error:  # noqa: BLE001  (a browser without its display libraries fails in many ways)
        pytest.skip(f"chromium does not start here (missing display libraries?): {str(error).splitlines()[0]}")


def _canvas(path: Path) -> np.ndarray:
    from matplotlib.image import imread

    image = imread(path)[..., :3]
    return (image[:, : VIEWPORT["width"] - PANEL_WIDTH] * 255).astype(np.int16)


def _die_with_parent() -> None:
    """The server stops when the test process dies (Linux prctl PR_SET_PDEATHSIG)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def test_the_page_renders_in_a_browser_and_plays_a_trajectory(gripper_run, tmp_path):
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (pip install playwright; the test extra has it)"
    )
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [
        sys.executable,
        "-c",
        "import sys; from qdtraj_maniskill.cli import main; sys.exit(main())",
        "view",
        str(gripper_run),
        "--port",
        str(port),
    ]
    server = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=_die_with_parent
    )
    try:
        line = server.stdout.readline()
        assert f"at http://127.0.0.1:{port}/" in line, line
        with sync_api.sync_playwright() as playwright:
            browser = _browser_or_skip(playwright)
            try:
                page = browser.new_page(viewport=VIEWPORT)
                page.goto(f"http://127.0.0.1:{port}/")
                page.get_by_label("play").wait_for(timeout=30_000)
                page.wait_for_timeout(1500)
                shots = [tmp_path / f"{name}.png" for name in ("first", "still", "played")]
                page.screenshot(path=shots[0], timeout=60_000)
                page.wait_for_timeout(800)
                page.screenshot(path=shots[1], timeout=60_000)
                page.get_by_label("elite").click()
                page.get_by_role("option").nth(1).click()  # another elite
                page.get_by_label("play").check()
                page.wait_for_timeout(1500)
                page.get_by_label("play").uncheck()
                page.wait_for_timeout(500)
                page.screenshot(path=shots[2], timeout=60_000)
            finally:
                browser.close()
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
    first, still, played = map(_canvas, shots)
    # The scene rendered: the moving part's red and the successful starts' yellow (fitness ~1).
    red = (first[..., 0] > 90) & (first[..., 0] > first[..., 1] + 50) & (first[..., 0] > first[..., 2] + 50)
    yellow = (first[..., 0] > 180) & (first[..., 1] > 160) & (first[..., 2] < 110)
    assert red.sum() > 500, "no moving part on the page"
    assert yellow.sum() > 3, "no successful start on the page"
    assert first.std() > 10  # not blank
    # Nothing moves by itself; playing moves the gripper and the door.
    assert np.abs(first - still).max(axis=2).__gt__(40).sum() < 50
    changed = np.abs(still - played).max(axis=2) > 40
    assert changed.sum() > 2000, "playing the trajectory changed nothing on the page"


FLOAT32_POSE_TOLERANCE = 1e-4  # metres / matrix entries: PhysX link poses are float32


@pytest.mark.parametrize("uid", ["so100", "koch-v1.1", "fetch"])
def test_the_viewer_draws_the_other_arms_with_the_envs_joints_and_tcp(uid):
    import gymnasium as gym
    import torch

    from qdtraj_maniskill.uses.view.robot import load_robot_model

    env = gym.make(
        "ArticulationActivation-v0", task="experimental_box:hinge_close", robot_uids=uid, render_backend="none"
    ).unwrapped
    try:
        model = load_robot_model(uid)
        assert model.joint_names == [joint.name for joint in env.agent.robot.get_active_joints()]
        # Every link with a visual is drawn, each mesh as the GLB the browser loads (Fetch's COLLADA
        # visuals by their collision meshes, SO-100's STL converted).
        assert {v.link for v in model.visuals} == {v.link for v in model.description.visuals}
        assert all(visual.glb_bytes()[:4] == b"glTF" for visual in model.visuals)
        # The viewer's TCP (its carrying link times the TCP frame) is where the env's TCP link is.
        qpos = env.robot_setup.rest_qpos
        env.agent.robot.set_qpos(torch.as_tensor(qpos, dtype=torch.float32)[None])
        root = env.agent.robot.pose.sp.to_transformation_matrix()
        links = model.link_poses(qpos)
        viewer_tcp = root @ links[model.tcp_link] @ model.tcp_offset
        env_tcp = env.tcp_link.pose.sp.to_transformation_matrix()
        assert np.allclose(viewer_tcp, env_tcp, atol=FLOAT32_POSE_TOLERANCE)
    finally:
        env.close()
