import itertools
import math

import numpy as np
import pytest

from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.retrieval import posterior_distance, retrieval_measures

MEASURES = ("nn", "ft", "st", "dcg", "map")


def _block_distances(labels, within=1.0, between=2.0):
    labels = np.asarray(labels)
    d = np.where(labels[:, None] == labels[None, :], within, between).astype(float)
    np.fill_diagonal(d, 0.0)
    return d


def test_perfect_ranking_scores_100():
    labels = ["a", "a", "a", "b", "b", "c", "c", "c", "c"]
    res = retrieval_measures(_block_distances(labels), labels)
    for key in MEASURES:
        assert res[key] == pytest.approx(100.0)
        assert isinstance(res[key], float)
    assert res["n_queries"] == 9 and res["n_skipped"] == 0


def test_crafted_ranking_known_values():
    # Items 0, 1, 2 are class a, 3, 4, 5 class b. Query 0 ranks the others
    #   rank:  1    2    3    4    5
    #   item:  3    1    4    5    2
    #   gain:  0    1    0    0    1          C = 2 relevant items
    # NN = 0; FT = recall in the top 2 = 1/2; ST = recall in the top 4 = 1/2;
    # DCG = (1/log2(2) + 1/log2(5)) / (1 + 1/log2(2)) = (1 + 0.4306766) / 2;
    # AP = (1/2 + 2/5) / 2 = 0.45.
    # Every other query ranks perfectly (100 for every measure).
    labels = ["a", "a", "a", "b", "b", "b"]
    d = _block_distances(labels)
    d[0, [3, 1, 4, 5, 2]] = [0.1, 0.2, 0.3, 0.4, 0.5]
    expected_q0 = {"nn": 0.0, "ft": 50.0, "st": 50.0,
                   "dcg": 100.0 * (1.0 + 1.0 / math.log2(5)) / 2.0, "map": 45.0}
    res = retrieval_measures(d, labels)
    assert res["n_queries"] == 6
    for key, value in expected_q0.items():
        assert res[key] == pytest.approx((value + 5 * 100.0) / 6)


def test_query_is_excluded_from_its_own_ranking():
    # Within-class distances are larger than between-class ones: every ranking is as bad as
    # it can be, whatever the (zero or huge) self-distance on the diagonal.
    labels = ["a", "a", "b", "b"]
    d = _block_distances(labels, within=3.0, between=1.0)
    res = retrieval_measures(d, labels)
    assert res["nn"] == 0.0 and res["ft"] == 0.0
    # C = 1, the relevant item is at rank 3 of 3: ST recall in the top 2 is 0, AP = 1/3.
    assert res["st"] == 0.0
    assert res["map"] == pytest.approx(100.0 / 3)
    assert res["dcg"] == pytest.approx(100.0 / math.log2(3))
    np.fill_diagonal(d, 1e9)
    assert retrieval_measures(d, labels) == res
    # A genuine duplicate (another item at distance 0) does count.
    d2 = _block_distances(labels, within=0.0, between=1.0)
    assert retrieval_measures(d2, labels)["nn"] == 100.0


def test_all_tied_gives_expected_values_over_random_orders():
    # Constant distances: n - 1 = 5 items, C = 2 relevant, so every rank position holds a
    # relevant item with probability 2/5.
    labels = ["a", "a", "a", "b", "b", "b"]
    d = np.ones((6, 6))
    res = retrieval_measures(d, labels)
    disc = [1.0, 1.0, 1 / math.log2(3), 1 / math.log2(4), 1 / math.log2(5)]
    assert res["nn"] == pytest.approx(40.0)
    assert res["ft"] == pytest.approx(40.0)  # 2 * 0.4 / 2
    assert res["st"] == pytest.approx(80.0)  # 4 * 0.4 / 2
    assert res["dcg"] == pytest.approx(100.0 * 0.4 * sum(disc) / 2.0)
    assert res["map"] == pytest.approx(40.0)  # one threshold: precision 2/5


def _brute_force(d, labels):
    """Expected NN/FT/ST/DCG over all tie orders, by enumeration; AP by scikit-learn."""
    n = len(labels)
    out = {k: [] for k in MEASURES}
    for i in range(n):
        items = [j for j in range(n) if j != i]
        rel = np.array([labels[j] == labels[i] for j in items], dtype=float)
        dist = d[i, items]
        c = int(rel.sum())
        if c == 0:
            continue
        rankings = [p for p in itertools.permutations(range(len(items)))
                    if all(dist[p[k]] <= dist[p[k + 1]] for k in range(len(p) - 1))]
        acc = np.zeros(4)
        for p in rankings:
            g = rel[list(p)]
            disc = np.r_[1.0, 1.0 / np.log2(np.arange(2, len(g) + 1))]
            acc += (g[0], g[:c].sum() / c, g[:min(2 * c, len(g))].sum() / c,
                    (g @ disc) / disc[:c].sum())
        acc /= len(rankings)
        for key, value in zip(("nn", "ft", "st", "dcg"), acc, strict=True):
            out[key].append(value)
        out["map"].append(average_precision(rel.astype(bool), -dist))
    return {k: 100.0 * float(np.mean(v)) for k, v in out.items()}


def test_partial_ties_match_enumeration_and_ignore_item_order():
    rng = np.random.default_rng(7)
    labels = np.array(["a", "a", "a", "b", "b", "c", "c"])
    d = rng.integers(0, 3, size=(7, 7)).astype(float)  # many ties
    res = retrieval_measures(d, labels)
    expected = _brute_force(d, labels)
    for key in MEASURES:
        assert res[key] == pytest.approx(expected[key])
    # Unbiased: renumbering the items changes nothing (a stable sort on the index would).
    perm = rng.permutation(7)
    again = retrieval_measures(d[np.ix_(perm, perm)], labels[perm])
    for key in MEASURES:
        assert again[key] == pytest.approx(res[key])


def test_average_precision_matches_scikit_learn_rule():
    rng = np.random.default_rng(3)
    labels = rng.choice(["a", "b", "c"], size=30)
    d = np.round(rng.random((30, 30)), 1)
    aps = []
    for i in range(30):
        others = np.arange(30) != i
        rel = labels[others] == labels[i]
        if rel.any():
            aps.append(average_precision(rel, -d[i, others]))
    assert retrieval_measures(d, labels)["map"] == pytest.approx(100.0 * np.mean(aps))


def test_singleton_classes_are_skipped_and_counted():
    labels = ["a", "a", "b", "c", "c", "c"]
    res = retrieval_measures(_block_distances(labels), labels)
    assert res["n_queries"] == 5 and res["n_skipped"] == 1
    assert res["map"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="no query"):
        retrieval_measures(np.ones((3, 3)), ["a", "b", "c"])


def test_invalid_input_is_rejected():
    with pytest.raises(ValueError, match="square"):
        retrieval_measures(np.ones((3, 4)), ["a", "a", "b"])
    with pytest.raises(ValueError, match="labels"):
        retrieval_measures(np.ones((3, 3)), ["a", "a"])
    d = np.ones((3, 3))
    d[0, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        retrieval_measures(d, ["a", "a", "b"])


def test_posterior_distance_properties():
    rng = np.random.default_rng(0)
    logp = rng.normal(size=(8, 4)) * 3
    dist = posterior_distance(logp)
    assert dist.shape == (8, 8)
    assert np.array_equal(dist, dist.T)
    assert dist.min() >= 0.0 and dist.max() <= 1.0
    # Only normalised posteriors matter: a constant per row changes nothing.
    assert np.allclose(posterior_distance(logp + rng.normal(size=(8, 1)) * 50), dist)
    # Hand check: p_i = softmax(logp_i), d_ij = 1 - p_i . p_j.
    p = np.exp(logp) / np.exp(logp).sum(axis=1, keepdims=True)
    assert dist[2, 5] == pytest.approx(1.0 - p[2] @ p[5])


def test_posterior_distance_one_hot():
    hot = np.array([[1, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=bool)
    one_hot = np.where(hot, 0.0, -np.inf)  # log-posteriors; -inf entries are probabilities 0
    dist = posterior_distance(one_hot)
    assert np.allclose(np.diag(dist), 0.0)
    assert dist[0, 2] == 0.0 and dist[0, 1] == 1.0 and dist[1, 2] == 1.0
    # Used for retrieval: same-class meshes come first.
    assert retrieval_measures(dist, ["x", "y", "x"])["n_queries"] == 2
    with pytest.raises(ValueError):
        posterior_distance(np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError):
        posterior_distance(np.full((1, 2), -np.inf))


def test_posterior_distance_between_two_sets():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(4, 3))
    dist = posterior_distance(a, b)
    pa = np.exp(a) / np.exp(a).sum(axis=1, keepdims=True)
    pb = np.exp(b) / np.exp(b).sum(axis=1, keepdims=True)
    assert dist.shape == (5, 4)
    assert np.allclose(dist, 1.0 - pa @ pb.T)
    assert np.allclose(posterior_distance(a, a), posterior_distance(a))
    with pytest.raises(ValueError, match="classes"):
        posterior_distance(a, rng.normal(size=(4, 2)))
