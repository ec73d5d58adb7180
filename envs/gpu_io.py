"""The simulation I/O of batched GPU sub-scenes: ManiSkill's GPU buffers, applied and fetched.

On the GPU backend, state written through ManiSkill's setters reaches PhysX only when applied,
link poses follow joint positions only after a kinematics update, and reads see PhysX's state
only after a fetch. Every such sequence of the env is here, in the order PhysX needs it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from mani_skill.utils.structs import Articulation, ArticulationJoint

from .sim_io import ContactForces, JointTargets, ScheduledTargets, SimulationIO, StepReadings, contact_body_pairs


class GpuJointTargets(JointTargets):
    def __init__(self, scene, articulation: Articulation, joints: Sequence[ArticulationJoint]):
        self.scene = scene
        self._gx, self._gy = articulation.get_joint_target_indices(list(joints))

    def write(self, positions, velocities=None, env_idx=None) -> None:
        px = self.scene.px
        self._write(px.cuda_articulation_target_qpos.torch(), positions, env_idx)
        px.gpu_apply_articulation_target_position()
        if velocities is not None:
            self._write(px.cuda_articulation_target_qvel.torch(), velocities, env_idx)
            px.gpu_apply_articulation_target_velocity()

    def _write(self, buffer: torch.Tensor, values, env_idx) -> None:
        rows = slice(None) if env_idx is None else torch.as_tensor(env_idx, device=self._gx.device)
        gx, gy = self._gx[rows], self._gy[rows]
        values = torch.as_tensor(values, dtype=torch.float32).to(buffer.device)
        buffer[gx, gy] = values.expand(buffer[gx, gy].shape)


class GpuScheduledTargets(ScheduledTargets):
    def __init__(self, writer: GpuJointTargets, positions: np.ndarray, velocities: np.ndarray, device):
        self._writer = writer
        self._positions = torch.as_tensor(np.asarray(positions), device=device).to(torch.float32)
        self._velocities = torch.as_tensor(np.asarray(velocities), device=device).to(torch.float32)

    def start_control_step(self, rows: np.ndarray) -> None:
        self._rows = torch.as_tensor(rows, device=self._positions.device)

    def write(self, substep: int) -> None:
        index = self._rows + substep
        self._writer.write(self._positions[index][:, None], velocities=self._velocities[index][:, None])


class GpuSimulationIO(SimulationIO):
    """:class:`SimulationIO` of a GPU scene with ``num_envs`` sub-scenes."""

    def __init__(self, scene, robot, tcp, articulated_object, task_joint_index, contact_pairs, read_pairs=None):
        super().__init__(scene, robot, tcp, articulated_object, task_joint_index, contact_pairs, read_pairs)
        body_pairs, pair_of_entry = contact_body_pairs(contact_pairs)
        self.num_envs = scene.num_envs
        # The query returns one impulse per body pair, ordered as built: link pair major,
        # sub-scene minor.
        self._query = scene.px.gpu_create_contact_pair_impulse_query(body_pairs)
        self._pair_of_link_pair = torch.tensor(pair_of_entry, dtype=torch.long, device=scene.device).reshape(
            -1, self.num_envs
        )[:, 0]

    def joint_targets(self, articulation, joints) -> GpuJointTargets:
        return GpuJointTargets(self.scene, articulation, joints)

    def scheduled_targets(self, joint, positions, velocities) -> GpuScheduledTargets:
        return GpuScheduledTargets(
            GpuJointTargets(self.scene, joint.articulation, [joint]), positions, velocities, self.scene.device
        )

    def hold_object(self, root_pose, qpos, env_idx) -> None:
        obj = self.object
        start = qpos.expand(len(env_idx), -1)
        obj.set_root_pose(root_pose)
        obj.set_qpos(start)
        obj.set_qvel(torch.zeros_like(start))
        joints = obj.get_active_joints()
        indices = torch.arange(len(joints), device=self.scene.device)
        obj.set_joint_drive_targets(start, joints=joints, joint_indices=indices)
        obj.set_joint_drive_velocity_targets(torch.zeros_like(start), joints=joints, joint_indices=indices)

    def step(self) -> None:
        self.scene.px.step()

    def step_and_sync(self) -> None:
        self.scene._gpu_apply_all()
        self.scene.px.step()
        self.scene._gpu_fetch_all()

    def sync_kinematics(self) -> None:
        self.scene._gpu_apply_all()
        self.scene.px.gpu_update_articulation_kinematics()
        self.scene._gpu_fetch_all()

    def tcp_poses(self) -> np.ndarray:
        return self.tcp.pose.raw_pose.cpu().numpy()

    def contact_forces(self, pairs: int | None = None) -> np.ndarray:
        # One query holds every pair; it costs the same whichever columns are kept.
        px = self.scene.px
        px.gpu_query_contact_pair_impulses(self._query)
        impulses = self._query.cuda_impulses.torch().clone().reshape(-1, self.num_envs, 3)
        magnitudes = impulses.norm(dim=-1).T / px.timestep  # [num_envs, num_link_pairs]
        out = torch.zeros(self.num_envs, self.num_pairs, device=self.scene.device)
        index = self._pair_of_link_pair.expand(self.num_envs, -1)
        return out.scatter_reduce(1, index, magnitudes, reduce="amax")[:, :pairs].cpu().numpy()

    def read(self) -> StepReadings:
        # BaseEnv fetches GPU buffers only after the control step's hooks; these reads must see this step.
        self.scene._gpu_fetch_all()
        speeds = torch.cat([self.robot.get_qvel(), self.object.get_qvel()], dim=1).abs().amax(dim=1)
        joint = self.object.get_qpos()[:, self.task_joint_index : self.task_joint_index + 1]
        state = torch.cat([self.tcp.pose.raw_pose, self.robot.get_qpos(), joint], dim=1)
        return StepReadings(
            state=state.cpu().numpy(),
            max_speed=speeds.cpu().numpy(),
            contacts=ContactForces(self.contact_forces(self.read_pairs)),
        )
