"""What ``qdtraj deploy`` writes: ``trajectories.json``, ``trajectories.npz``, ``deployment.png``.

``trajectories.npz`` (K selected trajectories, T + 1 = 49 samples at the control rate):

* ``tcp_poses_base [K, T + 1, 7]`` float64: TCP poses (x, y, z, qw, qx, qy, qz) in the robot
  base frame, one quaternion hemisphere per path; what a Cartesian controller is sent;
* ``timestamps [T + 1]`` float64: seconds from the start, ``k / control_freq``;
* ``joint_paths [K, T + 1, D]`` float32: the arm's joint path (``joint_names``, fingers last);
* ``genotypes [K, 7]``: start poses in the object frame; ``fitness [K]``: archive fitness;
  ``cells [K, 3]``: archive cells; ``replay_fitness [K]``, ``replay_success [K]`` (NaN / False
  without verification); ``peak_speed_ratio [K]``: the largest joint speed along the path over
  that joint's URDF velocity limit (above 1: slow the path down on a real arm).

``trajectories.json``: ``{"schema": "qdtraj_maniskill.uses.deploy/1", "report": {...DeployReport...},
"joint_names": [...], "timestamps": [...], "obstacles": [...in the base frame...],
"infeasible": [{"rank", "cause", "step", "detail"} per infeasible elite],
"trajectories": [{"rank", "selection_order", "genotype", "cell", "fitness", "replay_fitness",
"replay_success", "peak_speed_ratio", "tcp_poses_base", "joint_path"} per selected trajectory]}``; ``rank`` is the
elite's place among the run's successful elites, best first.

Written into a staging folder next to ``out`` that replaces it only once complete.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np
from matplotlib import colormaps

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.uses.figures import draw_shapes, figure_3d, frame_3d, png_bytes

from .errors import DeployError

SCHEMA = "qdtraj_maniskill.uses.deploy/1"
JSON_NAME = "trajectories.json"
NPZ_NAME = "trajectories.npz"
FIGURE_NAME = "deployment.png"
_CAUSE_COLOURS = {
    "out_of_reach": "0.75",
    "joint_limits": "tab:orange",
    "discontinuity": "tab:brown",
    "self_collision": "tab:purple",
    "object_collision": "tab:red",
    "obstacle_collision": "tab:pink",
    "moving_part_collision": "tab:olive",
}


def check_out_dir(out: Path) -> Path:
    """``out`` if it is absent or an empty folder (nothing a user wrote is overwritten)."""
    if out.is_symlink() and not out.exists():
        raise DeployError(
            f"{out} is a symbolic link to {os.readlink(out)}, which does not exist: "
            "choose another output folder (--out)"
        )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DeployError(f"{out} exists and is not an empty folder: choose another output folder (--out)")
    return out


def write_outputs(
    out: Path,
    *,
    report,
    elites,
    selected,
    verdicts,
    tcp_in_base,
    joint_paths,
    joint_names,
    peak_speed,
    outcomes,
    boxes,
    moving_part,
    started: float,
) -> None:
    """Writes the three files (see the module docstring) atomically into ``out``."""
    timestamps = np.arange(tcp_in_base.shape[1], dtype=np.float64) / report.extra["control_freq"]
    k = len(selected)
    replay_fitness = np.full(k, np.nan) if outcomes is None else np.array([o.fitness for o in outcomes])
    replay_success = np.zeros(k, dtype=bool) if outcomes is None else np.array([o.success for o in outcomes])
    arrays = dict(
        tcp_poses_base=tcp_in_base[selected],
        timestamps=timestamps,
        joint_paths=joint_paths,
        genotypes=elites.genotype[selected].numpy(),
        fitness=elites.fitness[selected].numpy(),
        cells=elites.cell_index[selected].numpy(),
        replay_fitness=replay_fitness,
        replay_success=replay_success,
        peak_speed_ratio=np.asarray(peak_speed, dtype=np.float64),
    )
    obstacles = [
        dict(name=box.name, center_base=pose.p.tolist(), quat_base=pose.q.tolist(), half_size=list(box.half_size))
        for box, pose in boxes
    ]
    trajectories = [
        dict(
            rank=int(i),
            selection_order=order,
            genotype=elites.genotype[i].tolist(),
            cell=elites.cell_index[i].tolist(),
            fitness=float(elites.fitness[i]),
            replay_fitness=None if outcomes is None else float(replay_fitness[order]),
            replay_success=None if outcomes is None else bool(replay_success[order]),
            peak_speed_ratio=peak_speed[order],
            tcp_poses_base=tcp_in_base[i].tolist(),
            joint_path=joint_paths[order].tolist(),
        )
        for order, i in enumerate(selected)
    ]
    infeasible = [
        dict(rank=i, cause=v.cause, step=v.step, detail=v.detail) for i, v in enumerate(verdicts) if not v.feasible
    ]
    figure = _draw(
        report,
        elites,
        selected,
        verdicts,
        tcp_in_base,
        replay_success if outcomes is not None else None,
        boxes,
        moving_part,
    )

    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.{uuid.uuid4().hex}.tmp"
    staging.mkdir()
    try:
        np.savez_compressed(staging / NPZ_NAME, **arrays)
        (staging / FIGURE_NAME).write_bytes(figure)
        summary = {**report.to_dict(), "seconds": time.perf_counter() - started}
        document = dict(
            schema=SCHEMA,
            report=summary,
            joint_names=joint_names,
            timestamps=timestamps.tolist(),
            obstacles=obstacles,
            infeasible=infeasible,
            trajectories=trajectories,
        )
        (staging / JSON_NAME).write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
        if out.exists():
            if any(out.iterdir()):
                raise QDTrajError(f"{out} was filled while the deployment ran: its results are left in {staging}")
            out.rmdir()
        os.replace(staging, out)
    except QDTrajError:
        raise
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _draw(report, elites, selected, verdicts, tcp_in_base, replay_success, boxes, moving_part) -> bytes:
    """Start positions of every successful elite (feasible: green; infeasible: by cause), the
    selected TCP paths, the moving part at s_init and the obstacle boxes, in the base frame."""
    figure, axes = figure_3d((8, 6.5))
    points = [np.zeros((1, 3)), *moving_part]
    draw_shapes(axes, moving_part, colour="0.55", alpha=0.2)
    for box, pose in boxes:
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(
            box.half_size
        )
        matrix = pose.to_transformation_matrix()
        corners = corners @ matrix[:3, :3].T + matrix[:3, 3]
        points.append(corners)
        draw_shapes(axes, [corners], colour="tab:pink", alpha=0.15)
    starts = tcp_in_base[:, 0, :3]
    points.append(starts)
    feasible = np.array([v.feasible for v in verdicts])
    axes.scatter(*starts[feasible].T, color="tab:green", s=6, label=f"feasible start ({int(feasible.sum())})")
    for cause, colour in _CAUSE_COLOURS.items():
        rows = np.array([v.cause == cause for v in verdicts])
        if rows.any():
            axes.scatter(*starts[rows].T, color=colour, s=6, marker="x", label=f"{cause} ({int(rows.sum())})")
    cycle = colormaps["tab10"]
    for order, i in enumerate(selected):
        status = "" if replay_success is None else (" replay ok" if replay_success[order] else " replay failed")
        axes.plot(
            *tcp_in_base[i, :, :3].T,
            color=cycle(order % 10),
            linewidth=1.5,
            label=f"#{order}: fitness {float(elites.fitness[i]):.2f}{status}" if order < 10 else None,
        )
    axes.scatter([0], [0], [0], color="k", marker="^", s=40, label="robot base")
    frame_3d(axes, np.concatenate(points, axis=0), frame="base", legend_size=6, min_radius=0.1)
    rate = "" if report.replay_success_rate is None else f", replay success {report.replay_successes}/{report.selected}"
    axes.set_title(
        f"{report.extra['task']} ({report.extra['source_robot']} archive) -> {report.robot}: "
        f"{report.feasible}/{report.successful_elites} feasible, {report.selected} selected{rate}",
        fontsize=9,
    )
    return png_bytes(figure)
