"""PNG figures of a run: the archive in 3-D with its best trajectories, and the filling curve.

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
from matplotlib.ticker import MaxNLocator

from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.qd.archive import GridArchive
from qdtraj_maniskill.core.atomic import atomic_write_bytes
from qdtraj_maniskill.qd.metrics import GenerationMetrics

DEFAULT_NUM_TRAJECTORIES = 30
"""The paper's "Qualitative results" figure draws the 30 best trajectories of each archive."""


def plot_archive_3d(
    archive: GridArchive,
    path: str | os.PathLike,
    *,
    num_trajectories: int = DEFAULT_NUM_TRAJECTORIES,
    title: str | None = None,
) -> Path:
    """Start positions of the grasping elites coloured by fitness, and the best trajectories.

    Elites that did not grasp are not drawn (they are not trajectories). Each of the
    ``num_trajectories`` best grasping elites (``archive.best`` order) is drawn as the line of
    its trajectory's TCP positions (``trajectory[:, :3]``), coloured by its fitness, if the
    archive stores trajectories. Axes (metres, object frame, equal scale) span the archive's
    region and the drawn trajectories.

    Args:
        archive: the archive to draw.
        path: the PNG file to write (atomically).
        num_trajectories: how many trajectories to draw, ``>= 0``.
        title: first line of the title (counts are appended).

    Returns:
        ``path`` as a ``Path``.
    """
    elites = archive.elites
    grasping = elites.grasp
    positions = elites.genotype[grasping, :3].cpu().numpy()
    fitness = elites.fitness[grasping].cpu().numpy()
    stats = archive.stats()

    figure = Figure(figsize=(7.5, 6.5), dpi=110)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot(projection="3d")
    colour = Normalize(vmin=0.0, vmax=1.0)
    cmap = colormaps["viridis"]
    axes.scatter(positions[:, 0], positions[:, 1], positions[:, 2], c=fitness, cmap=cmap, norm=colour, s=6, alpha=0.6, depthshade=False)

    best = archive.best(num_trajectories)
    # The axes span the region and every drawn trajectory (a door swing leaves the region), at
    # equal scale, so arcs look like arcs.
    extent = [archive.low.cpu().numpy(), archive.high.cpu().numpy()]
    if best.trajectory is not None:
        drawn = best.grasp.cpu().numpy()
        paths = best.trajectory.cpu().numpy()[drawn][:, :, :3]
        for line, value in zip(paths, best.fitness.cpu().numpy()[drawn]):
            axes.plot(line[:, 0], line[:, 1], line[:, 2], color=cmap(colour(value)), linewidth=1.4)
        starts = best.genotype[best.grasp, :3].cpu().numpy()
        # Black-rimmed start points show where each drawn trajectory begins.
        axes.scatter(starts[:, 0], starts[:, 1], starts[:, 2], facecolors="none", edgecolors="black", s=18, linewidths=0.8, depthshade=False)
        points = paths.reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        if len(points):
            extent += [points.min(axis=0), points.max(axis=0)]
    low, high = np.min(extent, axis=0), np.max(extent, axis=0)
    for set_limits, axis, lo, hi in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), (axes.xaxis, axes.yaxis, axes.zaxis), low, high):
        set_limits(lo, hi)
        axis.set_major_locator(MaxNLocator(5))
    axes.set_box_aspect(high - low)
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_zlabel("z (m)")
    heading = f"{title}\n" if title else ""
    axes.set_title(
        f"{heading}{stats.num_grasps} grasps, {stats.num_successes} successes (f >= {SUCCESS_THRESHOLD}), "
        f"{min(num_trajectories, stats.num_grasps)} best trajectories",
        fontsize=9,
    )
    figure.colorbar(ScalarMappable(norm=colour, cmap=cmap), ax=axes, shrink=0.6, label="fitness")
    return _save_png(figure, path)


def plot_filling_curve(history: Sequence[GenerationMetrics], path: str | os.PathLike, *, title: str | None = None) -> Path:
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
    axes.plot(generations, [m.archive.num_successes for m in history], marker=".", label=f"successful trajectories (f >= {SUCCESS_THRESHOLD})")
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
