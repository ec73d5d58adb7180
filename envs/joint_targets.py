"""Drive targets of a few joints, written in every sub-scene, every simulation step if need be."""

from __future__ import annotations

import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs import Articulation, ArticulationJoint


class JointTargetWriter:
    """Writes drive targets of a few joints of one articulation in every sub-scene.

    On the CPU backend it calls the PhysX joints directly: ManiSkill's batched setters build
    tensors and loop in Python, which cost more than the physics when called every sim step.
    """

    def __init__(self, scene: ManiSkillScene, articulation: Articulation, *joints: ArticulationJoint):
        self.scene = scene
        self.articulation = articulation
        self.joints = list(joints)
        if scene.gpu_sim_enabled:
            self._gx, self._gy = articulation.get_joint_target_indices(self.joints)
        else:
            self._px_joints = [j._objs[0] for j in self.joints]

    def write_scalar(self, position: float, velocity: float | None = None):
        """CPU backend: the same target for every joint of the writer."""
        for joint in self._px_joints:
            joint.set_drive_target(position)
            if velocity is not None:
                joint.set_drive_velocity_target(velocity)

    def write(self, positions: torch.Tensor, env_idx: torch.Tensor | None = None, velocities: torch.Tensor | None = None):
        """``positions`` (and ``velocities``): ``[B, len(joints)]`` or broadcastable, for sub-scenes ``env_idx`` (all if None)."""
        positions = torch.as_tensor(positions, dtype=torch.float32)
        if self.scene.gpu_sim_enabled:
            px = self.scene.px
            self._write_gpu(px.cuda_articulation_target_qpos.torch(), positions, env_idx)
            px.gpu_apply_articulation_target_position()
            if velocities is not None:
                self._write_gpu(px.cuda_articulation_target_qvel.torch(), velocities, env_idx)
                px.gpu_apply_articulation_target_velocity()
            return
        for joint, value in zip(self._px_joints, self._cpu_values(positions)):
            joint.set_drive_target(value)
        if velocities is not None:
            for joint, value in zip(self._px_joints, self._cpu_values(velocities)):
                joint.set_drive_velocity_target(value)

    def _write_gpu(self, buffer: torch.Tensor, values: torch.Tensor, env_idx: torch.Tensor | None) -> None:
        rows = slice(None) if env_idx is None else env_idx
        gx, gy = self._gx[rows], self._gy[rows]
        buffer[gx, gy] = torch.as_tensor(values, dtype=torch.float32).to(buffer.device).expand(buffer[gx, gy].shape)

    def _cpu_values(self, values: torch.Tensor) -> list[float]:
        """The one sub-scene's values as floats, one per joint (a single value is used for all)."""
        values = torch.as_tensor(values, dtype=torch.float32)
        flat = values.reshape(-1, values.shape[-1])[0].tolist() if values.ndim else [float(values)]
        return flat * len(self._px_joints) if len(flat) == 1 else flat
