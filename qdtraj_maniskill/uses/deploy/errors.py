"""Errors of the deployment query."""

from __future__ import annotations

from qdtraj_maniskill.core.errors import QDTrajError


class DeployError(QDTrajError):
    """A deployment that cannot run: bad base pose, robot, ``top``, run folder or output folder."""


class NothingFeasibleError(DeployError):
    """No successful elite can be followed from the base; ``counts`` maps each cause to how many
    elites it stopped (``out_of_reach``, ``joint_limits``, ``discontinuity``, ``self_collision``,
    ``object_collision``, ``moving_part_collision``, ``obstacle_collision``)."""

    def __init__(self, message: str, counts: dict[str, int]):
        super().__init__(message)
        self.counts = counts
