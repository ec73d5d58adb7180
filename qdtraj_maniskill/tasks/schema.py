"""The fields of a task suite file, as data: the one table the loader checks keys against and the
documentation site's task YAML reference is generated from, so that the two cannot drift.

Each :class:`FieldSection` is one mapping of a suite file (the top level, ``defaults``, a task, an
object) or the inline task dict of ``load_task``; each :class:`TaskField` says what a key takes,
whether it is required, its default and what it means. The defaults shown are built from the
constants the loader uses. ``loading.py`` derives its key checks from :func:`keys`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from qdtraj_maniskill.partnet.description import (
    PARTNET_DIR_ENV,
    PARTNET_MASS_CAP,
    PARTNET_MASS_FLOOR,
    PARTNET_PASSIVE_DAMPING,
    PARTNET_URDF,
)
from qdtraj_maniskill.tasks.joint_values import TASK_JOINT_TYPES
from qdtraj_maniskill.tasks.model import (
    AUTO_COLLISION,
    AUTO_INTERACTION,
    BUILTIN_PREFIX,
    COLLISION_MODES,
    COOK_FAILURE_MODES,
    DEFAULT_ROBOT,
    DEFAULT_ROBOT_POSE,
    TASK_INTERACTIONS,
)

AUTO_ROBOT_POSE = "auto"
"""``robot_pose: auto``: the base placed from the moving part's geometry (``tasks.robot_placement``)."""


def _pose(pose: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{value:g}" for value in pose) + "]"


@dataclass(frozen=True)
class TaskField:
    """One key of a suite file's mapping.

    Attributes:
        name: the key.
        required: whether the mapping must have it.
        value: what it takes, in a few words.
        default: what holds without it, for people ("" for a required key).
        meaning: what it does, one or two sentences.
    """

    name: str
    required: bool
    value: str
    default: str
    meaning: str


@dataclass(frozen=True)
class FieldSection:
    """One mapping of a suite file, or the inline task dict.

    Attributes:
        name: the section's identifier (``suite``, ``defaults``, ``task``, ``object``, ``inline``).
        title: its heading in the reference.
        where: where the mapping stands in a suite file.
        fields: its keys, in the order a reader meets them.
    """

    name: str
    title: str
    where: str
    fields: tuple[TaskField, ...]


_JOINT_VALUE = "joint value"
_POSE = "7 numbers"

SUITE_FIELDS = FieldSection(
    "suite",
    "Suite file",
    "the top level of the YAML file",
    (
        TaskField(
            "suite", False, "text", "the file name stem",
            "A label for the reader. The suite's name, in task references (suite:task) and reports, is always the "
            "file's name without .yaml: the file is what you point at.",
        ),
        TaskField(
            "object", False, "object mapping", "none: each task names its own",
            "The object of every task that names none (see Object).",
        ),
        TaskField("defaults", False, "defaults mapping", "none", "Settings for every task of the file (see Defaults)."),
        TaskField(
            "tasks", True, "mapping of task name to task", "",
            "The tasks, in the order they run. A name is letters, digits, '_' or '-', not starting with a digit.",
        ),
    ),
)  # fmt: skip

_ROBOT = TaskField(
    "robot", False, "robot uid", DEFAULT_ROBOT,
    "The robot that is placed and evaluated: an arm placed by IK (panda, panda_wristcam, fetch, so100, koch-v1.1) "
    "or floating_panda_gripper (the panda hand alone, its root at the start pose); docs/guide/robots.md.",
)  # fmt: skip
_ROBOT_POSE = TaskField(
    "robot_pose", False, f"{_POSE} or {AUTO_ROBOT_POSE}", AUTO_ROBOT_POSE,
    "The robot base in the world, x y z qw qx qy qz (the object's front faces -x). auto (also a task without one) "
    "places the base from the geometry for the part's whole motion: in front of the object, facing its front, clear "
    "of everything the part sweeps, where the arm's reach holds from s_init to s_target, on a pedestal only where "
    "that holds clearly more, or, for a robot whose arm rides a lift (Fetch's torso), with the lift lowered (a z "
    "below 0: the arm that much lower, the base on the ground); --remedies off gives a task without one the fixed "
    f"base {_pose(DEFAULT_ROBOT_POSE)}.",
)  # fmt: skip
_ROBOT_BASE_HEIGHT = TaskField(
    "robot_base_height", False, "metres (>= 0)", "chosen with the base",
    f"The pedestal height of a robot_pose: {AUTO_ROBOT_POSE} base; only with {AUTO_ROBOT_POSE}.",
)  # fmt: skip
_PARTNET_DIR = TaskField(
    "partnet_dir", False, "folder", f"${PARTNET_DIR_ENV}",
    "The PartNet-Mobility dataset folder (the one holding <id>/ folders), relative to the YAML file. "
    f"The command line's --partnet-dir overrides it; it overrides ${PARTNET_DIR_ENV}.",
)  # fmt: skip

DEFAULTS_FIELDS = FieldSection(
    "defaults",
    "Defaults",
    "defaults: at the top level; a task's own value wins",
    (_ROBOT, _ROBOT_POSE, _ROBOT_BASE_HEIGHT, _PARTNET_DIR),
)

_HOLD = TaskField(
    "hold", False, "mapping of joint name to joint value", "each joint at its rest (0, clamped into its limits)",
    "Where the joints outside the task are held during the evaluation (a door held open for its drawers).",
)  # fmt: skip

TASK_FIELDS = FieldSection(
    "task",
    "Task",
    "tasks: <name>:",
    (
        TaskField(
            "joint", True, "URDF joint name", "",
            f"The joint to move: {' or '.join(TASK_JOINT_TYPES)}, with finite limits. The moving part is its child "
            "link and every link below it (a handle modelled as a link of its own).",
        ),
        TaskField("s_init", True, _JOINT_VALUE, "", "Where the joint starts (see Joint values)."),
        TaskField("s_target", True, _JOINT_VALUE, "", "Where the joint must go; it must differ from s_init."),
        TaskField("description", False, "text", "empty", "What the task is, for people and reports."),
        _ROBOT,
        _ROBOT_POSE,
        _ROBOT_BASE_HEIGHT,
        TaskField(
            "interaction", False, " | ".join((AUTO_INTERACTION, *TASK_INTERACTIONS)), AUTO_INTERACTION,
            "How the robot moves the part in place of QDTraj's grasp (a run that asks for a baseline keeps it). "
            "press: the closed gripper pushes the part along its joint's axis (a push button); auto (also a task "
            "without one): press where the moving part is too shallow for two fingers to pinch, else the run's; "
            "--remedies off keeps the run's for a task without one.",
        ),
        TaskField("object", False, "object mapping", "the suite's object", "The task's own object (see Object)."),
        TaskField(
            "hold", False, "mapping of joint name to joint value", "the object's hold",
            "Where other joints are held; overrides the object's hold joint by joint.",
        ),
    ),
)  # fmt: skip

OBJECT_FIELDS = FieldSection(
    "object",
    "Object",
    "object: at the top level or in a task; give exactly one of urdf and partnet",
    (
        TaskField(
            "urdf", False, f"path or {BUILTIN_PREFIX}<name>", "none: give urdf or partnet",
            f"A URDF file, relative to the YAML file, or a built-in object ({BUILTIN_PREFIX}experimental_box). "
            "It is taken as metric and placed at pose.",
        ),
        TaskField(
            "partnet", False, "PartNet-Mobility id", "none: give urdf or partnet",
            f"The object <partnet_dir>/<id>/{PARTNET_URDF}, scaled to its category's size and placed in front of the "
            "robot (see the PartNet-Mobility defaults below).",
        ),
        TaskField("name", False, "text", "the PartNet id or the URDF's stem", "The object's name in reports."),
        TaskField(
            "scale", False, "number > 0", "1 for a URDF; the category's size for a PartNet object",
            "Scales the geometry, and the limits and values of prismatic joints.",
        ),
        TaskField(
            "pose", False, _POSE, "the origin for a URDF; on the ground or a pedestal, front at x = -0.22, for PartNet",
            "The object's root link in the world, x y z qw qx qy qz.",
        ),
        TaskField(
            "pedestal_height", False, "metres (>= 0)", "the category's pedestal for PartNet; none for a URDF",
            "Stand the object's body this high, front towards the robot; not with pose.",
        ),
        TaskField(
            "density", False, "kg/m^3", "1000 (SAPIEN's)", "The density of links that have no <inertial> in the URDF.",
        ),
        TaskField(
            "mass_cap", False, "kg or null", f"{PARTNET_MASS_CAP:g} for PartNet; none for a URDF",
            "Every link heavier than this is made this heavy, its inertia scaled alike (null: no cap).",
        ),
        TaskField(
            "mass_floor", False, "kg or null", f"{PARTNET_MASS_FLOOR:g} for PartNet; none for a URDF",
            "Every link lighter than this is made this heavy (a button of 1e-5 kg makes contacts unstable).",
        ),
        TaskField(
            "passive_damping", False, "N m s/rad or N s/m", f"{PARTNET_PASSIVE_DAMPING:g} for PartNet; the URDF's",
            "Damping of the object's joints, so that a joint nothing drives does not swing freely.",
        ),
        _HOLD,
        TaskField(
            "collision", False, " | ".join((AUTO_COLLISION, *COLLISION_MODES)), AUTO_COLLISION,
            "The collision shapes. hull: one convex hull per mesh file; coacd: a convex decomposition (CoACD) of every "
            "link; coacd_moving_link: of the moving part only; coacd_overlap: of the other links' pieces whose hull "
            "swallows part of the moving part at s_init; auto: coacd_overlap where such a piece exists, else hull. "
            "Decompositions are cached by mesh content.",
        ),
        TaskField(
            "cook_failure", False, " | ".join(COOK_FAILURE_MODES), COOK_FAILURE_MODES[0],
            "A collision mesh PhysX cannot cook: error names it; fallback_hull uses the hull of the link's visual "
            "meshes instead, with a warning.",
        ),
    ),
)  # fmt: skip

_INLINE_RENAMED = {"pose": "object_pose"}
"""Object keys an inline task dict spells differently (its pose would be ambiguous)."""
_INLINE_DROPPED_OBJECT_KEYS = ("name", "hold")
"""Object keys an inline dict does not take from the object: name and hold are the task's there."""

INLINE_FIELDS = FieldSection(
    "inline",
    "Inline task dict (Python)",
    'gym.make("ArticulationActivation-v0", task={...}) or load_task({...}): one task with its object\'s keys',
    tuple(_HOLD if field.name == "hold" else field for field in TASK_FIELDS.fields if field.name != "object")
    + tuple(
        dataclasses.replace(field, name=_INLINE_RENAMED.get(field.name, field.name))
        for field in OBJECT_FIELDS.fields
        if field.name not in _INLINE_DROPPED_OBJECT_KEYS
    )
    + (
        TaskField("name", False, "task name", "inline", "The task's name."),
        TaskField(
            "partnet_dir", False, "folder", f"${PARTNET_DIR_ENV}",
            "The PartNet-Mobility dataset folder, relative to the working directory.",
        ),
    ),
)  # fmt: skip

SECTIONS = (SUITE_FIELDS, DEFAULTS_FIELDS, TASK_FIELDS, OBJECT_FIELDS, INLINE_FIELDS)
"""Every mapping a task can be written in, in the reference's order."""

JOINT_VALUES = (
    ("a plain number", "0.2", "in the URDF's units: rad, or URDF metres scaled with the object (prismatic joints)"),
    ("a number with a unit", "90deg, 1.2rad, 20cm, 200mm, 0.2m", "a physical quantity in the world, never scaled"),
    ("a fraction of the joint's range", "0%, 15%, 100%", "lower + f * (upper - lower); not for continuous joints"),
)
"""The three ways to write s_init, s_target and hold values: (kind, examples, meaning)."""


EXAMPLE_SUITE = """
suite: my_tasks                   # a label; the suite is named after its file
object:                           # the object of every task that names none
  partnet: 45213                  # or  urdf: path/to/object.urdf
defaults:
  robot: panda
  partnet_dir: ../partnet-mobility
tasks:
  door_open:
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: Open the door halfway.
  drawer_open:
    joint: joint_1
    s_init: 0cm
    s_target: 20cm
    hold: {joint_0: 100%}         # the door held wide open
    robot_pose: auto
"""
"""A suite file using the common fields: the reference shows it, a test checks it against the table."""


def keys(section: FieldSection) -> dict[str, bool]:
    """The section's keys -> whether each is required: what the loader checks a mapping against."""
    return {field.name: field.required for field in section.fields}
