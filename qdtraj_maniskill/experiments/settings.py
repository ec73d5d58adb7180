"""The defaults of ``qdtraj study``, ``qdtraj suite`` and ``qdtraj bench``, importable without torch
or the simulator (the CLI builds its parsers from them)."""

from __future__ import annotations

import os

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

# --- qdtraj bench -------------------------------------------------------------------------------
BENCH_DEFAULTS = {
    "evaluations": 400,
    "workers": os.cpu_count() or 1,
    "full_repeats": 11,
    "batch_sizes": (16, 64, 256),
    "generations": 7,
    "num_envs": (1024, 4096),
    "reconfiguration_freq": (0, 1),
    "task": "hinge_close",
    "robot": "panda",
    "ray_address": None,
}
"""The benchmark's defaults of the flags that only some of its modes use (:data:`BENCH_FLAG_MODES`)."""
BENCH_FLAG_MODES = {
    "evaluations": ("local",),
    "workers": ("local", "ray"),
    "full_repeats": ("local",),
    "batch_sizes": ("ray",),
    "generations": ("ray", "gpu"),
    "num_envs": ("gpu",),
    "reconfiguration_freq": ("gpu",),
    "task": ("ray", "gpu"),
    "robot": ("ray", "gpu"),
    "ray_address": ("ray",),
}
"""The modes (``local``; ``ray``: ``--backend ray``; ``gpu``: ``--sim-backend physx_cuda``) that
use each flag: a flag given to a mode that does not use it is refused rather than ignored."""
