"""The dataset card: ``README.md`` in the dataset, what a reader needs to know before using it."""

from __future__ import annotations

from collections.abc import Sequence

from qdtraj_maniskill.uses.dataset.writers import LEROBOT_DIR, MANISKILL_DIR, DatasetEpisode

PARTNET_TERMS = (
    "The objects come from PartNet-Mobility (the SAPIEN dataset, https://sapien.ucsd.edu/), released for "
    "non-commercial research and educational use only, under the terms users accept when they download it; the "
    "models come from ShapeNet/PartNet, whose terms apply too. This dataset holds no mesh, only object ids and "
    "simulated states; whoever uses it accepts those terms and cites SAPIEN (Xiang et al., CVPR 2020), PartNet (Mo "
    "et al., CVPR 2019) and ShapeNet (Chang et al., 2015). Objects from other URDFs carry their own terms."
)


def dataset_card(
    episodes: Sequence[DatasetEpisode],
    tasks: Sequence[dict],
    *,
    settings: dict,
    command: str,
    images_reason: str,
    files: Sequence[str],
) -> str:
    """The card's markdown.

    Args:
        episodes: the dataset's episodes.
        tasks: one entry per source task: ``task_name``, ``task_text``, ``object_id``, ``robot``,
            ``source_run``, ``candidates``, ``replayed``, ``replay_successes``, ``episodes``.
        settings: the build's settings (``dataset.json``).
        command: the command line that built it.
        images_reason: why the episodes hold no camera images.
        files: the dataset's files and folders, relative to it.
    """
    objects = sorted({e.object_id for e in episodes})
    frames = sum(t.get("frames", 0) for t in tasks)
    lines = [
        "---",
        "license: other",
        "license_name: partnet-mobility-terms",
        "tags: [robotics, LeRobot, ManiSkill, qdtraj, articulated-objects]",
        "---",
        "",
        "# QDTraj activation demonstrations",
        "",
        f"{len(episodes)} episodes ({frames} control steps) over {sum(1 for t in tasks if t['episodes'])} tasks of "
        f"{len(objects)} objects, robot {', '.join(sorted({e.robot for e in episodes}))}, actions in "
        f"{settings['control_mode']}. Each episode is a QDTraj archive elite replayed robot-driven (the stiff robot "
        "follows the recorded path, the object's joint passive), as `qdtraj export` replays them.",
        "",
        "## Tasks",
        "",
        "| task | text | object | robot | successful elites | replayed | replays succeeded | episodes |",
        "| --- | --- | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for t in tasks:
        lines.append(
            f"| {t['task_name']} | {t['task_text']} | {t['object_id']} | {t['robot']} | {t['candidates']} | "
            f"{t['replayed']} | {t['replay_successes']} | {t['episodes']} |"
        )
    lines += ["", "## Sources", ""]
    lines += [f"- `{source}`" for source in settings["sources"]]
    lines += ["", "## Settings", ""]
    lines += [f"- {key}: `{value}`" for key, value in settings.items() if key != "sources"]
    lines += ["", "Made with:", "", "```", command, "```", ""]
    lines += [
        "## Episodes",
        "",
        "Per episode: the task's text and name, the object id, the robot, the archive fitness, the replay's fitness "
        "and success (QDTraj's fitness: joint travel at the last finger contact, success at >= 0.65), the source run "
        "and the elite's archive cell and start pose (ManiSkill json: `episodes[i].qdtraj`; LeRobot: the `qdtraj/...` "
        "columns of `meta/episodes`).",
        "",
        "Observations: the robot's joint positions and velocities, the TCP pose in the object frame and the task "
        "joint's position and target (LeRobot `observation.state`, its names in `meta/info.json`; ManiSkill "
        "`obs`).",
        "",
        f"Camera images: none. {images_reason}",
        "",
        "## Files",
        "",
    ]
    lines += [f"- `{name}`" for name in files]
    if any(name.startswith(MANISKILL_DIR) for name in files):
        lines += [
            "",
            "Replay a ManiSkill file: `python -m mani_skill.trajectory.replay_trajectory --traj-path "
            f"{MANISKILL_DIR}/TASK.h5 -b physx_cpu --use-env-states`.",
        ]
    if any(name.startswith(LEROBOT_DIR) for name in files):
        lines += [
            "",
            f"Load the LeRobot dataset: `LeRobotDataset('local/qdtraj', root='{LEROBOT_DIR}')`.",
        ]
    lines += ["", "## Licence", "", PARTNET_TERMS, ""]
    return "\n".join(lines)
