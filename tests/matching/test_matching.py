import numpy as np
import pytest
from helpers import bumpy_ellipsoid, permuted
from scipy.linalg import expm

from rmvm.matching import (
    MATCHERS,
    CentroidFit,
    Embedding,
    ExactMatcher,
    Matcher,
    MatchResult,
    RefinedMatcher,
    SampledMatcher,
    align_identity,
    initial_signs,
    make_matcher,
    matcher_params,
    mutual_point_maps,
    point_map,
    procrustes,
    refine_rotation,
    upsample_map,
    weighted_quantiles,
)
from rmvm.matching.base import fit_centroid_by_matching
from rmvm.model import embedding_of
from rmvm.spectrum import compute_spectrum


@pytest.fixture(scope="module")
def pair():
    """A bumpy ellipsoid, and the same mesh permuted with some eigenvector signs flipped."""
    mesh = bumpy_ellipsoid(3)
    spec = compute_spectrum(mesh, n_eigs=10)
    other, perm = permuted(mesh, seed=7)
    spec2 = compute_spectrum(other, n_eigs=10)
    flips = np.where(np.random.default_rng(3).random(10) < 0.5, -1.0, 1.0)
    flips[0] = -1.0
    emb2 = Embedding(spec2.eigenvectors * flips, spec2.mass, spec2.order)
    return embedding_of(spec), emb2, perm, flips


def test_exact_matching_recovers_permutation_and_signs(pair):
    emb, emb2, perm, flips = pair
    result = ExactMatcher(max_iter=5).match(emb2, emb)
    # query row i (vertex perm[i] of the original) must map to original vertex perm[i]
    correct = np.mean(result.target_rows == perm[result.query_rows])
    assert correct >= 0.99
    assert result.d2 == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(np.abs(np.diag(result.rotation)), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.diag(result.rotation), flips, atol=1e-6)
    assert result.converged


def test_sampled_matching_recovers_the_sample(pair):
    emb, emb2, perm, _ = pair
    m = SampledMatcher(n_samples=200)
    qv, tv = m.view(emb2), m.view(emb)
    result = m.match(qv, tv)
    # the FPS sample is the same point set in both, so the match is exact
    q_vertices = perm[emb2.order[:200][result.query_rows]]
    t_vertices = emb.order[:200][result.target_rows]
    assert np.mean(q_vertices == t_vertices) >= 0.99
    assert result.d2 == pytest.approx(0.0, abs=1e-6)


def test_refined_matching_recovers_the_sample_and_signs(pair):
    emb, emb2, perm, flips = pair
    m = RefinedMatcher(n_samples=100, n_refine=400)
    qv, tv = m.view(emb2), m.view(emb)
    assert qv.n_points == tv.n_points == 400
    result = m.match(qv, tv)
    # pull-back pairs: every target row once, with the query row of the same vertex
    np.testing.assert_array_equal(result.target_rows, np.arange(400))
    q_vertices = perm[emb2.order[:400][result.query_rows]]
    t_vertices = emb.order[:400][result.target_rows]
    assert np.mean(q_vertices == t_vertices) >= 0.99
    assert result.d2 == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(np.diag(result.rotation), flips, atol=1e-6)
    # the start given: refinement alone reaches the same rotation
    again = m.match(qv, tv, init=np.diag(flips) + 0.05 * np.triu(np.ones((10, 10)), 1))
    np.testing.assert_allclose(again.rotation, result.rotation, atol=1e-8)


def test_refine_rotation_undoes_a_small_rotation():
    rng = np.random.default_rng(11)
    n, p = 600, 6
    values = np.linalg.qr(rng.standard_normal((n, p)))[0] * np.sqrt(n)  # orthonormal in 1/n
    a, _ = np.linalg.qr(rng.standard_normal((p, p)))
    small = procrustes(np.eye(p) + 0.03 * a)  # a rotation close to I
    perm = rng.permutation(n)
    weights = np.full(n, 1.0 / n)
    target = Embedding(values, weights, np.arange(n))
    query = Embedding(values[perm] @ small.T, weights, np.arange(n))  # query @ small = target
    rot = refine_rotation(query, target, np.eye(p), max_iter=20)
    np.testing.assert_allclose(rot, small, atol=1e-10)
    np.testing.assert_array_equal(refine_rotation(query, target, np.eye(p), max_iter=0),
                                  np.eye(p))


def test_upsample_map_recovers_permutation_and_the_signs_of_added_eigenvectors(pair):
    emb, _, _, _ = pair
    n, big = emb.n_points, emb.values.shape[1]  # 10 eigenvectors; the matching used 4
    rng = np.random.default_rng(2)
    perm = rng.permutation(n)
    flips = np.where(rng.random(big) < 0.5, -1.0, 1.0)
    flips[:4] = 1.0
    flips[6] = -1.0
    query = Embedding(emb.values[perm] * flips, emb.mass[perm], emb.order)
    # a start that is a little off on the first 4 columns
    start = procrustes(np.eye(4) + 0.02 * rng.standard_normal((4, 4)))
    rot, mapping = upsample_map(query, emb, start, step=2)
    np.testing.assert_array_equal(mapping, perm)  # query row i is target vertex perm[i]
    np.testing.assert_allclose(rot, np.diag(flips), atol=1e-8)
    with pytest.raises(ValueError, match="same K"):
        upsample_map(query, Embedding(emb.values[:, :3], emb.mass, emb.order), start)
    with pytest.raises(ValueError, match="step"):
        upsample_map(query, emb, start, step=0)


def test_point_map_is_the_exact_nearest_row():
    rng = np.random.default_rng(5)
    fq, ft = rng.standard_normal((700, 8)), rng.standard_normal((300, 8))  # > one block
    d = ((fq[:, None, :] - ft[None, :, :]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(point_map(fq, ft), d.argmin(axis=1))
    np.testing.assert_array_equal(point_map(ft[::-1], ft), np.arange(300)[::-1])
    # Single precision finds the same rows except where two distances tie to ~1e-6.
    single = point_map(fq, ft, dtype=np.float32)
    gap = np.sort(d, axis=1)[:, 1] - d.min(axis=1)
    clear = gap > 1e-4 * d.min(axis=1).clip(1.0)
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(single[clear], d.argmin(axis=1)[clear])
    np.testing.assert_array_equal(point_map(ft[::-1], ft, dtype=np.float32),
                                  np.arange(300)[::-1])
    with pytest.raises(ValueError, match="same p"):
        point_map(fq, ft[:, :3])
    with pytest.raises(ValueError, match="at least one"):
        point_map(fq, ft[:0])


def test_mutual_point_maps_are_both_nearest_row_maps():
    rng = np.random.default_rng(6)
    fq, ft = rng.standard_normal((700, 8)), rng.standard_normal((300, 8))  # > two blocks
    d = ((fq[:, None, :] - ft[None, :, :]) ** 2).sum(axis=2)
    to_target, to_query = mutual_point_maps(fq, ft)
    np.testing.assert_array_equal(to_target, d.argmin(axis=1))
    np.testing.assert_array_equal(to_query, d.argmin(axis=0))
    np.testing.assert_array_equal(to_target, point_map(fq, ft))
    np.testing.assert_array_equal(to_query, point_map(ft, fq))
    # Ties go to the lowest index in both directions, across blocks too: every query row
    # is repeated 300 rows later, in another block.
    twice = np.concatenate([fq[:300], fq[:300]])
    to_target, to_query = mutual_point_maps(twice, ft)
    np.testing.assert_array_equal(to_target[:300], to_target[300:])
    assert to_query.max() < 300
    np.testing.assert_array_equal(to_query, point_map(ft, twice))
    single = mutual_point_maps(fq, ft, dtype=np.float32)
    assert np.mean(single[0] == d.argmin(axis=1)) > 0.95
    with pytest.raises(ValueError, match="same p"):
        mutual_point_maps(fq, ft[:, :3])
    with pytest.raises(ValueError, match="at least one"):
        mutual_point_maps(fq[:0], ft)


def test_distance_is_positive_for_a_different_shape(pair):
    emb, _, _, _ = pair
    other = embedding_of(compute_spectrum(bumpy_ellipsoid(3, seed=5), n_eigs=10))
    m = SampledMatcher(n_samples=200)
    d_other = m.match(m.view(other), m.view(emb)).d2
    assert d_other > 0.5


def test_rectangular_normalisation_gives_zero_for_a_subsampled_copy(pair):
    emb, _, _, _ = pair
    keep = emb.order[:300]  # farthest-point order: its prefix is the coarse start's sample
    # the same functions sampled at fewer, uniformly weighted points
    small = Embedding(emb.values[keep], np.full(keep.size, 1.0 / keep.size),
                      np.arange(keep.size))
    big = Embedding(emb.values, np.full(emb.n_points, 1.0 / emb.n_points), emb.order)
    res = ExactMatcher().match(small, big)
    assert res.d2 < 0.01
    np.testing.assert_array_equal(res.target_rows, keep[res.query_rows])
    np.testing.assert_allclose(res.rotation, np.eye(10), atol=1e-6)


def test_identity_alignment_and_procrustes_convention():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(60, 5)))
    rot = procrustes(rng.normal(size=(5, 5)))
    w = np.full(60, 1 / 60)
    a = Embedding(q / np.sqrt(w)[:, None], w, np.arange(60))
    b = Embedding((q @ rot) / np.sqrt(w)[:, None], w, np.arange(60))
    res = align_identity(a, b)
    # W = X_* R X_0^T: X_* R must reproduce X_0
    np.testing.assert_allclose(q @ res.rotation, q @ rot, atol=1e-10)
    assert res.d2 == pytest.approx(0.0, abs=1e-10)
    np.testing.assert_allclose(res.rotation @ res.rotation.T, np.eye(5), atol=1e-12)


def test_initial_signs_from_value_distributions():
    rng = np.random.default_rng(2)
    vals = rng.gamma(2.0, 1.0, size=(500, 3)) - 2.0  # skewed columns
    w = np.full(500, 1 / 500)
    a = Embedding(vals, w, np.arange(500))
    b = Embedding(vals[rng.permutation(500)] * [1, -1, -1], w, np.arange(500))
    np.testing.assert_array_equal(initial_signs(b, a), [1, -1, -1])


def test_weighted_quantiles_match_numpy_for_equal_weights():
    x = np.random.default_rng(0).normal(size=(1001, 2))
    q = weighted_quantiles(x, np.ones(1001), np.array([0.25, 0.5, 0.75]))
    expected = np.quantile(x, [0.25, 0.5, 0.75], axis=0, method="hazen")
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_refined_matcher_parameters():
    m = make_matcher("refined", n_samples=50, n_refine=200, refine_iter=3)
    assert m.params() == {"max_iter": 5, "n_samples": 50, "n_refine": 200, "refine_iter": 3}
    with pytest.raises(ValueError, match="n_refine"):
        make_matcher("refined", n_samples=300, n_refine=100)
    with pytest.raises(ValueError, match="refine_iter"):
        make_matcher("refined", refine_iter=-1)


def test_make_matcher_errors():
    assert isinstance(make_matcher("sampled", n_samples=50), SampledMatcher)
    with pytest.raises(ValueError, match="unknown matching strategy"):
        make_matcher("fast")
    with pytest.raises(ValueError, match="bad parameters"):
        make_matcher("exact", n_samples=3)
    with pytest.raises(ValueError, match="at least 2"):
        SampledMatcher(n_samples=1)


def test_every_strategy_is_a_matcher_of_its_own_class():
    for name, strategy in MATCHERS.items():
        m = make_matcher(name)
        assert isinstance(m, Matcher) and type(m) is strategy and m.name == name
        assert set(m.params()) == set(strategy.parameter_names())
    assert ExactMatcher.full_resolution and not SampledMatcher.full_resolution
    assert not RefinedMatcher.full_resolution
    # composition, not prefix inheritance: the refined strategy holds its sampled start
    assert not issubclass(RefinedMatcher, SampledMatcher)
    r = RefinedMatcher(n_samples=40, n_refine=80, max_iter=3)
    assert isinstance(r.start, SampledMatcher)
    assert (r.start.n_samples, r.start.max_iter) == (r.n_samples, r.max_iter) == (40, 3)
    with pytest.raises(TypeError):
        Matcher()  # abstract


def test_make_matcher_passes_only_declared_parameters():
    assert ExactMatcher.parameter_names() == ("max_iter",)
    assert SampledMatcher.parameter_names() == ("n_samples", "max_iter")
    assert RefinedMatcher.parameter_names() == ("n_samples", "n_refine", "refine_iter",
                                                "max_iter")
    every = {"max_iter": 4, "n_samples": 60, "n_refine": 120, "refine_iter": 2}
    assert matcher_params("exact", every) == {"max_iter": 4}
    assert matcher_params("sampled", every) == {"max_iter": 4, "n_samples": 60}
    assert matcher_params("refined", every) == every
    assert make_matcher("refined", **matcher_params("refined", every)).params() == every
    with pytest.raises(ValueError, match="unknown matching strategy"):
        matcher_params("fast", every)
    with pytest.raises(ValueError, match=r"bad parameters.*\['n_refine'\]"):
        make_matcher("sampled", n_samples=60, n_refine=120)


def test_views_carry_the_vertex_of_each_row():
    spec = compute_spectrum(bumpy_ellipsoid(3), n_eigs=6)
    emb = embedding_of(spec)
    np.testing.assert_array_equal(emb.vertices, np.arange(spec.n_vertices))
    assert emb.vertices.dtype == np.int64
    assert ExactMatcher().view(emb).vertices is emb.vertices
    sampled = SampledMatcher(n_samples=50).view(emb)
    np.testing.assert_array_equal(sampled.vertices, spec.order[:50])
    refined = RefinedMatcher(n_samples=50, n_refine=120)
    view = refined.view(emb)
    np.testing.assert_array_equal(view.vertices, spec.order[:120])
    # the start's view of the refined view is the sampled view of the mesh
    np.testing.assert_array_equal(refined.start.view(view).vertices, spec.order[:50])
    np.testing.assert_array_equal(refined.start.view(view).values, sampled.values)
    with pytest.raises(ValueError, match="one vertex id per row"):
        Embedding(emb.values, emb.mass, emb.order, np.arange(3))


def test_distance_is_the_d2_of_match_to_the_bit(pair):
    """``Matcher.distance`` (what scoring calls) is ``match(...).d2``; the refined strategy
    skips its pull-back pairs there, and neither the distance nor the rotation moves."""
    emb, _, _, _ = pair
    other = embedding_of(compute_spectrum(bumpy_ellipsoid(3, seed=5), n_eigs=10))
    for m in (SampledMatcher(n_samples=80), RefinedMatcher(n_samples=60, n_refine=150)):
        query, target = m.view(other), m.view(emb)
        full = m.match(query, target)
        assert full.d2 > 0.1 and len(full.query_rows) > 0
        assert m.distance(query, target) == full.d2
        fit = m.fit_centroid([m.view(emb), query], 0, max_iter=10, tol=1e-8)
        again = [m.match(v, fit.centroid) for v in (m.view(emb), query)]
        np.testing.assert_array_equal(fit.distances, [a.d2 for a in again])


def test_fit_centroid_of_each_strategy(pair):
    emb, emb2, _, _ = pair
    for m in (SampledMatcher(n_samples=80), RefinedMatcher(n_samples=60, n_refine=150)):
        views = [m.view(emb), m.view(emb2)]
        fit = m.fit_centroid(views, 1, max_iter=10, tol=1e-8)
        assert isinstance(fit, CentroidFit) and fit.converged
        assert fit.distances.shape == (2,) and np.all(fit.distances < 1e-3)
        assert len(fit.rotations) == 2 and fit.rotations[0].shape == (10, 10)
        # the centroid lives on the reference view's rows and keeps their vertex ids
        np.testing.assert_array_equal(fit.centroid.vertices, views[1].vertices)
        np.testing.assert_array_equal(fit.centroid.order, views[1].order)


class _CyclingMatcher:
    """Stub whose assignments alternate by round: good (all rows, rotation ``Q``), then bad
    (every row mapped from row 0), as discrete assignments can cycle on a class of
    different objects."""

    def __init__(self, n_views: int, q: np.ndarray) -> None:
        self.calls, self.n_views, self.q = 0, n_views, q

    def match(self, view, centroid, init=None):
        good = (self.calls // self.n_views) % 2 == 0
        self.calls += 1
        n = view.values.shape[0]
        rows = np.arange(n, dtype=np.int64)
        query = rows if good else np.zeros(n, dtype=np.int64)
        return MatchResult(self.q, query, rows, 0.0 if good else 1.0, 1, True)


def test_centroid_fit_stops_when_the_assignments_cycle_and_keeps_the_best_round(pair):
    emb, _, _, _ = pair
    view = SampledMatcher(n_samples=80).view(emb)
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(10, 10)))
    fit = fit_centroid_by_matching(_CyclingMatcher(3, q), [view] * 3, 0, max_iter=20,
                                   tol=1e-8)
    # round 1 (good) moves the centroid to X Q; round 2 (bad) lowers the objective: stop
    assert fit.converged and fit.n_iter == 2
    np.testing.assert_allclose(fit.centroid.stiefel(), view.stiefel() @ q, atol=1e-10)
    np.testing.assert_array_equal(fit.distances, np.zeros(3))  # matched to the kept round


class _DriftingMatcher:
    """Stub whose assignments never change (every row to itself) while its rotation keeps
    turning, by half as much each round: the centroid moves, the objective does not."""

    def __init__(self, n_views: int, skew: np.ndarray) -> None:
        self.calls, self.n_views, self.skew = 0, n_views, skew

    def match(self, view, centroid, init=None):
        r = self.calls // self.n_views
        self.calls += 1
        rows = np.arange(view.values.shape[0], dtype=np.int64)
        return MatchResult(expm(0.1 * 0.5**r * self.skew), rows, rows, 0.0, 1, True)


def test_centroid_fit_stops_when_a_round_gains_less_than_tol(pair):
    emb, _, _, _ = pair
    view = SampledMatcher(n_samples=80).view(emb)
    a = np.random.default_rng(1).normal(size=(10, 10))
    stub = _DriftingMatcher(3, a - a.T)
    fit = fit_centroid_by_matching(stub, [view] * 3, 0, max_iter=20, tol=1e-8)
    # round 2 moves the centroid by far more than tol, but the objective (the nuclear norm
    # of 3 copies of one Stiefel matrix: 3 p) gains nothing: the fit stops there
    assert fit.converged and fit.n_iter == 2
    moved = np.linalg.norm(view.stiefel() @ (expm(0.05 * (a - a.T)) - expm(0.1 * (a - a.T))))
    assert moved > 1e-2
    np.testing.assert_allclose(fit.centroid.stiefel(), view.stiefel() @ expm(0.05 * (a - a.T)),
                               atol=1e-10)


def test_first_match_is_kept_and_equal_to_the_bit(pair):
    from rmvm.matching.base import first_match

    emb, emb2, _, _ = pair
    m = SampledMatcher(n_samples=70)
    a, b = m.view(emb2), m.view(emb)
    kept = first_match(m, a, b)
    fresh = m.match(a, b)
    assert kept.d2 == fresh.d2
    np.testing.assert_array_equal(kept.rotation, fresh.rotation)
    np.testing.assert_array_equal(kept.query_rows, fresh.query_rows)
    # a repeat, with equal views made anew, is the kept result itself, read-only
    again = first_match(m, m.view(emb2), m.view(emb))
    assert again is kept and not again.rotation.flags.writeable
    # other parameters, or other views, are another matching
    assert first_match(SampledMatcher(n_samples=71), a, b) is not kept
    assert first_match(m, b, a) is not kept


def test_centroid_fit_is_the_same_with_the_first_round_kept(pair):
    from rmvm.matching import base

    emb, emb2, _, _ = pair
    m = RefinedMatcher(n_samples=60, n_refine=150)
    views = [m.view(emb), m.view(emb2)]
    base._KEPT.items.clear()
    cold = m.fit_centroid(views, 1, max_iter=10, tol=1e-8)
    assert len(base._KEPT.items) == 2  # each view matched to the reference view
    warm = m.fit_centroid(views, 1, max_iter=10, tol=1e-8)
    np.testing.assert_array_equal(warm.distances, cold.distances)
    np.testing.assert_array_equal(warm.centroid.values, cold.centroid.values)
    assert (warm.n_iter, warm.converged) == (cold.n_iter, cold.converged)
