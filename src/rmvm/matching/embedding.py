"""What matching works on and what it returns: embeddings, match results, centroid fits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False, init=False)
class Embedding:
    """Per-point eigenvector values with point weights: a spectrum, a view or a centroid.

    Attributes
    ----------
    values : numpy.ndarray, shape (n_points, p), float64
        Function values (mass-orthonormal: ``values.T @ diag(mass) @ values ~ I``).
    mass : numpy.ndarray, shape (n_points,), float64
        Point masses summing to about 1 (vertex areas of a unit-area mesh, or ``1/n``).
    order : numpy.ndarray, shape (n_order,), int64
        Farthest-point order of (some of) the rows, as row indices, for subsampling.
    vertices : numpy.ndarray, shape (n_points,), int64
        The source mesh vertex of each row: ``arange(n_points)`` for a full spectrum (the
        default when not given), ``embedding.vertices[idx]`` for a view of rows ``idx``
        (:meth:`rmvm.matching.Matcher.view`), the reference mesh's vertices for a class
        centroid.
    """

    values: np.ndarray
    mass: np.ndarray
    order: np.ndarray
    vertices: np.ndarray

    def __init__(self, values: np.ndarray, mass: np.ndarray, order: np.ndarray,
                 vertices: np.ndarray | None = None) -> None:
        # A hand-written __init__ (not the generated one) so that ``vertices`` may be left
        # out while the attribute is always an array once the object exists.
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "order", order)
        n = int(np.shape(self.values)[0])
        if vertices is None:
            object.__setattr__(self, "vertices", np.arange(n, dtype=np.int64))
        else:
            ids = np.asarray(vertices, dtype=np.int64)
            if ids.shape != (n,):
                raise ValueError(f"vertices has shape {ids.shape}, expected ({n},): one "
                                 "vertex id per row")
            object.__setattr__(self, "vertices", ids)

    @property
    def n_points(self) -> int:
        """Number of rows."""
        return int(self.values.shape[0])

    def stiefel(self) -> np.ndarray:
        """``diag(sqrt(mass)) @ values``, shape (n_points, p)."""
        return np.sqrt(self.mass)[:, None] * self.values


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Outcome of aligning a query embedding to a target embedding.

    Attributes
    ----------
    rotation : numpy.ndarray, shape (p, p)
        Orthogonal ``R`` in the convention ``W = X_* R X_0^T``.
    query_rows, target_rows : numpy.ndarray, shape (n_matched,), int64
        Matched pairs, as row indices of the two embeddings given to
        :meth:`rmvm.matching.Matcher.match` (views, not the original meshes, for the sampled
        strategies; ``view.vertices[rows]`` are the mesh vertices).
    d2 : float
        Normalised squared distance ``>= 0``.
    n_iter : int
        Alternations performed.
    converged : bool
        Whether the assignment stopped changing within ``max_iter``.
    """

    rotation: np.ndarray
    query_rows: np.ndarray
    target_rows: np.ndarray
    d2: float
    n_iter: int
    converged: bool


@dataclass(frozen=True, eq=False)
class CentroidFit:
    """Outcome of learning a class centroid from the views of its meshes.

    Attributes
    ----------
    centroid : Embedding
        The eigenvector centroid ``Phi_0`` on the reference mesh's view rows
        (``centroid.vertices`` are that mesh's vertices).
    distances : numpy.ndarray, shape (n_meshes,)
        Squared distance ``d^2`` of every mesh to the centroid (the training distances).
    n_iter : int
        Centroid/rotation alternations performed.
    converged : bool
        Whether the alternation stopped by its criterion within ``max_iter``: the centroid
        stopped moving, or the assignments cycle
        (:func:`rmvm.matching.base.fit_centroid_by_matching`).
    rotations : tuple of numpy.ndarray, each shape (p, p)
        Each mesh's rotation into the centroid's frame (``W = X_i R_i X_0^T``), in the
        order of the views.
    """

    centroid: Embedding
    distances: np.ndarray
    n_iter: int
    converged: bool
    rotations: tuple[np.ndarray, ...]
