"""Evaluation protocols and metrics (docs/method.md §5).

:func:`run_evaluation` / :func:`run_cross_collection` are what ``rmvm evaluate`` runs, and
:func:`write_run_report` its report.

The names below are imported on first use (PEP 562 module ``__getattr__``): importing one
submodule (``rmvm.evaluation.errors``) does not import the classifier and scikit-learn.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

#: Public name -> the submodule that defines it (imported by :func:`__getattr__`).
_LAZY = {
    "Augmentation": "augment", "AugmentationError": "errors", "EvaluationError": "errors",
    "average_precision": "metrics", "EvaluationResult": "protocol", "evaluate": "protocol",
    "kfold_splits": "protocol", "available_methods": "registry", "make_method": "registry",
    "EvaluationRun": "run", "run_cross_collection": "run", "run_evaluation": "run",
    "write_run_report": "run_report",
}


def __getattr__(name: str) -> Any:
    """Import a public name of :data:`_LAZY` on first access (then cached as a global)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rmvm.evaluation' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"rmvm.evaluation.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
