"""A run's elites as a ManiSkill demonstration dataset (``qdtraj export``).

Every exported elite is replayed robot-driven (:mod:`qdtraj_maniskill.uses.replay`) in
``ArticulationActivation-v0`` with ``interaction="replay"``, under ManiSkill's own
``RecordEpisode`` wrapper, so the files are the ones ManiSkill writes for its demonstrations:

* ``trajectory.h5``: one group ``traj_<i>`` per episode with ``actions [T, A]`` (in the chosen
  control mode), ``terminated``, ``truncated``, ``success``, ``fail``, ``rewards`` ``[T]``,
  ``env_states`` (``T + 1`` states) and ``obs`` (``T + 1`` observations of the chosen mode);
* ``trajectory.json``: ``env_info`` (``env_id``, ``env_kwargs``, ``max_episode_steps``),
  ``commit_info``, ``source_type``, ``source_desc`` and one ``episodes`` entry per group
  (``episode_id``, ``episode_seed``, ``control_mode``, ``elapsed_steps``, ``reset_kwargs``,
  ``success``, ``fail``).

What this module sets beyond ``RecordEpisode``'s defaults:

* ``env_info.env_id`` is ``"qdtraj_maniskill:ArticulationActivation-v0"``: ``gym.make`` imports
  the package (which registers the env) before looking the id up, so ManiSkill's tools that only
  import ``mani_skill.envs`` find it.
* Each episode's ``reset_kwargs`` are ``{"seed": <run seed>, "options": {"genotypes": [[7
  numbers]], "start_qpos": [[D numbers]]}}``: ``env.reset(**reset_kwargs)`` recreates its start
  (the replay env accepts these JSON lists). The genotype is also in every env state
  (``env_states/genotype``, the env's ``get_state_dict``), for replays that ignore reset options
  (ManiSkill's GPU replay) and for datasets recorded with ``num_envs > 1``.
* ``episodes[i]["qdtraj"]``: the elite's ``genotype``, archive ``cell_index`` and
  ``archive_fitness``, and its ``replay_fitness`` / ``replay_success`` (QDTraj's fitness of the
  replay, joint travel at the last finger contact; the episode's own ``success`` is the env's,
  joint travel from the state, so it also counts a part pushed on after contact was lost); a
  top-level ``"qdtraj"`` entry names the run folder, the resolved task, the robot and the counts.

Replaying the dataset with ManiSkill: ``python -m mani_skill.trajectory.replay_trajectory
--traj-path OUT/trajectory.h5 --use-env-states`` (``-o state`` re-records flat state observations,
what ManiSkill's behaviour-cloning baselines read). ManiSkill's ``convert_to_lerobot`` reads
``obs/agent/qpos`` and fails on a flat observation array, hence the default ``state_dict``
observations (``none`` works too, without robot state).

Nothing is left behind on error: the files are written into a temporary folder next to ``OUT``
that replaces ``OUT`` (absent or empty) only once complete. An export killed with SIGKILL leaves
that folder behind; the next export to the same ``OUT`` removes it (a lock file next to each
staging folder tells a live export's from a dead one's).
"""

from __future__ import annotations

import glob
import os
import shutil
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
from mani_skill.utils.io_utils import dump_json, load_json
from mani_skill.utils.wrappers import RecordEpisode
from tqdm import tqdm

from qdtraj_maniskill.core.errors import PathExistsError
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.runs.lock import RunFolderLock, is_locked, make_output_parent
from qdtraj_maniskill.uses.replay import (
    ENV_ID,
    GYM_ENV_ID,
    ReplayInputError,
    check_control_mode,
    load_run,
    replay_env_kwargs,
    replay_episode,
    successful_recordings,
)
from qdtraj_maniskill.uses.settings import DEFAULT_CONTROL_MODE, DEFAULT_OBS_MODE, SUPPORTED_OBS_MODES

TRAJECTORY_NAME = "trajectory"
SOURCE_TYPE = "qdtraj"
"""``source_type`` of exported datasets (ManiSkill's own say "motionplanning", "rl", "human")."""


def dataset_recorder(env, folder: str | os.PathLike, source_desc: str | None = None) -> RecordEpisode:
    """ManiSkill's ``RecordEpisode`` around ``env`` as an export records: ``folder/trajectory.h5`` and
    ``.json``, the rewards, no video, each episode written when flushed (not at the next reset)."""
    return RecordEpisode(
        env,
        str(folder),
        trajectory_name=TRAJECTORY_NAME,
        save_video=False,
        save_on_reset=False,
        record_reward=True,
        source_type=SOURCE_TYPE,
        source_desc=source_desc,
    )


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_run` wrote.

    Attributes:
        out_dir: the dataset folder.
        trajectory_path: its ``trajectory.h5`` (``trajectory.json`` next to it).
        control_mode: the actions' control mode.
        obs_mode: the observations' mode.
        replayed: successful elites replayed.
        replay_successes: replays that reached fitness >= ``SUCCESS_THRESHOLD``.
        exported: episodes in the dataset.
    """

    out_dir: Path
    trajectory_path: Path
    control_mode: str
    obs_mode: str
    replayed: int
    replay_successes: int
    exported: int

    def to_dict(self) -> dict:
        return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(self).items()}


def export_run(
    run_dir: str | os.PathLike,
    out: str | os.PathLike,
    *,
    control_mode: str = DEFAULT_CONTROL_MODE,
    obs_mode: str = DEFAULT_OBS_MODE,
    only_replay_successes: bool = False,
    limit: int | None = None,
    progress: bool = False,
    accept_version_change: bool = False,
) -> ExportReport:
    """Writes ``out/trajectory.h5`` and ``out/trajectory.json`` from a run's successful elites.

    Args:
        run_dir: a ``qdtraj run`` output folder.
        out: the dataset folder; must not exist or be empty.
        control_mode: ``pd_joint_pos`` (the recorded joint path) or ``pd_ee_delta_pose`` (the
            recorded TCP path through ManiSkill's end-effector controller).
        obs_mode: one of :data:`SUPPORTED_OBS_MODES`.
        only_replay_successes: export only elites whose replay reaches fitness >= 0.65 (QDTraj's
            fitness: joint travel at the last finger contact); by default every successful elite
            is exported, and its episode's ``success`` flags (joint travel from the state, which
            counts a push without contact too) and ``qdtraj.replay_success`` tell how it went.
        limit: export only the ``limit`` best successful elites.
        progress: a tqdm bar on stderr.
        accept_version_change: export a run made with other package versions (``runs.layout.load_run``).

    Returns:
        An :class:`ExportReport`.

    Raises:
        ReplayInputError: an unknown control or observation mode, a bad ``limit``, an empty
            archive or one without successful elites, or (``only_replay_successes``) no
            successful replay.
        FileExistsError: ``out`` exists and is not an empty folder.
        FileNotFoundError: ``run_dir`` is not a finished run folder (:func:`~qdtraj_maniskill.runs.layout.load_run`).
        FingerprintMismatchError, CorruptFileError: the run's task or archive is not the one it
            was made with (``runs.layout.load_run``).
        RunFolderError: ``out``'s parent cannot be created or is not writable.
    """
    check_control_mode(control_mode)
    if obs_mode not in SUPPORTED_OBS_MODES:
        raise ReplayInputError(f"unknown observation mode {obs_mode!r}: one of {list(SUPPORTED_OBS_MODES)}")
    out = Path(out)
    if out.is_symlink() and not out.exists():
        raise PathExistsError(
            f"{out} is a symbolic link to {os.readlink(out)}, which does not exist: choose another output folder"
        )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise PathExistsError(f"{out} exists and is not an empty folder: choose another output folder")
    run = load_run(run_dir, accept_version_change=accept_version_change, action="export")
    recordings = successful_recordings(run, limit)

    make_output_parent(out)
    remove_stale_staging(out)
    # Next to ``out`` so the final rename stays on one file system; mkdir (not mkdtemp, 0700)
    # gives the dataset the umask's permissions. The lock next to it tells a later export that
    # this staging folder is in use (one left by a killed export is not, and is removed).
    token = uuid.uuid4().hex
    staging = out.parent / f".{out.name}.{token}.tmp"
    staging_lock = RunFolderLock(
        staging, purpose="qdtraj export", lock_file=out.parent / f".{out.name}.{token}.lock"
    ).acquire()
    try:
        staging.mkdir()
        env = gym.make(ENV_ID, **replay_env_kwargs(run, control_mode, obs_mode))
        recorder = dataset_recorder(
            env,
            staging,
            source_desc=(
                f"QDTraj archive elites of {run.config.task} ({run.config.robot}, {run.config.interaction} evaluation, "
                f"seed {run.config.seed}), each replayed robot-driven with the object joint passive: the stiff robot "
                f"follows the recorded {'joint path' if control_mode == 'pd_joint_pos' else 'TCP path'} in "
                f"{control_mode}."
            ),
        )
        kept = []
        replay_successes = 0
        try:
            for i in tqdm(range(len(recordings)), disable=not progress, desc="export", unit="elite"):
                outcome = replay_episode(recorder, recordings, i, seed=run.config.seed)
                replay_successes += outcome.success
                keep = outcome.success or not only_replay_successes
                recorder.flush_trajectory(save=keep)
                if keep:
                    kept.append((i, outcome))
        finally:
            recorder.close()
        if not kept:
            raise ReplayInputError(
                f"{run.path}: no replay of its {len(recordings)} successful elites reached fitness >= "
                f"{SUCCESS_THRESHOLD}: "
                "nothing to export with only_replay_successes"
            )
        json_path = staging / f"{TRAJECTORY_NAME}.json"
        data = load_json(json_path)
        data["env_info"]["env_id"] = GYM_ENV_ID
        for episode, (i, outcome) in zip(data["episodes"], kept):
            episode["qdtraj"] = {
                "genotype": recordings.genotype[i].tolist(),
                "cell_index": recordings.cell_index[i].tolist(),
                "archive_fitness": float(recordings.fitness[i]),
                "replay_fitness": outcome.fitness,
                "replay_success": outcome.success,
            }
        report = ExportReport(
            out_dir=out,
            trajectory_path=out / f"{TRAJECTORY_NAME}.h5",
            control_mode=control_mode,
            obs_mode=obs_mode,
            replayed=len(recordings),
            replay_successes=replay_successes,
            exported=len(kept),
        )
        data["qdtraj"] = {
            "run_dir": str(run.path.resolve()),
            "task": run.task.to_dict(),
            "robot": run.config.robot,
            **{k: v for k, v in report.to_dict().items() if k not in ("out_dir", "trajectory_path")},
            "only_replay_successes": only_replay_successes,
        }
        dump_json(json_path, data, indent=2)
        if out.exists():
            out.rmdir()
        os.replace(staging, out)
    except BaseException:
        # BaseException: an interrupted export must not leave a half-written dataset either.
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        staging_lock.release()
        staging_lock.path.unlink(missing_ok=True)
    return report


def remove_stale_staging(out: str | os.PathLike) -> list[Path]:
    """Removes the staging folders of earlier exports to ``out`` that no live export holds
    (left by a SIGKILL, which no ``except`` sees), with their lock files.

    Returns:
        The staging folders removed.
    """
    out = Path(out)
    removed = []
    for staging in sorted(out.parent.glob(f".{glob.escape(out.name)}.*.tmp")):
        token = staging.name[len(out.name) + 2 : -len(".tmp")]
        lock_file = out.parent / f".{out.name}.{token}.lock"
        if not staging.is_dir() or is_locked(staging, lock_file=lock_file):
            continue
        shutil.rmtree(staging, ignore_errors=True)
        lock_file.unlink(missing_ok=True)
        removed.append(staging)
    return removed
