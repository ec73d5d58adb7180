"""The interaction modes an evaluation (genotype -> result) runs in, named without loading the env
(``envs/interactions.py`` implements them and adds ``replay``)."""

PAPER_INTERACTIONS = ("adaptive", "where2act", "vatmart")
"""QDTraj's adaptive, object-guided evaluation and the paper's two robot-driven baselines
(Where2Act-AS, VAT-Mart-AS): what the comparison study runs by default."""
PRESS_INTERACTION = "press"
"""The closed gripper pushes the part along its joint's axis (a push button too shallow to pinch)."""
SEARCH_INTERACTIONS = (*PAPER_INTERACTIONS, PRESS_INTERACTION)
"""Every interaction a search evaluates genotypes in; ``ArticulationActivation-v0`` accepts each as
``interaction=``."""
