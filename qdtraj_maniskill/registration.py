"""Registers ``ArticulationActivation-v0`` with gymnasium without loading ManiSkill or SAPIEN.

``import qdtraj_maniskill`` puts a lazy entry in gymnasium's registry: the env module (and with
it ManiSkill, SAPIEN and PhysX, seconds to import) is imported by the first ``gym.make``, which then builds
the env through ManiSkill's own registration (``mani_skill.utils.registration.make``), as an
eager import would have. The QD core, the tasks and the CLI's ``--help`` thus start without a
simulator.
"""

from __future__ import annotations

ENV_ID = "ArticulationActivation-v0"
"""The gymnasium / ManiSkill id of the activation env."""
MAX_EPISODE_STEPS = 48
"""``EvaluationSchedule().total_steps``, the env's registered episode length (checked by the tests)."""
ENV_MODULE = "qdtraj_maniskill.envs.articulation_activation"


def load_env_module() -> None:
    """Imports the env module (and ManiSkill, SAPIEN and PhysX), which registers the env with ManiSkill."""
    import importlib

    # The module's @register_env also registers with gymnasium: this lazy entry goes first, so
    # that it is replaced instead of overridden with a warning (envs/__init__.py drops it).
    drop_lazy_entry()
    importlib.import_module(ENV_MODULE)


def _make(**kwargs):
    """The lazy entry point: loads the env module, which registers it with ManiSkill, then builds it."""
    load_env_module()
    from mani_skill.utils.registration import make

    return make(ENV_ID, **kwargs)


def register_lazily() -> None:
    """Adds the lazy ``ArticulationActivation-v0`` entry, unless the env is registered already."""
    import gymnasium as gym
    from gymnasium.envs.registration import WrapperSpec

    if ENV_ID in gym.registry:
        return
    gym.register(
        ENV_ID,
        entry_point=_make,
        max_episode_steps=MAX_EPISODE_STEPS,
        # ManiSkill's settings for its envs (mani_skill.utils.registration.register_env).
        disable_env_checker=True,
        additional_wrappers=(
            WrapperSpec(
                "MSTimeLimit",
                entry_point="mani_skill.utils.registration:TimeLimitWrapper",
                kwargs=dict(max_episode_steps=MAX_EPISODE_STEPS),
            ),
        ),
    )


def drop_lazy_entry() -> None:
    """Removes the lazy entry before the env module registers the real one (called by
    :mod:`qdtraj_maniskill.envs`, so that importing it directly does not warn about an override)."""
    import gymnasium as gym

    spec = gym.registry.get(ENV_ID)
    if spec is not None and spec.entry_point is _make:
        gym.registry.pop(ENV_ID)
