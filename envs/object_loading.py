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
:func:`decomposition_cache_dir`, never next to the dataset's meshes (often read-only). First use
says so: one line naming the pieces, an estimate of the time and the cache folder, then a
progress bar on a terminal. Each piece runs in a child Python that imports only CoACD and trimesh
(not through SAPIEN's ``do_coacd``, whose ``spawn`` child re-imports the caller's ``__main__``),
so that a piece using more than :func:`coacd_time_cap` seconds of CPU time is stopped: its convex
hull stands in for it, with a warning, and the cache remembers the cap it was stopped at (a larger
cap tries again). The cap counts CPU time, not wall time, so a busy machine stops the same pieces
as an idle one and the cache (hence every later evaluation) does not depend on the load at first
use; a child still running after :data:`COACD_WALL_GUARD` times the cap in wall time is stopped
too, its hull used for this load only, nothing cached.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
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
COACD_TIME_CAP_ENV = "QDTRAJ_COACD_TIME_CAP"
"""Environment variable: seconds one mesh piece's CoACD run may take (default :data:`DEFAULT_COACD_TIME_CAP`)."""
DEFAULT_COACD_TIME_CAP = 180.0
COACD_WALL_GUARD = 20.0
"""A CoACD child still running after this many times the cap in wall time (a stalled machine, a
hung child) is stopped; nothing is cached for it."""
COACD_SECONDS_PER_KILOFACE = 4.0
"""The first-use estimate: CoACD seconds per 1,000 faces of a piece on one core, never under 5 s
nor over the cap per piece (a rough rate: CoACD's time depends on the shape as much as its size)."""

logger = logging.getLogger("qdtraj_maniskill")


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
    the mesh ``files`` when given, by one record per CoACD part (first use announced: module docstring)."""
    chosen = []
    for link_builder in builder.link_builders:
        if links is not None and link_builder.name not in links:
            continue
        for record in link_builder.collision_records:
            if record.type == "convex_mesh" and (files is None or Path(record.filename).resolve() in files):
                chosen.append((link_builder.name, Path(record.filename)))
    parts = _decompose_files([path for _, path in chosen], links=sorted({link for link, _ in chosen}))
    for link_builder in builder.link_builders:
        records = []
        for record in link_builder.collision_records:
            path = Path(record.filename) if record.type == "convex_mesh" else None
            if path is None or (link_builder.name, path) not in chosen:
                records.append(record)
                continue
            records.extend(dataclasses.replace(record, filename=str(part)) for part in parts[path])
        link_builder.collision_records = records


def coacd_time_cap() -> float:
    """Seconds a piece's CoACD run may take: ``$QDTRAJ_COACD_TIME_CAP``, else :data:`DEFAULT_COACD_TIME_CAP`."""
    raw = os.environ.get(COACD_TIME_CAP_ENV)
    if not raw:
        return DEFAULT_COACD_TIME_CAP
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{COACD_TIME_CAP_ENV}={raw!r} is not a number of seconds") from None
    if not value > 0:
        raise ValueError(f"{COACD_TIME_CAP_ENV}={raw!r} must be a positive number of seconds")
    return value


def _decompose_files(paths: list[Path], links: list[str]) -> dict[Path, list[Path]]:
    """The CoACD parts of every distinct file in ``paths``; when some are not cached yet, one line
    says what is decomposed, how long it may take and where it is cached, and a bar (on a
    terminal) follows the pieces."""
    unique = list(dict.fromkeys(paths))
    missing = [path for path in unique if not _cached(path)]
    if not missing:  # all cached: nothing to announce or follow
        return {path: convex_parts(path) for path in unique}
    cap = coacd_time_cap()
    estimate = sum(min(max(COACD_SECONDS_PER_KILOFACE * _face_count(path) / 1000, 5.0), cap) for path in missing)
    print(
        f"qdtraj: CoACD decomposes {len(missing)} collision mesh piece(s) of {unique[0].parent.parent.name} "
        f"(links {', '.join(links)}) on first use: about {_duration(estimate)} on one core, at "
        f"most {cap:.0f} s a piece "
        f"(${COACD_TIME_CAP_ENV}); cached in {decomposition_cache_dir()}",
        file=sys.stderr,
        flush=True,
    )
    from tqdm import tqdm

    parts = {}
    with tqdm(total=len(missing), desc="CoACD", unit="piece", disable=not sys.stderr.isatty(), file=sys.stderr) as bar:
        for path in unique:
            cached = path not in missing
            parts[path] = convex_parts(path)
            if not cached:
                bar.update(1)
    return parts


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def _face_count(path: Path) -> int:
    import trimesh

    try:
        return len(trimesh.load(path, force="mesh", process=False, skip_materials=True).faces)
    except Exception:  # an unreadable file: CoACD will say so
        return 0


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
    folder = _cache_folder(mesh_path)
    manifest = folder / "parts.json"
    cap = coacd_time_cap()
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f"{folder.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not _manifest_holds(manifest, cap) and not _write_parts(mesh_path, folder, cap):
            return [mesh_path]  # stopped by the wall-time guard: the hull, this time only
    names = _manifest_parts(manifest)
    # One part is the piece's own hull again: the original file keeps SAPIEN's exact hull.
    return [folder / name for name in names] if len(names) > 1 else [mesh_path]


def _coacd_version() -> str:
    try:
        import coacd
    except ImportError as e:
        raise ImportError(
            "collision 'auto' / 'coacd' / 'coacd_moving_link' / 'coacd_overlap' needs the coacd package "
            "(a dependency of qdtraj-maniskill): pip install coacd; collision 'hull' needs nothing"
        ) from e
    return getattr(coacd, "__version__", "")


def _cache_folder(mesh_path: Path) -> Path:
    """The cache entry of a mesh file: its content, CoACD's settings and version."""
    digest = hashlib.sha256(mesh_path.read_bytes())
    digest.update(json.dumps({"params": COACD_PARAMS, "coacd": _coacd_version()}, sort_keys=True).encode())
    return decomposition_cache_dir() / digest.hexdigest()[:32]


def _manifest_parts(manifest: Path) -> list[str]:
    """The part files a manifest names: a list of names, or ``{"parts": [], "stopped_at_cpu_s": cap}``
    for a piece stopped at a cap (its hull stands in)."""
    data = json.loads(manifest.read_text())
    return data if isinstance(data, list) else list(data.get("parts", []))


def _manifest_holds(manifest: Path, cap: float) -> bool:
    """The entry answers for ``cap``: decomposed, or stopped at a CPU-time cap at least as large
    (an entry stopped at a wall-time cap, as older versions wrote, depended on the machine's load:
    it is tried again)."""
    if not manifest.is_file():
        return False
    data = json.loads(manifest.read_text())
    return isinstance(data, list) or float(data.get("stopped_at_cpu_s", 0.0)) >= cap


def _cached(mesh_path: Path) -> bool:
    try:
        return _manifest_holds(_cache_folder(mesh_path) / "parts.json", coacd_time_cap())
    except (OSError, ValueError, json.JSONDecodeError):
        return False


_CHILD = """
import json, sys
import numpy as np, trimesh, coacd
mesh_path, out, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
mesh = trimesh.load(mesh_path, force="mesh", process=False, skip_materials=True)
coacd.set_log_level("warn")  # its "info" level prints about a hundred progress lines per piece
cpu_cap = float(sys.argv[4])
if cpu_cap > 0:  # SIGPROF ends this process once it has used cpu_cap seconds of CPU time
    import signal
    signal.setitimer(signal.ITIMER_PROF, cpu_cap)
parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **params)
np.savez(out, *[np.asarray(a) for part in parts for a in part])
"""
"""The child that decomposes one piece: CoACD and trimesh only, nothing of the caller."""


class _WallGuardExpired(Exception):
    """The CoACD child ran :data:`COACD_WALL_GUARD` times its cap in wall time."""


def _coacd_parts(mesh_path: Path, cap: float) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """CoACD's ``(vertices, faces)`` parts of ``mesh_path`` with :data:`COACD_PARAMS`, from a child
    Python stopped once its decomposition has used ``cap`` seconds of CPU time (``None`` then).

    Raises:
        _WallGuardExpired: the child was still running after :data:`COACD_WALL_GUARD` x ``cap``
            seconds of wall time.
    """
    import signal

    with tempfile.TemporaryDirectory(prefix="qdtraj-coacd-") as scratch:
        out = Path(scratch) / "parts.npz"
        try:
            subprocess.run(
                [sys.executable, "-c", _CHILD, str(mesh_path), str(out), json.dumps(COACD_PARAMS), repr(cap)],
                check=True, timeout=max(COACD_WALL_GUARD * cap, 60.0),
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            raise _WallGuardExpired from None
        except subprocess.CalledProcessError as error:
            if error.returncode == -signal.SIGPROF:
                return None
            raise RuntimeError(
                f"CoACD failed on {mesh_path}: {(error.stderr or '').strip().splitlines()[-1:] or error}"
            ) from None
        with np.load(out) as arrays:
            return [(arrays[f"arr_{2 * i}"], arrays[f"arr_{2 * i + 1}"]) for i in range(len(arrays.files) // 2)]


def _write_parts(mesh_path: Path, folder: Path, cap: float) -> bool:
    """Runs CoACD on ``mesh_path`` (:func:`_coacd_parts`, stopped after ``cap`` seconds of CPU
    time) and writes ``folder/part_<i>.obj`` and ``folder/parts.json`` atomically; ``False``, with
    nothing written, when the wall-time guard stopped it."""
    import trimesh

    staging = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    try:
        started = time.perf_counter()
        try:
            pieces = _coacd_parts(mesh_path, cap)
        except _WallGuardExpired:
            logger.warning(
                "qdtraj_maniskill: CoACD still running on %s after %.0f s of wall time: its convex hull stands in "
                "for it this time (nothing cached; the next use tries again)",
                mesh_path,
                time.perf_counter() - started,
            )
            shutil.rmtree(staging, ignore_errors=True)
            return False
        if pieces is None:
            logger.warning(
                "qdtraj_maniskill: CoACD stopped on %s after %.0f s of CPU time (the cap, $%s): its convex hull "
                "stands in for it",
                mesh_path,
                cap,
                COACD_TIME_CAP_ENV,
            )
            manifest: list | dict = {"parts": [], "stopped_at_cpu_s": cap}
        else:
            manifest = []
            for vertices, faces in pieces:
                if _hull_volume(np.asarray(vertices, dtype=np.float64)) < _MIN_PART_VOLUME:
                    continue
                name = f"part_{len(manifest)}.obj"
                trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False).export(staging / name)
                manifest.append(name)
            logger.debug("CoACD: %s in %.1f s, %d parts", mesh_path, time.perf_counter() - started, len(manifest))
        (staging / "parts.json").write_text(json.dumps(manifest))
        if folder.exists():
            # A stale entry without its manifest (a killed run), or one stopped at a smaller cap:
            # the lock is held, so replace it.
            shutil.rmtree(folder)
        os.replace(staging, folder)
        return True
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
