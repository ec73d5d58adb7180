"""``--ray [ADDRESS]`` of ``qdtraj run/study/suite`` reaches the backend arguments (no Ray started:
the run functions are replaced by recorders)."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.cli import main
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
    [([], "local", None), (["--ray"], "ray", None), (["--ray", "auto"], "ray", "auto"), (["--ray", "10.0.0.1:6379"], "ray", "10.0.0.1:6379")],
)
def test_ray_flag_reaches_study_and_suite(calls, tmp_path, flags, backend, address):
    for argv in (["study", "--out", str(tmp_path / "study"), *flags], ["suite", "experimental_box", "--out", str(tmp_path / "suite"), *flags]):
        with pytest.raises(Stop):
            main(argv)
        name, kwargs = calls[-1]
        assert name == argv[0] and (kwargs["backend"], kwargs["ray_address"]) == (backend, address)


def test_ray_flag_makes_run_build_a_ray_evaluator(calls, tmp_path, monkeypatch):
    built = []
    monkeypatch.setattr(run_module, "make_evaluator", lambda config, **kwargs: built.append(kwargs))
    with pytest.raises(Stop):
        main(["run", "--out", str(tmp_path / "run"), "--ray", "auto"])
    (_, kwargs) = calls[-1]
    kwargs["evaluator_factory"](run_module.RunConfig())
    assert built == [{"backend": "ray", "ray_address": "auto"}]
