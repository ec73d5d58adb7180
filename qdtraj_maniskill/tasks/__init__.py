"""Activation tasks: move one joint of an articulated object from ``s_init`` to ``s_target``.

The YAML suite format is documented in :mod:`qdtraj_maniskill.tasks.loading`.
"""

from qdtraj_maniskill.tasks.loading import *  # noqa: F401,F403
from qdtraj_maniskill.tasks.loading import __all__  # noqa: F401
