"""The start candidates' disk cache (envs/candidate_cache.py): the same poses, bit for bit, read
back for the same inputs; computed afresh for other inputs or an unreadable file."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.envs import candidate_cache, object_loading
from qdtraj_maniskill.envs.candidate_cache import cached_candidates, candidate_cache_dir, candidates_key

CALLS: list[dict] = []


def noisy_poses(points, count, seed=0):
    """A stand-in for the candidate functions: deterministic in its inputs, counting its calls."""
    CALLS.append({"count": count, "seed": seed})
    rng = np.random.default_rng(seed)
    return (sum(float(np.sum(p)) for p in points) + rng.normal(size=(count, 7))).astype(np.float32)


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(object_loading.CACHE_DIR_ENV, str(tmp_path / "cache"))
    CALLS.clear()
    return candidate_cache_dir()


def test_the_same_inputs_read_the_same_poses_back_without_computing(cache_dir):
    points = [np.eye(3), np.ones((4, 3))]
    first = cached_candidates(noisy_poses, points=points, count=16)
    assert len(CALLS) == 1 and len(list(cache_dir.glob("*.npy"))) == 1
    again = cached_candidates(noisy_poses, points=points, count=16)
    assert len(CALLS) == 1, "read back, not computed"
    assert again.dtype == first.dtype == np.float32 and np.array_equal(again, first)
    assert np.array_equal(first, noisy_poses(points, 16)), "the cache holds what the function returns"


def test_other_inputs_are_computed_afresh(cache_dir):
    points = [np.eye(3)]
    cached_candidates(noisy_poses, points=points, count=16)
    cached_candidates(noisy_poses, points=points, count=16, seed=1)
    cached_candidates(noisy_poses, points=[np.eye(3) * 2], count=16)
    cached_candidates(noisy_poses, points=points, count=8)
    assert len(CALLS) == 4 and len(list(cache_dir.glob("*.npy"))) == 4
    # Shapes and types count, not only the bytes: one [2, 3] array is not two [3] ones, 1 is not 1.0.
    pair = np.arange(6.0).reshape(2, 3)
    assert candidates_key(noisy_poses, {"points": pair}) != candidates_key(noisy_poses, {"points": list(pair)})
    assert candidates_key(noisy_poses, {"count": 1}) != candidates_key(noisy_poses, {"count": 1.0})


def test_an_unreadable_cache_file_is_computed_again_and_replaced(cache_dir, caplog):
    points = [np.eye(3)]
    first = cached_candidates(noisy_poses, points=points, count=4)
    (path,) = cache_dir.glob("*.npy")
    path.write_bytes(b"not an array")
    again = cached_candidates(noisy_poses, points=points, count=4)
    assert len(CALLS) == 2 and np.array_equal(again, first) and "unreadable" in caplog.text
    assert np.array_equal(np.load(path), first), "the file is written again"


def test_a_cache_that_cannot_be_written_is_skipped(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would go")
    monkeypatch.setenv(object_loading.CACHE_DIR_ENV, str(blocked))
    CALLS.clear()
    poses = cached_candidates(noisy_poses, points=[np.eye(3)], count=4)
    assert len(CALLS) == 1 and poses.shape == (4, 7)


def test_the_code_that_computes_them_is_part_of_the_key(monkeypatch):
    before = candidates_key(noisy_poses, {"count": 1})
    real_read = candidate_cache.Path.read_bytes
    monkeypatch.setattr(candidate_cache.Path, "read_bytes", lambda self: real_read(self) + b"# edited")
    assert candidates_key(noisy_poses, {"count": 1}) != before


def box_env():
    return gym.make("ArticulationActivation-v0", task="experimental_box:hinge_close", num_envs=1).unwrapped


def test_an_env_reads_its_candidates_back_bit_for_bit(cache_dir):
    first = box_env()
    try:
        computed = first.grasp_candidates()
    finally:
        first.close()
    assert len(list(cache_dir.glob("*.npy"))) == 1
    second = box_env()
    try:
        assert torch.equal(second.grasp_candidates(), computed)
    finally:
        second.close()
    assert len(list(cache_dir.glob("*.npy"))) == 1
