"""The library's errors are named (issue 29, 12): the env's bad arguments, closed envs and
evaluators, an unknown robot in a worker process."""

from __future__ import annotations

import time

import pytest
import torch

from qdtraj_maniskill.core.errors import QDTrajError


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"num_envs": 0}, "num_envs"), ({"num_envs": -1}, "num_envs"), ({"sim_backend": "bogus"}, "sim_backend")],
)
def test_the_env_names_a_bad_num_envs_or_sim_backend(kwargs, message):
    import gymnasium as gym

    with pytest.raises(QDTrajError, match=message):
        gym.make("ArticulationActivation-v0", task="experimental_box:hinge_close", render_backend="none", **kwargs)


def test_closed_envs_and_evaluators_raise_named_errors_and_grad_genotypes_evaluate():
    import gymnasium as gym

    from qdtraj_maniskill.assets.box_handles import handle_genotype
    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    genotype = handle_genotype("slider_open") + torch.tensor(
        [[0.0, 0.0, 0.2, 0, 0, 0, 0]]
    )  # above the handle: a short evaluation
    env = gym.make(
        "ArticulationActivation-v0",
        task="experimental_box:slider_open",
        robot_uids="floating_panda_gripper",
        render_backend="none",
    ).unwrapped
    plain = env.evaluate_genotypes(genotype)
    # Genotypes that require grad (a policy's output) are evaluated as their values: the simulation has no gradients.
    with_grad = env.evaluate_genotypes(genotype.clone().requires_grad_(True))
    assert torch.equal(plain.trajectory, with_grad.trajectory) and not with_grad.genotypes.requires_grad
    env.close()
    with pytest.raises(QDTrajError, match="closed"):
        env.evaluate_genotypes(genotype)
    evaluator = Evaluator("experimental_box:slider_open", robot="floating_panda_gripper", num_workers=0)
    evaluator.close()
    for call in (lambda: evaluator.evaluate(genotype), evaluator.grasp_candidates, evaluator.timing):
        with pytest.raises(QDTrajError, match="closed"):
            call()


def test_an_unknown_robot_is_named_without_a_worker_traceback_and_no_worker_stays():
    import multiprocessing

    from qdtraj_maniskill.evaluation.evaluator import Evaluator

    with pytest.raises(QDTrajError, match="'nope'") as caught:
        Evaluator("experimental_box:hinge_close", robot="nope", num_workers=1)
    assert "Traceback" not in str(caught.value) and len(str(caught.value).splitlines()) == 1, caught.value
    deadline = time.monotonic() + 10
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not multiprocessing.active_children()
