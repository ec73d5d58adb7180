"""ManiSkill environments of qdtraj_maniskill; importing this package registers them."""

from .articulation_activation import ArticulationActivationEnv, DEFAULT_SCHEDULE
from .schedule import EvaluationSchedule

__all__ = ["ArticulationActivationEnv", "DEFAULT_SCHEDULE", "EvaluationSchedule"]
