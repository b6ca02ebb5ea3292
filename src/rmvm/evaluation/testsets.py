"""Spectra of an evaluation's meshes: the clean collection and its transformed test sets.

:func:`compute_batch` is the one place where an evaluation's spectrum settings reach
:func:`rmvm.batch.compute_spectra`. A transformed test set holds, for every usable mesh of
the collection, the spectrum of its copy under one transformation spec (``None`` where the
copy failed), made with the evaluation's seed (:func:`rmvm.transforms.
apply_transform`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

from rmvm.batch import BatchResult, compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.evaluation.errors import EvaluationError
from rmvm.mesh import Mesh
from rmvm.parallel import Backend
from rmvm.spectrum import SpectrumSettings
from rmvm.transforms import TransformHook, canonical_spec

__all__ = ["BatchCheck", "check_batch", "compute_batch", "failure_rows",
           "transformed_test_sets"]

logger = logging.getLogger(__name__)

#: ``check(batch, paths, allow_empty)``: report a batch's failures, raise to stop the run.
BatchCheck = Callable[[BatchResult, Sequence[Path], bool], None]


def compute_batch(paths: Sequence[Path], settings: SpectrumSettings, *,
                  cache: SpectrumCache | None = None,
                  backend: Backend | None = None, progress: bool = False,
                  mesh_hook: Callable[[Mesh], Mesh] | None = None) -> BatchResult:
    """Spectra of ``paths`` with the spectrum ``settings`` of an evaluation.

    Parameters
    ----------
    paths : sequence of Path
    settings : SpectrumSettings
    cache, backend, progress, mesh_hook
        As :func:`rmvm.batch.compute_spectra` takes them. The progress bar is labelled
        ``spectra``, or ``spectra [SPEC]`` when ``mesh_hook`` is a
        :class:`~rmvm.transforms.TransformHook`, so that each test set's bar says which
        set it computes.

    Returns
    -------
    BatchResult
    """
    desc = (f"spectra [{canonical_spec(mesh_hook.spec)}]"
            if isinstance(mesh_hook, TransformHook) else "spectra")
    return compute_spectra(paths, settings, cache=cache, progress=progress, mesh_hook=mesh_hook,
                           backend=backend, desc=desc)


def failure_rows(batch: BatchResult, paths: Sequence[Path]) -> list[dict]:
    """``{"path", "reason"}`` of every failed mesh of ``batch``, in input order."""
    return [{"path": str(paths[i]), "reason": msg} for i, msg in sorted(batch.failures.items())]


def check_batch(batch: BatchResult, paths: Sequence[Path], allow_empty: bool = False, *,
                strict: bool = False) -> None:
    """The default :data:`BatchCheck`: log every failed mesh as a warning.

    Raises
    ------
    EvaluationError
        With ``strict``, when a mesh failed; and when none succeeded (unless
        ``allow_empty``).
    """
    for i in sorted(batch.failures):
        logger.warning("failed: %s", batch.failures[i])
    if batch.failures and strict:
        raise EvaluationError(f"{len(batch.failures)} of {len(paths)} meshes failed (strict)")
    if not batch.ok and not allow_empty:
        raise EvaluationError("no mesh could be used")


def transformed_test_sets(paths: Sequence[Path], specs: Sequence[str], *, seed: int,
                          compute: Callable[[Sequence[Path], Callable[[Mesh], Mesh]],
                                            BatchResult]
                          ) -> list[tuple[str, BatchResult]]:
    """The batch of the transformed copies of ``paths`` for each canonical spec.

    Parameters
    ----------
    paths : sequence of Path
        The usable meshes of the collection.
    specs : sequence of str
        Canonical ``"name:strength"`` specs (:func:`rmvm.transforms.
        transform_specs`).
    seed : int
        Transform seed of every copy.
    compute : callable
        ``compute(paths, mesh_hook) -> BatchResult``.
    """
    return [(spec, compute(paths, TransformHook(spec, seed))) for spec in specs]
