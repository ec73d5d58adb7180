"""The deployment query: which of an archive's trajectories can a given arm execute from a given base.

``deploy_run(run_dir, robot_base=..., obstacles=..., top=K)`` checks every successful elite
(IK along its TCP path, joint limits, continuity, self-collision, collisions with the object and
obstacle boxes), picks the K best and most spread feasible ones, verifies them by replay and
writes them as ``trajectories.json`` / ``.npz`` with a picture (``qdtraj deploy``).
"""

from .errors import DeployError, NothingFeasibleError
from .obstacles import ObstacleBox, ObstacleFileError, load_obstacles
from .query import DEFAULT_MIN_FITNESS, DEFAULT_TOP, DEPLOY_ROBOTS, DeployReport, default_base_pose, deploy_run
from .selection import farthest_point_selection

__all__ = [
    "DEFAULT_MIN_FITNESS",
    "DEFAULT_TOP",
    "DEPLOY_ROBOTS",
    "DeployError",
    "DeployReport",
    "NothingFeasibleError",
    "ObstacleBox",
    "ObstacleFileError",
    "default_base_pose",
    "deploy_run",
    "farthest_point_selection",
    "load_obstacles",
]
