"""The defaults and choices of ``qdtraj inspect``, ``replay``, ``export`` and ``deploy``, importable
without torch or the simulator (the CLI builds its parsers from them)."""

from __future__ import annotations

from qdtraj_maniskill.robots import ARM_NAMES

# --- qdtraj inspect -----------------------------------------------------------------------------
DEFAULT_INSPECT_EVALUATIONS = 256
"""Random evaluations of ``qdtraj inspect`` (:func:`qdtraj_maniskill.uses.diagnosis.diagnose_task`), at most."""
DEFAULT_INSPECT_ENOUGH_SUCCESSES = 8
"""``qdtraj inspect`` stops at the evaluation that brings the successes to this many (after its
first round): the verdict is then "ok", and every further success runs the whole schedule."""
INSPECT_FIRST_ROUND = 64
"""Random evaluations ``qdtraj inspect`` always runs before it may stop: the shares it reports
(reach, start collisions, outcomes) rest on them."""

# --- qdtraj replay / export ---------------------------------------------------------------------
REPLAY_VARIANTS = {"joint": "pd_joint_pos", "ee": "pd_ee_delta_pose"}
"""Replay variant -> the control mode its actions are in."""
SUPPORTED_CONTROL_MODES = tuple(REPLAY_VARIANTS.values())
DEFAULT_SHOWN_EPISODES = 5
"""Replays filmed or drawn by ``video=True``: the first (best) ones."""

SUPPORTED_OBS_MODES = ("state_dict", "state", "none")
"""Observations an exported dataset can record."""
DEFAULT_OBS_MODE = "state_dict"
DEFAULT_CONTROL_MODE = "pd_joint_pos"

# --- qdtraj deploy ------------------------------------------------------------------------------
DEPLOY_ROBOTS = ARM_NAMES
"""Arms a deployment can target (the floating gripper needs no feasibility check)."""
DEFAULT_TOP = 10
"""Trajectories a deployment selects."""
DEFAULT_MIN_FITNESS = 0.9
"""``qdtraj deploy`` selects among feasible elites at or above this fitness first (success is 0.65)."""
DEFAULT_PENETRATION_TOLERANCE = 0.01
"""Metres of interpenetration tolerated: PhysX reports contacts within its contact offset, and
the panda's collision shapes are convex hulls of its links, so configurations the simulated arm
reaches by itself overlap them by up to ~6 mm (link 2 and link 5 when the elbow folds)."""

# --- qdtraj dataset -----------------------------------------------------------------------------
DATASET_FORMATS = ("maniskill", "lerobot")
"""Formats a dataset is written in: ManiSkill's h5 + json, LeRobot v3.0."""
DATASET_MANISKILL_LAYOUTS = ("per-task", "single")
"""ManiSkill files of a dataset: one h5 + json per task, or one for all."""
DATASET_OBS_MODES = ("state_dict", "state")
"""Observations a dataset records (LeRobot's ``observation.state`` is their flattening)."""
DEFAULT_DATASET_OBS_MODE = "state_dict"
