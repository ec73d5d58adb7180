"""A deterministic stand-in for the simulation evaluator, for the QD tests (no simulator).

A vertical "handle" bar stands at x = HANDLE_X, y = 0, z in [-HANDLE_HALF_LENGTH,
HANDLE_HALF_LENGTH]. A genotype grasps when its position is within GRASP_RADIUS of the bar, the
gripper's approach axis (the rotation's z axis) points towards +x (cosine > MIN_ALIGNMENT) and it
is "reachable" (z below UNREACHABLE_Z). Fitness falls smoothly with distance and misalignment,
scaled by the interaction's FITNESS_GAIN (so a study's interactions give different numbers).
Each row depends only on its own genotype, as the real evaluator promises.

Results have the real evaluator's layout (``EvaluationResult.layout`` for the env's default
schedule, ``T = 48`` control steps, and the panda's 9 joints): a grasping row moves with the
joint until its ``detach_step`` (``round(fitness * T)``, at least 1), a row without a grasp
detaches at step 0, and every path repeats its last pose after detachment. Genotypes are
checked like the real evaluator's (``validate_genotypes``: shape, dtype, finite, unit quaternions).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from qdtraj_maniskill.core.genotypes import validate_genotypes
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD, EvaluationResult
from qdtraj_maniskill.registration import MAX_EPISODE_STEPS

REGION_LOW = (-0.06, -0.06, -0.06)
REGION_HIGH = (0.06, 0.06, 0.06)
HANDLE_X = 0.02
HANDLE_HALF_LENGTH = 0.04
GRASP_RADIUS = 0.05
MIN_ALIGNMENT = 0.3
UNREACHABLE_Z = 0.055
NUM_STEPS = MAX_EPISODE_STEPS
"""``T``: control steps of the env's default schedule (the registered episode length; importing
the schedule would load ManiSkill with the env package)."""
NUM_ROBOT_JOINTS = 9
FITNESS_GAIN = {"adaptive": 1.6, "where2act": 1.2, "vatmart": 1.0}
"""Per interaction: fitness = clamp(gain * grasp quality, 0, 1); a lower gain, fewer successes."""


@dataclass(frozen=True)
class FakeTask:
    ref: str = "fake:handle"
    name: str = "handle"

    def to_dict(self) -> dict:
        return {"ref": self.ref, "name": self.name, "s_init": 0.0, "s_target": 1.57}


class FakeEvaluator:
    """Evaluator protocol over a closed-form fitness; ``step_delay_s`` slows each batch down."""

    def __init__(
        self, *, task_ref: str = "fake:handle", step_delay_s: float = 0.0, interaction: str = "adaptive"
    ) -> None:
        self.task = FakeTask(ref=task_ref)
        self.step_delay_s = step_delay_s
        self.gain = FITNESS_GAIN[interaction]
        self.calls = 0
        self.closed = False

    def search_region(self) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.tensor(REGION_LOW), torch.tensor(REGION_HIGH)

    def grasp_candidates(self) -> torch.Tensor:
        """Poses on the bar approaching it along +x (a quarter turn about y), as the real
        evaluator's ``grasp_candidates()``."""
        z = torch.linspace(-HANDLE_HALF_LENGTH, HANDLE_HALF_LENGTH, 33)
        half = math.sqrt(0.5)
        return torch.stack(
            [
                torch.full_like(z, HANDLE_X),
                torch.zeros_like(z),
                z,
                *(torch.full_like(z, q) for q in (half, 0.0, half, 0.0)),
            ],
            dim=1,
        )

    @property
    def result_layout(self) -> dict:
        return EvaluationResult.layout(NUM_STEPS, NUM_ROBOT_JOINTS)

    @property
    def device(self) -> torch.device:
        return torch.device("cpu")

    def evaluate(self, genotypes: torch.Tensor) -> EvaluationResult:
        self.calls += 1
        if self.step_delay_s:
            time.sleep(self.step_delay_s)
        genotypes = validate_genotypes(genotypes)
        n = genotypes.shape[0]
        pos, quat = genotypes[:, :3], genotypes[:, 3:] / genotypes[:, 3:].norm(dim=1, keepdim=True)
        nearest = torch.stack(
            [torch.full((n,), HANDLE_X), torch.zeros(n), pos[:, 2].clamp(-HANDLE_HALF_LENGTH, HANDLE_HALF_LENGTH)],
            dim=1,
        )
        distance = (pos - nearest).norm(dim=1)
        w, x, y, z = quat.unbind(1)
        approach_x = 2 * (x * z + w * y)  # x component of the rotation's z axis
        reachable = pos[:, 2] < UNREACHABLE_Z
        grasp = reachable & (distance < GRASP_RADIUS) & (approach_x > MIN_ALIGNMENT)
        quality = (1 - distance / GRASP_RADIUS) * (approach_x - MIN_ALIGNMENT) / (1 - MIN_ALIGNMENT)
        fitness = torch.where(grasp, (self.gain * quality).clamp(0, 1), torch.zeros(n))

        detach_step = torch.where(
            grasp, (fitness * NUM_STEPS).round().long().clamp(min=1), torch.zeros(n, dtype=torch.long)
        )
        # Progress along the motion at each recorded step, frozen from the detach step on.
        steps = torch.arange(NUM_STEPS + 1)
        progress = torch.minimum(steps[None, :], detach_step[:, None]).float() / NUM_STEPS
        motion = torch.tensor([-0.05, 0.02, 0.0])
        trajectory = genotypes[:, None, :].repeat(1, NUM_STEPS + 1, 1)
        trajectory[:, :, :3] += progress[:, :, None] * motion
        joint_pos = progress * 1.57
        qpos = torch.sin(
            genotypes[:, None, :1] * 10 + torch.arange(NUM_ROBOT_JOINTS)[None, None, :] + progress[:, :, None]
        )
        result = EvaluationResult(
            genotypes=genotypes.clone(),
            ik_success=reachable,
            start_collision=torch.zeros(n, dtype=torch.bool),
            grasp_success=grasp,
            fitness=fitness,
            success=fitness >= SUCCESS_THRESHOLD,
            detach_step=detach_step,
            physics_unstable=torch.zeros(n, dtype=torch.bool),
            trajectory=trajectory,
            qpos=qpos,
            joint_pos=joint_pos,
        )
        result.check_layout(self.result_layout)
        return result

    def close(self) -> None:
        self.closed = True


def fake_factory(config) -> FakeEvaluator:
    """``run_qd``'s evaluator factory for tests."""
    return FakeEvaluator(task_ref=config.task, interaction=config.interaction)


def _fake_fingerprint(config, task=None) -> dict:
    """The fingerprint ``run_qd`` records for a fake run of ``config``, without an evaluator (what
    a study or suite compares existing runs with; the fake task is named by ``config.task`` only)."""
    from qdtraj_maniskill.runs.fingerprint import task_fingerprint

    return task_fingerprint(
        FakeTask(ref=config.task), robot=config.robot, interaction=config.interaction, sim_backend=config.sim_backend
    )


fake_factory.fingerprint = _fake_fingerprint


@dataclass(frozen=True)
class SlowFakeFactory:
    """``run_qd``'s evaluator factory whose evaluators take ``step_delay_s`` per batch (a run
    that lasts long enough to be interrupted); picklable, so it can travel to Ray workers."""

    step_delay_s: float

    def __call__(self, config) -> FakeEvaluator:
        return FakeEvaluator(task_ref=config.task, interaction=config.interaction, step_delay_s=self.step_delay_s)
