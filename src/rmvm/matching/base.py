"""The matching-strategy interface, and the alternating algorithm the strategies share.

:class:`Matcher` is what the model, the classifier and the evaluation use: a strategy says
which rows of an embedding take part (:meth:`Matcher.view`), how two views are aligned
(:meth:`Matcher.match`) and how a class centroid is learnt from the views of its meshes
(:meth:`Matcher.fit_centroid`).

The shared pieces (docs/method.md §4), used by the ``exact`` and ``sampled`` strategies
as they are and by ``refined`` through its sampled start:

- :func:`alternate`: from a start, alternate the assignment ``P`` maximising
  ``Tr(W^T P)`` (on the affinities of :func:`rmvm.matching.affinity`) and the Procrustes
  rotation, until the assignment stops changing;
- :func:`correspondence_free_start`: the start without correspondence (coarse sign search,
  then eigenvectors added in steps);
- :func:`fit_centroid_by_matching`: the centroid iteration, every mesh matched to the
  current centroid and the matched rows averaged.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import threading
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Sequence

import numpy as np

from rmvm.matching.embedding import CentroidFit, Embedding, MatchResult
from rmvm.matching.linalg import (
    affinity,
    initial_signs,
    matched_distance,
    polar_with_norm,
    procrustes,
)

logger = logging.getLogger(__name__)

#: Points (farthest-point prefix) and eigenvectors of the coarse sign search.
COARSE_POINTS = 64
COARSE_EIGS = 6
#: Number of least-certain signs among the coarse eigenvectors searched exhaustively.
SIGN_SEARCH = 4

#: An assignment solver: affinities (m, n) -> matched (rows, cols), int64.
Assign = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

#: Matchings :func:`first_match` keeps per process (the least recently used go first;
#: a few MB for the sampled views, up to about 80 MB for full-resolution 5k-vertex ones).
FIRST_MATCHES_KEPT = 1024


class Matcher(ABC):
    """A matching strategy: which rows take part, how two views align, how a centroid is learnt.

    Instances are stateless and cheap; their parameters are plain attributes named as the
    arguments of ``__init__`` (:meth:`parameter_names`), which is how the classifier and
    :func:`rmvm.matching.make_matcher` know what to pass.

    Attributes
    ----------
    name : str
        Registry name (:data:`rmvm.matching.MATCHERS`).
    full_resolution : bool
        Whether the pairs of :meth:`match` cover every vertex (no separate full-resolution
        map is needed to evaluate the correspondence).
    """

    name: str = ""
    full_resolution: bool = False

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        """The parameters ``__init__`` declares, in order (those :meth:`params` reports)."""
        sig = inspect.signature(cls.__init__)
        return tuple(n for n, p in sig.parameters.items() if n != "self"
                     and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))

    @abstractmethod
    def params(self) -> dict:
        """Parameters that define the strategy (JSON-serialisable)."""

    @abstractmethod
    def view(self, embedding: Embedding) -> Embedding:
        """The rows of ``embedding`` that take part in matching.

        Parameters
        ----------
        embedding : Embedding
            A full spectrum's embedding (:func:`rmvm.model.embedding_of`) or a centroid.

        Returns
        -------
        Embedding
            Its ``vertices`` are ``embedding.vertices`` of the rows kept.
        """

    @abstractmethod
    def match(self, query: Embedding, target: Embedding,
              init: np.ndarray | None = None) -> MatchResult:
        """Align ``query`` to ``target``; both should come from :meth:`view`.

        Parameters
        ----------
        query, target : Embedding
            With the same number of columns ``p``.
        init : numpy.ndarray, shape (p, p), optional
            Starting rotation (e.g. the previous one, when the target moved a little);
            skips the correspondence-free start.

        Returns
        -------
        MatchResult
        """

    def distance(self, query: Embedding, target: Embedding) -> float:
        """``match(query, target).d2``; a strategy may skip the pairs it then does not need.

        Parameters
        ----------
        query, target : Embedding
            As :meth:`match`.

        Returns
        -------
        float
            The ``d^2`` of :meth:`match`, to the bit.
        """
        return self.match(query, target).d2

    @abstractmethod
    def fit_centroid(self, views: Sequence[Embedding], ref: int, *, max_iter: int,
                     tol: float) -> CentroidFit:
        """Learn a class centroid from the views of its meshes (not in correspondence).

        Parameters
        ----------
        views : sequence of Embedding, length n_meshes
            ``self.view`` of each mesh's embedding, all with the same ``p``.
        ref : int
            The reference mesh, whose view rows the centroid starts from and lives on.
        max_iter, tol : int, float
            Alternation cap, and the change of the centroid (Frobenius norm) or the
            relative gain of its objective that stops it (:func:`fit_centroid_by_matching`).

        Returns
        -------
        CentroidFit
        """

    def assign(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the assignment maximising ``sum W[rows, cols]``.

        Dense Hungarian/Jonker-Volgenant (``scipy.optimize.linear_sum_assignment``).

        Parameters
        ----------
        w : numpy.ndarray, shape (m, n)
            Affinities (:func:`rmvm.matching.affinity`); rectangular allowed
            (``min(m, n)`` pairs).

        Returns
        -------
        rows, cols : numpy.ndarray, shape (min(m, n),), int64
        """
        from scipy.optimize import linear_sum_assignment  # here: slow to import

        rows, cols = linear_sum_assignment(w, maximize=True)
        return rows.astype(np.int64), cols.astype(np.int64)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


class AlternatingMatcher(Matcher):
    """A strategy that matches its views by :func:`alternate` (from the correspondence-free
    start) and learns a centroid by :func:`fit_centroid_by_matching`; subclasses choose the
    rows (:meth:`Matcher.view`) and set ``max_iter``."""

    max_iter: int

    def match(self, query: Embedding, target: Embedding,
              init: np.ndarray | None = None) -> MatchResult:
        return alternate(query, target, self.assign, max_iter=self.max_iter, init=init)

    def fit_centroid(self, views: Sequence[Embedding], ref: int, *, max_iter: int,
                     tol: float) -> CentroidFit:
        return fit_centroid_by_matching(self, views, ref, max_iter=max_iter, tol=tol)


def alternate(query: Embedding, target: Embedding, assign: Assign, *, max_iter: int,
              init: np.ndarray | None = None) -> MatchResult:
    """Alternating assignment and Procrustes between two embeddings (docs/method.md §4.2).

    1. ``W = X_* R X_0^T``;
    2. ``P`` = the (partial) permutation maximising ``Tr(W^T P)``, ``assign`` on
       ``-|f_* R - f_0|^2`` (:func:`rmvm.matching.affinity`);
    3. ``R`` = the orthogonal Procrustes solution of ``X_*^T P X_0``;

    until the assignment stops changing or after ``max_iter`` alternations, from ``init``
    or from :func:`correspondence_free_start`. The squared distance is
    ``d^2 = 2p - 2 Tr(R^T X_*^T P X_0) / sum_matched sqrt(w_* w_0)``
    (:func:`rmvm.matching.matched_distance`).

    Parameters
    ----------
    query, target : Embedding
        With the same number of columns ``p``; rows in farthest-point order first
        (``order``) are used by the correspondence-free start.
    assign : callable
        Assignment solver (e.g. :meth:`Matcher.assign`).
    max_iter : int
    init : numpy.ndarray, shape (p, p), optional
        Starting rotation; skips the correspondence-free start.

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
        rot, rows, cols = correspondence_free_start(query, target, assign)
    else:
        rot = np.asarray(init, dtype=np.float64)
        rows, cols = assign(affinity(fq @ rot, ft))
    xq, xt = query.stiefel(), target.stiefel()
    converged, n_iter = False, 0
    for n_iter in range(1, max_iter + 1):
        rot = procrustes(xq[rows].T @ xt[cols])
        new_rows, new_cols = assign(affinity(fq @ rot, ft))
        same = np.array_equal(new_rows, rows) and np.array_equal(new_cols, cols)
        rows, cols = new_rows, new_cols
        if same:
            converged = True
            break
    rot = procrustes(xq[rows].T @ xt[cols])
    d2 = matched_distance(xq[rows], xt[cols], rot,
                          np.sqrt(query.mass[rows] * target.mass[cols]).sum())
    return MatchResult(rot, rows, cols, d2, n_iter, converged)


def correspondence_free_start(query: Embedding, target: Embedding, assign: Assign
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Correspondence-free start: coarse sign search, then eigenvectors added in steps.

    1. On the first :data:`COARSE_POINTS` points of each farthest-point order and the
       first :data:`COARSE_EIGS` eigenvectors, try every sign pattern of the
       :data:`SIGN_SEARCH` columns whose value distributions decide their sign least
       clearly (:func:`sign_candidates`), and keep the one of best assignment objective
       (the first of equal ones).
    2. Extend the rotation to all ``p`` eigenvectors in steps (:func:`extend_rotation`).

    Returns
    -------
    rotation : numpy.ndarray, shape (p, p)
    rows, cols : numpy.ndarray, shape (n_matched,), int64
        The assignment the rotation gives on all points.
    """
    best: tuple[float, np.ndarray | None] = (-np.inf, None)
    for objective, rot in sign_candidates(query, target, assign):
        if objective > best[0]:
            best = (objective, rot)
    # The first sign pattern beats -inf unless its objective is NaN.
    assert best[1] is not None, "no sign pattern gave a finite objective"
    return extend_rotation(query, target, assign, best[1])


def sign_candidates(query: Embedding, target: Embedding, assign: Assign, *,
                    n_eigs: int = COARSE_EIGS, n_search: int = SIGN_SEARCH
                    ) -> list[tuple[float, np.ndarray]]:
    """The coarse sign search of :func:`correspondence_free_start`, every pattern kept.

    Column ``k`` of the query starts with the sign of :func:`rmvm.matching.initial_signs`
    (flipped when the quantile function of ``-phi_k`` is closer to the target's than that
    of ``phi_k``); every sign pattern of the :data:`SIGN_SEARCH` least certain of the
    first :data:`COARSE_EIGS` columns is then tried on the first :data:`COARSE_POINTS`
    points of each farthest-point order, with three alternations of assignment and
    Procrustes each. ``n_eigs`` and ``n_search`` replace :data:`COARSE_EIGS` and
    :data:`SIGN_SEARCH` (``2 ** n_search`` patterns).

    Returns
    -------
    list of (float, numpy.ndarray of shape (k0, k0))
        The assignment objective ``Tr`` of the affinities of the matched pairs (higher is
        better) and the rotation on the first ``k0 = min(n_eigs, p)`` eigenvectors,
        one per pattern, in pattern order. A mesh and its mirror image, or two poses of a
        left/right symmetric shape, give two patterns of about the same objective: the
        intrinsic embedding cannot tell them apart (:mod:`rmvm.correspondence` tells them by
        orientation).
    """
    p = query.values.shape[1]
    fq, ft = query.values, target.values
    k0 = min(n_eigs, p)
    cq = query.order[:COARSE_POINTS]
    ct = target.order[:COARSE_POINTS]
    signs, confidence = initial_signs(query, target, confidence=True)
    doubtful = np.argsort(confidence[:k0])[: min(n_search, k0)]
    aq, at = fq[cq, :k0], ft[ct, :k0]  # the coarse points, gathered once
    out = []
    for pattern in range(2 ** doubtful.size):
        trial = signs[:k0].copy()
        for bit, col in enumerate(doubtful):
            if pattern >> bit & 1:
                trial[col] = -trial[col]
        rot = np.diag(trial)
        for _ in range(3):
            r, c = assign(affinity(aq @ rot, at))
            rot = procrustes(aq[r].T @ at[c])
        out.append((float(affinity(aq[r] @ rot, at[c]).trace()), rot))
    return out


def extend_rotation(query: Embedding, target: Embedding, assign: Assign, rotation: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grow a rotation on the first ``k0`` eigenvectors to all ``p``, in steps.

    The count grows by about x1.5 per step; each step solves Procrustes on the current
    assignment over all points (a new column's sign and mixing follow from the
    correspondence found so far) and re-assigns.

    Parameters
    ----------
    query, target : Embedding
        With ``p`` columns each.
    assign : callable
    rotation : numpy.ndarray, shape (k0, k0)
        ``k0 <= p``.

    Returns
    -------
    rotation : numpy.ndarray, shape (p, p)
    rows, cols : numpy.ndarray, shape (n_matched,), int64
        The assignment at the last rotation.
    """
    p = query.values.shape[1]
    fq, ft = query.values, target.values
    rot = rotation
    k0 = rot.shape[0]
    rows, cols = assign(affinity(fq[:, :k0] @ rot, ft[:, :k0]))
    xq, xt = query.stiefel(), target.stiefel()
    for k in _steps(k0, p)[1:]:
        rot = procrustes(xq[rows, :k].T @ xt[cols, :k])
        rows, cols = assign(affinity(fq[:, :k] @ rot, ft[:, :k]))
    if rot.shape[0] < p:
        rot = procrustes(xq[rows].T @ xt[cols])
    return rot, rows, cols


def fit_centroid_by_matching(matcher: Matcher, views: Sequence[Embedding], ref: int, *,
                             max_iter: int, tol: float) -> CentroidFit:
    """Alternate matching every view to the centroid and averaging (docs/method.md §3.4).

    The centroid starts as the reference view; each round matches every view to it
    (``matcher.match``, from the view's last rotation after the first round: the centroid
    then moves little; the first round's matchings of one mesh to another are kept across
    fits by :func:`first_match`) and sets ``Phi_0 = polar(A)``, ``A = sum_i P_i^T X_i R_i``, on the
    reference view's rows. The round's objective is ``Tr(Phi_0^T A)``, the nuclear norm of
    ``A`` (how well the matched meshes agree with the centroid). The alternation stops,
    *converged*, when ``Phi_0`` moves less than ``tol`` (Frobenius), when a round raises
    the objective by less than ``tol`` of it (the assignments have settled and what is
    left is the slow drift of the rotations, which gains 1e-7 to 1e-14 a round on the
    classes of experiments/RESULTS.md, "Centroid rounds after the assignments settle"), or
    when a round lowers the objective below the best one so far: the assignments, which
    are discrete, then cycle (as on a class of different objects, where no centroid fits
    every mesh), and the centroid of the best round is kept. It stops unconverged after
    ``max_iter`` rounds.
    The distances are each view's final ``d^2`` to the centroid, matched from its last
    rotation.

    Parameters
    ----------
    matcher : Matcher
        Whose :meth:`Matcher.match` aligns a view to the centroid (target rows: the
        centroid's).
    views : sequence of Embedding, length n_meshes
    ref : int
    max_iter, tol : int, float
        Round cap; the centroid's change (Frobenius) and the objective's relative gain
        below which a round ends the alternation.

    Returns
    -------
    CentroidFit
        The centroid keeps the reference view's weights, order and vertices.
    """
    base = views[ref]
    sqrt_w = np.sqrt(base.mass)[:, None]
    phi0 = base.stiefel()
    centroid = base
    rotations: list[np.ndarray | None] = [None] * len(views)
    best: tuple[float, Embedding, list[np.ndarray | None]] | None = None
    converged, n_iter = False, 0
    for n_iter in range(1, max_iter + 1):
        acc = np.zeros_like(phi0)
        for i, view in enumerate(views):
            # The first round matches each view to the reference view, as every fit of a
            # class with both meshes does (first_match keeps it); after it the centroid
            # moves little: start from the last rotation.
            m = (first_match(matcher, view, base) if n_iter == 1 else
                 matcher.match(view, centroid, init=rotations[i]))
            rotations[i] = m.rotation
            acc[m.target_rows] += view.stiefel()[m.query_rows] @ m.rotation
        new, objective = polar_with_norm(acc)
        if best is not None and objective < best[0] * (1.0 - 1e-9):
            _, centroid, rotations = best  # the assignments cycle: keep the best round
            converged = True
            logger.info("centroid: round %d lowered the objective (%.6g < %.6g); kept the "
                        "best round", n_iter, objective, best[0])
            break
        change = float(np.linalg.norm(new - phi0))
        gain = np.inf if best is None else (objective - best[0]) / max(objective, 1e-300)
        phi0 = new
        centroid = Embedding(phi0 / sqrt_w, base.mass, base.order, base.vertices)
        best = (objective, centroid, list(rotations))
        if change < tol or gain < tol:
            converged = True
            break
    final = [matcher.match(view, centroid, init=rot) for view, rot in zip(views, rotations,
                                                                           strict=True)]
    x = np.array([m.d2 for m in final])
    return CentroidFit(centroid, x, n_iter, converged, tuple(m.rotation for m in final))


class _Kept:
    """The matchings of :func:`first_match`: a bounded, least-recently-used map."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.items: OrderedDict[tuple, MatchResult] = OrderedDict()
        self.lock = threading.Lock()

    def get(self, key: tuple) -> MatchResult | None:
        with self.lock:
            found = self.items.get(key)
            if found is not None:
                self.items.move_to_end(key)
            return found

    def put(self, key: tuple, value: MatchResult) -> None:
        with self.lock:
            self.items[key] = value
            while len(self.items) > self.size:
                self.items.popitem(last=False)


_KEPT = _Kept(FIRST_MATCHES_KEPT)


def _digest(embedding: Embedding) -> bytes:
    """What a matching reads of an embedding (values, masses, order), hashed."""
    h = hashlib.blake2b(digest_size=16)
    for a in (embedding.values, embedding.mass, embedding.order):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.data)
    return h.digest()


def first_match(matcher: Matcher, query: Embedding, target: Embedding) -> MatchResult:
    """``matcher.match(query, target)`` from the correspondence-free start, kept for reuse.

    The first round of :func:`fit_centroid_by_matching` matches each mesh's view to the
    reference mesh's view. In cross-validation the same two meshes are in the training set
    of most folds, and the reference mesh (:func:`rmvm.model.reference_mesh`) is mostly
    the same mesh, so the same matching recurs fold after fold. The matching is a function
    of the strategy's parameters and of the two views' values, masses and order, so it is
    kept under a hash of them (the last :data:`FIRST_MATCHES_KEPT` of this process) and a
    repeat returns it as computed: the same result to the bit (its arrays read-only).
    Strategies are stateless (:class:`Matcher`); an object that is not a :class:`Matcher`
    is asked every time.

    Parameters
    ----------
    matcher : Matcher
    query, target : Embedding
        Views of the two meshes (:meth:`Matcher.view`).

    Returns
    -------
    MatchResult
    """
    if not isinstance(matcher, Matcher):
        return matcher.match(query, target)
    key = (type(matcher).__module__, type(matcher).__qualname__,
           tuple(sorted((k, repr(v)) for k, v in matcher.params().items())),
           _digest(query), _digest(target))
    found = _KEPT.get(key)
    if found is not None:
        return found
    m = matcher.match(query, target)
    for a in (m.rotation, m.query_rows, m.target_rows):
        a.setflags(write=False)
    _KEPT.put(key, m)
    return m


def _steps(k0: int, p: int) -> list[int]:
    """Eigenvector counts of the progressive start: ``k0``, then about x1.5 up to ``p``."""
    out = [k0]
    while out[-1] < p:
        out.append(min(p, max(out[-1] + 1, int(round(out[-1] * 1.5)))))
    return out
