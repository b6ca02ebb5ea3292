"""Statistics edge cases: degenerate classes, extreme eigenvalues, meshes far from every class.

Known answers used: the Gamma MLE equation ``log k - digamma(k) = log(mean x) - mean(log x)``;
scale equivariance (Gamma scale and log-normal ``mu`` move with the data, shape and
``sigma`` do not; the log-normal density picks up the Jacobian ``-p log c``), hence
posteriors that do not change when every eigenvalue is multiplied by the same factor.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import digamma

from rmvm.classifier import RMVMClassifier
from rmvm.stats import MAX_SHAPE, MIN_DISTANCE, fit_gamma, fit_lognormal

P = 10


#: The paper's per-class statistics, whose degenerate cases these tests pin down.
PAPER_STATS = {"eigen_model": "lognormal", "gamma_model": "class", "vector_weight": 1.0}


def _clf(**kw) -> RMVMClassifier:
    return RMVMClassifier(n_eigs=P, n_samples=100, **{**PAPER_STATS, **kw})


def _scaled(spec, factor):
    return dataclasses.replace(spec, eigenvalues=spec.eigenvalues * factor)


def _check_posteriors(clf, test):
    scores = clf.decision_function(test)
    proba = clf.predict_proba(test)
    assert np.all(np.isfinite(scores))
    assert not np.any(np.isnan(proba)) and np.all(proba >= 0)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(clf.predict(test), clf.classes_[np.argmax(scores, axis=1)])
    return scores, proba


# -- the fits themselves ---------------------------------------------------------------------
@pytest.mark.parametrize("x", [
    [0.0], [0.3], [0.0] * 5, [0.5] * 5, [0.5, 0.5 * (1 + 1e-13)], [1e8, 2e8, 3e8],
    [1e-12, 2e-12], [1e-9, 1e-9, 1.0], [1e-300, 1e300],
], ids=["one-zero", "one", "all-zero", "all-equal", "nearly-equal", "huge", "below-floor",
        "spread", "extreme"])
def test_gamma_fit_of_degenerate_samples_is_finite(x):
    fit = fit_gamma(np.array(x))
    assert np.isfinite(fit.shape) and 0 < fit.shape <= MAX_SHAPE
    assert np.isfinite(fit.scale) and fit.scale > 0
    clipped = np.maximum(x, MIN_DISTANCE)
    assert fit.shape * fit.scale == pytest.approx(clipped.mean(), rel=1e-12)  # mean kept
    # Squared distances lie in [0, 4p]; far beyond that is still finite.
    logp = fit.logpdf(np.array([0.0, MIN_DISTANCE, 1e-3, 1.0, 80.0, 1e8]))
    assert np.all(np.isfinite(logp))


def test_gamma_fit_fallbacks_and_mle():
    assert fit_gamma(np.array([0.3])).shape == 1.0  # one sample: an exponential
    assert fit_gamma(np.zeros(4)).shape == MAX_SHAPE  # all equal: the capped shape
    x = np.random.default_rng(0).gamma(3.0, 2.0, size=4000)
    fit = fit_gamma(x)
    s = np.log(x.mean()) - np.log(x).mean()
    assert np.log(fit.shape) - digamma(fit.shape) == pytest.approx(s, rel=1e-9)
    assert fit.shape == pytest.approx(3.0, rel=0.08) and fit.scale == pytest.approx(2.0, rel=0.08)


@pytest.mark.parametrize("factor", [1e8, 1e-4])
def test_gamma_fit_is_scale_equivariant(factor):
    # Down to MIN_DISTANCE, an absolute floor: squared distances are dimensionless.
    x = np.random.default_rng(1).gamma(2.0, 0.2, size=50) + 1e-3
    base, scaled = fit_gamma(x), fit_gamma(x * factor)
    assert scaled.shape == pytest.approx(base.shape, rel=1e-9)
    assert scaled.scale == pytest.approx(base.scale * factor, rel=1e-9)
    np.testing.assert_allclose(scaled.logpdf(x * factor), base.logpdf(x) - np.log(factor),
                               rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("factor", [1.0, 1e8, 1e-8])
def test_lognormal_fit_of_identical_and_extreme_eigenvalues(factor):
    lam = factor * np.tile(np.arange(1.0, P + 1), (4, 1))  # four identical meshes
    fit = fit_lognormal(lam, min_sigma=1e-2)
    np.testing.assert_allclose(fit.mu, np.log(lam[0]), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(fit.sigma, np.full(P, 1e-2))
    expected = -P * (np.log(1e-2) + 0.5 * np.log(2 * np.pi)) - np.log(lam[0]).sum()
    assert fit.logpdf(lam[0]) == pytest.approx(expected, rel=1e-12)
    far = fit.logpdf(lam[0] * 100.0)
    assert np.isfinite(far)
    z = np.log(100.0) / 1e-2
    assert far == pytest.approx(expected - P * (0.5 * z**2 + np.log(100.0)), rel=1e-12)
    assert np.isfinite(fit.logpdf(np.zeros(P)))  # clipped at the smallest positive float


# -- the classifier on degenerate classes ----------------------------------------------------
def test_a_class_of_one_mesh(synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = spectra[:4] + [spectra[4]] + spectra[8:11]
    y = labels[:4] + [labels[4]] + labels[8:11]
    clf = _clf().fit(train, y)
    lonely = clf.models_[list(clf.classes_).index(labels[4])]
    assert lonely.gamma.n_samples == 1 and lonely.gamma.shape == 1.0
    np.testing.assert_array_equal(lonely.eigen.sigma, np.full(P, 1e-2))
    test = [spectra[4], spectra[5], spectra[3], spectra[11]]
    scores, proba = _check_posteriors(clf, test)
    assert clf.predict(test[:1])[0] == labels[4]  # its own mesh
    assert list(clf.predict([spectra[3], spectra[11]])) == [labels[3], labels[11]]


def test_pooled_statistics_with_a_class_of_one_mesh_and_one_of_identical_meshes(
        synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = [spectra[0]] * 4 + [spectra[4]] + spectra[8:11]
    y = ["twins"] * 4 + [labels[4]] + labels[8:11]
    clf = _clf(eigen_model="pooled", gamma_model="pooled", vector_weight=0.5).fit(train, y)
    # the pooled Gamma: the 4 + 3 distances of the two larger classes; the one-mesh class's
    # distance 0 (it is its own centroid) says nothing of the spread and is left out
    assert np.isfinite(clf.models_[0].gamma.shape) and clf.models_[0].gamma.n_samples == 7
    assert np.linalg.eigvalsh(clf.models_[0].eigen.cov).min() > 0
    test = [spectra[0], spectra[4], spectra[9], _scaled(spectra[0], 100.0)]
    _check_posteriors(clf, test)
    assert list(clf.predict(test[:3])) == ["twins", labels[4], labels[9]]


def test_a_class_of_identical_meshes(synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = [spectra[0]] * 4 + spectra[4:8]
    y = ["twins"] * 4 + labels[4:8]
    clf = _clf().fit(train, y)
    twins = clf.models_[list(clf.classes_).index("twins")]
    assert np.all(twins.train_distances <= 1e-10)  # all training distances 0
    assert twins.gamma.shape == MAX_SHAPE and np.isfinite(twins.gamma.scale)
    np.testing.assert_allclose(twins.eigen.mu, np.log(spectra[0].eigenvalues[:P]), rtol=1e-12)
    np.testing.assert_array_equal(twins.eigen.sigma, np.full(P, 1e-2))
    test = [spectra[0], spectra[1], spectra[6], _scaled(spectra[0], 100.0)]
    scores, _ = _check_posteriors(clf, test)
    assert clf.predict(test[:1])[0] == "twins"
    assert clf.predict(test[2:3])[0] == labels[6]


@pytest.mark.parametrize("factor", [1e8, 1e-8])
def test_huge_and_tiny_eigenvalues_give_the_same_posteriors(synthetic_spectra, factor):
    spectra, labels = synthetic_spectra
    train, test = spectra[:3] + spectra[4:7] + spectra[8:11], spectra[3::4]
    y = labels[:3] + labels[4:7] + labels[8:11]
    base = _clf().fit(train, y)
    scaled = _clf().fit([_scaled(s, factor) for s in train], y)
    test_scaled = [_scaled(s, factor) for s in test]
    scores, proba = _check_posteriors(scaled, test_scaled)
    # The log-normal Jacobian shifts every class's score by the same -p log(factor).
    np.testing.assert_allclose(scores, base.decision_function(test) - P * np.log(factor),
                               rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(proba, base.predict_proba(test), atol=1e-9)
    assert list(scaled.predict(test_scaled)) == labels[3::4]


def test_a_mesh_far_from_every_class(synthetic_spectra):
    spectra, labels = synthetic_spectra
    clf = _clf(cascade=None).fit(spectra, labels)  # every class's score, not bounds
    # Eigenvalues of a class-0 mesh x100 on the eigenvectors of a class-2 mesh.
    far = dataclasses.replace(spectra[8], eigenvalues=spectra[0].eigenvalues * 100.0,
                              source="far")
    farther = dataclasses.replace(far, eigenvalues=spectra[0].eigenvalues * 1000.0)
    scores, proba = _check_posteriors(clf, [far, farther])
    # Far out the eigenvalue term dominates: the ranking of the classes is that of the
    # standardised distance sum_i ((log lambda_i - mu_i) / sigma_i)^2, closest first.
    loglam = np.log(far.eigenvalues[:P])
    dist = np.array([(((loglam - m.eigen.mu) / m.eigen.sigma) ** 2).sum() for m in clf.models_])
    assert np.argsort(-scores[0]).tolist() == np.argsort(dist).tolist()
    # A further mesh scores lower for every class, by the known log-normal difference
    # (same eigenvectors, so the Gamma term cancels).
    step = np.log(10.0)
    expected = np.array([(-0.5 * (((loglam + step - m.eigen.mu) / m.eigen.sigma) ** 2
                                  - ((loglam - m.eigen.mu) / m.eigen.sigma) ** 2)
                          - step).sum() for m in clf.models_])
    np.testing.assert_allclose(scores[1] - scores[0], expected, rtol=1e-9)
    assert np.all(scores[1] < scores[0])
    # The winner takes (numerically) all, without NaN from the huge score gaps.
    assert proba[0].max() == pytest.approx(1.0, abs=1e-12)
