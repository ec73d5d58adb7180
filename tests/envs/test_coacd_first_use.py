"""CoACD's first use is said (pieces, estimate, cache folder), its parts match an in-process run,
and a piece past the CPU-time cap keeps its hull with a warning, the same on a busy machine."""

from __future__ import annotations

import logging
from unittest import mock

import numpy as np
import pytest

coacd = pytest.importorskip("coacd")
trimesh = pytest.importorskip("trimesh")

from qdtraj_maniskill.envs import object_loading  # noqa: E402

QUICK_PARAMS = {
    "threshold": 0.1,
    "seed": 0,
    "preprocess_mode": "off",
    "resolution": 300,
    "mcts_nodes": 4,
    "mcts_iterations": 8,
    "mcts_max_depth": 2,
}
"""CoACD settings that split the test's block in about a second (the loader's own take longer)."""


@pytest.fixture(autouse=True)
def quick_coacd(monkeypatch, tmp_path):
    monkeypatch.setattr(object_loading, "COACD_PARAMS", QUICK_PARAMS)
    monkeypatch.setenv(object_loading.CACHE_DIR_ENV, str(tmp_path / "cache"))


def _u_shape(path):
    """A U-shaped block (three boxes): concave, so CoACD splits it in a second or two."""
    boxes = [trimesh.creation.box((0.3, 0.1, 0.1), trimesh.transformations.translation_matrix(t)) for t in ((0, 0, 0),)]
    boxes += [
        trimesh.creation.box((0.1, 0.1, 0.3), trimesh.transformations.translation_matrix((x, 0, 0.2)))
        for x in (-0.1, 0.1)
    ]
    trimesh.util.concatenate(boxes).export(path)
    return path


def test_first_use_is_announced_and_parts_equal_an_in_process_run(tmp_path, capsys):
    mesh = _u_shape(tmp_path / "u.obj")
    parts = object_loading._decompose_files([mesh], links=["link_0"])[mesh]
    said = capsys.readouterr().err
    assert "CoACD decomposes 1 collision mesh piece(s)" in said and "link_0" in said and str(tmp_path / "cache") in said
    assert "about" in said and "at most 180 s a piece" in said
    loaded = trimesh.load(mesh, force="mesh", process=False)
    coacd.set_log_level("warn")
    expected = coacd.run_coacd(coacd.Mesh(np.asarray(loaded.vertices), np.asarray(loaded.faces)), **QUICK_PARAMS)
    assert len(parts) == len(expected) > 1
    for k, (part, (vertices, faces)) in enumerate(zip(parts, expected)):
        # The in-process run's part, written as the loader writes parts.
        reference = tmp_path / f"reference_{k}.obj"
        trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False).export(reference)
        assert part.read_bytes() == reference.read_bytes()
    # Cached: silent, the same files, and no progress bar at all (even a disabled tqdm makes a
    # process-shared lock).
    with mock.patch("tqdm.tqdm", side_effect=AssertionError("a bar for cached parts")):
        assert object_loading._decompose_files([mesh], links=["link_0"])[mesh] == parts
    assert capsys.readouterr().err == ""


def test_a_piece_past_the_cap_keeps_its_hull_with_a_warning(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(object_loading.COACD_TIME_CAP_ENV, "0.01")
    mesh = _u_shape(tmp_path / "u.obj")
    with caplog.at_level(logging.WARNING, logger="qdtraj_maniskill"):
        assert object_loading.convex_parts(mesh) == [mesh]
    assert "CoACD stopped on" in caplog.text and "of CPU time" in caplog.text and "hull stands in" in caplog.text
    assert object_loading._cached(mesh)  # remembered at this cap
    monkeypatch.setenv(object_loading.COACD_TIME_CAP_ENV, "600")
    assert not object_loading._cached(mesh)  # a larger cap tries again


def test_a_bad_time_cap_is_named(monkeypatch):
    monkeypatch.setenv(object_loading.COACD_TIME_CAP_ENV, "soon")
    with pytest.raises(ValueError, match="QDTRAJ_COACD_TIME_CAP='soon'"):
        object_loading.coacd_time_cap()


def test_the_cap_counts_cpu_time_so_a_waiting_child_is_not_stopped(tmp_path, monkeypatch):
    """A child that waits (a busy machine gives it no CPU) runs past the cap in wall time and is
    still decomposed: only the CPU time it uses counts."""
    monkeypatch.setenv(object_loading.COACD_TIME_CAP_ENV, "2.5")  # the split itself uses about a second
    waiting = object_loading._CHILD.replace(
        "parts = coacd.run_coacd(", "__import__('time').sleep(3)\nparts = coacd.run_coacd("
    )
    assert waiting != object_loading._CHILD
    monkeypatch.setattr(object_loading, "_CHILD", waiting)
    mesh = _u_shape(tmp_path / "u.obj")
    assert len(object_loading.convex_parts(mesh)) > 1


def test_an_entry_stopped_by_wall_time_is_tried_again(tmp_path):
    mesh = _u_shape(tmp_path / "u.obj")
    folder = object_loading._cache_folder(mesh)
    folder.mkdir(parents=True)
    (folder / "parts.json").write_text('{"parts": [], "stopped_at_s": 180.0}')  # a load-dependent entry
    assert not object_loading._cached(mesh)
    assert len(object_loading.convex_parts(mesh)) > 1 and object_loading._cached(mesh)


def test_a_child_past_the_wall_guard_leaves_nothing_cached(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(object_loading, "_coacd_parts", _raise_wall_guard)
    mesh = _u_shape(tmp_path / "u.obj")
    with caplog.at_level(logging.WARNING, logger="qdtraj_maniskill"):
        assert object_loading.convex_parts(mesh) == [mesh]
    assert "nothing cached" in caplog.text and not object_loading._cached(mesh)


def _raise_wall_guard(mesh_path, cap):
    raise object_loading._WallGuardExpired
