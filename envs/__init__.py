"""ManiSkill environments of qdtraj_maniskill; importing this package registers them."""

from qdtraj_maniskill.registration import drop_lazy_entry

drop_lazy_entry()  # before the env module below registers the real entry

from .articulation_activation import DEFAULT_SCHEDULE, ArticulationActivationEnv  # noqa: E402
from .schedule import EvaluationSchedule  # noqa: E402

__all__ = ["ArticulationActivationEnv", "DEFAULT_SCHEDULE", "EvaluationSchedule"]
