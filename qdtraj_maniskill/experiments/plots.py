"""PNG figures of a run: the archive over the object with its best trajectories, and the filling curve.

Figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas directly, so no
pyplot state or display backend is involved (headless machines, parallel runs).
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from qdtraj_maniskill.core.atomic import atomic_write_bytes
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.qd.metrics import GenerationMetrics
from qdtraj_maniskill.uses.view.families import GraspFamily

DEFAULT_NUM_TRAJECTORIES = 30
"""The paper's "Qualitative results" figure draws the 30 best trajectories of each archive."""
NUM_LABELLED_FAMILIES = 3
GRASP_COLOUR = "#eb6ec8"
"""Grasps without success: the viewer's colour (:data:`qdtraj_maniskill.uses.view.scene.GRASP_COLOUR`)."""


def plot_archive_3d(
    archive: GridArchive,
    path: str | os.PathLike,
    *,
    num_trajectories: int = DEFAULT_NUM_TRAJECTORIES,
    title: str | None = None,
    task=None,
    families: Sequence[GraspFamily] = (),
) -> Path:
    """The archive over the object: where its trajectories start and where the best ones go.

    Drawn in the world frame (metres, equal scale, the floor at z = 0): the object's collision
    geometry at ``s_init`` with the other joints held (grey, its moving part red; the convex
    hulls SAPIEN builds, read from the URDF), the robot base (black square), one dot per grasping
    elite at its start (successful ones coloured by fitness, grasps without success pink), the
    ``num_trajectories`` best trajectories as the lines of their TCP positions, and the number of
    each of the largest grasp families at its centre. The title counts the successful
    trajectories, the grasps and the cells they fill.

    Args:
        archive: the archive to draw.
        path: the PNG file to write (atomically).
        num_trajectories: how many trajectories to draw, ``>= 0``.
        title: first line of the title (counts are appended).
        task: the run's :class:`~qdtraj_maniskill.tasks.ActivationTask`, for the object, its pose
            and the robot base; anything else (a test's stand-in) draws the archive alone, in
            the object frame.
        families: the run's grasp families (:func:`~qdtraj_maniskill.uses.view.families.task_families`).

    Returns:
        ``path`` as a ``Path``.
    """
    from qdtraj_maniskill.tasks import ActivationTask

    has_task = isinstance(task, ActivationTask)
    rotation, offset = _pose_parts(task.object_pose) if has_task else (np.eye(3), np.zeros(3))

    def world(points: np.ndarray) -> np.ndarray:
        return points @ rotation.T + offset

    elites = archive.elites
    positions = world(elites.genotype[:, :3].cpu().numpy().astype(np.float64))
    fitness = elites.fitness.cpu().numpy()
    success = elites.success.cpu().numpy()
    grasp_only = elites.grasp.cpu().numpy() & ~success
    stats = archive.stats()

    figure = Figure(figsize=(8.0, 7.5), dpi=110)
    FigureCanvasAgg(figure)
    # Drawn in order (object, starts, paths, labels), not by depth: the starts stay visible on the object.
    axes = figure.add_subplot(projection="3d", computed_zorder=False)
    colour = Normalize(vmin=SUCCESS_THRESHOLD, vmax=1.0)
    cmap = colormaps["viridis"]
    extent = [positions[elites.grasp.cpu().numpy()]] if stats.num_grasps else []
    handles = []
    if has_task:
        extent += _draw_object(axes, task, rotation, offset)
        base = np.asarray(task.robot_pose[:3])
        axes.scatter(*base, color="black", marker="s", s=50, depthshade=False, zorder=3)
        extent.append(base[None])
        handles += [
            Patch(facecolor="#bbbbbb", label="object at s_init"),
            Patch(facecolor="#d62728", label=f"moving part ({task.moving_link})"),
            Line2D([], [], color="black", marker="s", linestyle="none", label="robot base"),
        ]
    axes.scatter(*positions[grasp_only].T, color=GRASP_COLOUR, s=5, alpha=0.6, depthshade=False, zorder=3)
    axes.scatter(
        *positions[success].T, c=fitness[success], cmap=cmap, norm=colour, s=6, alpha=0.8, depthshade=False, zorder=3
    )
    others = stats.num_grasps - stats.num_successes
    dot = {"marker": "o", "linestyle": "none"}
    handles += [
        Line2D([], [], color=cmap(0.6), **dot, label=f"start of a successful trajectory ({stats.num_successes:,})"),
        Line2D([], [], color=GRASP_COLOUR, **dot, label=f"start of a grasp without success ({others:,})"),
    ]
    best = archive.best(num_trajectories)
    drawn_count = 0
    if best.trajectory is not None:
        drawn = best.grasp.cpu().numpy()
        paths = best.trajectory.cpu().numpy()[drawn][:, :, :3].astype(np.float64)
        values = best.fitness.cpu().numpy()[drawn]
        drawn_count = len(paths)
        for line, value in zip(paths, values):
            line = world(line)
            line_colour = cmap(colour(value)) if value >= SUCCESS_THRESHOLD else GRASP_COLOUR
            axes.plot(*line.T, color=line_colour, linewidth=1.4, zorder=4)
        starts = world(best.genotype[best.grasp, :3].cpu().numpy().astype(np.float64))
        axes.scatter(*starts.T, facecolors="none", edgecolors="black", s=18, linewidths=0.8, depthshade=False, zorder=4)
        points = world(paths.reshape(-1, 3))
        points = points[np.isfinite(points).all(axis=1)]
        if len(points):
            extent.append(points)
        if drawn_count:
            label = f"the {drawn_count} best trajectories (TCP path from its start)"
            style = {"marker": "o", "markerfacecolor": "none", "markeredgecolor": "black"}
            handles.append(Line2D([], [], color=cmap(0.8), linewidth=1.4, **style, label=label))
    for k, family in enumerate(list(families)[:NUM_LABELLED_FAMILIES]):
        centre = world(np.asarray(family.centre)[None])[0]
        axes.text(*centre, f" {k + 1}", fontsize=10, fontweight="bold", color="black", zorder=5)
    if len(families):
        labelled = ", ".join(str(k + 1) for k in range(min(len(families), NUM_LABELLED_FAMILIES)))
        label = f"{labelled}: the largest grasp families ({len(families)} in all; summary.json)"
        handles.append(Line2D([], [], linestyle="none", label=label))
    if not extent:
        extent = [world(np.stack([archive.low.cpu().numpy(), archive.high.cpu().numpy()]).astype(np.float64))]
    stacked = np.concatenate(extent)
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    centre, radius = (low + high) / 2, max(float((high - low).max()) / 2, 0.05) * 1.05
    axes.set_xlim(centre[0] - radius, centre[0] + radius)
    axes.set_ylim(centre[1] - radius, centre[1] + radius)
    bottom = max(centre[2] - radius, 0.0) if has_task else centre[2] - radius
    axes.set_zlim(bottom, bottom + 2 * radius)
    axes.set_box_aspect((1, 1, 1), zoom=1.05)
    for axis in (axes.xaxis, axes.yaxis, axes.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    frame = "world" if has_task else "object frame"
    axes.set_xlabel(f"x (m, {frame})")
    axes.set_ylabel(f"y (m, {frame})")
    axes.set_zlabel(f"z (m, {frame})")
    axes.view_init(elev=22, azim=-135)
    figure.legend(handles=handles, loc="lower center", ncol=2, fontsize=7, frameon=False)
    heading = f"{title}\n" if title else ""
    figure.suptitle(
        f"{heading}{stats.num_successes:,} successful trajectories (fitness >= {SUCCESS_THRESHOLD}) and "
        f"{others:,} grasps without success, one per filled {100 * archive.cell_size:g} cm cell",
        fontsize=9,
    )
    bar = ScalarMappable(norm=colour, cmap=cmap)
    figure.colorbar(bar, ax=axes, shrink=0.45, pad=0.1, label="fitness of a successful trajectory")
    figure.subplots_adjust(left=0.06, right=0.9, top=0.92, bottom=0.13)
    return _save_png(figure, path)


def _pose_parts(pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """A ``(x, y, z, qw, qx, qy, qz)`` pose as its rotation matrix and translation."""
    w, x, y, z = (float(v) for v in pose[3:])
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return rotation, np.asarray(pose[:3], dtype=np.float64)


def _draw_object(axes, task, rotation: np.ndarray, offset: np.ndarray) -> list[np.ndarray]:
    """The task's collision shapes at ``s_init`` (world frame), moving part red; returns their points."""
    from qdtraj_maniskill.partnet import describe_object
    from qdtraj_maniskill.uses.figures import draw_shapes
    from qdtraj_maniskill.uses.view.families import moving_part_links

    description = describe_object(task.urdf_path)
    shapes = description.shape_points({**dict(task.hold), task.joint: task.s_init}, task.scale)
    moving = set(moving_part_links(task))
    points = []
    for link, link_shapes in shapes.items():
        world = [shape @ rotation.T + offset for shape in link_shapes]
        colour, alpha = ("#d62728", 0.45) if link in moving else ("#bbbbbb", 0.18)
        draw_shapes(axes, world, colour=colour, alpha=alpha)
        points.extend(world)
    return points


def plot_filling_curve(
    history: Sequence[GenerationMetrics], path: str | os.PathLike, *, title: str | None = None
) -> Path:
    """Successful trajectories (and grasps) in the archive after each generation.

    Args:
        history: per-generation metrics, in order.
        path: the PNG file to write (atomically).
        title: the figure's title.

    Returns:
        ``path`` as a ``Path``.
    """
    generations = [m.generation for m in history]
    figure = Figure(figsize=(6.5, 4.0), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    axes.plot(
        generations,
        [m.archive.num_successes for m in history],
        marker=".",
        label=f"successful trajectories (f >= {SUCCESS_THRESHOLD})",
    )
    axes.plot(generations, [m.archive.num_grasps for m in history], marker=".", linestyle="--", label="grasps")
    axes.set_xlabel("generation")
    axes.set_ylabel("elites in the archive")
    axes.grid(alpha=0.3)
    axes.legend(loc="upper left", fontsize=8)
    if title:
        axes.set_title(title, fontsize=9)
    figure.tight_layout()
    return _save_png(figure, path)


def _save_png(figure: Figure, path: str | os.PathLike) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return atomic_write_bytes(path, buffer.getvalue())
