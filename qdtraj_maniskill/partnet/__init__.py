"""Articulated objects on disk, without a simulator.

* :mod:`~qdtraj_maniskill.partnet.urdf`: a generic URDF reader (joints, collision geometry,
  forward kinematics);
* :mod:`~qdtraj_maniskill.partnet.description`: PartNet-Mobility folders (``semantics.txt``,
  ``meta.json``, the category table) and :class:`ObjectDescription`, for any URDF.
"""

from qdtraj_maniskill.partnet.description import (
    CATEGORY_DEFAULTS,
    FRONT_X,
    PARTNET_DIR_ENV,
    PARTNET_MASS_CAP,
    PARTNET_MASS_FLOOR,
    PARTNET_PASSIVE_DAMPING,
    PARTNET_URDF,
    CategoryDefaults,
    ObjectDescription,
    PartLabel,
    describe_object,
    partnet_urdf,
)
from qdtraj_maniskill.partnet.urdf import MOVABLE_JOINT_TYPES, CollisionGeometry, URDFError, URDFJoint, read_urdf_joints

__all__ = [
    "CATEGORY_DEFAULTS",
    "FRONT_X",
    "MOVABLE_JOINT_TYPES",
    "PARTNET_DIR_ENV",
    "PARTNET_MASS_CAP",
    "PARTNET_MASS_FLOOR",
    "PARTNET_PASSIVE_DAMPING",
    "PARTNET_URDF",
    "CategoryDefaults",
    "CollisionGeometry",
    "ObjectDescription",
    "PartLabel",
    "URDFError",
    "URDFJoint",
    "describe_object",
    "partnet_urdf",
    "read_urdf_joints",
]
