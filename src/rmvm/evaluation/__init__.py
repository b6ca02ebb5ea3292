"""Evaluation protocols and metrics (docs/method.md §5).

:func:`run_evaluation` / :func:`run_cross_collection` are what ``rmvm evaluate`` runs, and
:func:`write_run_report` its report.
"""

from rmvm.evaluation.augment import Augmentation
from rmvm.evaluation.errors import AugmentationError, EvaluationError
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import EvaluationResult, evaluate, kfold_splits
from rmvm.evaluation.registry import available_methods, make_method
from rmvm.evaluation.run import EvaluationRun, run_cross_collection, run_evaluation
from rmvm.evaluation.run_report import write_run_report

__all__ = ["Augmentation", "AugmentationError", "EvaluationError", "EvaluationResult",
           "EvaluationRun", "available_methods", "average_precision", "evaluate",
           "kfold_splits", "make_method", "run_cross_collection", "run_evaluation",
           "write_run_report"]
