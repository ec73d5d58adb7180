"""The one-CPU-sub-scene fast path (envs/one_scene_fast_path.py) gives the one definition's bits:
the rules on scalars equal EvaluationState's on arrays, the contact sums equal ManiSkill's numpy sums."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from qdtraj_maniskill.envs.evaluation_state import ARM_PAIR, EvaluationState
from qdtraj_maniskill.envs.one_scene_fast_path import (
    CpuContactForces,
    CpuStepReadings,
    OneSceneEvaluationState,
    summed_impulse,
)
from qdtraj_maniskill.envs.schedule import EvaluationSchedule
from qdtraj_maniskill.envs.sim_io import ContactForces, StepReadings

FIELDS = (
    "grasp_success",
    "physics_unstable",
    "done",
    "fitness",
    "detach_step",
    "last_contact_step",
    "steps",
    "state_path",
)


class _ScalarForces(ContactForces):
    """Eager magnitudes with the fast path's scalar read."""

    def value(self, pair: int) -> float:
        return float(self._values[0, pair])


@pytest.mark.parametrize("press_window", [0, 3], ids=["grasp", "press"])
def test_the_fast_path_runs_the_rules_of_the_array_state(press_window):
    """Random readings (grasps, lost contact, non-finite states, fast joints, NaN forces) through
    ``EvaluationState`` on N rows and through N ``OneSceneEvaluationState``: every field equal bit
    for bit, for a grasp's rules and a press's."""
    rng = np.random.default_rng(0)
    schedule = EvaluationSchedule(close_steps=2, move_steps=6, hold_steps=2, detach_patience=2)
    n, dof = 64, 2
    arrays = EvaluationState(n, schedule, robot_dof=dof, s_init=0.1, travel=-0.7, press_window=press_window)
    scalars = [
        OneSceneEvaluationState(schedule, robot_dof=dof, s_init=0.1, travel=-0.7, press_window=press_window)
        for _ in range(n)
    ]
    ik_ok, collided = rng.random(n) > 0.1, rng.random(n) < 0.1
    arrays.start(np.arange(n), ik_ok, collided)
    for i, one in enumerate(scalars):
        one.start(np.array([0]), ik_ok[i : i + 1], collided[i : i + 1])
    for _ in range(schedule.total_steps + 2):
        state = rng.normal(size=(n, 7 + dof + 1)).astype(np.float32)
        state[:, -1] = rng.uniform(-1.0, 0.4, size=n)
        state[rng.random((n, 7 + dof + 1)) < 0.003] = np.nan
        state[rng.random((n, 7 + dof + 1)) < 0.003] = np.inf
        speed = np.where(rng.random(n) < 0.02, 60.0, rng.uniform(0, 5, n)).astype(np.float32)
        speed[rng.random(n) < 0.01] = np.nan
        forces = (rng.random((n, 3)) < 0.85).astype(np.float32) * rng.uniform(0.4, 2.0, (n, 3)).astype(np.float32)
        forces[:, ARM_PAIR] *= rng.random(n) < 0.1  # an arm link on the part now and then
        forces[rng.random((n, 3)) < 0.01] = np.nan
        assert arrays.running == any(one.running for one in scalars)
        arrays.update(StepReadings(state=state, max_speed=speed, contacts=ContactForces(forces)))
        for i, one in enumerate(scalars):
            one.update(CpuStepReadings(state[i].tolist(), float(speed[i]), _ScalarForces(forces[i : i + 1])))
    assert arrays.grasp_success.any() and arrays.physics_unstable.any() and (arrays.detach_step > 0).any()
    assert arrays.fitness.any() and arrays.done.all()
    for name in FIELDS:
        together = np.concatenate([getattr(one, name) for one in scalars])
        assert getattr(arrays, name).tobytes() == together.tobytes(), name
    rows = arrays.schedule_rows(10).tolist()
    assert rows == [one.schedule_rows(10)[0] for one in scalars]


class _Point:
    def __init__(self, impulse):
        self._impulse = np.asarray(impulse, dtype=np.float32)

    @property
    def impulse(self):
        return self._impulse.copy()  # SAPIEN returns a new array per access


class _Contact:
    def __init__(self, bodies, points):
        self.bodies = bodies
        self.points = points


def _random_float32(rng, n: int) -> np.ndarray:
    """Signed values over a wide exponent range, with zeros, subnormals and NaN."""
    values = (rng.normal(size=n) * 10.0 ** rng.integers(-40, 5, size=n)).astype(np.float32)
    values[rng.random(n) < 0.05] = rng.choice(np.array([0.0, -0.0, 1e-45, np.nan], np.float32), size=1)
    return values


def _maniskill_forces(contacts, body_pair_of, body_pairs_of_group, timestep) -> np.ndarray:
    """The definition: ManiSkill's ``compute_total_impulse`` per body pair (points summed in
    float32, contacts in float64), its norm over the time step, the largest body pair's per pair."""
    totals = {}
    for contact in contacts:
        hit = body_pair_of.get(contact.bodies)
        if hit is None or not contact.points:
            continue
        index, sign = hit
        totals.setdefault(index, np.zeros(3))
        totals[index] += np.sum([point.impulse for point in contact.points], axis=0) * sign
    out = np.zeros(len(body_pairs_of_group))
    for pair, indices in enumerate(body_pairs_of_group):
        for index in indices:
            if index in totals:
                out[pair] = np.maximum(out[pair], np.sqrt(np.einsum("i,i->", totals[index], totals[index])) / timestep)
    return out.astype(np.float32)[None]


def test_contact_sums_equal_maniskills_numpy_sums():
    rng = np.random.default_rng(1)
    bodies = ["finger1", "finger2", "door", "hand"]
    body_pairs = [("finger1", "door"), ("finger2", "door"), ("hand", "door")]
    body_pair_of = {}
    for index, (a, b) in enumerate(body_pairs):
        body_pair_of[(a, b)], body_pair_of[(b, a)] = (index, 1.0), (index, -1.0)
    body_pairs_of_group = [[0], [1], [0, 1, 2]]  # the third pair holds the others, as the robot-object pair does
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # overflow and NaN: the values compared
        for _ in range(500):
            contacts = []
            for _ in range(rng.integers(0, 8)):
                pair = [bodies[i] for i in rng.choice(4, size=2, replace=False)]
                points = [_Point(_random_float32(rng, 3)) for _ in range(rng.integers(0, 5))]
                contacts.append(_Contact(tuple(pair), points))
            expected = _maniskill_forces(contacts, body_pair_of, body_pairs_of_group, 0.005)
            forces = CpuContactForces(contacts, body_pair_of, body_pairs_of_group, 0.005)
            assert forces.all().tobytes() == expected.tobytes()
            alone = CpuContactForces(contacts, body_pair_of, body_pairs_of_group, 0.005)
            assert alone.column(1).tobytes() == expected[:, 1].tobytes(), "a pair summed on its own"


def test_summed_impulse_equals_numpys_float32_sum():
    rng = np.random.default_rng(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(2_000):
            points = [_Point(_random_float32(rng, 3)) for _ in range(rng.integers(1, 6))]
            expected = np.sum([point.impulse for point in points], axis=0)
            assert np.array(summed_impulse(points), dtype=np.float32).tobytes() == expected.tobytes()
