"""Task fingerprints: what defines a run's evaluations, so a resume can tell when it changed.

A run's checkpoint and ``summary.json`` store :func:`task_fingerprint`: a flat mapping of named
fields and the SHA-256 ``digest`` of them all. The fields are

* ``task.<field>``: every field of the resolved task that decides an evaluation (joint, limits,
  s_init, s_target, poses, scale, masses, damping, hold, collision mode, ...); its free-text
  description and the absolute paths of its files are left out, the files count by content:
* ``urdf``: the SHA-256 of the URDF file, and ``mesh:<link>/<file>`` of each collision mesh;
* ``remedy.<field>``: ``True`` for each setting the loader chose itself (``task.remedies``: the
  placement, the collision decomposition, the press interaction); absent when it chose none, so tasks that give their
  settings keep the fingerprint they had;
* ``schedule.<field>``: the evaluation schedule (close, move, hold steps, detach patience);
* ``robot``, ``interaction`` (the one the task is evaluated with: :func:`evaluated_interaction`),
  ``sim_backend`` and ``sim.<field>``: the simulation settings (frequencies, solver iterations,
  contact offset);
* ``version.<package>``: the versions of this package, ManiSkill, SAPIEN and torch.

:func:`fingerprint_differences` names the fields that differ between two fingerprints;
:func:`check_resume_fingerprint` refuses a resume on any difference, or only on differences
outside ``version.*`` when the caller accepts a version change.

Every command that reads a finished run (``replay``, ``export``, ``deploy``) makes the same check
through :func:`check_run_record`: the fingerprint its ``summary.json`` records against the one its
``config.yaml`` gives today, and the SHA-256 of ``archive.pt`` that the run recorded when it wrote
the archive (:data:`ARCHIVE_DIGEST_KEY`) against the file's, so an edited task, another task in
``config.yaml`` or another run's archive dropped into the folder is refused, naming what differs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from qdtraj_maniskill.core.errors import QDTrajError, excerpt
from qdtraj_maniskill.core.safe_load import CorruptFileError

FINGERPRINT_FORMAT = 1
VERSION_PREFIX = "version."
EXCLUDED_TASK_FIELDS = ("source", "urdf_path", "description", "remedies", "interaction")
"""Task fields that do not decide an evaluation (paths count by their files' content instead;
the remedies' effect is in the fields they set, their names are ``remedy.*`` fields), or decide it
in another field (the task's interaction is in ``interaction``: :func:`evaluated_interaction`)."""
VERSIONED_PACKAGES = ("qdtraj-maniskill", "mani-skill", "sapien", "torch")
ARCHIVE_DIGEST_KEY = "archive_sha256"
"""The ``summary.json`` key of the SHA-256 of the ``archive.pt`` the run wrote."""
LISTED_DIFFERENCES = 5
"""Differing fields a refusal lists by name (the rest are counted)."""
RESUME_REMEDY = "going on would mix two tasks in one archive or table (restore them or use another output folder)"


class FingerprintMismatchError(QDTrajError):
    """A run would resume with a task or settings other than those its checkpoint was made with.

    Attributes:
        differences: ``(field, stored value, current value)`` of each differing field.
        version_only: every differing field is a ``version.*`` one.
    """

    def __init__(self, message: str, differences: list[tuple[str, Any, Any]]) -> None:
        super().__init__(message)
        self.differences = differences
        self.version_only = all(name.startswith(VERSION_PREFIX) for name, _, _ in differences)


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _plain(value: Any) -> Any:
    """JSON-comparable data: tuples as lists, paths as strings."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy arrays and scalars
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    return value


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping) and value:
        for key, item in value.items():
            _flatten(f"{prefix}.{key}", item, out)
    else:
        out[prefix] = value


def package_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None if it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def default_sim_settings() -> dict[str, Any]:
    """The simulation settings ``ArticulationActivation-v0`` runs with (its ``_default_sim_config``)."""
    from qdtraj_maniskill.envs.articulation_activation import ArticulationActivationEnv

    # The property reads no instance state; building an env only to read it would cost seconds.
    config = ArticulationActivationEnv._default_sim_config.fget(None)
    return _plain(config)


def evaluated_interaction(task: Any, interaction: str) -> str:
    """The interaction a run asking for ``interaction`` evaluates ``task`` with
    (``ActivationTask.evaluated_with``: the task's own, a press, in place of ``adaptive``); a task
    object without one keeps ``interaction``."""
    evaluated_with = getattr(task, "evaluated_with", None)
    return interaction if evaluated_with is None else evaluated_with(interaction)


def task_fingerprint(
    task: Any,
    *,
    robot: str,
    interaction: str,
    sim_backend: str,
    schedule: Mapping[str, Any] | None = None,
    sim_settings: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The fingerprint of evaluating ``task`` with these settings (module docstring).

    Args:
        task: the resolved task (``ActivationTask``, or any object with ``to_dict()``; a
            ``urdf_path`` field adds the URDF's and its collision meshes' content hashes).
        robot, interaction, sim_backend: the evaluator's.
        schedule: the env's ``schedule`` kwarg (``None``: the default schedule).
        sim_settings: the env's simulation settings (``None``: :func:`default_sim_settings`).

    Returns:
        ``{"format": 1, "digest": hex, "fields": {name: value}}``, plain JSON data.
    """
    from qdtraj_maniskill.envs.schedule import EvaluationSchedule

    fields: dict[str, Any] = {}
    task_dict = _plain(task.to_dict())
    for name, value in task_dict.items():
        if name not in EXCLUDED_TASK_FIELDS:
            fields[f"task.{name}"] = value
    for name in task_dict.get("remedies") or {}:
        fields[f"remedy.{name}"] = True
    urdf_path = task_dict.get("urdf_path")
    if urdf_path:
        fields.update(_urdf_hashes(Path(urdf_path)))
    _flatten("schedule", EvaluationSchedule(**(schedule or {})).to_dict(), fields)
    fields["robot"] = robot
    fields["interaction"] = interaction
    fields["sim_backend"] = sim_backend
    _flatten("sim", _plain(sim_settings) if sim_settings is not None else default_sim_settings(), fields)
    for package in VERSIONED_PACKAGES:
        fields[f"{VERSION_PREFIX}{package}"] = package_version(package)
    # Through JSON: only plain data goes into checkpoints (weights_only loading) and summary.json.
    fields = json.loads(json.dumps(fields, default=str))
    canonical = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return {
        "format": FINGERPRINT_FORMAT,
        "digest": hashlib.sha256(canonical.encode("utf-8")).hexdigest(),
        "fields": fields,
    }


def _urdf_hashes(urdf_path: Path) -> dict[str, str]:
    from qdtraj_maniskill.partnet import describe_object

    hashes = {"urdf": file_sha256(urdf_path)}
    for geometry in describe_object(urdf_path).geometry:
        if geometry.mesh is not None:
            hashes[f"mesh:{geometry.link}/{Path(geometry.mesh).name}"] = file_sha256(geometry.mesh)
    return hashes


def fingerprint_differences(stored: Mapping[str, Any], current: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(field, stored value, current value)`` of every field that differs (absent: ``None``)."""
    before, after = stored.get("fields", {}), current.get("fields", {})
    missing = object()
    differences = []
    for name in sorted(set(before) | set(after)):
        a, b = before.get(name, missing), after.get(name, missing)
        if a != b:
            differences.append((name, None if a is missing else a, None if b is missing else b))
    return differences


def _show(name: str, value: Any) -> str:
    if name == "urdf" or name.startswith("mesh:"):
        return "absent" if value is None else str(value)[:12]
    return excerpt(value, 40)


def check_resume_fingerprint(
    stored: Mapping[str, Any] | None,
    current: Mapping[str, Any],
    *,
    where: str,
    accept_version_change: bool = False,
    action: str = "resume",
    remedy: str = RESUME_REMEDY,
) -> list[tuple[str, Any, Any]]:
    """Checks that a run may resume: ``current`` equals the fingerprint it was made with.

    Args:
        stored: the checkpoint's (or a finished run's ``summary.json``) fingerprint; ``None`` (a
            run written before fingerprints existed) cannot be checked and passes.
        current: the fingerprint of the task and settings the run would resume with.
        where: the run folder, for the message.
        accept_version_change: let differences in ``version.*`` fields only pass.
        action: what the caller would do with the run, for the message (``"resume"``, or
            ``"reuse the finished run"`` for a study or suite that would tabulate it).
        remedy: what the message advises for a change outside the versions.

    Returns:
        The accepted differences (version fields), empty when identical.

    Raises:
        FingerprintMismatchError: a field differs (the message names each one).
    """
    if stored is None:
        return []
    differences = fingerprint_differences(stored, current)
    if not differences:
        return []
    error = FingerprintMismatchError("", differences)
    if error.version_only and accept_version_change:
        return differences
    # The task's fields first: a version difference matters only once they agree.
    shown = differences if error.version_only else [d for d in differences if not d[0].startswith(VERSION_PREFIX)]
    listed = ", ".join(f"{name} ({_show(name, a)} -> {_show(name, b)})" for name, a, b in shown[:LISTED_DIFFERENCES])
    hidden = len(differences) - min(len(shown), LISTED_DIFFERENCES)
    if hidden:
        listed += f" and {hidden} more field(s)"
    if error.version_only:
        message = (
            f"cannot {action} {where}: it was made with other package versions: {listed}; "
            f"pass --accept-version-change to {action} anyway"
        )
    else:
        changed = "its task or evaluation settings changed since it was made"
        message = f"cannot {action} {where}: {changed}: {listed}; {remedy}"
    raise FingerprintMismatchError(message, differences)


def check_run_record(
    summary: Mapping[str, Any],
    current: Mapping[str, Any],
    *,
    run_dir: str | Path,
    archive_path: str | Path,
    accept_version_change: bool = False,
    action: str,
) -> None:
    """Checks a finished run before a command reads it (module docstring): ``archive_path`` is the
    archive the run wrote, and ``current`` the fingerprint its task and settings had.

    Args:
        summary: the run's ``summary.json``; a run written before fingerprints or archive
            digests existed passes the check it cannot make.
        current: the task fingerprint of the run's ``config.yaml`` today.
        run_dir, archive_path: the run folder and its archive, for the check and the message.
        accept_version_change: let differences in ``version.*`` fields only pass.
        action: what the caller does with the run (``"replay"``), for the message.

    Raises:
        CorruptFileError: ``archive_path`` is not the file the run wrote.
        FingerprintMismatchError: the task or settings differ (the message names the fields).
    """
    digest = summary.get(ARCHIVE_DIGEST_KEY)
    if digest is not None and file_sha256(archive_path) != digest:
        raise CorruptFileError(
            f"{archive_path}: not the archive this run wrote (its SHA-256 differs from the one "
            f"{Path(run_dir).name}/summary.json recorded): restore the run's own archive.pt, "
            f"or {action} the run it came from"
        )
    check_resume_fingerprint(
        summary.get("fingerprint"), current, where=str(run_dir), action=action,
        accept_version_change=accept_version_change,
        remedy="its trajectories belong to the task as it was (restore the task's files, or run the search again)",
    )  # fmt: skip
