"""What the 3-D pictures share (the replay's ``replay_<variant>.png``,
:mod:`qdtraj_maniskill.uses.replay`, and the deployment's ``deployment.png``,
:mod:`qdtraj_maniskill.uses.deploy.output`): an off-screen figure, convex collision shapes, equal axes
around what was drawn, PNG bytes."""

from __future__ import annotations

import io
from collections.abc import Iterable

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from scipy.spatial import ConvexHull, QhullError


def figure_3d(figsize: tuple[float, float]) -> tuple[Figure, object]:
    """A figure drawn off-screen (Agg, no display needed) and its one 3-D axes."""
    figure = Figure(figsize=figsize, dpi=110)
    FigureCanvasAgg(figure)
    return figure, figure.add_subplot(projection="3d")


def draw_shapes(axes: object, shapes: Iterable[np.ndarray], *, colour: str, alpha: float) -> None:
    """Each ``[K, 3]`` point set as its convex hull's faces; a flat or degenerate one as its points."""
    for shape in shapes:
        try:
            hull = ConvexHull(shape)
        except QhullError:
            axes.scatter(*shape.T, color=colour, s=2)
            continue
        axes.add_collection3d(Poly3DCollection(shape[hull.simplices], facecolor=colour, edgecolor="none", alpha=alpha))


def frame_3d(axes: object, points: np.ndarray, *, frame: str, legend_size: float, min_radius: float = 0.0) -> None:
    """Equal axes (a cube, at least ``min_radius`` metres half-wide) around ``[P, 3]`` ``points``,
    axis labels in metres of ``frame`` (``"base"``; ``""``: unnamed) and the legend, top left."""
    centre, radius = (
        (points.max(axis=0) + points.min(axis=0)) / 2,
        max((points.max(axis=0) - points.min(axis=0)).max() / 2, min_radius),
    )
    for set_limits, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre):
        set_limits(c - radius, c + radius)
    axes.set_box_aspect((1, 1, 1))
    unit = f"m, {frame}" if frame else "m"
    axes.set_xlabel(f"x ({unit})")
    axes.set_ylabel(f"y ({unit})")
    axes.set_zlabel(f"z ({unit})")
    axes.legend(loc="upper left", fontsize=legend_size)


def png_bytes(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()
