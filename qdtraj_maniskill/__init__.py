"""QDTraj for ManiSkill3: Quality-Diversity search of diverse articulated-object manipulation trajectories.

Importing the package registers ``ArticulationActivation-v0`` with gymnasium, lazily: ManiSkill
and SAPIEN load at the first ``gym.make`` (:mod:`qdtraj_maniskill.registration`).
"""

from qdtraj_maniskill import _quiet_sapien  # noqa: F401, I001  (before anything imports SAPIEN)
import importlib.util as _importlib_util
import os as _os

from qdtraj_maniskill.registration import register_lazily

if _importlib_util.find_spec(f"{__name__}.envs") is None:
    # A source checkout that is not pip-installed: envs/ and partnet_tasks/ sit at the repository
    # root beside this folder (pyproject maps them into the package on install); look there too.
    _root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
    if _os.path.isfile(_os.path.join(_root, "envs", "__init__.py")):
        __path__.append(_root)

register_lazily()

__version__ = "0.6.0"
