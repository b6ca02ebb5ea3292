"""Augmentation copies: transformed copies of training meshes, as extra training centres.

For partial test meshes the eigenvalue model ``eigen_model="mixture"`` can take cut copies
of every training mesh as further centres of its class
(:meth:`rmvm.classifier.RMVMClassifier.fit`'s ``extra_X``). Copy ``c`` of mesh ``i`` is the
transformation at a strength drawn uniformly in ``1..AUGMENT_LEVELS`` (one seeded draw per
copy and mesh, :func:`augmentation_strengths`), with transform seed ``seed + 1 + c`` (the
transformed *test* copies of an evaluation use ``seed`` itself). ``rmvm evaluate`` and
``rmvm fit`` (``--augment-copies``) and ``experiments/partiality.py`` all draw them here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmvm.batch import BatchResult
from rmvm.evaluation.errors import AugmentationError
from rmvm.mesh import Mesh
from rmvm.spectrum import Spectrum
from rmvm.transforms import MAX_STRENGTH, TransformHook, parse_transform

__all__ = ["AUGMENT_LEVELS", "Augmentation", "AugmentationGroup", "DamageGroup",
           "augment_copies", "augmentation_plan", "augmentation_strengths", "copy_seed",
           "damage_plan"]

logger = logging.getLogger(__name__)

#: Strengths of the copies are drawn in 1..AUGMENT_LEVELS.
AUGMENT_LEVELS: int = MAX_STRENGTH
#: At least this many rows of strengths are drawn, so that the strengths of copy ``c`` do
#: not depend on how many copies are asked for.
_MIN_DRAWS = 32

#: ``compute(paths, mesh_hook)``: the spectra of ``paths`` after ``mesh_hook``.
Compute = Callable[[Sequence[Path], Callable[[Mesh], Mesh]], BatchResult]


@dataclass(frozen=True)
class Augmentation:
    """What an evaluation adds to every training set.

    Attributes
    ----------
    n_copies : int
        Copies per training mesh (0: none).
    transform : str
        A name of :data:`rmvm.transforms.TRANSFORMS`.
    """

    n_copies: int
    transform: str = "partiality"


@dataclass(frozen=True)
class AugmentationGroup:
    """The meshes ``rows`` whose copy ``copy`` is made at ``strength`` with seed ``seed``."""

    copy: int
    strength: int
    seed: int
    rows: np.ndarray


@dataclass(frozen=True)
class DamageGroup:
    """The meshes ``rows`` whose copy ``copy`` is made by transform ``spec`` with ``seed``."""

    copy: int
    spec: str
    seed: int
    rows: np.ndarray


def damage_plan(n_meshes: int, n_copies: int, seed: int = 0, *,
                kinds: Sequence[str] = ("partiality", "holes", "noise", "topology"),
                rows: Sequence[int] | None = None) -> list[DamageGroup]:
    """Copies of mixed damage: copy ``c`` of mesh ``i`` is one transform of ``kinds`` at a
    strength in ``1..AUGMENT_LEVELS``, both drawn by ``default_rng([seed, 11])`` for every
    (copy, mesh), made with seed :func:`copy_seed`.

    Returns
    -------
    list of DamageGroup
        By copy, then kind, then strength; groups without meshes are left out.
    """
    rng = np.random.default_rng([seed, 11])
    size = (max(n_copies, _MIN_DRAWS), n_meshes)
    kind = rng.integers(0, len(kinds), size=size)
    level = rng.integers(1, AUGMENT_LEVELS + 1, size=size)
    chosen = np.arange(n_meshes) if rows is None else np.asarray(rows, dtype=np.int64)
    plan = []
    for c in range(n_copies):
        for j, name in enumerate(kinds):
            for k in range(1, AUGMENT_LEVELS + 1):
                members = chosen[(kind[c, chosen] == j) & (level[c, chosen] == k)]
                if members.size:
                    plan.append(DamageGroup(c, f"{name}:{k}", copy_seed(seed, c), members))
    return plan


def copy_seed(seed: int, copy: int) -> int:
    """Transform seed of copy ``copy`` (``seed + 1 + copy``)."""
    return seed + 1 + copy


def augmentation_strengths(n_meshes: int, n_copies: int, seed: int = 0) -> np.ndarray:
    """Strength of every copy of every mesh, seeded.

    Returns
    -------
    numpy.ndarray of int64, shape (max(n_copies, 32), n_meshes)
        Row ``c`` holds the strengths of copy ``c``, uniform in ``1..AUGMENT_LEVELS``, drawn
        by ``numpy.random.default_rng([seed, 7])``; only the first ``n_copies`` rows are
        used.
    """
    return np.random.default_rng([seed, 7]).integers(
        1, AUGMENT_LEVELS + 1, size=(max(n_copies, _MIN_DRAWS), n_meshes))


def augmentation_plan(n_meshes: int, n_copies: int, seed: int = 0, *,
                      rows: Sequence[int] | None = None,
                      strength: int | None = None) -> list[AugmentationGroup]:
    """The copies to make, grouped by copy and strength (one batch of meshes each).

    Parameters
    ----------
    n_meshes : int
        Size of the collection (the draw covers every mesh, usable or not).
    n_copies : int
    seed : int
    rows : sequence of int, optional
        The meshes that get copies (default: all).
    strength : int, optional
        Every copy at this strength instead of the seeded draw.

    Returns
    -------
    list of AugmentationGroup
        By copy, then by increasing strength; groups without meshes are left out.
    """
    draws = augmentation_strengths(n_meshes, n_copies, seed)
    if strength is not None:
        draws[:] = strength
    chosen = np.arange(n_meshes) if rows is None else np.asarray(rows, dtype=np.int64)
    plan = []
    for c in range(n_copies):
        for k in range(1, AUGMENT_LEVELS + 1):
            members = chosen[draws[c, chosen] == k]
            if members.size:
                plan.append(AugmentationGroup(c, k, copy_seed(seed, c), members))
    return plan


def augment_copies(paths: Sequence[Path], ok: Sequence[int], *, n_copies: int,
                   compute: Compute, transform: str = "partiality", seed: int = 0
                   ) -> dict[str, list[Spectrum]]:
    """Transformed copies of the usable meshes, by mesh path (see the module docstring).

    Parameters
    ----------
    paths : sequence of Path
        Every mesh of the collection.
    ok : sequence of int
        Indices of the usable meshes: they get copies.
    n_copies : int
    compute : callable
        ``compute(paths, mesh_hook) -> BatchResult``: the spectra (e.g. through a cache); a
        copy that fails is left out.
    transform : str
    seed : int

    Returns
    -------
    dict of str to list of Spectrum
        ``str(path)`` of every usable mesh -> its copies (the form
        :class:`rmvm.evaluation.methods.RMVMMethod` takes as ``augment``).

    Raises
    ------
    AugmentationError
        For an unknown transformation name (before any work).
    """
    try:
        parse_transform(f"{transform}:1")  # an unknown name fails before any work
    except ValueError as exc:
        raise AugmentationError(str(exc), reason="transform") from None
    copies: dict[str, list[Spectrum]] = {str(paths[i]): [] for i in ok}
    for group in augmentation_plan(len(paths), n_copies, seed, rows=ok):
        hook = TransformHook(f"{transform}:{group.strength}", group.seed)
        batch = compute([paths[i] for i in group.rows], hook)
        for i, spectrum in zip(group.rows, batch.spectra, strict=True):
            if spectrum is not None:
                copies[str(paths[i])].append(spectrum)
    logger.info("%d augmentation copies of %d meshes", sum(map(len, copies.values())),
                len(copies))
    return copies
