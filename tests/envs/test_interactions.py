"""The interaction objects and the evaluation bookkeeping, without a simulator."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from qdtraj_maniskill.envs.evaluation_state import ARM_PAIR, EvaluationState
from qdtraj_maniskill.envs.interactions import (
    ALL_INTERACTIONS,
    COMPLIANT_DRIVE,
    OBJECT_DRIVE,
    PRESS_APPROACH,
    PRESS_OVERSHOOT,
    PRESS_RETURN_SPRING,
    SEARCH_INTERACTIONS,
    AdaptiveInteraction,
    PressInteraction,
    ReplayInteraction,
    VatMartInteraction,
    Where2ActInteraction,
    make_interaction,
)
from qdtraj_maniskill.envs.schedule import EvaluationSchedule
from qdtraj_maniskill.envs.sim_io import ContactForces, StepReadings


class _Joint:
    def __init__(self, name):
        self.name = name
        self.drive = self.friction = None

    def set_drive_properties(self, *gains):
        self.drive = gains

    def set_friction(self, friction):
        self.friction = friction


def _fake_env():
    task_joint, other = _Joint("task"), _Joint("other")
    arm = [_Joint("arm1"), _Joint("arm2")]
    return SimpleNamespace(
        object=SimpleNamespace(get_active_joints=lambda: [task_joint, other]),
        task_joint=task_joint,
        robot_setup=SimpleNamespace(drive_joints=lambda agent: arm),
        agent=None,
        arm=arm,
        other=other,
    )


def test_names_and_flags():
    assert ALL_INTERACTIONS == (*SEARCH_INTERACTIONS, "replay")
    kinds = {name: type(make_interaction(name)) for name in ALL_INTERACTIONS}
    assert kinds == {
        "adaptive": AdaptiveInteraction,
        "where2act": Where2ActInteraction,
        "vatmart": VatMartInteraction,
        "press": PressInteraction,
        "replay": ReplayInteraction,
    }
    assert [make_interaction(n).follows_schedule for n in ALL_INTERACTIONS] == [True, False, False, False, False]
    assert [make_interaction(n).takes_actions for n in ALL_INTERACTIONS] == [False, False, False, False, True]
    assert [make_interaction(n).presses for n in ALL_INTERACTIONS] == [False, False, False, True, False]
    with pytest.raises(ValueError, match="interaction must be one of"):
        make_interaction("push")
    with pytest.raises(ValueError, match="passive_damping"):
        make_interaction("replay", passive_damping=-1)


def test_adaptive_holds_the_object_stiff_and_makes_the_robot_compliant():
    env = _fake_env()
    AdaptiveInteraction().configure_drives(env)
    assert env.task_joint.drive == OBJECT_DRIVE and env.other.drive == OBJECT_DRIVE
    assert all(joint.drive == COMPLIANT_DRIVE for joint in env.arm)


@pytest.mark.parametrize("name", ["replay", "where2act"])
def test_passive_interactions_free_the_task_joint_only(name, monkeypatch):
    env = _fake_env()
    interaction = make_interaction(name, passive_damping=2.0, passive_friction=0.3)
    # The robot-driven tracker needs a robot; the drive gains are what is checked here.
    monkeypatch.setattr(type(interaction), "configure_drives", ReplayInteraction.configure_drives, raising=False)
    interaction.configure_drives(env)
    assert env.task_joint.drive == (0.0, 2.0, OBJECT_DRIVE[2]) and env.task_joint.friction == 0.3
    assert env.other.drive == OBJECT_DRIVE
    assert all(joint.drive is None for joint in env.arm), "the robot keeps its controllers' stiff gains"


def test_where2act_paths_follow_the_given_primitives():
    interaction = Where2ActInteraction(primitive_length=0.2)
    start = torch.tensor([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]] * 2)
    paths = interaction.path_targets(start, start, seed=0, steps=4, options={"where2act_primitives": [0, 1]})
    assert paths.shape == (2, 4, 7)
    # push moves along the TCP's z axis, pull against it, by the primitive length at the end.
    assert torch.allclose(paths[0, -1, :3], torch.tensor([0.0, 0.0, 0.2]), atol=1e-6)
    assert torch.allclose(paths[1, -1, :3], torch.tensor([0.0, 0.0, -0.2]), atol=1e-6)
    with pytest.raises(ValueError, match="where2act_primitives"):
        interaction.path_targets(start, start, seed=0, steps=4, options={"where2act_primitives": [0, 6]})


def test_vatmart_paths_are_reproducible_per_genotype():
    interaction = VatMartInteraction(num_waypoints=3)
    start = torch.tensor([[0.1, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]])
    first = interaction.path_targets(start, start, seed=1, steps=6, options={})
    again = interaction.path_targets(start[1:], start[1:], seed=1, steps=6, options={})
    assert first.shape == (2, 6, 7) and torch.equal(first[1:], again)


def test_press_paths_run_straight_along_the_push_through_the_gap_the_stroke_and_the_overshoot():
    interaction = PressInteraction()
    # What configure_drives sets from the env: the push in the world and the path's length for a 2 mm stroke.
    interaction._direction_world = torch.tensor([0.0, 1.0, 0.0])
    interaction._length = PRESS_APPROACH + 0.002 + PRESS_OVERSHOOT
    start = torch.tensor([[0.1, 0.2, 0.3, 0.5, 0.5, 0.5, 0.5]])
    paths = interaction.path_targets(start, start, seed=5, steps=4, options={})
    assert paths.shape == (1, 4, 7) and torch.equal(paths[0, :, 3:], start[:, 3:].expand(4, -1)), "orientation kept"
    travelled = paths[0, :, :3] - start[0, :3]
    assert torch.allclose(travelled[:, [0, 2]], torch.zeros(4, 2)), "straight along the push"
    assert travelled[-1, 1].item() == pytest.approx(PRESS_APPROACH + 0.002 + PRESS_OVERSHOOT, abs=1e-7)
    assert torch.equal(paths, interaction.path_targets(start, start, seed=9, steps=4, options={})), "no seed"


def _press_state(**schedule):
    schedule = EvaluationSchedule(**schedule)
    state = EvaluationState(1, schedule, robot_dof=2, s_init=0.0, travel=0.5, press_window=2)
    state.start(np.array([0]), np.array([True]), np.array([False]))
    return state


def test_a_press_touches_within_its_window_then_scores_the_travel_at_its_last_contact():
    state = _press_state(close_steps=2, move_steps=6, hold_steps=0, detach_patience=2)
    light, free = [0.002, 0.0, 0.0], [0.0, 0.0, 0.0]  # one finger pushing a passive part: millinewtons
    for forces, joint in [(free, 0.0), (free, 0.0), (free, 0.0), (light, 0.1), (light, 0.4), (free, 0.45), (free, 0.5)]:
        state.update(_readings(forces, joint_pos=joint))
    assert state.grasp_success[0] and state.done[0]
    assert state.detach_step[0] == 5 and state.fitness[0] == pytest.approx(0.8)


def test_a_press_that_touches_nothing_in_its_window_scores_zero():
    state = _press_state(close_steps=2, move_steps=6, hold_steps=0)
    for _ in range(4):  # the close phase, then the window's two move steps
        state.update(_readings([0.0, 0.0, 0.0], joint_pos=0.3))
    assert state.done[0] and not state.grasp_success[0] and state.fitness[0] == 0 and state.detach_step[0] == 0
    grasp = _state(close_steps=2)
    for _ in range(2):  # a grasp's rules ignore the same light touch
        grasp.update(_readings([0.002, 0.002, 0.0]))
    assert grasp.done[0] and not grasp.grasp_success[0]


def test_the_replay_of_a_press_keeps_the_return_spring():
    env = _fake_env()
    env.judges_press = True
    ReplayInteraction(passive_damping=2.0).configure_drives(env)
    assert env.task_joint.drive == (PRESS_RETURN_SPRING, 2.0, OBJECT_DRIVE[2])
    env = _fake_env()
    ReplayInteraction(passive_damping=2.0).configure_drives(env)
    assert env.task_joint.drive == (0.0, 2.0, OBJECT_DRIVE[2]), "any other replay: passive"


def _readings(forces, joint_pos=0.0, speed=0.0, tcp_x=0.0):
    state = np.zeros((1, 7 + 2 + 1), dtype=np.float32)
    state[0, 0], state[0, 3], state[0, -1] = tcp_x, 1.0, joint_pos
    return StepReadings(
        state=state, max_speed=np.array([speed], np.float32), contacts=ContactForces(np.array([forces], np.float32))
    )


def _state(**schedule):
    state = EvaluationState(1, EvaluationSchedule(**schedule), robot_dof=2, s_init=0.0, travel=0.5)
    state.start(np.array([0]), np.array([True]), np.array([False]))
    return state


def test_grasp_then_detachment_keeps_the_fitness_at_the_last_contact():
    state = _state(close_steps=2, move_steps=6, hold_steps=0, detach_patience=2)
    touching, free = [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]
    for step, (forces, joint) in enumerate(
        [(touching, 0.0), (touching, 0.0), (touching, 0.1), (touching, 0.2), (free, 0.3), (free, 0.4)], 1
    ):
        state.update(_readings(forces, joint_pos=joint, tcp_x=step))
    assert state.grasp_success[0] and state.done[0]
    assert state.detach_step[0] == 4 and state.fitness[0] == pytest.approx(0.4)
    assert state.success[0] is np.False_
    frozen = state.frozen(state.tcp_path)
    assert frozen[0, :, 0].tolist() == [0, 1, 2, 3, 4, 4, 4, 4, 4], "entries after the detachment repeat it"


def test_no_grasp_ends_at_the_close_step_with_zero_fitness():
    state = _state(close_steps=2)
    state.update(_readings([1.0, 0.0, 0.0]))
    state.update(_readings([1.0, 0.0, 0.0]))
    assert state.done[0] and not state.grasp_success[0] and state.fitness[0] == 0 and state.detach_step[0] == 0


@pytest.mark.parametrize("bad", [dict(speed=60.0), dict(joint_pos=float("nan"))])
def test_a_blown_up_step_scores_zero(bad):
    state = _state(close_steps=1)
    state.update(_readings([1.0, 1.0, 0.0]))
    state.update(_readings([1.0, 1.0, 0.0], **{"joint_pos": 0.5, **bad}))
    assert state.physics_unstable[0] and state.done[0] and state.fitness[0] == 0 and state.detach_step[0] == 0


def test_contact_regained_within_the_patience_keeps_the_evaluation_going():
    state = _state(close_steps=1, move_steps=5, hold_steps=0, detach_patience=2)
    touching, free = [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]
    for forces, joint in [
        (touching, 0.0),
        (free, 0.1),
        ([0.0, 1.0, 0.0], 0.2),
        (free, 0.3),
        (touching, 0.45),
        (touching, 0.5),
    ]:
        state.update(_readings(forces, joint_pos=joint))
    assert state.done[0] and state.grasp_success[0] and not state.physics_unstable[0]
    assert state.detach_step[0] == 6 and state.fitness[0] == 1.0, "the schedule's end keeps the last contact's fitness"


def test_an_arm_link_on_the_part_ends_the_carry_at_the_last_step_without_it():
    """A door closing into the compliant arm's body while a finger still touches it: the steps
    with an arm link on the part do not count, so the fitness is the travel carried by the grasp."""
    state = _state(close_steps=1, move_steps=6, hold_steps=0, detach_patience=2)
    held, pushed = [1.0, 1.0, 0.0], [1.0, 1.0, 0.6]
    for forces, joint in [(held, 0.0), (held, 0.1), (held, 0.2), (pushed, 0.3), (pushed, 0.4), (pushed, 0.5)]:
        state.update(_readings(forces, joint_pos=joint))
    assert state.done[0] and state.grasp_success[0]
    assert state.detach_step[0] == 3 and state.fitness[0] == pytest.approx(0.4)
    grazed = _state(close_steps=1, move_steps=4, hold_steps=0, detach_patience=2)
    for forces, joint in [(held, 0.0), (held, 0.1), ([1.0, 1.0, 0.4], 0.2), (held, 0.3), (held, 0.5)]:
        grazed.update(_readings(forces, joint_pos=joint))
    assert grazed.fitness[0] == 1.0, "a touch under ARM_CONTACT_FORCE is no push"


def test_a_nan_contact_force_is_no_touch():
    state = _state(close_steps=1)
    state.update(_readings([1.0, float("nan"), 0.0]))
    assert state.done[0] and not state.grasp_success[0]


def test_each_sub_scene_follows_the_rules_on_its_own():
    """Sub-scenes updated together equal each updated alone, bit for bit, on random readings
    (grasps, lost contact, non-finite states, fast joints, NaN forces): the rules read a
    sub-scene's own row, and the contact reads they skip change no result."""
    rng = np.random.default_rng(0)
    schedule = EvaluationSchedule(close_steps=2, move_steps=6, hold_steps=2, detach_patience=2)
    n, dof = 64, 2
    batched = EvaluationState(n, schedule, robot_dof=dof, s_init=0.1, travel=-0.7)
    singles = [EvaluationState(1, schedule, robot_dof=dof, s_init=0.1, travel=-0.7) for _ in range(n)]
    ik_ok, collided = rng.random(n) > 0.1, rng.random(n) < 0.1
    batched.start(np.arange(n), ik_ok, collided)
    for i, single in enumerate(singles):
        single.start(np.array([0]), ik_ok[i : i + 1], collided[i : i + 1])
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
        batched.update(StepReadings(state=state, max_speed=speed, contacts=ContactForces(forces)))
        for i, single in enumerate(singles):
            single.update(
                StepReadings(
                    state=state[i : i + 1], max_speed=speed[i : i + 1], contacts=ContactForces(forces[i : i + 1])
                )
            )
    assert batched.grasp_success.any() and batched.physics_unstable.any() and (batched.detach_step > 0).any()
    assert batched.fitness.any() and batched.done.all()
    for name in (
        "grasp_success",
        "physics_unstable",
        "done",
        "fitness",
        "detach_step",
        "last_contact_step",
        "steps",
        "tcp_path",
        "qpos_path",
        "joint_path",
    ):
        together = np.concatenate([getattr(single, name) for single in singles])
        assert getattr(batched, name).tobytes() == together.tobytes(), name


def test_the_env_passes_its_interaction_options_through():
    import gymnasium as gym

    from qdtraj_maniskill.envs.interactions import INTERACTION_OPTIONS

    assert INTERACTION_OPTIONS[:2] == ("passive_damping", "passive_friction")
    with pytest.raises(TypeError):
        make_interaction("adaptive", stiffness=1.0)
    env = gym.make(
        "ArticulationActivation-v0",
        interaction="vatmart",
        vatmart_waypoints=3,
        passive_damping=2.0,
        obs_mode="none",
        render_backend="none",
    ).unwrapped
    try:
        assert env.interaction.options["num_waypoints"] == 3 and env.interaction.passive_damping == 2.0
    finally:
        env.close()


class _CountingContacts(ContactForces):
    """Eager values that record which pairs the bookkeeping asked for."""

    def __init__(self, values, asked):
        super().__init__(np.array([values], np.float32))
        self._asked = asked

    def column(self, pair):
        self._asked.append(pair)
        return super().column(pair)


def test_the_rules_read_only_the_finger_contacts_they_need():
    """No pair while the gripper closes, both at the grasp check, then the second finger only
    when the first is off the part, and the arm's pair only when a finger is on it (the CPU I/O
    sums a pair's contacts when first asked)."""
    state = _state(close_steps=2, move_steps=6, hold_steps=0, detach_patience=2)
    asked_per_step = []
    for forces in ([1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]):
        asked = []
        state.update(
            StepReadings(
                state=np.array([[0, 0, 0, 1, 0, 0, 0, 0, 0, 0.1]], np.float32),
                max_speed=np.zeros(1, np.float32),
                contacts=_CountingContacts(forces, asked),
            )
        )
        asked_per_step.append(asked)
    assert asked_per_step == [[], [0, 1], [0, ARM_PAIR], [0, 1, ARM_PAIR], [0, 1]]
    assert state.grasp_success[0] and state.last_contact_step[0] == 4
