"""The fixed evaluation schedule shared by every sub-scene: close, move, hold."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch


@dataclass(frozen=True)
class EvaluationSchedule:
    """Control-step counts of the three phases of one evaluation.

    The robot closes its gripper for ``close_steps`` control steps with the object held at
    s_init; the grasp is judged at the end of that phase. The object's joint drive then moves
    its target linearly from s_init to s_target over ``move_steps`` (with the matching velocity
    target), then holds s_target for ``hold_steps``. The defaults are the prototype's measured
    settings at 20 Hz control (``FEASIBILITY.md``): a 2 s move, because a 1 s move lost the
    panda's grip on the door.

    Attributes:
        close_steps: gripper closing phase, control steps.
        move_steps: object actuation phase, control steps.
        hold_steps: final hold at s_target, control steps.
        detach_patience: contact counts as lost after this many consecutive control steps
            without any finger touching the moving link (checking a single step gave false
            losses when the motion starts).
    """

    close_steps: int = 4
    move_steps: int = 40
    hold_steps: int = 4
    detach_patience: int = 3

    def __post_init__(self):
        for name in ("close_steps", "move_steps", "detach_patience"):
            if getattr(self, name) < 1:
                raise ValueError(f"EvaluationSchedule.{name} must be >= 1, got {getattr(self, name)}")
        if self.hold_steps < 0:
            raise ValueError(f"EvaluationSchedule.hold_steps must be >= 0, got {self.hold_steps}")

    @property
    def total_steps(self) -> int:
        """Control steps of a full evaluation, ``T``."""
        return self.close_steps + self.move_steps + self.hold_steps

    def to_dict(self) -> dict:
        return asdict(self)

    def joint_targets(
        self, s_init: float, s_target: float, sim_steps_per_control: int, sim_timestep: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Object joint drive targets for every simulation step of the schedule.

        Returns:
            ``(positions, velocities)`` in joint units and joint units per second, each
            ``[total_steps * sim_steps_per_control]`` float64: entry ``k * sim_steps_per_control + j`` is
            the target written before simulation step ``j`` of control step ``k`` (0-based).
        """
        n_close = self.close_steps * sim_steps_per_control
        n_move = self.move_steps * sim_steps_per_control
        n_hold = self.hold_steps * sim_steps_per_control
        # The target reached at the end of each move sub-step, so the last move step lands on s_target.
        ramp = torch.arange(1, n_move + 1, dtype=torch.float64) / n_move
        positions = torch.cat(
            [
                torch.full((n_close,), s_init, dtype=torch.float64),
                s_init + (s_target - s_init) * ramp,
                torch.full((n_hold,), s_target, dtype=torch.float64),
            ]
        )
        move_time = n_move * sim_timestep
        velocities = torch.cat(
            [
                torch.zeros(n_close, dtype=torch.float64),
                torch.full((n_move,), (s_target - s_init) / move_time, dtype=torch.float64),
                torch.zeros(n_hold, dtype=torch.float64),
            ]
        )
        return positions, velocities
