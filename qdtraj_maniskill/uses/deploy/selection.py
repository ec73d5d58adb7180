"""Choosing K trajectories that are good and spread out: farthest-point selection over start positions."""

from __future__ import annotations

import numpy as np


def farthest_point_selection(
    positions: np.ndarray, fitness: np.ndarray, k: int, *, min_fitness: float | None = None
) -> np.ndarray:
    """Indices of ``min(k, n)`` rows: the fittest first, then each time the row farthest from
    those already chosen (largest distance to its nearest chosen start), the fitter one on ties.

    Farthest-point picks the archive's outskirts, where the elites that barely pass the success
    threshold live; ``min_fitness`` keeps the choice among the rows at or above it while there
    are any left, and only then goes on with the others.

    Args:
        positions: ``[n, 3]`` start positions.
        fitness: ``[n]`` fitness.
        k: how many to choose, >= 1.
        min_fitness: rows below it are chosen only after every row at or above it.

    Returns:
        ``[min(k, n)]`` int64 indices in the order chosen.
    """
    positions = np.asarray(positions, dtype=np.float64)
    fitness = np.asarray(fitness, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 3 or fitness.shape != (len(positions),):
        raise ValueError(f"positions must be [n, 3] and fitness [n], got {positions.shape} and {fitness.shape}")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    n = len(positions)
    if n == 0:
        return np.empty(0, dtype=np.int64)
    # Rank by fitness (stable: equal fitness keeps the input order), so argmax ties go to the fitter.
    order = np.argsort(-fitness, kind="stable")
    ranked = positions[order]
    preferred = np.ones(n, dtype=bool) if min_fitness is None else fitness[order] >= min_fitness
    chosen = [0]
    nearest = np.linalg.norm(ranked - ranked[0], axis=1)
    while len(chosen) < min(k, n):
        nearest[chosen] = -np.inf
        open_preferred = preferred & np.isfinite(nearest)
        candidates = np.where(open_preferred if open_preferred.any() else np.isfinite(nearest), nearest, -np.inf)
        pick = int(np.argmax(candidates))
        chosen.append(pick)
        nearest = np.minimum(nearest, np.linalg.norm(ranked - ranked[pick], axis=1))
    return order[np.array(chosen)].astype(np.int64)
