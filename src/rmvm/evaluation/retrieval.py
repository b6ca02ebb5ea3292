"""Mesh-as-query retrieval measures (Princeton Shape Benchmark / SHREC definitions).

Every mesh of a collection is a query in turn; the *other* ``n - 1`` meshes are ranked by
increasing distance to it (the query itself is removed by index, so its zero
self-distance never counts, while a genuine duplicate of it does). The relevant items are
the other members of the query's class, ``C = |class| - 1`` of them. Measures (Shilane,
Min, Kazhdan, Funkhouser, "The Princeton Shape Benchmark", SMI 2004), each averaged over
the queries and returned as a percentage:

- **NN** (nearest neighbour): the share of queries whose top item is relevant.
- **FT** (first tier): recall in the top ``C`` items.
- **ST** (second tier): recall in the top ``2C`` items (all ``n - 1`` if fewer).
- **DCG**: with gains ``G_k`` (1 for a relevant item at rank ``k``, else 0),
  ``DCG_1 = G_1``, ``DCG_k = DCG_{k-1} + G_k / log2(k)`` over the whole ranking, divided by
  the ideal value ``1 + sum_{j=2}^{C} 1 / log2(j)``.
- **mAP**: the mean over queries of the average precision of each ranking.

Queries whose class has no other member have no relevant item: they are skipped and
counted (``n_skipped``).

Ties
----
Distances equal as floats form a tied group, and the rule is neither optimistic nor
pessimistic, and independent of item numbering (a rule such as a stable sort on
``(distance, index)`` would favour whichever class comes first in the collection):

- NN, FT, ST and DCG are the **expected values over uniformly random orders of every tied
  group**. They are linear in the gains, and in a group of ``g`` tied items of which ``r``
  are relevant each of the group's rank positions holds a relevant item with probability
  ``r / g``; the expectation is computed exactly by giving every position of the group the
  gain ``r / g``.
- mAP uses scikit-learn's rule, the one of :func:`rmvm.evaluation.metrics.average_precision`
  (the model-as-query protocol): a tied group is one threshold, and its relevant items all
  get the precision of the ranking cut after the whole group.

Without ties both rules reduce to the plain definitions.

Methods without a global descriptor get a distance from out-of-fold class posteriors with
:func:`posterior_distance`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from rmvm.classifier import posteriors
from rmvm.evaluation.methods import Method

if TYPE_CHECKING:
    from rmvm.evaluation.protocol import EvaluationResult
    from rmvm.spectrum import Spectrum

__all__ = ["cross_collection_retrieval", "has_descriptors", "mesh_as_query",
           "posterior_distance", "retrieval_measures"]


def retrieval_measures(distances: np.ndarray, labels: Sequence[str] | np.ndarray) -> dict:
    """NN, first tier, second tier, DCG and mAP of mesh-as-query retrieval.

    Parameters
    ----------
    distances : array_like, shape (n, n)
        ``distances[i, j]``: how far item ``j`` is from query ``i`` (smaller is more
        similar). Need not be symmetric; the diagonal is ignored. ``+inf`` is allowed,
        NaN is not.
    labels : sequence of str, shape (n,)
        Class of each item (compared as strings).

    Returns
    -------
    dict
        ``nn``, ``ft``, ``st``, ``dcg``, ``map``: floats in ``[0, 100]``, means over the
        queries; ``n_queries`` (int): queries evaluated; ``n_skipped`` (int): queries
        skipped because their class has no other member. Ties follow the module's rule.

    Raises
    ------
    ValueError
        For a non-square or NaN matrix, a label count that does not match, or when no
        query has a relevant item.
    """
    d = np.asarray(distances, dtype=np.float64)
    lab = np.asarray([str(v) for v in labels])
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"distances must be a square matrix, got shape {d.shape}")
    n = d.shape[0]
    if lab.shape != (n,):
        raise ValueError(f"{n} x {n} distances but {lab.size} labels")
    if np.isnan(d).any():
        raise ValueError("distances contain NaN")
    m = n - 1
    # Rank discounts of the PSB DCG: 1 at rank 1, 1 / log2(k) at rank k >= 2.
    discount = np.ones(max(m, 1))
    if m > 1:
        discount[1:] = 1.0 / np.log2(np.arange(2, m + 1))
    sums = np.zeros(5)
    n_queries = n_skipped = 0
    others = ~np.eye(n, dtype=bool)
    for i in range(n):
        dist = d[i, others[i]]
        rel = (lab[others[i]] == lab[i]).astype(np.float64)
        c = int(rel.sum())
        if c == 0:
            n_skipped += 1
            continue
        order = np.argsort(dist, kind="stable")
        dist, rel = dist[order], rel[order]
        starts = np.flatnonzero(np.r_[True, dist[1:] != dist[:-1]])
        sizes = np.diff(np.r_[starts, m])
        group_rel = np.add.reduceat(rel, starts)
        gain = np.repeat(group_rel / sizes, sizes)  # expected gain of each rank position
        cum = np.cumsum(gain)
        nn = gain[0]
        ft = cum[c - 1] / c
        st = cum[min(2 * c, m) - 1] / c
        dcg = float(gain @ discount[:m]) / float(discount[:c].sum())
        ap = float(np.sum(group_rel * np.cumsum(group_rel) / np.cumsum(sizes))) / c
        sums += (nn, ft, st, dcg, ap)
        n_queries += 1
    if n_queries == 0:
        raise ValueError("no query has another member of its class to retrieve")
    means = 100.0 * sums / n_queries
    return {
        "nn": float(means[0]), "ft": float(means[1]), "st": float(means[2]),
        "dcg": float(means[3]), "map": float(means[4]),
        "n_queries": int(n_queries), "n_skipped": int(n_skipped),
    }


def posterior_distance(log_posteriors: np.ndarray,
                       other: np.ndarray | None = None) -> np.ndarray:
    """Distance between meshes from their class posteriors: ``1 - sum_c p(c|i) p(c|j)``.

    Two meshes are similar when the same classes explain them: ``sum_c p(c|i) p(c|j)`` is
    the probability that both are drawn from one class when each is assigned a class
    independently from its posterior. Meant for supervised methods without a global
    descriptor, fed with *out-of-fold* scores (each mesh scored by models that never saw
    it), so that mesh-as-query retrieval does not reward memorising the training set.

    Parameters
    ----------
    log_posteriors : array_like, shape (n, n_classes)
        Log-posteriors, or any per-class log-scores: each row is normalised with a
        log-sum-exp (a softmax), so a constant added to a row changes nothing. ``-inf``
        (probability zero) is allowed; NaN, ``+inf`` or an all ``-inf`` row is not.
    other : array_like, shape (m, n_classes), optional
        Posteriors of a second set (e.g. the clean versions of transformed queries): the
        result is then ``1 - P Q^T`` of shape (n, m), not symmetrised.

    Returns
    -------
    numpy.ndarray, shape (n, n) or (n, m), float64
        In ``[0, 1]``. Without ``other``: symmetric, with the diagonal
        ``1 - sum_c p(c|i)^2``, 0 for a one-hot posterior and positive for an uncertain one
        (retrieval ignores the diagonal).

    Raises
    ------
    ValueError
        For an input that is not 2-D or has invalid values.
    """
    p = _softmax_rows(log_posteriors)
    if other is None:
        dist = 1.0 - p @ p.T
        dist = 0.5 * (dist + dist.T)
    else:
        q = _softmax_rows(other)
        if q.shape[1] != p.shape[1]:
            raise ValueError(f"{p.shape[1]} and {q.shape[1]} classes: the posteriors must agree")
        dist = 1.0 - p @ q.T
    return np.clip(dist, 0.0, 1.0)


def _softmax_rows(log_posteriors: np.ndarray) -> np.ndarray:
    """Each row's posteriors (:func:`rmvm.classifier.posteriors`), after checking the values."""
    s = np.asarray(log_posteriors, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"log_posteriors must be 2-D (n, n_classes), got shape {s.shape}")
    if np.isnan(s).any() or np.isposinf(s).any():
        raise ValueError("log_posteriors contain NaN or +inf")
    if s.size and not np.all(np.isfinite(s.max(axis=1))):
        raise ValueError("a row of log_posteriors is -inf everywhere")
    return posteriors(s, np.zeros(s.shape[1]))


def has_descriptors(method: Method) -> bool:
    """Whether the method has a global descriptor (overrides :meth:`Method.descriptors`)."""
    return type(method).descriptors is not Method.descriptors


def mesh_as_query(method: Method, result: EvaluationResult, clean_result: EvaluationResult,
                  clean: Sequence[Spectrum], tested: Sequence[Spectrum | None],
                  labels: Sequence[str], *, fitted: Method | None = None) -> dict:
    """Mesh-as-query measures of a k-fold run: each tested mesh queries the clean ones.

    Query ``i`` is the tested version of mesh ``i`` (the clean one itself, or a transformed
    copy); the ranked items are the clean meshes, mesh ``i`` excluded. Methods with a
    descriptor compare descriptors (the method fitted on the whole clean collection: its
    descriptor grid and standardisation use no label); the others compare out-of-fold
    class posteriors (:func:`posterior_distance`), averaged over repeats.

    Parameters
    ----------
    fitted : Method, optional
        ``method`` already fitted on ``clean`` (descriptor methods only), so that several
        test sets share one fit.

    Returns
    -------
    dict
        As :func:`retrieval_measures`; empty when fewer than two meshes were tested or no
        class has two members.
    """
    keep = np.array([i for i, t in enumerate(tested) if t is not None], dtype=np.int64)
    if keep.size < 2:
        return {}
    if has_descriptors(method):
        if fitted is None:
            fitted = method.clone().fit(list(clean), list(labels))
        queries = _descriptors(fitted, [t for t in tested if t is not None])
        items = _descriptors(fitted, [clean[i] for i in keep])
        dist = fitted.descriptor_distance(queries, items)
    else:
        dist = np.mean([posterior_distance(q[keep], c[keep]) for q, c in
                        zip(_oof_scores(result), _oof_scores(clean_result), strict=True)],
                       axis=0)
    return _measures_if_any(dist, np.asarray(labels)[keep])


def cross_collection_retrieval(results: Mapping[str, EvaluationResult],
                               methods: Mapping[str, Method], train: Sequence[Spectrum],
                               train_labels: Sequence[str], test: Sequence[Spectrum],
                               test_labels: Sequence[str]) -> dict[str, dict]:
    """Mesh-as-query within the test collection of a cross-collection run, per method.

    Descriptor methods are fitted on the training collection; the others compare the class
    posteriors that the training models gave the test meshes.
    """
    out = {}
    for name, res in results.items():
        if has_descriptors(methods[name]):
            fitted = methods[name].clone().fit(list(train), list(train_labels))
            d = _descriptors(fitted, list(test))
            dist = fitted.descriptor_distance(d, d)
        else:
            dist = posterior_distance(_oof_scores(res)[0])
        out[name] = _measures_if_any(dist, test_labels)
    return out


def _descriptors(fitted: Method, spectra: Sequence[Spectrum]) -> np.ndarray:
    """``fitted.descriptors(spectra)`` of a method that :func:`has_descriptors`."""
    d = fitted.descriptors(spectra)
    if d is None:
        raise ValueError(f"{type(fitted).__name__} returned no descriptors")
    return d


def _oof_scores(result: EvaluationResult) -> np.ndarray:
    """``result.oof_scores``, which a k-fold or cross-collection run always records."""
    if result.oof_scores is None:
        raise ValueError("the evaluation result has no out-of-fold scores")
    return result.oof_scores


def _measures_if_any(dist: np.ndarray, labels: Sequence[str] | np.ndarray) -> dict:
    """:func:`retrieval_measures`, or ``{}`` when no class has two members."""
    _, counts = np.unique(np.asarray([str(v) for v in labels]), return_counts=True)
    return retrieval_measures(dist, labels) if (counts > 1).any() else {}
