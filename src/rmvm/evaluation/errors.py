"""Errors of an evaluation run that the caller can act on (bad arguments, unusable data)."""

from __future__ import annotations

from rmvm._errors import RMVMError

__all__ = ["AugmentationError", "EvaluationError"]


class EvaluationError(RMVMError, ValueError):
    """An evaluation that cannot run as asked: a bad transform spec, too few meshes for the
    protocol, a failed mesh under ``strict``, no usable mesh."""


class AugmentationError(EvaluationError):
    """Augmentation copies that cannot be made or used.

    Attributes
    ----------
    reason : {"eigen_model", "transform"}
        What is wrong: an RMVM method whose eigenvalue model is not ``"mixture"`` (the
        only one that uses copies), or an unknown transformation name.
    """

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason
