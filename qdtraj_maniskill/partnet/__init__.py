"""Articulated objects on disk: PartNet-Mobility folders and any other URDF, without a simulator."""

from qdtraj_maniskill.partnet.description import *  # noqa: F401,F403
