"""The env's backend I/O: the CPU reads equal ManiSkill's, the GPU sequence runs in PhysX's order."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

import qdtraj_maniskill  # noqa: F401  (registers the env)
from qdtraj_maniskill.assets.box_handles import handle_genotype
from qdtraj_maniskill.envs.cpu_io import CpuSimulationIO
from qdtraj_maniskill.envs.evaluation_state import ARM_PAIR, ROBOT_OBJECT_PAIR
from qdtraj_maniskill.envs.gpu_io import GpuSimulationIO
from qdtraj_maniskill.envs.robot_setup import arm_links


@pytest.fixture(scope="module")
def grasping_env():
    """The panda holding the box door, a few control steps into the move phase."""
    env = gym.make("ArticulationActivation-v0", obs_mode="none", render_backend="none").unwrapped
    env.reset(seed=0, options={"genotypes": handle_genotype("hinge_close")})
    for _ in range(env.schedule.close_steps + 3):
        env.step(None)
    yield env
    env.close()


def test_cpu_io_is_the_cpu_implementation(grasping_env):
    assert isinstance(grasping_env.sim_io, CpuSimulationIO)


def test_cpu_reads_equal_maniskill_getters(grasping_env):
    env = grasping_env
    readings = env.sim_io.read()
    robot, obj = env.agent.robot, env.object
    j = env.task_joint_index
    assert np.array_equal(readings.tcp_pose, env.agent.tcp.pose.raw_pose.numpy())
    assert np.array_equal(readings.robot_qpos, robot.get_qpos().numpy())
    assert np.array_equal(readings.joint_pos, obj.get_qpos()[:, j].numpy())
    speeds = torch.cat([robot.get_qvel(), obj.get_qvel()], dim=1).abs().amax(dim=1)
    assert np.array_equal(readings.max_speed, speeds.numpy())
    assert readings.state.dtype == np.float32 and readings.contact_forces.dtype == np.float32
    assert readings.state.shape == (1, 7 + robot.max_dof + 1) and readings.max_speed.shape == (1,)


def test_cpu_contact_forces_equal_maniskill_pairwise_forces(grasping_env):
    env = grasping_env
    forces = env.sim_io.contact_forces()
    assert forces.shape == (1, 4)
    for column, finger in enumerate([env.agent.finger1_link, env.agent.finger2_link]):
        expected = torch.linalg.norm(env.scene.get_pairwise_contact_forces(finger, env.moving_link), dim=1)
        assert forces[0, column] == pytest.approx(float(expected[0]), rel=1e-5, abs=1e-6)
        assert forces[0, column] >= 0.5, "the handle grasp touches with both fingers"
    assert forces[0, ARM_PAIR] == 0, "the arm's links (outside the hand) do not touch the handle"
    assert forces[0, ROBOT_OBJECT_PAIR] >= forces[0, :2].max(), "the robot-object pair includes the fingers"


def _colliding(links):
    """The links with collision shapes, as the env passes them to ``arm_links``."""
    return [link for link in links if link._bodies[0].get_collision_shapes()]


def test_the_arm_pair_holds_the_pandas_arm_and_the_floating_gripper_has_no_arm(grasping_env):
    robot = grasping_env.agent.robot
    fingers = [grasping_env.agent.finger1_link, grasping_env.agent.finger2_link]
    assert [link.name for link in arm_links(_colliding(robot.get_links()), fingers)] == [
        f"panda_link{i}" for i in range(8)
    ]
    everything = {link.name for link in arm_links(robot.get_links(), fingers)}
    assert everything.isdisjoint({"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_hand_tcp"})
    floating = gym.make(
        "ArticulationActivation-v0", robot_uids="floating_panda_gripper", obs_mode="none", render_backend="none"
    ).unwrapped
    try:
        hand = floating.agent.robot
        fingers = [hand.links_map[name] for name in floating.robot_description.contact_links]
        assert arm_links(_colliding(hand.get_links()), fingers) == [], "the floating root's links have no shapes"
    finally:
        floating.close()


def test_cpu_read_reports_the_finger_pairs_only(grasping_env):
    io = grasping_env.sim_io
    readings = io.read()
    assert io.read_pairs == 3 and readings.contact_forces.shape == (1, 3)
    assert readings.contact_forces.tobytes() == io.contact_forces()[:, :3].tobytes()
    assert io.contact_forces(3).tobytes() == readings.contact_forces.tobytes()
    # A pair summed on its own, the second one first: the same float32 values as all pairs at once.
    alone = io.read().contacts
    second, first = alone.column(1), alone.column(0)
    assert [second.tobytes(), first.tobytes()] == [readings.contact_forces[:, i].tobytes() for i in (1, 0)]


class _DriveRecorder:
    def __init__(self):
        self.writes = []

    def set_drive_target(self, value):
        self.writes.append(("position", value))

    def set_drive_velocity_target(self, value):
        self.writes.append(("velocity", value))


def test_cpu_control_step_writes_a_velocity_target_only_when_it_changes(grasping_env):
    """Every physics step gets its position target; the velocity target is written at the
    control step's first physics step and then only when the table's value changes."""
    rows = [(0.1, 0.0), (0.2, 0.5), (0.3, 0.5), (0.4, 0.5), (0.5, 0.0)]
    joint = _DriveRecorder()
    table = SimpleNamespace(px_joint=joint, control_step_rows=lambda substeps: iter(rows[:substeps]))
    physics = grasping_env.sim_io.control_step(len(rows), table)
    assert physics > 0
    assert joint.writes == [
        ("position", 0.1),
        ("velocity", 0.0),
        ("position", 0.2),
        ("velocity", 0.5),
        ("position", 0.3),
        ("position", 0.4),
        ("position", 0.5),
        ("velocity", 0.0),
    ]
    grasping_env.sim_io.control_step(2, table)
    assert joint.writes[-3:] == [("velocity", 0.0), ("position", 0.2), ("velocity", 0.5)], (
        "a new control step writes it again"
    )


class _Recorder:
    """A fake GPU PhysX system and scene: every call lands in ``log``, in order."""

    def __init__(self, num_envs: int = 2, dof: int = 3):
        self.log: list[str] = []
        self.num_envs = num_envs
        self.target_qpos = torch.zeros(num_envs, dof)
        self.target_qvel = torch.zeros(num_envs, dof)
        self.impulses = torch.arange(num_envs * 2 * 3, dtype=torch.float32).reshape(-1, 3)
        record = self.record
        px = SimpleNamespace(
            timestep=0.5,
            step=record("px.step"),
            gpu_update_articulation_kinematics=record("px.gpu_update_articulation_kinematics"),
            gpu_create_contact_pair_impulse_query=lambda pairs: SimpleNamespace(
                cuda_impulses=SimpleNamespace(torch=lambda: self.impulses)
            ),
            gpu_query_contact_pair_impulses=record("px.gpu_query_contact_pair_impulses"),
            cuda_articulation_target_qpos=SimpleNamespace(torch=lambda: self.target_qpos),
            cuda_articulation_target_qvel=SimpleNamespace(torch=lambda: self.target_qvel),
            gpu_apply_articulation_target_position=record("px.gpu_apply_articulation_target_position"),
            gpu_apply_articulation_target_velocity=record("px.gpu_apply_articulation_target_velocity"),
        )
        self.scene = SimpleNamespace(
            px=px,
            device=torch.device("cpu"),
            num_envs=num_envs,
            gpu_sim_enabled=True,
            _gpu_apply_all=record("scene._gpu_apply_all"),
            _gpu_fetch_all=record("scene._gpu_fetch_all"),
        )
        self.robot = self._articulation("robot", dof)
        self.object = self._articulation("object", 2)
        self.tcp = SimpleNamespace(pose=SimpleNamespace(raw_pose=torch.zeros(num_envs, 7)))
        link = lambda: SimpleNamespace(_bodies=[object() for _ in range(num_envs)])  # noqa: E731
        self.pairs = [([link()], [link()]), ([link()], [link()])]

    def record(self, name: str):
        return lambda *args, **kwargs: self.log.append(name)

    def _articulation(self, name: str, dof: int):
        def read(kind):
            def getter():
                self.log.append(f"{name}.{kind}")
                return torch.ones(self.num_envs, dof)

            return getter

        grid = torch.meshgrid(torch.arange(self.num_envs), torch.arange(1), indexing="ij")
        return SimpleNamespace(
            get_qpos=read("get_qpos"), get_qvel=read("get_qvel"), get_joint_target_indices=lambda joints: grid
        )

    def io(self) -> GpuSimulationIO:
        return GpuSimulationIO(self.scene, self.robot, self.tcp, self.object, 1, self.pairs)


def test_gpu_sync_kinematics_applies_updates_then_fetches():
    fake = _Recorder()
    fake.io().sync_kinematics()
    assert fake.log == ["scene._gpu_apply_all", "px.gpu_update_articulation_kinematics", "scene._gpu_fetch_all"]


def test_gpu_probe_step_applies_steps_then_fetches():
    fake = _Recorder()
    fake.io().step_and_sync()
    assert fake.log == ["scene._gpu_apply_all", "px.step", "scene._gpu_fetch_all"]


def test_gpu_read_fetches_before_reading():
    fake = _Recorder()
    readings = fake.io().read()
    assert fake.log[0] == "scene._gpu_fetch_all"
    assert "px.gpu_query_contact_pair_impulses" in fake.log
    assert readings.state.shape == (2, 7 + 3 + 1) and readings.max_speed.shape == (2,)
    # Impulses are link-pair major, sub-scene minor; each pair's force is its norm over the time step.
    impulses = fake.impulses.reshape(2, 2, 3)
    expected = (impulses.norm(dim=-1) / 0.5).T
    assert np.allclose(readings.contact_forces, expected.numpy())


def test_gpu_joint_targets_write_the_buffer_before_applying_it():
    fake = _Recorder()
    writer = fake.io().joint_targets(fake.robot, ["joint"])
    applied_buffer = []
    fake.scene.px.gpu_apply_articulation_target_position = lambda: applied_buffer.append(fake.target_qpos.clone())
    writer.write(torch.tensor([[0.25], [0.5]]), velocities=torch.tensor([[1.0], [2.0]]))
    assert torch.equal(applied_buffer[0][:, 0], torch.tensor([0.25, 0.5]))
    assert torch.equal(fake.target_qvel[:, 0], torch.tensor([1.0, 2.0]))
    assert fake.log == ["px.gpu_apply_articulation_target_velocity"]


def test_gpu_scheduled_targets_write_each_sub_scene_its_row():
    fake = _Recorder()
    io = fake.io()
    schedule = io.scheduled_targets(SimpleNamespace(articulation=fake.object), np.arange(10.0), -np.arange(10.0))
    schedule.start_control_step(np.array([0, 5]))
    schedule.write(2)
    assert torch.equal(fake.target_qpos[:, 0], torch.tensor([2.0, 7.0]))
    assert torch.equal(fake.target_qvel[:, 0], torch.tensor([-2.0, -7.0]))
