"""Batch evaluation of genotypes in simulation."""

from .result import SUCCESS_THRESHOLD, EvaluationResult

__all__ = ["SUCCESS_THRESHOLD", "EvaluationResult"]
