"""What the env changes in a robot's URDF as ManiSkill's agent loads it.

* a TCP the URDF lacks (``RobotDescription.tcp_frame``) is added as a fixed, massless-like link
  (:data:`~qdtraj_maniskill.robots.ADDED_TCP_LINK`), so IK, the recorded TCP path and the
  replays place and read it as any other link;
* without a render device, the visual materials are dropped: SAPIEN creates a render material
  for every ``<material>`` of a URDF and fails where no device can render (Fetch, SO-100 and
  Koch colour their meshes; the panda's URDF has none, so nothing changes for it).
"""

from __future__ import annotations

import contextlib

import numpy as np
import sapien

from qdtraj_maniskill.robots import ADDED_TCP_LINK, RobotDescription

ADDED_LINK_MASS = 1e-3
"""Kilograms: the added TCP link's mass (PhysX needs one; it carries no shape)."""


@contextlib.contextmanager
def robot_loader_hooks(scene, robot: RobotDescription, *, keep_materials: bool):
    """While active, ``scene.create_urdf_loader()`` returns loaders that apply the module's changes."""
    if robot.tcp_frame is None and keep_materials:
        yield
        return
    create = scene.create_urdf_loader

    def create_loader():
        loader = create()
        if not keep_materials:
            build_link = loader._build_link

            def build_link_without_materials(link, link_builder):
                for visual in link.visuals:
                    visual.material = None
                return build_link(link, link_builder)

            loader._build_link = build_link_without_materials
        if robot.tcp_frame is not None:
            parse = loader.parse

            def parse_with_tcp(*args, **kwargs):
                parsed = parse(*args, **kwargs)
                for builder in parsed["articulation_builders"]:
                    _add_tcp_link(builder, robot)
                return parsed

            loader.parse = parse_with_tcp
        return loader

    scene.create_urdf_loader = create_loader
    try:
        yield
    finally:
        del scene.create_urdf_loader  # the class's own method again


def _add_tcp_link(builder, robot: RobotDescription) -> None:
    frame = robot.tcp_frame
    parents = [link for link in builder.link_builders if link.name == frame.link]
    if len(parents) != 1:
        raise ValueError(f"robot {robot.name}: the TCP's link {frame.link} is not in its URDF")
    link = builder.create_link_builder(parents[0])
    link.set_name(ADDED_TCP_LINK)
    link.set_joint_name(f"{ADDED_TCP_LINK}_joint")
    link.set_joint_properties("fixed", [], sapien.Pose(p=frame.position, q=frame.quaternion), sapien.Pose())
    link.set_mass_and_inertia(ADDED_LINK_MASS, sapien.Pose(), np.full(3, 1e-7))
