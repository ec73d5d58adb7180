"""QDTraj for ManiSkill3: Quality-Diversity search of diverse articulated-object manipulation trajectories.

Importing the package registers ``ArticulationActivation-v0`` with ManiSkill and gymnasium.
"""

from qdtraj_maniskill import _quiet_sapien  # noqa: F401, I001  (before anything imports SAPIEN)
from qdtraj_maniskill import envs  # noqa: F401  (registers the environments)

__version__ = "0.1.0"
