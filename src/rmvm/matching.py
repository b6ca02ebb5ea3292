"""Correspondence-free alignment of two spectral embeddings (METHOD.md section 4).

Given a query embedding ``X_*`` and a target ``X_0`` (rows: points, columns: the ``p``
eigenvectors, as points of the Stiefel manifold), alternate

1. ``W = X_* R X_0^T``;
2. ``P`` = the (partial) permutation maximising ``Tr(W^T P)``, a linear assignment (solved
   on ``-|f_* R - f_0|^2`` of the function values, which gives the same permutation when
   the problem is square and stays unbiased when it is rectangular: see :func:`affinity`);
3. ``R`` = the orthogonal Procrustes solution: ``svd(X_*^T P X_0) = U L V^T``, ``R = U V^T``;

until the assignment stops changing. The squared distance is
``d^2 = 2p - 2 Tr(R^T X_*^T P X_0) / sum_matched sqrt(w_* w_0)``: the normaliser makes a perfect
match give 0 whatever the two point counts and weights (for equal uniform weights it is 1;
for ``m`` and ``n`` uniform points it is the ``sqrt(max/min)`` correction of entries that
scale like ``1/sqrt(n)``).

Strategies differ only in which rows take part (:meth:`Matcher.view`) and how the assignment
is solved (:meth:`Matcher.assign`): ``exact`` uses every vertex with its area weight (dense
Hungarian/Jonker-Volgenant, ``O(n^3)``: the reference), ``sampled`` uses a fixed
farthest-point sample of ``n_samples`` vertices per mesh with equal weights ``1/n_samples``.
``refined`` (the default) starts like ``sampled`` and then refines the rotation on a larger
farthest-point sample (``n_refine`` points) by iterative closest points in the rotated
spectral embedding, both directions (:func:`refine_rotation`): no assignment problem is
solved there, so the cost is ``O(n_refine^2 p)`` per iteration in blocks of rows (linear
memory); its ``d^2`` is the sampled assignment's at the refined rotation.

A rotation induces a pointwise map at any resolution: every query vertex goes to its nearest
target vertex in the aligned embedding (:func:`point_map`, the usual functional-map to
point-map conversion); :func:`upsample_map` refines that map with more eigenvectors than the
matching used (ZoomOut).

The start ``R_0`` is a diagonal of signs chosen without correspondence: column ``k`` of the
query is flipped when the quantile function of ``-phi_k`` is closer to the target's than that
of ``phi_k`` (sign ambiguity of eigenvectors, METHOD.md section 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

#: Quantile levels used to compare eigenvector value distributions.
_QUANTILES = np.linspace(0.01, 0.99, 99)
#: Points (farthest-point prefix) and eigenvectors of the coarse sign search.
COARSE_POINTS = 64
COARSE_EIGS = 6
#: Number of least-certain signs among the coarse eigenvectors searched exhaustively.
SIGN_SEARCH = 4


@dataclass(frozen=True, eq=False)
class Embedding:
    """Per-point eigenvector values with point weights: a spectrum or a class centroid.

    Attributes
    ----------
    values : numpy.ndarray, shape (n_points, p), float64
        Function values (mass-orthonormal: ``values.T @ diag(weights) @ values ~ I``).
    weights : numpy.ndarray, shape (n_points,), float64
        Point weights summing to about 1 (vertex areas of a unit-area mesh, or ``1/n``).
    order : numpy.ndarray, shape (n_order,), int64
        Farthest-point order of (some of) the rows, for subsampling.
    """

    values: np.ndarray
    weights: np.ndarray
    order: np.ndarray

    @property
    def n_points(self) -> int:
        """Number of rows."""
        return int(self.values.shape[0])

    def stiefel(self) -> np.ndarray:
        """``diag(sqrt(weights)) @ values``, shape (n_points, p)."""
        return np.sqrt(self.weights)[:, None] * self.values


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Outcome of aligning a query embedding to a target embedding.

    Attributes
    ----------
    rotation : numpy.ndarray, shape (p, p)
        Orthogonal ``R`` in the convention ``W = X_* R X_0^T``.
    query_rows, target_rows : numpy.ndarray, shape (n_matched,), int64
        Matched pairs, as row indices of the two embeddings given to :meth:`Matcher.match`
        (views, not the original meshes, for the sampled strategy).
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


class Matcher:
    """Base matching strategy: alternating assignment and Procrustes on full embeddings.

    Subclasses choose the rows that take part (:meth:`view`) and the assignment solver
    (:meth:`assign`). Instances are stateless and cheap; parameters are plain attributes.

    Parameters
    ----------
    max_iter : int
        Maximum number of assignment/Procrustes alternations.
    """

    name = "exact"
    #: Whether the pairs of :meth:`match` cover every vertex (no separate full-resolution
    #: map is needed to evaluate the correspondence).
    full_resolution = True

    def __init__(self, max_iter: int = 5) -> None:
        self.max_iter = int(max_iter)

    def params(self) -> dict:
        """Parameters that define the strategy (JSON-serialisable)."""
        return {"max_iter": self.max_iter}

    def view(self, embedding: Embedding) -> Embedding:
        """The rows that take part in matching; the base strategy uses all of them."""
        return embedding

    def assign(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the assignment maximising ``sum W[rows, cols]``.

        Parameters
        ----------
        w : numpy.ndarray, shape (m, n)
            Affinities (:func:`affinity`); rectangular allowed (``min(m, n)`` pairs).
        """
        rows, cols = linear_sum_assignment(w, maximize=True)
        return rows.astype(np.int64), cols.astype(np.int64)

    def match(self, query: Embedding, target: Embedding,
              init: np.ndarray | None = None) -> MatchResult:
        """Align ``query`` to ``target``; both should come from :meth:`view`.

        Parameters
        ----------
        query, target : Embedding
            With the same number of columns ``p``; rows in farthest-point order first
            (``order``) are used by the coarse start.
        init : numpy.ndarray, shape (p, p), optional
            Starting rotation (e.g. the previous one, when the target moved a little);
            skips the coarse start.

        Returns
        -------
        MatchResult
        """
        p = query.values.shape[1]
        if target.values.shape[1] != p:
            raise ValueError(
                f"embeddings have {p} and {target.values.shape[1]} eigenvectors; they must agree"
            )
        fq, ft = query.values, target.values
        if init is None:
            rot, rows, cols = self._start(query, target)
        else:
            rot = np.asarray(init, dtype=np.float64)
            rows, cols = self.assign(affinity(fq @ rot, ft))
        xq, xt = query.stiefel(), target.stiefel()
        converged, n_iter = False, 0
        for n_iter in range(1, self.max_iter + 1):
            rot = procrustes(xq[rows].T @ xt[cols])
            new_rows, new_cols = self.assign(affinity(fq @ rot, ft))
            same = np.array_equal(new_rows, rows) and np.array_equal(new_cols, cols)
            rows, cols = new_rows, new_cols
            if same:
                converged = True
                break
        rot = procrustes(xq[rows].T @ xt[cols])
        d2 = matched_distance(xq[rows], xt[cols], rot,
                              np.sqrt(query.weights[rows] * target.weights[cols]).sum())
        return MatchResult(rot, rows, cols, d2, n_iter, converged)

    def _start(self, query: Embedding, target: Embedding
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Correspondence-free start: coarse sign search, then eigenvectors added in steps.

        1. On the first :data:`COARSE_POINTS` points of each farthest-point order and the
           first :data:`COARSE_EIGS` eigenvectors, try every sign pattern of the
           :data:`SIGN_SEARCH` columns whose value distributions decide their sign least
           clearly (the others take the sign of :func:`initial_signs`), a few alternations
           each, and keep the one of best assignment objective.
        2. Extend the rotation to more eigenvectors in steps, each time by Procrustes on
           the current assignment over all points (a new column's sign and mixing then
           follow from the correspondence found so far), and re-assign.

        Returns the rotation and the assignment (rows, cols) it gives on all points.
        """
        p = query.values.shape[1]
        fq, ft = query.values, target.values
        k0 = min(COARSE_EIGS, p)
        cq = query.order[:COARSE_POINTS]
        ct = target.order[:COARSE_POINTS]
        signs, confidence = initial_signs(query, target, confidence=True)
        doubtful = np.argsort(confidence[:k0])[: min(SIGN_SEARCH, k0)]
        best = (-np.inf, None)
        for pattern in range(2 ** doubtful.size):
            trial = signs[:k0].copy()
            for bit, col in enumerate(doubtful):
                if pattern >> bit & 1:
                    trial[col] = -trial[col]
            rot = np.diag(trial)
            for _ in range(3):
                r, c = self.assign(affinity(fq[cq, :k0] @ rot, ft[ct, :k0]))
                rot = procrustes(fq[cq[r], :k0].T @ ft[ct[c], :k0])
            objective = affinity(fq[cq[r], :k0] @ rot, ft[ct[c], :k0]).trace()
            if objective > best[0]:
                best = (objective, rot)
        rot = best[1]
        rows, cols = self.assign(affinity(fq[:, :k0] @ rot, ft[:, :k0]))
        xq, xt = query.stiefel(), target.stiefel()
        for k in _steps(k0, p)[1:]:
            rot = procrustes(xq[rows, :k].T @ xt[cols, :k])
            rows, cols = self.assign(affinity(fq[:, :k] @ rot, ft[:, :k]))
        if rot.shape[0] < p:
            rot = procrustes(xq[rows].T @ xt[cols])
        return rot, rows, cols


class SampledMatcher(Matcher):
    """Exact assignment on a fixed farthest-point sample of each embedding.

    Each mesh (or centroid) contributes its first ``n_samples`` points in farthest-point
    order, each with weight ``1 / n_samples``, the sampled values re-orthonormalised in that
    weighting (:func:`orthonormalize`) so that the view is a point of the Stiefel manifold
    and ``d^2`` stays in ``[0, 4p]``; the assignment is then a dense
    ``n_samples x n_samples`` problem (about 10 ms at 300). The sample is fixed per mesh, so
    repeated matchings of the same pair agree.

    Parameters
    ----------
    n_samples : int
        Points per mesh (default 300).
    max_iter : int
        Maximum number of alternations.
    """

    name = "sampled"
    full_resolution = False

    def __init__(self, n_samples: int = 300, max_iter: int = 5) -> None:
        super().__init__(max_iter=max_iter)
        if n_samples < 2:
            raise ValueError(f"n_samples must be at least 2, got {n_samples}")
        self.n_samples = int(n_samples)

    def params(self) -> dict:
        return {"max_iter": self.max_iter, "n_samples": self.n_samples}

    def view(self, embedding: Embedding) -> Embedding:
        idx = embedding.order[: self.n_samples]
        k = idx.shape[0]
        weights = np.full(k, 1.0 / k)
        return Embedding(
            values=orthonormalize(embedding.values[idx], weights),
            weights=weights,
            order=np.arange(k, dtype=np.int64),
        )


class RefinedMatcher(SampledMatcher):
    """The sampled matching, then closest-point refinement on a larger sample.

    The view is the first ``n_refine`` points of the farthest-point order with equal
    weights and the eigenvector values as they are (not re-orthonormalised, unlike
    :class:`SampledMatcher`), so the rotation found is in the basis of the full-resolution
    eigenvectors and applies to every vertex (:func:`point_map`). Matching

    1. runs the sampled strategy (its view: the first ``n_samples`` rows,
       re-orthonormalised; the correspondence-free start and its alternations), unless a
       starting rotation is given;
    2. refines the rotation on all ``n_refine`` rows by :func:`refine_rotation` (symmetric
       nearest neighbours and Procrustes, ``refine_iter`` iterations at most);
    3. reports the pull-back pairs at the final rotation: every target row with its nearest
       query row (``target_rows = arange(n_target)``; query rows may repeat), and the
       ``d^2`` of the sampled strategy's assignment at that rotation: one exact assignment
       between the two ``n_samples``-point views (re-orthonormalised), no further
       alternation, ``d^2 = 2p - 2 Tr(R^T X_*^T P X_0)`` as in :class:`SampledMatcher`. So
       ``d^2`` has the sampled strategy's scale and comes from a bijection: the residual
       over the nearest-neighbour pairs, which are not one, separated faust_5k classes
       worse (eigenvector-only mAP 56.1 against 61.7, benchmarks/RESULTS.md).

    A class centroid is not accumulated over these pull-back pairs (it keeps drifting):
    :func:`rmvm.model.fit_class_model` learns it by the sampled strategy and one
    nearest-neighbour pass.

    Parameters
    ----------
    n_samples : int
        Points of the assignment problem of the start (default 300).
    n_refine : int
        Points of the refinement (default 1000; capped by the stored farthest-point order,
        :data:`rmvm.spectrum.DEFAULT_SAMPLE_SIZE`).
    refine_iter : int
        Maximum closest-point iterations (default 10).
    max_iter : int
        Maximum alternations of the start.
    """

    name = "refined"

    def __init__(self, n_samples: int = 300, n_refine: int = 1000, refine_iter: int = 10,
                 max_iter: int = 5) -> None:
        super().__init__(n_samples=n_samples, max_iter=max_iter)
        if n_refine < n_samples:
            raise ValueError(f"n_refine ({n_refine}) must be at least n_samples ({n_samples})")
        if refine_iter < 0:
            raise ValueError(f"refine_iter must be non-negative, got {refine_iter}")
        self.n_refine = int(n_refine)
        self.refine_iter = int(refine_iter)

    def params(self) -> dict:
        return {**super().params(), "n_refine": self.n_refine, "refine_iter": self.refine_iter}

    def view(self, embedding: Embedding) -> Embedding:
        idx = embedding.order[: self.n_refine]
        k = idx.shape[0]
        return Embedding(embedding.values[idx], np.full(k, 1.0 / k),
                         np.arange(k, dtype=np.int64))

    def match(self, query: Embedding, target: Embedding,
              init: np.ndarray | None = None) -> MatchResult:
        """Align two :meth:`view` embeddings (see the class docstring)."""
        # The sampled strategy's views of these views are its views of the meshes.
        sq, st = super().view(query), super().view(target)
        if init is None:
            # The sampled strategy's rotation, then refined in the basis of the plain
            # eigenvector values.
            start = super().match(sq, st)
            rot, n_iter, converged = start.rotation, start.n_iter, start.converged
        else:
            if target.values.shape[1] != query.values.shape[1]:
                raise ValueError(f"embeddings have {query.values.shape[1]} and "
                                 f"{target.values.shape[1]} eigenvectors; they must agree")
            rot, n_iter, converged = np.asarray(init, dtype=np.float64), 0, True
        rot = refine_rotation(query, target, rot, max_iter=self.refine_iter)
        rows = point_map(target.values, query.values @ rot)
        cols = np.arange(target.n_points, dtype=np.int64)
        r, c = self.assign(affinity(sq.values @ rot, st.values))
        d2 = matched_distance(sq.stiefel()[r], st.stiefel()[c], rot,
                              np.sqrt(sq.weights[r] * st.weights[c]).sum())
        return MatchResult(rot, rows, cols, d2, n_iter, converged)


#: Every matching strategy, by name (classifier, CLI ``--matching``, :func:`make_matcher`).
MATCHERS: dict[str, type[Matcher]] = {"exact": Matcher, "sampled": SampledMatcher,
                                      "refined": RefinedMatcher}


def make_matcher(name: str = "refined", **params: object) -> Matcher:
    """Instantiate a registered matching strategy.

    Raises
    ------
    ValueError
        For an unknown name or a parameter the strategy does not take.
    """
    if name not in MATCHERS:
        raise ValueError(f"unknown matching strategy {name!r}; choose from "
                         f"{sorted(MATCHERS)}")
    try:
        return MATCHERS[name](**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for matching strategy {name!r}: {exc}") from None


#: Rows per block of :func:`point_map` (a block of distances is ``_NN_BLOCK x n`` floats).
_NN_BLOCK = 256


def point_map(fq: np.ndarray, ft: np.ndarray) -> np.ndarray:
    """Nearest row of ``ft`` for every row of ``fq`` (Euclidean), exact, in linear memory.

    Brute force in blocks of :data:`_NN_BLOCK` rows (BLAS products): in ``p = 20``
    dimensions a k-d tree prunes little (benchmarks/SPEED.md), and the memory is
    ``O((m + n) p + _NN_BLOCK n)``. Ties go to the lowest index.

    Parameters
    ----------
    fq : numpy.ndarray, shape (m, p)
        Query points (e.g. query eigenvector values already rotated, ``F_* R``).
    ft : numpy.ndarray, shape (n, p)

    Returns
    -------
    numpy.ndarray, shape (m,), int64
        Row of ``ft`` nearest to each row of ``fq``.
    """
    fq = np.asarray(fq, dtype=np.float64)
    ft = np.asarray(ft, dtype=np.float64)
    if fq.ndim != 2 or ft.ndim != 2 or fq.shape[1] != ft.shape[1]:
        raise ValueError(f"point_map needs two (rows, p) arrays with the same p; got "
                         f"{fq.shape} and {ft.shape}")
    if ft.shape[0] == 0:
        raise ValueError("point_map needs at least one target row")
    norms = np.einsum("ij,ij->i", ft, ft)
    out = np.empty(fq.shape[0], dtype=np.int64)
    # One buffer for every block: a fresh 2 MB temporary per block is often a fresh mmap
    # (glibc's threshold), whose page faults doubled the cost of ``refined`` matching in
    # a process that had not allocated much before (measured: 1.9 s against 1.2 s to fit
    # a faust_5k class).
    buffer = np.empty((min(_NN_BLOCK, fq.shape[0]), ft.shape[0]))
    for start in range(0, fq.shape[0], _NN_BLOCK):
        rows = fq[start:start + _NN_BLOCK]
        block = np.matmul(rows, ft.T, out=buffer[: rows.shape[0]])
        block *= -2.0
        block += norms[None, :]
        out[start:start + _NN_BLOCK] = block.argmin(axis=1)
    return out


def refine_rotation(query: Embedding, target: Embedding, rotation: np.ndarray, *,
                    max_iter: int = 10) -> np.ndarray:
    """Iterative closest points in the spectral embedding, both directions.

    Each iteration maps every query row to its nearest target row and every target row to
    its nearest query row at the current rotation (:func:`point_map` on ``F_* R`` and
    ``F_0``), then solves Procrustes on the union of the two pair sets in Stiefel rows:
    ``R = polar(X_*[i]^T X_0[j] + ...)``. It stops when the rotation stops changing
    (``1e-10``) or after ``max_iter`` iterations. Using both directions keeps one side
    from collapsing onto a few points of the other (a one-sided closest-point map is not a
    bijection).

    Parameters
    ----------
    query, target : Embedding
        With the same ``p``; any point counts and weights.
    rotation : numpy.ndarray, shape (p, p)
        Start, in the convention ``W = X_* R X_0^T``.
    max_iter : int

    Returns
    -------
    numpy.ndarray, shape (p, p)
        The refined orthogonal rotation.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    fq, ft = query.values, target.values
    xq, xt = query.stiefel(), target.stiefel()
    for _ in range(max_iter):
        moved = fq @ rot
        to_target = point_map(moved, ft)
        to_query = point_map(ft, moved)
        new = procrustes(xq.T @ xt[to_target] + xq[to_query].T @ xt)
        done = bool(np.abs(new - rot).max() < 1e-10)
        rot = new
        if done:
            break
    return rot


def upsample_map(query: Embedding, target: Embedding, rotation: np.ndarray, *,
                 step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Spectral upsampling of the map a rotation induces (ZoomOut, Melzi et al. 2019).

    Starting from the nearest-neighbour map at ``rotation`` on the first ``k = p`` columns,
    repeat with ``k`` grown by ``step`` up to all ``K`` columns of the embeddings: the
    orthogonal ``k x k`` map that best carries the query's first ``k`` eigenvectors onto
    the target's through the current point map (Procrustes, weighted by the query's point
    weights: ``C = polar(F_*^T W F_0[T])``), then the nearest-neighbour map at ``C``
    (:func:`point_map`). Each step costs one nearest-neighbour search; memory is linear.
    The map only refines within the basin it starts in: a left/right mirrored start stays
    mirrored.

    Parameters
    ----------
    query, target : Embedding
        Full-resolution embeddings with ``K >= p`` columns each (spectra computed with
        more eigenpairs than the matching used).
    rotation : numpy.ndarray, shape (p, p)
        The matching's rotation on the first ``p`` columns (``W = X_* R X_0^T``).
    step : int
        Columns added per step.

    Returns
    -------
    rotation : numpy.ndarray, shape (K, K)
        The last orthogonal map.
    mapping : numpy.ndarray, shape (n_query,), int64
        Target row of every query row.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    p, big = rot.shape[0], query.values.shape[1]
    if target.values.shape[1] != big or big < p:
        raise ValueError(f"upsample_map needs embeddings with the same K >= p = {p} columns; "
                         f"got {big} and {target.values.shape[1]}")
    if step < 1:
        raise ValueError(f"step must be at least 1, got {step}")
    fq, ft, w = query.values, target.values, query.weights
    mapping = point_map(fq[:, :p] @ rot, ft[:, :p])
    k = p
    while k < big:
        k = min(big, k + step)
        rot = procrustes(fq[:, :k].T @ (w[:, None] * ft[mapping, :k]))
        mapping = point_map(fq[:, :k] @ rot, ft[:, :k])
    return rot, mapping


def affinity(fq: np.ndarray, ft: np.ndarray) -> np.ndarray:
    """``-|fq_i - ft_j|^2`` for every pair of rows: the assignment's objective.

    For a square assignment this ranks permutations exactly as ``Tr(W^T P)`` does (the
    squared norms add the same constant to every permutation); for a rectangular one it
    does not favour rows of large norm, which the plain inner product would. Computed on
    function values (not Stiefel rows), so point counts and weights do not bias it.

    Parameters
    ----------
    fq : numpy.ndarray, shape (m, p)
        Query values, already rotated.
    ft : numpy.ndarray, shape (n, p)

    Returns
    -------
    numpy.ndarray, shape (m, n)
    """
    out = fq @ ft.T
    out *= 2.0
    out -= np.einsum("ij,ij->i", fq, fq)[:, None]
    out -= np.einsum("ij,ij->i", ft, ft)[None, :]
    return out


def orthonormalize(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The nearest ``F'`` to ``F`` with ``F'^T diag(w) F' = I``: ``F' = F G^{-1/2}``.

    ``G = F^T diag(w) F`` is the Gram matrix of the sampled functions; the symmetric
    inverse square root changes each column as little as possible (orthogonal polar factor
    of ``diag(sqrt(w)) F``), keeping signs and order.

    Parameters
    ----------
    values : numpy.ndarray, shape (n, p)
    weights : numpy.ndarray, shape (n,)
    """
    x = np.sqrt(weights)[:, None] * values
    u, _, vt = np.linalg.svd(x, full_matrices=False)
    return (u @ vt) / np.sqrt(weights)[:, None]


def procrustes(b: np.ndarray) -> np.ndarray:
    """Orthogonal ``R`` maximising ``Tr(R^T B)``: ``R = U V^T`` for ``B = U L V^T``.

    Parameters
    ----------
    b : numpy.ndarray, shape (p, p)
    """
    u, _, vt = np.linalg.svd(b)
    return u @ vt


def matched_distance(xq: np.ndarray, xt: np.ndarray, rot: np.ndarray, norm: float) -> float:
    """``2p - 2 Tr(R^T xq^T xt) / norm``, clipped at 0.

    Parameters
    ----------
    xq, xt : numpy.ndarray, shape (n_matched, p)
        Matched Stiefel rows, pair by pair.
    rot : numpy.ndarray, shape (p, p)
    norm : float
        The sum of ``sqrt(w_q w_t)`` over the matched pairs (1 for a full, equal-weight match).
    """
    p = xq.shape[1]
    trace = float(np.einsum("ij,ij->", xq @ rot, xt))
    return max(0.0, 2.0 * p - 2.0 * trace / max(norm, 1e-300))


def align_identity(query: Embedding, target: Embedding) -> MatchResult:
    """Alignment of two embeddings in vertex correspondence (row ``i`` matches row ``i``).

    Only the rotation is estimated (one Procrustes step is optimal for a fixed ``P``).
    ``d^2 = 2p - 2 Tr(R^T X_*^T X_0) = ||X_* R - X_0||_F^2``: both Stiefel matrices are
    orthonormal, so no normaliser is needed (the ``sum sqrt(w_* w_0)`` of
    :func:`matched_distance` is for views of different point counts; with the vertex areas
    of two poses of one triangulation it is below 1 and would make test distances smaller
    than the training distances of :func:`rmvm.model.fit_class_model`, which use none).
    """
    if query.n_points != target.n_points:
        raise ValueError("identity alignment needs embeddings with the same number of rows")
    xq, xt = query.stiefel(), target.stiefel()
    rot = procrustes(xq.T @ xt)
    rows = np.arange(query.n_points, dtype=np.int64)
    return MatchResult(rot, rows, rows, matched_distance(xq, xt, rot, 1.0), 1, True)


def initial_signs(query: Embedding, target: Embedding, *, confidence: bool = False
                  ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Correspondence-free sign start: compare each eigenvector's value distribution.

    Column ``k`` of the query is flipped when the quantile function of ``-phi_k`` is
    closer (in L2) to the target's than that of ``phi_k``.

    Returns
    -------
    signs : numpy.ndarray, shape (p,)
        ``+1`` or ``-1`` per column of the query.
    certainty : numpy.ndarray, shape (p,)
        Only with ``confidence=True``: ``|keep - flip| / (keep + flip)`` in ``[0, 1]``,
        near 0 for (nearly) symmetric distributions whose sign the test cannot tell.
    """
    qq = weighted_quantiles(query.values, query.weights, _QUANTILES)
    qt = weighted_quantiles(target.values, target.weights, _QUANTILES)
    flipped = -qq[::-1]
    keep = ((qq - qt) ** 2).sum(axis=0)
    flip = ((flipped - qt) ** 2).sum(axis=0)
    signs = np.where(flip < keep, -1.0, 1.0)
    if not confidence:
        return signs
    return signs, np.abs(keep - flip) / np.maximum(keep + flip, 1e-300)


def _steps(k0: int, p: int) -> list[int]:
    """Eigenvector counts of the progressive start: ``k0``, then about x1.5 up to ``p``."""
    out = [k0]
    while out[-1] < p:
        out.append(min(p, max(out[-1] + 1, int(round(out[-1] * 1.5)))))
    return out


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Column-wise quantiles of weighted samples.

    Parameters
    ----------
    values : numpy.ndarray, shape (n, p)
    weights : numpy.ndarray, shape (n,)
    levels : numpy.ndarray, shape (q,)
        In (0, 1).

    Returns
    -------
    numpy.ndarray, shape (q, p)
    """
    order = np.argsort(values, axis=0)
    sorted_vals = np.take_along_axis(values, order, axis=0)
    cum = np.cumsum(weights[order], axis=0)
    cum = (cum - 0.5 * weights[order]) / cum[-1]
    out = np.empty((levels.shape[0], values.shape[1]))
    for k in range(values.shape[1]):
        out[:, k] = np.interp(levels, cum[:, k], sorted_vals[:, k])
    return out
