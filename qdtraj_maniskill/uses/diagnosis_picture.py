"""The picture ``qdtraj inspect`` writes: a task's collision geometry at ``s_init`` and
``s_target``, the volume the moving part sweeps between them, the search region, the robot arm
at a sample start configuration, its base and reach (matplotlib Agg, no render device).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from qdtraj_maniskill.core.atomic import atomic_write_bytes
from qdtraj_maniskill.core.rotations import quaternion_matrix
from qdtraj_maniskill.tasks.robot_placement import reach_of


def _reach_circle(robot: str) -> tuple[float, float]:
    """``(radius, shoulder height)`` of the grey reach circle: the arm's reach from its shoulder
    (its reach map's); the panda's for a robot without an arm."""
    reach = reach_of(robot)
    return (reach.shoulder_reach or reach.radius), reach.shoulder_height


def _box_edges(low: np.ndarray, high: np.ndarray) -> list[np.ndarray]:
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    edges = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(corners[i] != corners[j]) == 1:
                edges.append(corners[[i, j]])
    return edges


def _hull_faces(points: np.ndarray) -> list[np.ndarray]:
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except QhullError:
        return []
    return [points[simplex] for simplex in hull.simplices]


def plot_diagnosis(
    task,
    shapes_init: dict,
    shapes_target: dict | None,
    region_object: tuple[np.ndarray, np.ndarray],
    path,
    *,
    title: str = "",
    moving_part=None,
    arm_shapes: list[np.ndarray] | None = None,
    sweep_shapes: list[dict] | None = None,
) -> Path:
    """Draws the object's collision geometry at ``s_init`` and ``s_target`` (the moving part in
    red: ``moving_part``'s link names, default the task's moving link), the moving part at the
    positions between them (``sweep_shapes``, :func:`~qdtraj_maniskill.envs.probes.object_shapes`
    of each: its swept volume, light red), the search region (blue box), the robot arm at a sample
    start configuration (``arm_shapes``: world points of each collision shape, dark; on the
    ``s_init`` panel), the robot base (black) and its reach (grey circle at shoulder height), world
    frame; written atomically as PNG. Returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    part = {task.moving_link} if moving_part is None else set(moving_part)
    rotation = quaternion_matrix(task.object_pose[3:])
    offset = np.asarray(task.object_pose[:3])
    region_edges = [e @ rotation.T + offset for e in _box_edges(*region_object)]
    base = np.asarray(task.robot_pose[:3])
    figure = Figure(figsize=(12, 6))
    FigureCanvasAgg(figure)
    states = [("s_init", task.s_init, shapes_init), ("s_target", task.s_target, shapes_target or {})]
    everything = [base[None]] + [np.concatenate(v) for v in shapes_init.values()] + list(arm_shapes or [])
    points = np.concatenate(everything)
    center = (points.min(axis=0) + points.max(axis=0)) / 2
    half = float((points.max(axis=0) - points.min(axis=0)).max()) / 2 + 0.05
    for k, (label, value, shapes) in enumerate(states):
        axes = figure.add_subplot(1, 2, k + 1, projection="3d")
        for link, link_shapes in shapes.items():
            moving = link in part
            faces = [f for shape in link_shapes for f in _hull_faces(shape)]
            if faces:
                axes.add_collection3d(
                    Poly3DCollection(
                        faces,
                        facecolor="#d62728" if moving else "#bbbbbb",
                        edgecolor="none",
                        alpha=0.9 if moving else 0.25,
                    )
                )
        swept = [
            f
            for shapes_at in sweep_shapes or []
            for link in part
            for shape in shapes_at.get(link, [])
            for f in _hull_faces(shape)
        ]
        if swept:
            axes.add_collection3d(Poly3DCollection(swept, facecolor="#ff9896", edgecolor="none", alpha=0.15))
        if k == 0 and arm_shapes:
            arm = [f for shape in arm_shapes for f in _hull_faces(shape)]
            if arm:
                axes.add_collection3d(Poly3DCollection(arm, facecolor="#333333", edgecolor="none", alpha=0.6))
        axes.add_collection3d(Line3DCollection(region_edges, colors="#1f77b4", linewidths=1.0))
        axes.scatter(*base, color="black", s=40, marker="s")
        angle = np.linspace(0, 2 * math.pi, 100)
        reach, shoulder = _reach_circle(task.robot)
        shoulder_z = base[2] + shoulder
        axes.plot(
            base[0] + reach * np.cos(angle),
            base[1] + reach * np.sin(angle),
            np.full_like(angle, shoulder_z),
            color="#777777",
            lw=0.8,
        )
        axes.plot(
            base[0] + reach * np.cos(angle),
            np.full_like(angle, base[1]),
            shoulder_z + reach * np.sin(angle),
            color="#777777",
            lw=0.8,
        )
        axes.set_xlim(center[0] - half, center[0] + half)
        axes.set_ylim(center[1] - half, center[1] + half)
        axes.set_zlim(max(center[2] - half, -0.05), max(center[2] - half, -0.05) + 2 * half)
        axes.set_box_aspect((1, 1, 1))
        axes.view_init(elev=20, azim=-150)
        axes.set_xlabel("x (m)")
        axes.set_ylabel("y (m)")
        axes.set_zlabel("z (m)")
        unit = "m" if task.joint_type == "prismatic" else "rad"
        axes.set_title(f"{label} = {value:.3f} {unit}", fontsize=9)
    figure.suptitle(
        title + "  (red: moving part, light red: its sweep, dark: the arm at a sample start, blue: search region, "
        "black: robot base, grey: reach)",
        fontsize=9,
    )
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())
    return path
