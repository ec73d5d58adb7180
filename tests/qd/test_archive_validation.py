"""GridArchive.load refuses what no evaluation gives (issue 29, 5): each impossible value named
with the file, the field and the row."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from qdtraj_maniskill.core.safe_load import CorruptFileError
from qdtraj_maniskill.experiments.run import RunConfig, run_qd
from qdtraj_maniskill.qd.archive import GridArchive
from support.fake_evaluator import fake_factory
from support.run_checks import FAKE


def archive_state(tmp_path) -> tuple[Path, dict]:
    out = tmp_path / "run"
    run_qd(RunConfig(out=str(out), generations=2, **FAKE), evaluator_factory=fake_factory, progress=False)
    path = out / "archive.pt"
    return path, torch.load(path, weights_only=True)


def _set(state: dict, field: str, row: int, value) -> None:
    elites = state["elites"]
    target = elites["extra"] if field in elites["extra"] else elites
    target[field][row] = value


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda s, g: _set(s, "genotype", g, torch.tensor([float("nan")] * 7)),
            r"elites\.genotype: row \d+ is not finite",
        ),
        (
            lambda s, g: _set(s, "genotype", g, torch.tensor([0.0, 0, 0, 2, 0, 0, 0])),
            r"elites\.genotype: row \d+ has a quaternion of norm 2",
        ),
        (lambda s, g: _set(s, "fitness", g, 5.0), r"elites\.fitness: row \d+ is 5\.0, outside \[0, 1\]"),
        (lambda s, g: _set(s, "fitness", g, float("nan")), r"elites\.fitness: row \d+ is nan, outside \[0, 1\]"),
        (
            lambda s, g: (_set(s, "grasp", g, False), _set(s, "fitness", g, 0.9)),
            r"elites\.grasp: row \d+ has fitness 0\.9 without a grasp",
        ),
        (lambda s, g: _set(s, "cell_id", g, 10**9), r"elites\.cell_id: row \d+ is 1000000000, outside the grid"),
        (lambda s, g: _set(s, "generation", g, -3), r"elites\.generation: row \d+ is -3"),
        (lambda s, g: s["elites"].__setitem__("trajectory", s["elites"]["trajectory"][:-1]), r"trajectory"),
        (lambda s, g: s.__setitem__("low", torch.tensor([0.0, 0.0, float("nan")])), r"low"),
    ],
)
def test_archive_load_refuses_impossible_values_naming_file_and_field(tmp_path, edit, message):
    path, state = archive_state(tmp_path)
    grasping = int(state["elites"]["grasp"].nonzero()[0])
    edit(state, grasping)
    torch.save(state, path)
    with pytest.raises(CorruptFileError, match=message) as caught:
        GridArchive.load(path)
    assert str(caught.value).startswith(f"{path}: "), caught.value


def test_a_valid_archive_loads_as_it_was_saved(tmp_path):
    path, state = archive_state(tmp_path)
    loaded = GridArchive.load(path)
    assert torch.equal(loaded.state_dict()["elites"]["genotype"], state["elites"]["genotype"])
