"""``--ray [ADDRESS]`` of ``qdtraj run/study/suite`` reaches the backend arguments (no Ray started:
the run functions are replaced by recorders)."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.experiments import run as run_module
from qdtraj_maniskill.experiments import study as study_module
from qdtraj_maniskill.experiments import suite as suite_module


class Stop(Exception):
    pass


@pytest.fixture
def calls(monkeypatch):
    recorded = []

    def record(name):
        def fake(*args, **kwargs):
            recorded.append((name, kwargs))
            raise Stop

        return fake

    monkeypatch.setattr(run_module, "run_qd", record("run"))
    monkeypatch.setattr(study_module, "run_study", record("study"))
    monkeypatch.setattr(suite_module, "run_suite", record("suite"))
    return recorded


@pytest.mark.parametrize(
    "flags, backend, address",
    [
        ([], "local", None),
        (["--ray"], "ray", None),
        (["--ray", "auto"], "ray", "auto"),
        (["--ray", "10.0.0.1:6379"], "ray", "10.0.0.1:6379"),
    ],
)
def test_ray_flag_reaches_run_study_and_suite_as_the_same_keywords(calls, tmp_path, flags, backend, address):
    commands = (
        ["run", "--out", str(tmp_path / "run"), *flags],
        ["study", "--out", str(tmp_path / "study"), *flags],
        ["suite", "experimental_box", "--out", str(tmp_path / "suite"), *flags],
    )
    for argv in commands:
        with pytest.raises(Stop):
            main(argv)
        name, kwargs = calls[-1]
        assert name == argv[0] and (kwargs["backend"], kwargs["ray_address"]) == (backend, address)
        assert {"evaluator_factory", "progress", "accept_version_change", "backend", "ray_address"} <= set(kwargs)


def test_run_qd_on_ray_builds_a_ray_evaluator_and_an_injected_factory_takes_no_backend(tmp_path, monkeypatch):
    built = []

    def record(config, **kwargs):
        built.append(kwargs)
        raise Stop

    monkeypatch.setattr(run_module, "make_evaluator", record)
    monkeypatch.setattr(run_module, "_check_task_moves", lambda config: None)  # no env built
    with pytest.raises(Stop):
        run_module.run_qd(
            run_module.RunConfig(out=str(tmp_path / "run")), backend="ray", ray_address="auto", progress=False
        )
    assert built == [{"backend": "ray", "ray_address": "auto"}]
    with pytest.raises(run_module.ConfigError, match="an evaluator_factory decides that itself"):
        run_module.run_qd(run_module.RunConfig(out=str(tmp_path / "other")), evaluator_factory=record, backend="ray")
    with pytest.raises(run_module.ConfigError, match=r"backend must be one of \('local', 'ray'\)"):
        run_module.run_qd(run_module.RunConfig(out=str(tmp_path / "other")), backend="cluster")
    assert not (tmp_path / "other").exists()
