"""The interaction modes an evaluation (genotype -> result) runs in, named without loading the env
(``envs/interactions.py`` implements them and adds ``replay``)."""

SEARCH_INTERACTIONS = ("adaptive", "where2act", "vatmart")
"""QDTraj's adaptive, object-guided evaluation and the paper's two robot-driven baselines
(Where2Act-AS, VAT-Mart-AS); ``ArticulationActivation-v0`` accepts each as ``interaction=``."""
