"""History independence on the CPU backend: the same bodies in a new PhysX scene.

A CPU PhysX scene keeps state that no setter reaches: after a reset that restores every pose,
velocity and drive target, the same genotype still diverges after a few control steps depending
on what the scene simulated before (contact, island and broadphase bookkeeping). Rebuilding the
scene (ManiSkill's ``reconfiguration_freq=1``) removes it but costs more per reset than the
physics of a typical evaluation. The state lives in the PhysX *scene*, not in the bodies: moving
every entity into a newly created ``PhysxCpuSystem`` gives results bit-identical to a rebuilt
scene (tested for every interaction and both robots) at a small fraction of the rebuild's cost
(docs/results/design_measurements.md).
"""

from __future__ import annotations

import sapien
from mani_skill.envs.scene import ManiSkillScene
from sapien import physx


def can_move_to_fresh_physx_system(scene: ManiSkillScene) -> bool:
    """True for a one-sub-scene CPU scene without a render system.

    A GPU system is shared by all sub-scenes and initialised once, and render systems hold
    cameras and render bodies that this module does not move; those scenes are rebuilt instead.
    """
    if scene.gpu_sim_enabled or len(scene.sub_scenes) != 1:
        return False
    try:
        scene.sub_scenes[0].render_system
    except RuntimeError:  # SAPIEN raises when the scene has no render system
        return True
    return False


def move_to_fresh_physx_system(scene: ManiSkillScene) -> None:
    """Moves every entity of ``scene`` into a new ``PhysxCpuSystem`` and points ``scene`` at it.

    The caller sets SAPIEN's global PhysX scene config first (``BaseEnv._set_scene_config``):
    a new system takes it at creation. The bodies keep their shapes, materials, masses, joint
    drive gains, limits and friction; every articulation joint's position and velocity drive
    targets are set to 0, the value a freshly built articulation has, so that a reset that
    does not write some target (a baseline's stiff arm during the collision probe) behaves as
    after a rebuild. Poses and velocities are left for the reset to set, as after a rebuild.

    Raises:
        ValueError: ``scene`` is not a one-sub-scene CPU scene without rendering.
    """
    if not can_move_to_fresh_physx_system(scene):
        raise ValueError("move_to_fresh_physx_system needs a one-sub-scene CPU ManiSkill scene without a render system")
    old_scene = scene.sub_scenes[0]
    old_system = scene.px
    system = physx.PhysxCpuSystem()
    system.timestep = old_system.timestep
    new_scene = sapien.Scene([system])
    entities = list(old_scene.entities)
    for entity in entities:
        entity.remove_from_scene()
    for entity in entities:
        new_scene.add_entity(entity)
    roots = [link for link in system.get_articulation_link_components() if link.is_root]
    for root in roots:
        for joint in root.articulation.active_joints:
            joint.set_drive_target(0.0)
            joint.set_drive_velocity_target(0.0)
    scene.sub_scenes[0] = new_scene
    scene.px = system
