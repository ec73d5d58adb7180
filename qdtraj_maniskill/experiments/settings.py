"""The defaults of ``qdtraj study`` and ``qdtraj suite``, importable without torch or the simulator
(the CLI builds its parsers from them)."""

from __future__ import annotations

# --- qdtraj study -------------------------------------------------------------------------------
DEFAULT_STUDY_SELECTIONS = ("explore", "success_unsolved", "random")
"""The paper's three grasp strategies, "MAP-Elites Success" in its ``success_unsolved`` reading
(successful elites are never parents): the reading that reproduces the paper's Explore / Success
ratios at a paper-like batch, where ``success`` does not (docs/results/design_measurements.md).
:mod:`qdtraj_maniskill.qd.selection` has both readings; ``--selections`` picks any of
:data:`~qdtraj_maniskill.qd.settings.SELECTIONS`."""
DEFAULT_STUDY_TASKS = ("experimental_box:hinge_close", "experimental_box:slider_open")
DEFAULT_STUDY_SEEDS = (0, 1, 2)
DEFAULT_STUDY_GENERATIONS = 20
DEFAULT_STUDY_BATCH_SIZE = 64
"""The default CPU budget: 2 tasks x 9 combinations x 3 seeds = 54 runs of 20 x 64 = 1,280
evaluations each, to finish in about 60 minutes with 2 jobs on the 2-core dev machine. A run's
cost grows with its grasp rate (grasping evaluations run the whole interaction), so explore runs
cost the most and random ones the least; ``results.csv``'s ``wall_time_s`` says what each took."""
DEFAULT_STUDY_SAMPLER = "uniform"
"""The paper's sampler: the study reproduces its Table I whatever ``qdtraj run`` defaults to."""
DEFAULT_STUDY_OUT = "runs/study"

# --- qdtraj suite -------------------------------------------------------------------------------
DEFAULT_SUITE_GENERATIONS = 10
DEFAULT_SUITE_BATCH_SIZE = 32
"""The default CPU budget: 10 x 32 = 320 evaluations per task."""
