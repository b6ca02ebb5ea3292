import numpy as np
import pytest
from helpers import bumpy_ellipsoid, permuted

from rmvm.matching import RefinedMatcher, SampledMatcher, make_matcher
from rmvm.mesh import mesh_from_arrays
from rmvm.model import embedding_of, fit_class_model, shared_gamma
from rmvm.spectrum import compute_spectrum
from rmvm.stats import fit_gamma


def _jittered(mesh, seed, scale=0.01):
    rng = np.random.default_rng(seed)
    return mesh_from_arrays(mesh.vertices + rng.normal(scale=scale, size=mesh.vertices.shape),
                            mesh.faces)


def test_class_in_correspondence_uses_rows_directly():
    base = bumpy_ellipsoid(3)
    spectra = [compute_spectrum(_jittered(base, s), n_eigs=8) for s in range(4)]
    model = fit_class_model(spectra, "a", SampledMatcher(100))
    assert model.faces_digest == spectra[0].faces_digest
    assert model.converged and model.n_iter >= 1
    phi0 = model.centroid.stiefel()
    np.testing.assert_allclose(phi0.T @ phi0, np.eye(8), atol=1e-10)
    assert phi0.shape[0] == base.n_vertices
    assert np.all(model.train_distances < 0.5)
    np.testing.assert_allclose(np.exp(model.eigen.mu),
                               np.exp(np.mean([np.log(s.eigenvalues) for s in spectra], 0)))


def test_training_and_test_distances_agree_in_correspondence():
    # Poses of one triangulation with different vertex areas (stretched, jittered): scoring
    # a training mesh against its converged centroid must give its training distance; a
    # normaliser on one side only (sum sqrt(w w0) < 1) made test distances smaller.
    base = bumpy_ellipsoid(3)
    meshes = [mesh_from_arrays(_jittered(base, s, 0.02).vertices * (1.0 + 0.15 * s, 1.0, 1.0),
                               base.faces) for s in range(4)]
    spectra = [compute_spectrum(m, n_eigs=8) for m in meshes]
    assert np.std([sp.mass for sp in spectra], axis=0).max() > 1e-5  # the areas do differ
    model = fit_class_model(spectra, "a", SampledMatcher(100), tol=1e-10, max_iter=200)
    assert model.converged
    test = [model.distance(sp, SampledMatcher(100)) for sp in spectra]
    np.testing.assert_allclose(test, model.train_distances, rtol=1e-6, atol=1e-9)
    assert min(test) > 1e-3


def test_class_without_correspondence_matches_to_the_centroid():
    base = bumpy_ellipsoid(3)
    meshes = [permuted(_jittered(base, s), seed=10 + s)[0] for s in range(4)]
    spectra = [compute_spectrum(m, n_eigs=8) for m in meshes]
    matcher = SampledMatcher(150)
    model = fit_class_model(spectra, "a", matcher)
    assert model.faces_digest == ""
    assert model.centroid.n_points == 150
    phi0 = model.centroid.stiefel()
    np.testing.assert_allclose(phi0.T @ phi0, np.eye(8), atol=1e-10)
    # permuted, jittered copies of one shape: all close to their centroid
    assert np.all(model.train_distances < 1.0)
    # a different shape is far
    other = compute_spectrum(bumpy_ellipsoid(3, seed=9), n_eigs=8)
    assert model.distance(other, matcher) > 3 * model.train_distances.max()
    assert model.score(spectra[0], matcher) > model.score(other, matcher)


def test_refined_class_model_learns_a_full_resolution_centroid():
    base = bumpy_ellipsoid(3)
    meshes = [permuted(_jittered(base, s), seed=10 + s)[0] for s in range(4)]
    spectra = [compute_spectrum(m, n_eigs=8) for m in meshes]
    matcher = RefinedMatcher(n_samples=150, n_refine=400)
    model = fit_class_model(spectra, "a", matcher)
    assert model.faces_digest == "" and model.converged
    # the centroid lives on n_refine farthest-point rows, orthonormal in equal weights
    assert model.centroid.n_points == 400
    phi0 = model.centroid.stiefel()
    np.testing.assert_allclose(phi0.T @ phi0, np.eye(8), atol=1e-10)
    # training distances are the strategy's own d2, as a test mesh gets it
    test = [model.distance(sp, matcher) for sp in spectra]
    np.testing.assert_allclose(test, model.train_distances, rtol=1e-12)
    assert np.all(model.train_distances < 1.0)
    other = compute_spectrum(bumpy_ellipsoid(3, seed=9), n_eigs=8)
    assert model.distance(other, matcher) > 3 * model.train_distances.max()
    # the reference mesh's rows are the centroid's points: it is the closest member
    assert np.argmin(model.train_distances) == int(np.argmin(
        ((np.log([sp.eigenvalues for sp in spectra]) - model.eigen.mu) ** 2).sum(1)))
    again = fit_class_model(spectra, "a", matcher)
    np.testing.assert_array_equal(again.centroid.values, model.centroid.values)


def test_ablations_and_single_mesh_class():
    spec = compute_spectrum(bumpy_ellipsoid(2), n_eigs=6)
    matcher = SampledMatcher(50)
    only_values = fit_class_model([spec], "a", matcher, terms="eigenvalues")
    assert only_values.n_iter == 0
    both = fit_class_model([spec], "a", matcher)
    assert both.gamma.n_samples == 1
    assert np.isfinite(both.score(spec, matcher))
    with pytest.raises(ValueError, match="terms"):
        fit_class_model([spec], "a", matcher, terms="all")
    with pytest.raises(ValueError, match="no meshes"):
        fit_class_model([], "a", matcher)


def test_embedding_of_spectrum_is_mass_weighted():
    spec = compute_spectrum(bumpy_ellipsoid(2), n_eigs=5)
    emb = embedding_of(spec)
    np.testing.assert_allclose(emb.stiefel(), spec.stiefel())


def test_fit_class_model_asks_the_strategy_for_its_centroid():
    """No strategy test in the model: any Matcher's fit_centroid learns the centroid."""
    base = bumpy_ellipsoid(2)
    meshes = [permuted(_jittered(base, s), seed=10 + s)[0] for s in range(3)]
    spectra = [compute_spectrum(m, n_eigs=6) for m in meshes]
    calls = []

    class Recording(SampledMatcher):
        def fit_centroid(self, views, ref, *, max_iter, tol):
            calls.append((len(views), ref, max_iter, tol))
            return super().fit_centroid(views, ref, max_iter=max_iter, tol=tol)

    model = fit_class_model(spectra, "a", Recording(40), max_iter=7, tol=1e-5)
    assert calls == [(3, calls[0][1], 7, 1e-5)]
    expected = SampledMatcher(40).fit_centroid(
        [SampledMatcher(40).view(embedding_of(s)) for s in spectra], calls[0][1],
        max_iter=7, tol=1e-5)
    np.testing.assert_array_equal(model.centroid.values, expected.centroid.values)
    np.testing.assert_array_equal(model.train_distances, expected.distances)
    np.testing.assert_array_equal(model.centroid.vertices, spectra[calls[0][1]].order[:40])


def test_shared_gamma_leaves_out_the_zero_distance_of_a_one_mesh_class(synthetic_spectra):
    """A class of one mesh is its own centroid (distance 0): the pooled Gamma is the fit of
    the other classes' distances alone, as if that class were not there."""
    spectra, labels = synthetic_spectra
    matcher = make_matcher("refined", n_samples=100)
    by = {c: [s for s, lab in zip(spectra, labels, strict=True) if lab == c]
          for c in sorted(set(labels))}
    a, b, c = sorted(by)
    models = [fit_class_model(by[a], a, matcher), fit_class_model(by[b][:1], b, matcher),
              fit_class_model(by[c], c, matcher)]
    assert models[1].train_distances.size == 1 and models[1].train_distances[0] < 1e-10
    got = shared_gamma(models, [by[a][0], by[b][0], by[c][0]], matcher)
    want = fit_gamma(np.concatenate([models[0].train_distances, models[2].train_distances]))
    assert (got.shape, got.scale) == (want.shape, want.scale)
    with_zero = fit_gamma(np.concatenate([m.train_distances for m in models]))
    assert with_zero.shape < 0.5 * want.shape  # what the zero did: a far too wide Gamma
