"""Activation tasks: move one joint of an articulated object from ``s_init`` to ``s_target``.

* :mod:`~qdtraj_maniskill.tasks.model`: :class:`ActivationTask`, the resolved task;
* :mod:`~qdtraj_maniskill.tasks.joint_values`: joint values and their units (``90deg``, ``20cm``, ``50%``);
* :mod:`~qdtraj_maniskill.tasks.fields`: the checked field parsers and :class:`TaskError`;
* :mod:`~qdtraj_maniskill.tasks.loading`: YAML suites and task references (the suite format is
  documented there), :func:`load_task`, :func:`load_suite`.
"""

from qdtraj_maniskill.partnet import URDFError, URDFJoint, read_urdf_joints
from qdtraj_maniskill.tasks.fields import TaskError
from qdtraj_maniskill.tasks.joint_values import LIMIT_TOLERANCE, TASK_JOINT_TYPES
from qdtraj_maniskill.tasks.loading import TaskSuite, available_suites, load_suite, load_task
from qdtraj_maniskill.tasks.model import (
    COLLISION_MODES,
    COOK_FAILURE_MODES,
    DEFAULT_OBJECT_POSE,
    DEFAULT_ROBOT,
    DEFAULT_ROBOT_POSE,
    DEFAULT_TASK,
    ActivationTask,
)

__all__ = [
    "COLLISION_MODES",
    "COOK_FAILURE_MODES",
    "DEFAULT_OBJECT_POSE",
    "DEFAULT_ROBOT",
    "DEFAULT_ROBOT_POSE",
    "DEFAULT_TASK",
    "LIMIT_TOLERANCE",
    "TASK_JOINT_TYPES",
    "ActivationTask",
    "TaskError",
    "TaskSuite",
    "URDFError",
    "URDFJoint",
    "available_suites",
    "load_suite",
    "load_task",
    "read_urdf_joints",
]
