"""A run says each remedy (the loader's own placement and collision choices) in one line and
records it in summary.json and the fingerprint; --remedies reaches the task; bad values are named."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.experiments.run import RunConfig, make_evaluator, run_qd
from qdtraj_maniskill.experiments.suite import SuiteConfig, SuiteError
from qdtraj_maniskill.runs.config import ConfigError
from qdtraj_maniskill.tasks import load_task
from support.fake_evaluator import FakeEvaluator

PLACED_DOOR = {
    "urdf": "builtin:experimental_box",
    "name": "door",
    "joint": "door_hinge",
    "s_init": "90deg",
    "s_target": "0deg",
}
"""The box's door with no robot_pose: the loader places the base (a remedy)."""


def test_a_run_says_and_records_its_remedies(tmp_path, capsys):
    task = load_task(PLACED_DOOR)
    assert "robot_pose" in dict(task.remedies)

    class PlacedEvaluator(FakeEvaluator):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.task = task

    result = run_qd(
        RunConfig(task="my_tasks.yaml:door", generations=1, batch_size=4, out=str(tmp_path / "run"), num_workers=0),
        evaluator_factory=lambda config: PlacedEvaluator(), progress=False,
    )  # fmt: skip
    said = [line for line in capsys.readouterr().err.splitlines() if "robot_pose: auto: base at" in line]
    assert len(said) == 1 and said[0].startswith("my_tasks.yaml:door: ") and "--remedies off" in said[0]
    assert result.summary["remedies"] == dict(task.remedies)
    assert result.summary["fingerprint"]["fields"]["remedy.robot_pose"] is True
    given = load_task({**PLACED_DOOR, "robot_pose": list(task.robot_pose)})
    assert given.remedies == ()


def test_remedies_reach_the_task_the_run_evaluates(monkeypatch):
    from qdtraj_maniskill.experiments import run
    from qdtraj_maniskill.runs import config as run_config

    seen = []
    monkeypatch.setattr(
        run_config, "load_task", lambda ref, **kwargs: seen.append(kwargs) or load_task(PLACED_DOOR, **kwargs)
    )
    assert "remedy.robot_pose" in run.config_fingerprint(RunConfig())["fields"]
    assert "remedy.robot_pose" not in run.config_fingerprint(RunConfig(remedies="off"))["fields"]
    assert [k["remedies"] for k in seen] == [True, False]
    assert make_evaluator.fingerprint is run.config_fingerprint


def test_bad_remedies_values_are_named(tmp_path):
    with pytest.raises(ConfigError, match="remedies"):
        RunConfig(remedies="sometimes")
    with pytest.raises(SuiteError, match="remedies"):
        SuiteConfig(suite="experimental_box", remedies="never")
    assert (
        SuiteConfig(suite="experimental_box", remedies="off")
        .run_config(tmp_path / "s.yaml", load_task("experimental_box:hinge_close"))
        .remedies
        == "off"
    )


def test_a_press_remedy_is_said_recorded_and_evaluated_with(tmp_path, capsys, monkeypatch):
    from qdtraj_maniskill.experiments import run
    from qdtraj_maniskill.runs import config as run_config
    from support.procedural_button import PANEL_ROBOT_POSE, button_task, panel_with_button

    task = load_task(button_task(panel_with_button(tmp_path, proud=0.002, wall=False), robot_pose=PANEL_ROBOT_POSE))
    assert task.interaction == "press"

    class ButtonEvaluator(FakeEvaluator):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.task = task

    result = run_qd(
        RunConfig(task="panel.yaml:button", generations=1, batch_size=4, out=str(tmp_path / "run"), num_workers=0),
        evaluator_factory=lambda config: ButtonEvaluator(), progress=False,
    )  # fmt: skip
    said = [line for line in capsys.readouterr().err.splitlines() if "interaction: press (" in line]
    assert len(said) == 1 and "--remedies off: QDTraj's grasp" in said[0]
    assert "interaction" in result.summary["remedies"]
    fields = result.summary["fingerprint"]["fields"]
    assert fields["remedy.interaction"] is True and fields["interaction"] == "press"
    made = []
    monkeypatch.setattr(run_config, "load_task", lambda ref, **kwargs: task)
    monkeypatch.setattr(run, "Evaluator", lambda task, **kwargs: made.append(kwargs) or kwargs)
    make_evaluator(RunConfig(task="panel.yaml:button"))
    make_evaluator(RunConfig(task="panel.yaml:button", interaction="where2act"))
    assert [kwargs["interaction"] for kwargs in made] == ["press", "where2act"], "a baseline asked for is kept"


def test_a_press_asked_for_on_a_hinge_is_refused_before_any_search(tmp_path):
    with pytest.raises(ConfigError, match="interaction: press pushes a sliding part.*revolute"):
        make_evaluator.preflight(RunConfig(task="experimental_box:hinge_close", interaction="press"))
