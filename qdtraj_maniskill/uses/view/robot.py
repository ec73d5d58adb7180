"""The run's robot as the viewer draws it: ManiSkill's own URDF and visual meshes, posed along a
recorded path.

The robot is read with the package's URDF reader (``partnet.describe_object``, which reads any
URDF) from ManiSkill's asset folder, located without importing ManiSkill. A frame of a recorded
path puts every link at ``tcp_world @ inv(tcp(qpos)) @ link(qpos)``: the forward kinematics of
the recorded joint positions, anchored at the recorded TCP pose, so the gripper follows the TCP
path exactly and, for an arm, its base stays where the task put it (up to the recording's float
precision). Joint positions are in SAPIEN's order, the order of ``robot.get_qpos()``: a
breadth-first walk of the link tree from the root, children in file order.
"""

from __future__ import annotations

import importlib.util
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qdtraj_maniskill.partnet import ObjectDescription, describe_object
from qdtraj_maniskill.partnet.urdf import urdf_transform
from qdtraj_maniskill.robots import ROBOTS


def maniskill_asset_dir() -> Path:
    """ManiSkill's ``assets`` folder (``mani_skill.PACKAGE_ASSET_DIR``), found without importing ManiSkill."""
    spec = importlib.util.find_spec("mani_skill")
    return Path(next(iter(spec.submodule_search_locations))) / "assets"


READABLE_MESHES = (".glb", ".stl", ".ply", ".obj")
"""Mesh formats the viewer draws: GLB as it is, the others converted to GLB (trimesh reads them
without extra packages). A link whose visual mesh is in another format (Fetch's COLLADA ``.dae``)
is drawn with its collision meshes."""


@dataclass(frozen=True)
class RobotVisual:
    """One mesh the viewer draws for a robot link: its ``<visual>`` mesh, or its ``<collision>``
    mesh where the visual's format is not in :data:`READABLE_MESHES`.

    Attributes:
        link: the link.
        path: the mesh file.
        local: 4x4 pose of the mesh in the link's frame.
        scale: the mesh's scale per axis.
    """

    link: str
    path: Path
    local: np.ndarray
    scale: tuple[float, float, float]

    def glb_bytes(self) -> bytes:
        """The mesh as a GLB file, what the browser loads: the file itself, or its triangles converted."""
        if self.path.suffix.lower() == ".glb":
            return self.path.read_bytes()
        import trimesh

        from qdtraj_maniskill.uses.view.meshes import mesh_file_triangles

        triangles = mesh_file_triangles(self.path)
        return trimesh.Trimesh(triangles.vertices, triangles.faces, process=False).export(file_type="glb")


class RobotModel:
    """A robot's links, joints and visual meshes (module docstring).

    Args:
        uid: the ManiSkill agent uid.
        description: its URDF, read.
        tcp_link: the link whose pose the archive records.
    """

    def __init__(
        self, uid: str, description: ObjectDescription, tcp_link: str, tcp_offset: np.ndarray | None = None
    ) -> None:
        self.uid = uid
        self.description = description
        self.tcp_link = tcp_link
        self.tcp_offset = np.eye(4) if tcp_offset is None else np.asarray(tcp_offset, dtype=np.float64)
        """4x4 pose of the recorded TCP in ``tcp_link``'s frame (an added TCP link: its frame; else identity)."""
        self.joint_names = active_joint_order(description)
        self.visuals = tuple(
            RobotVisual(v.link, v.mesh, urdf_transform(v.xyz, v.rpy, 1.0), tuple(v.size))
            for v in _drawn_meshes(description)
        )
        parent = {joint.child: joint.parent for joint in description.joints.values()}
        hand = parent.get(tcp_link, tcp_link) if tcp_offset is None else tcp_link
        self.gripper_links = frozenset(link for link in description.link_poses() if _descends(link, hand, parent))
        """The TCP's parent link (the hand) and the links below it: the gripper."""

    def link_poses(self, qpos: np.ndarray | None) -> dict[str, np.ndarray]:
        """Every link's 4x4 pose in the robot's root frame at joint positions ``qpos`` (``[D]``,
        SAPIEN's order); ``None``: the rest configuration (each joint at 0 within its limits)."""
        values = None if qpos is None else dict(zip(self.joint_names, (float(v) for v in qpos)))
        return self.description.link_poses(values)

    def path_poses(self, tcp_world: np.ndarray, qpos: np.ndarray | None) -> dict[str, np.ndarray]:
        """Every link's world pose at each frame of a recorded path (module docstring).

        Args:
            tcp_world: ``[F, 4, 4]`` recorded TCP poses in the world.
            qpos: ``[F, D]`` recorded joint positions; ``None``: the rest configuration at every frame.

        Returns:
            Link name -> ``[F, 4, 4]`` world poses.
        """
        frames = len(tcp_world)
        poses: dict[str, np.ndarray] = {}
        rest = None if qpos is not None else self.link_poses(None)
        for t in range(frames):
            links = rest if qpos is None else self.link_poses(qpos[t])
            anchor = tcp_world[t] @ np.linalg.inv(links[self.tcp_link] @ self.tcp_offset)
            for name, pose in links.items():
                poses.setdefault(name, np.empty((frames, 4, 4)))[t] = anchor @ pose
        return poses


def active_joint_order(description: ObjectDescription) -> list[str]:
    """The movable joints in SAPIEN's order: breadth first from the root, children in file order
    (PhysX's link order; on a chain, as on every arm but Fetch, the same as depth first)."""
    children: dict[str, list] = {}
    for joint in description.joints.values():
        children.setdefault(joint.parent, []).append(joint)
    movable = description.movable_joints
    order, queue = [], deque([description.root_link])
    while queue:
        for joint in children.get(queue.popleft(), []):
            if joint.name in movable:
                order.append(joint.name)
            queue.append(joint.child)
    return order


def _drawn_meshes(description: ObjectDescription) -> list:
    """Each link's visual mesh elements, or its collision mesh elements where a visual mesh's
    format is not in :data:`READABLE_MESHES`."""

    def meshes(elements, link):
        return [e for e in elements if e.link == link and e.kind == "mesh"]

    def readable(elements):
        return all(e.mesh.suffix.lower() in READABLE_MESHES for e in elements)

    drawn = []
    for link in dict.fromkeys(e.link for e in (*description.visuals, *description.geometry)):
        visual = meshes(description.visuals, link)
        if visual and readable(visual):
            drawn += visual
        elif visual:
            drawn += [e for e in meshes(description.geometry, link) if readable([e])]
    return drawn


def _descends(link: str, ancestor: str, parent: dict[str, str]) -> bool:
    while link is not None:
        if link == ancestor:
            return True
        link = parent.get(link)
    return False


def load_robot_model(uid: str) -> RobotModel | None:
    """The robot model of a ManiSkill agent uid; ``None`` for a robot this viewer does not know
    (the viewer then draws the TCP as a coordinate frame)."""
    robot = ROBOTS.get(uid)
    if robot is None or robot.urdf is None:
        return None
    urdf = describe_object(maniskill_asset_dir() / robot.urdf)
    if robot.tcp_frame is None:
        return RobotModel(uid, urdf, robot.tcp_link)
    frame = robot.tcp_frame
    w, x, y, z = frame.quaternion
    offset = np.eye(4)
    offset[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    offset[:3, 3] = frame.position
    return RobotModel(uid, urdf, frame.link, offset)
