"""Loading a task's articulated object into every sub-scene, and measuring its moving part.

:func:`load_task_object` applies the task's normalisation (:class:`~qdtraj_maniskill.tasks.ActivationTask`):
scale, density, link mass bounds, joint damping and the collision mode; :func:`object_hold_qpos`
gives the joint configuration the object starts in and is held at.

Collision: with ``collision="hull"`` SAPIEN builds one convex hull per collision mesh file, which
fills concave pieces (a handle's grip, a recessed panel). ``"coacd"`` / ``"coacd_moving_link"``
split each mesh file of every link / of the moving link into convex parts with CoACD;
``"coacd_overlap"`` (what a task file's default ``auto`` resolves to when it applies) splits only
the other links' pieces whose hulls swallow part of the moving link
(``qdtraj_maniskill/tasks/collision_overlap.py``). CoACD takes seconds to a minute and more per
piece (minutes for a whole object), so its parts are cached by mesh content in
:func:`decomposition_cache_dir`, never next to the dataset's meshes (often read-only). It runs in
this process, not through SAPIEN's ``do_coacd``: that one starts a ``spawn`` child, which
re-imports the caller's ``__main__`` (unguarded scripts run twice) and nests processes inside the
Evaluator's own spawned workers.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import sapien
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.building.articulation_builder import ArticulationBuilder
from mani_skill.utils.structs import Articulation
from scipy.spatial import ConvexHull, QhullError

from qdtraj_maniskill.partnet import describe_object
from qdtraj_maniskill.tasks import ActivationTask

from .collision_cooking import check_collision_cooking
from .link_geometry import descends_from

OBJECT_NAME = "object"
CACHE_DIR_ENV = "QDTRAJ_CACHE_DIR"
"""Environment variable overriding :func:`decomposition_cache_dir`'s root."""
COACD_PARAMS = {"threshold": 0.05, "seed": 0}
"""CoACD settings (its defaults otherwise); part of the cache key."""
_MIN_PART_VOLUME = 1e-12
"""Unit-scale m^3: thinner CoACD parts are dropped (SAPIEN crashed cooking a 1 mm panel's parts)."""


def load_task_object(scene: ManiSkillScene, task: ActivationTask) -> Articulation:
    """Builds the task's URDF, fixed at ``task.object_pose``, in every sub-scene.

    Self-collisions inside the object are disabled: parts of real objects overlap their
    neighbours' convex hulls (a door inside the body's hull) and would lock the joints. Every
    joint gets a zero-stiffness drive damped by ``task.passive_damping`` (when set);
    ArticulationActivation-v0 replaces these drives by its holds, other users keep them.

    Args:
        scene: the ManiSkill scene.
        task: the task; its ``scale``, ``density``, ``mass_floor`` / ``mass_cap``,
            ``passive_damping`` and ``collision`` are applied.

    Returns:
        The object, named ``"object"``.

    Raises:
        URDFError: the URDF is malformed or names a missing mesh file (checked before SAPIEN,
            which would pass the bare file name on to PhysX).
        MeshCookingError: PhysX cannot cook a collision mesh (``envs/collision_cooking.py``).
        ValueError: the URDF holds more than one articulation, or loose links.
        ImportError: a CoACD collision mode without the ``coacd`` package.
    """
    describe_object(task.urdf_path)
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    loader.scale = task.scale
    loader.disable_self_collisions = True
    if task.density is not None:
        loader.set_density(task.density)
    parsed = loader.parse(task.urdf_path)
    builders = parsed["articulation_builders"]
    if len(builders) != 1 or parsed["actor_builders"]:
        raise ValueError(
            f"{task.urdf_path}: expected exactly one articulation, found {len(builders)} and "
            f"{len(parsed['actor_builders'])} loose actors"
        )
    builder = builders[0]
    if task.passive_damping is not None:
        for link_builder in builder.link_builders:
            link_builder.joint_record.damping = task.passive_damping
    if task.collision == "coacd_overlap":
        from qdtraj_maniskill.tasks.collision_overlap import overlapping_mesh_files

        _decompose_collisions(builder, None, files=overlapping_mesh_files(task))
    elif task.collision != "hull":
        _decompose_collisions(
            builder, None if task.collision == "coacd" else moving_part_names(builder, task.moving_link)
        )
    check_collision_cooking(builder, task.cook_failure, decomposition_cache_dir().parent / "fallback_hulls")
    builder.initial_pose = sapien.Pose(p=task.object_pose[:3], q=task.object_pose[3:])
    builder.set_name(OBJECT_NAME)
    builder.disable_self_collisions = True
    articulation = builder.build()
    _bound_link_masses(articulation, task.mass_floor, task.mass_cap)
    return articulation


def _bound_link_masses(articulation: Articulation, mass_floor: float | None, mass_cap: float | None) -> None:
    """Clamps every link's mass into ``[mass_floor, mass_cap]``, scaling its inertia by the same
    factor (the same mass distribution at another density). Links without collision shapes keep
    their placeholder mass."""
    if mass_floor is None and mass_cap is None:
        return
    for link in articulation.links:
        for component in link._objs:
            if not component.get_collision_shapes():
                continue
            mass = component.mass
            bounded = min(
                max(mass, mass_floor if mass_floor is not None else mass), mass_cap if mass_cap is not None else mass
            )
            if bounded != mass:
                factor = bounded / mass
                inertia = np.asarray(component.inertia) * factor
                component.set_mass(bounded)
                component.set_inertia(inertia)


def object_hold_qpos(task: ActivationTask, articulation: Articulation) -> torch.Tensor:
    """The object's start (and held) configuration: the task joint at ``s_init``, every other
    active joint at its ``task.hold`` value, or, if the hold omits it, at 0 clamped into its limits.

    Args:
        task: the task.
        articulation: the object built by :func:`load_task_object`.

    Returns:
        ``[articulation.max_dof]`` float32 tensor, in ``articulation.get_active_joints()``
        order, on the articulation's device.

    Raises:
        ValueError: the task's joint or a held joint is not an active joint of the articulation.
    """
    joints = articulation.get_active_joints()
    names = [joint.name for joint in joints]
    values = dict(task.hold)
    values[task.joint] = task.s_init
    missing = [name for name in values if name not in names]
    if missing:
        raise ValueError(
            f"{task.urdf_path}: joints {missing} of the task are not active joints of the loaded object; its active "
            f"joints: {names}"
        )
    qpos = torch.zeros(articulation.max_dof, dtype=torch.float32, device=articulation.device)
    for i, joint in enumerate(joints):
        if joint.name in values:
            qpos[i] = values[joint.name]
        else:
            lower, upper = (float(v) for v in joint._objs[0].limit[0])
            qpos[i] = min(max(0.0, lower), upper)
    return qpos


def decomposition_cache_dir() -> Path:
    """Where CoACD parts are cached: ``$QDTRAJ_CACHE_DIR/coacd``, else ``$XDG_CACHE_HOME/qdtraj_maniskill/coacd``
    (``~/.cache/qdtraj_maniskill/coacd``)."""
    if os.environ.get(CACHE_DIR_ENV):
        return Path(os.environ[CACHE_DIR_ENV]).expanduser() / "coacd"
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser()
    return root / "qdtraj_maniskill" / "coacd"


def moving_part_names(builder: ArticulationBuilder, moving_link: str) -> set[str]:
    """``moving_link`` and the links below it in the builder's tree (the env's ``moving_part``)."""
    return {link_builder.name for link_builder in builder.link_builders if descends_from(link_builder, moving_link)} | {
        moving_link
    }


def _decompose_collisions(builder: ArticulationBuilder, links: set[str] | None, files: set[Path] | None = None) -> None:
    """Replaces each convex-mesh collision record of ``links`` (every link if None), and only of
    the mesh ``files`` when given, by one record per CoACD part."""
    for link_builder in builder.link_builders:
        if links is not None and link_builder.name not in links:
            continue
        records = []
        for record in link_builder.collision_records:
            if record.type != "convex_mesh" or (files is not None and Path(record.filename).resolve() not in files):
                records.append(record)
                continue
            records.extend(
                dataclasses.replace(record, filename=str(part)) for part in convex_parts(Path(record.filename))
            )
        link_builder.collision_records = records


def convex_parts(mesh_path: Path) -> list[Path]:
    """The CoACD convex parts of a mesh file, computed once and cached.

    Concurrent callers (the Evaluator's workers) wait on a file lock for the first one's result.

    Args:
        mesh_path: the mesh file.

    Returns:
        One mesh file per part, in the mesh's own coordinates; ``[mesh_path]`` itself when
        CoACD leaves fewer than two usable parts (each at least ``_MIN_PART_VOLUME``): the piece
        is convex enough for its hull.

    Raises:
        ImportError: the ``coacd`` package is not installed.
    """
    try:
        import coacd
    except ImportError as e:
        raise ImportError(
            "collision 'auto' / 'coacd' / 'coacd_moving_link' / 'coacd_overlap' needs the coacd package "
            "(a dependency of qdtraj-maniskill): pip install coacd; collision 'hull' needs nothing"
        ) from e
    digest = hashlib.sha256(mesh_path.read_bytes())
    digest.update(
        json.dumps({"params": COACD_PARAMS, "coacd": getattr(coacd, "__version__", "")}, sort_keys=True).encode()
    )
    cache = decomposition_cache_dir()
    folder = cache / digest.hexdigest()[:32]
    manifest = folder / "parts.json"
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / f"{folder.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not manifest.is_file():
            _write_parts(coacd, mesh_path, folder)
    names = json.loads(manifest.read_text())
    # One part is the piece's own hull again: the original file keeps SAPIEN's exact hull.
    return [folder / name for name in names] if len(names) > 1 else [mesh_path]


def _write_parts(coacd, mesh_path: Path, folder: Path) -> None:
    """Runs CoACD on ``mesh_path`` and writes ``folder/part_<i>.obj`` and ``folder/parts.json`` atomically."""
    import trimesh

    mesh = trimesh.load(mesh_path, force="mesh", process=False, skip_materials=True)
    coacd.set_log_level("warn")  # its "info" level prints about a hundred progress lines per piece
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **COACD_PARAMS)
    staging = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    try:
        names = []
        for vertices, faces in parts:
            if _hull_volume(np.asarray(vertices, dtype=np.float64)) < _MIN_PART_VOLUME:
                continue
            name = f"part_{len(names)}.obj"
            trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False).export(staging / name)
            names.append(name)
        (staging / "parts.json").write_text(json.dumps(names))
        if folder.exists():
            # A stale entry without its manifest (a killed run): the lock is held, so replace it.
            shutil.rmtree(folder)
        os.replace(staging, folder)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _hull_volume(points: np.ndarray) -> float:
    """The volume of the points' convex hull; 0 for fewer than 4 points or a flat set."""
    if len(points) < 4:
        return 0.0
    try:
        return float(ConvexHull(points).volume)
    except QhullError:
        return 0.0
