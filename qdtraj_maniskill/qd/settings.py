"""The QD core's named choices and default settings, importable without torch: a run's settings
(:class:`~qdtraj_maniskill.runs.config.RunConfig`) check them and the command line's
parser shows them. The modules that implement them (:mod:`.selection`, :mod:`.initialisation`,
:mod:`.mutation`) import them from here."""

from __future__ import annotations

from qdtraj_maniskill.core.validation import check_choice

SELECTIONS = ("explore", "success", "success_unsolved", "random")
"""The grasp strategies (:mod:`qdtraj_maniskill.qd.selection`)."""
DEFAULT_PARENT_FRACTION = 0.75
"""Share of each population taken from the archive: three quarters. With the open-cell retries the
children of more parents spread over more of the grasping region (the box's main job: 1,698 ->
1,927 successful trajectories; docs/results/search.md). ``qdtraj study``, the paper's algorithm,
keeps :data:`PAPER_PARENT_FRACTION`; a run folder stores its own."""
PAPER_PARENT_FRACTION = 0.5
"""The paper's share of parents: half of each population."""

ORIENTATIONS = ("uniform", "box")
"""``uniform``: uniform on SO(3). ``box``: the paper's genotype, uniform in [-1, 1]^4 then normalised
(not uniform on SO(3): it over-samples orientations near the cube's diagonals)."""

SAMPLERS = ("uniform", "surface")
"""Where fresh genotypes come from. ``uniform``: the paper's, positions uniform in the search
region (:class:`~qdtraj_maniskill.qd.initialisation.UniformSampler`). ``surface``: grasp candidates
that straddle the moving link's collision surface, varied by the mutation
(:class:`~qdtraj_maniskill.qd.surface_sampling.SurfaceSampler`)."""
DEFAULT_SAMPLER = "surface"
"""What ``qdtraj run``, ``suite`` and ``inspect`` draw fresh genotypes with: it finds several
times the successful trajectories of the paper's ``uniform`` in the same evaluations, on the
box's door (Gamma_1) and on the PartNet suites (docs/results/design_measurements.md). ``qdtraj
study`` keeps ``uniform`` to compare with the paper's Table I."""

DEFAULT_OPEN_CELL_RETRIES = 3
"""How often a mutated child that lands in a solved cell (one holding a successful elite) or in a
cell a sibling took is drawn again, each time with a step one cell wider (``MapElites``). The
archive keeps one elite per cell, so such a child can at best raise a fitness; drawn again, it
tries a cell without a success. ``qdtraj run``/``suite`` use it; ``qdtraj study``, the paper's
algorithm, and a run made before this setting existed, use 0 (docs/results/search.md)."""

DEFAULT_POSITION_STEP = 0.01
"""Metres; half-width of the per-axis uniform position noise (one 1 cm cell)."""
DEFAULT_MAX_ROTATION_DEG = 15.0
"""Degrees; the largest rotation a mutation applies to the start orientation."""


def check_sampler(sampler: object) -> str:
    """Returns ``sampler`` if it names one of :data:`SAMPLERS`.

    Raises:
        QDInputError: any other value.
    """
    return check_choice(sampler, SAMPLERS, name="sampler")


def check_orientation(orientation: object) -> str:
    """Returns ``orientation`` if it names a sampling of :data:`ORIENTATIONS`.

    Raises:
        QDInputError: any other value.
    """
    return check_choice(orientation, ORIENTATIONS, name="orientation")
