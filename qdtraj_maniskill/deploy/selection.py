"""Choosing K trajectories that are good and spread out: farthest-point selection over start positions."""

from __future__ import annotations

import numpy as np


def farthest_point_selection(positions: np.ndarray, fitness: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``min(k, n)`` rows: the fittest first, then each time the row farthest from
    those already chosen (largest distance to its nearest chosen start), the fitter one on ties.

    Args:
        positions: ``[n, 3]`` start positions.
        fitness: ``[n]`` fitness.
        k: how many to choose, >= 1.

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
    chosen = [0]
    nearest = np.linalg.norm(ranked - ranked[0], axis=1)
    while len(chosen) < min(k, n):
        nearest[chosen] = -np.inf
        pick = int(np.argmax(nearest))
        chosen.append(pick)
        nearest = np.minimum(nearest, np.linalg.norm(ranked - ranked[pick], axis=1))
    return order[np.array(chosen)].astype(np.int64)
