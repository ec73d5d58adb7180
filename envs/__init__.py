"""ManiSkill environments of qdtraj_maniskill; importing this package registers them."""

from qdtraj_maniskill.registration import drop_lazy_entry

drop_lazy_entry()

from .articulation_activation import DEFAULT_SCHEDULE, ArticulationActivationEnv
from .schedule import EvaluationSchedule

__all__ = ["ArticulationActivationEnv", "DEFAULT_SCHEDULE", "EvaluationSchedule"]
