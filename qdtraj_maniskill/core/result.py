"""The outcome of evaluating a batch of genotypes, one row per genotype."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

SUCCESS_THRESHOLD = 0.65
"""A trajectory is a success when its fitness reaches this fraction of the joint travel (paper, Sec. IV-C)."""

FieldLayout = dict[str, tuple[tuple[int, ...], torch.dtype]]
"""Per-row shape and dtype of each field, by name."""


@dataclass
class EvaluationResult:
    """Per-genotype outcome of one batch evaluation.

    Every field is a torch tensor whose first dimension is the batch size ``N``, on the device of
    the evaluation. Trajectories have ``T + 1`` entries: index 0 is the pose right after reset
    (the genotype, up to IK error), then one entry per control step of the schedule. Entries after
    ``detach_step`` repeat the pose at detachment, so every row has the same length.

    Attributes:
        genotypes: ``[N, 7]`` float, the evaluated start poses (x, y, z, qw, qx, qy, qz) in the
            object frame, quaternions normalised.
        ik_success: ``[N]`` bool, the robot could be placed at the start pose.
        start_collision: ``[N]`` bool, the robot touched the object before the gripper closed.
        grasp_success: ``[N]`` bool, both fingers touched the task's moving link after closing.
        fitness: ``[N]`` float in [0, 1], fraction of the joint travel s_init -> s_target done
            while the gripper was still in contact with the moving link and no link of the arm
            outside the gripper pushed on it.
        success: ``[N]`` bool, ``fitness >= SUCCESS_THRESHOLD``.
        detach_step: ``[N]`` int64, control step at which contact was lost (``T`` if never,
            ``0`` if there was no grasp).
        physics_unstable: ``[N]`` bool, NaN poses or exploding velocities; such rows score 0.
        trajectory: ``[N, T + 1, 7]`` float, end-effector (TCP) pose in the object frame.
        qpos: ``[N, T + 1, D]`` float, the robot's joint positions along the trajectory.
        joint_pos: ``[N, T + 1]`` float, the task joint's position along the trajectory.
    """

    genotypes: torch.Tensor
    ik_success: torch.Tensor
    start_collision: torch.Tensor
    grasp_success: torch.Tensor
    fitness: torch.Tensor
    success: torch.Tensor
    detach_step: torch.Tensor
    physics_unstable: torch.Tensor
    trajectory: torch.Tensor
    qpos: torch.Tensor
    joint_pos: torch.Tensor

    def __len__(self) -> int:
        return self.genotypes.shape[0]

    @staticmethod
    def layout(num_steps: int, robot_dof: int) -> FieldLayout:
        """Per-row shape and dtype of every field for ``T = num_steps`` control steps and a robot of
        ``robot_dof`` joints (what an archive declares to store trajectories and extras)."""
        steps = num_steps + 1
        flags = ("ik_success", "start_collision", "grasp_success", "success", "physics_unstable")
        return {
            "genotypes": ((7,), torch.float32),
            **{name: ((), torch.bool) for name in flags},
            "fitness": ((), torch.float32),
            "detach_step": ((), torch.int64),
            "trajectory": ((steps, 7), torch.float32),
            "qpos": ((steps, robot_dof), torch.float32),
            "joint_pos": ((steps,), torch.float32),
        }

    def check_layout(self, layout: FieldLayout) -> None:
        """Checks every field against ``layout`` (from :meth:`layout`).

        Raises:
            ValueError: a field has another shape or dtype, or the fields disagree on ``N``.
        """
        n = len(self)
        for f in fields(self):
            shape, dtype = layout[f.name]
            value = getattr(self, f.name)
            if tuple(value.shape) != (n, *shape) or value.dtype != dtype:
                want = ", ".join(map(str, (n, *shape)))
                raise ValueError(
                    f"EvaluationResult.{f.name} must be [{want}] {dtype}, got {list(value.shape)} {value.dtype}"
                )

    def to(self, device: torch.device | str) -> EvaluationResult:
        """Returns a copy with every tensor on ``device``."""
        return EvaluationResult(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def index(self, rows: torch.Tensor | slice) -> EvaluationResult:
        """Returns the rows ``rows`` of every field."""
        return EvaluationResult(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    @classmethod
    def concatenate(cls, parts: list[EvaluationResult]) -> EvaluationResult:
        """Stacks results of consecutive shards back into one batch, in order."""
        if not parts:
            raise ValueError("EvaluationResult.concatenate needs at least one part")
        return cls(**{f.name: torch.cat([getattr(p, f.name) for p in parts]) for f in fields(cls)})

    def as_numpy_dict(self) -> dict:
        """Plain numpy arrays, e.g. for pickling across processes or saving with ``np.savez``."""
        return {f.name: getattr(self, f.name).cpu().numpy() for f in fields(self)}

    @classmethod
    def from_numpy_dict(cls, data: dict, device: torch.device | str = "cpu") -> EvaluationResult:
        return cls(**{f.name: torch.as_tensor(data[f.name], device=device) for f in fields(cls)})
