"""Which elites of a run a dataset replays, and in which order.

The candidates are a run's successful elites at or above ``min_fitness``. With a cap per task
they are ordered by farthest-point selection over their start positions (``deploy``'s
:func:`~qdtraj_maniskill.uses.deploy.selection.farthest_point_selection`): the fittest first,
then each time the one farthest from those chosen, so the first ``k`` of the order are ``k``
spread-out starts. Without a cap the order is the archive's (best first) and every candidate
is taken.

When only successful replays are kept, a capped task whose chosen replays fail takes the next
candidates of the same order, in rounds, until it holds its cap or runs out
(:func:`next_round`): the rounds depend only on the replays' outcomes, so a build that is
killed and restarted replays the same elites.
"""

from __future__ import annotations

import numpy as np

from qdtraj_maniskill.uses.deploy.selection import farthest_point_selection
from qdtraj_maniskill.uses.replay import Recordings


def candidate_order(recordings: Recordings, *, min_fitness: float | None, per_task: int | None) -> list[int]:
    """Indices into ``recordings`` (a run's successful elites, best first) in the order they are taken.

    Args:
        recordings: the run's successful elites.
        min_fitness: leave out elites below it (``None``: keep every successful elite).
        per_task: the cap per task; ``None``: no cap, the archive's order.
    """
    fitness = recordings.fitness.numpy().astype(np.float64)
    rows = np.arange(len(fitness)) if min_fitness is None else np.flatnonzero(fitness >= min_fitness)
    if per_task is None or len(rows) == 0:
        return rows.tolist()
    starts = recordings.genotype.numpy()[rows, :3]
    order = farthest_point_selection(starts, fitness[rows], len(rows))
    return rows[order].tolist()


def next_round(order: list[int], outcomes: dict[int, bool], *, per_task: int | None, keep_failures: bool) -> list[int]:
    """The candidates of ``order`` to replay next, given the replays done so far.

    Args:
        order: :func:`candidate_order`.
        outcomes: replayed index -> whether the episode is kept (its replay succeeded, or failures are kept).
        per_task: the cap; ``None`` replays the whole order at once.
        keep_failures: every replayed episode is kept, so the first ``per_task`` are the choice.

    Returns:
        Indices not replayed yet; empty when the task is complete.
    """
    if per_task is None or keep_failures:
        chosen = order if per_task is None else order[:per_task]
        return [i for i in chosen if i not in outcomes]
    pending = [i for i in order if i not in outcomes]
    kept = sum(1 for i in order if outcomes.get(i))
    # The replays so far are a prefix of the order (rounds take the next ones in order).
    return pending[: max(0, per_task - kept)]


def kept_indices(order: list[int], outcomes: dict[int, bool], *, per_task: int | None) -> list[int]:
    """The episodes the dataset holds for one task: the kept replays in the order, at most ``per_task``."""
    kept = [i for i in order if outcomes.get(i)]
    return kept if per_task is None else kept[:per_task]
