"""
Requirement evaluation: pure functions from sampled ``(t, f, P)`` arrays to results.

The same code scores a live run, a bag and an imported field measurement
(docs/requirements.md). Limits come from the edition files in ``config/requirements/``.
"""

from .results import Result, TestResult
from .settings import EvaluationSettings

__all__ = ['Result', 'TestResult', 'EvaluationSettings']
