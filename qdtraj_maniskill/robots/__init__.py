"""The robots a search, a replay, an export and a deploy can use: one :class:`RobotDescription`
per robot (one module each), listed in :data:`ROBOTS`.

Adding a robot is one module with its description plus its tests (``docs/guide/robots.md``);
nothing else in the package names a robot. :func:`robot_description` is the one way in: it
refuses an unknown name (listing the known ones), a ManiSkill robot without a gripper, and one
whose assets ManiSkill would have to download (no download is attempted).
"""

from __future__ import annotations

from qdtraj_maniskill.core.errors import excerpt
from qdtraj_maniskill.core.validation import QDInputError

from .description import ADDED_TCP_LINK, IKSettings, ReachMap, RobotDescription, TCPFrame
from .fetch import FETCH
from .floating_panda_gripper import FLOATING_PANDA_GRIPPER
from .koch import KOCH
from .panda import PANDA, PANDA_WRISTCAM
from .so100 import SO100

ROBOTS: dict[str, RobotDescription] = {
    robot.name: robot for robot in (PANDA, PANDA_WRISTCAM, FLOATING_PANDA_GRIPPER, FETCH, SO100, KOCH)
}
"""Every described robot by its ManiSkill uid."""
ROBOT_NAMES = tuple(ROBOTS)
ARM_NAMES = tuple(name for name, robot in ROBOTS.items() if robot.is_arm)
"""The robots with an arm placed by IK (``qdtraj deploy``'s targets)."""
DEFAULT_ROBOT = "panda"

__all__ = [
    "ADDED_TCP_LINK",
    "ARM_NAMES",
    "DEFAULT_ROBOT",
    "IKSettings",
    "ROBOTS",
    "ROBOT_NAMES",
    "ReachMap",
    "RobotDescription",
    "RobotUnavailableError",
    "TCPFrame",
    "robot_description",
]


class RobotUnavailableError(QDInputError):
    """A robot name that is not described, has no gripper, or whose assets are not installed."""


def robot_description(name: object, *, check_assets: bool = True) -> RobotDescription:
    """The description of robot ``name``.

    Args:
        name: a ManiSkill agent uid.
        check_assets: also check that ManiSkill has the robot's URDF on disk (ManiSkill's agent
            would otherwise offer to download it, or exit).

    Raises:
        RobotUnavailableError: ``name`` is not described (the message lists the known robots and
            says why a ManiSkill robot of that name is not usable: no gripper, or no description),
            or its assets are missing.
    """
    known = ", ".join(ROBOT_NAMES)
    robot = ROBOTS.get(name) if isinstance(name, str) else None
    if robot is None:
        agent = _maniskill_agent(name)
        if agent is None:
            raise RobotUnavailableError(f"unknown robot {excerpt(name)}: known robots are {known}")
        if not _has_gripper(agent):
            raise RobotUnavailableError(
                f"robot {name} has no gripper (QDTraj grasps with two contact surfaces): known robots are {known}"
            )
        missing = missing_assets(name)
        if missing is not None:
            raise RobotUnavailableError(
                f"robot {name}: its assets are not installed ({missing}); ManiSkill would download them, which is "
                f"not attempted (and it has no QDTraj description): known robots are {known}"
            )
        raise RobotUnavailableError(
            f"robot {name} has no QDTraj description (its joints, gripper and TCP; docs/guide/robots.md says how "
            f"to add one): known robots are {known}"
        )
    if check_assets:
        missing = missing_assets(name)
        if missing is not None:
            raise RobotUnavailableError(
                f"robot {name}: its assets are not installed ({missing}); ManiSkill would download them, "
                "which is not attempted"
            )
    return robot


def _has_gripper(agent) -> bool:
    """Whether ManiSkill's agent class names gripper or finger joints or links anywhere in its source."""
    import inspect

    try:
        source = inspect.getsource(agent)
    except (OSError, TypeError):
        return True  # cannot tell: say it lacks a description instead
    return "gripper" in source or "finger" in source


def _maniskill_agent(name: object):
    """ManiSkill's agent class registered as ``name``, or None."""
    if not isinstance(name, str):
        return None
    from mani_skill.agents.registration import REGISTERED_AGENTS

    entry = REGISTERED_AGENTS.get(name)
    return None if entry is None else entry.agent_cls


def missing_assets(name: str) -> str | None:
    """The robot's URDF or MJCF path when ManiSkill has not got it on disk, else None."""
    from pathlib import Path

    agent = _maniskill_agent(name)
    if agent is None:
        return f"no ManiSkill agent {name}"
    path = getattr(agent, "urdf_path", None) or getattr(agent, "mjcf_path", None)
    if path is None:
        return None
    from mani_skill import format_path  # the agent's own path formatting

    resolved = Path(format_path(str(path)))
    return None if resolved.is_file() else str(resolved)
