"""Class covariances between pooled and per class (RDA): formula, choice, classifier."""

import numpy as np
import pytest

from rmvm.classifier import RMVMClassifier
from rmvm.persistence import load_model, save_model
from rmvm.pooling import choose_pooling, class_covariances, fit_rda_lognormal
from rmvm.stats import fit_pooled_lognormal


def _groups(rng, spreads, means, n, p=6):
    """Log-normal eigenvalue groups, class k with isotropic log-spread ``spreads[k]``."""
    return [np.exp(m + s * rng.normal(size=(n, p))) for s, m in zip(spreads, means,
                                                                       strict=True)]


def test_class_covariances_interpolate_between_pooled_and_own_scatter():
    rng = np.random.default_rng(0)
    pooled = np.diag(rng.uniform(1, 2, 4))
    a = rng.normal(size=(10, 4))
    scatter = a.T @ a
    one = class_covariances([scatter], [10.0], pooled, 1.0)[0]
    np.testing.assert_allclose(one, pooled)
    tiny = class_covariances([scatter], [10.0], pooled, 1e-9)[0]
    np.testing.assert_allclose(tiny, scatter / 10, rtol=1e-6)
    # Friedman's weighting: the class's own scatter counts as n_c meshes, the pooled as N
    half = class_covariances([scatter, scatter], [10.0, 30.0], pooled, 0.5)
    np.testing.assert_allclose(half[0], (scatter + 40 * pooled) / 50)
    np.testing.assert_allclose(half[1], (scatter + 40 * pooled) / 70)
    with pytest.raises(ValueError, match="pooling"):
        class_covariances([scatter], [10.0], pooled, 0.0)


def test_equal_spreads_keep_the_pooled_model_exactly():
    rng = np.random.default_rng(1)
    means = [np.log(np.arange(1, 7) ** 2.0) + 0.15 * k for k in range(4)]
    groups = _groups(rng, [0.05] * 4, means, 12)
    assert choose_pooling(groups,
                          fit_pooled_lognormal(groups)[0].cov) == 1.0
    rda = fit_rda_lognormal(groups)
    pooled = fit_pooled_lognormal(groups)
    for r, q in zip(rda, pooled, strict=True):
        assert r.pooling == 1.0
        np.testing.assert_array_equal(r.cov, q.cov)
        np.testing.assert_array_equal(r.mu, q.mu)


def test_classes_of_different_spreads_get_their_own_covariances_and_classify_better():
    rng = np.random.default_rng(2)
    p = 6
    means = [np.zeros(p), np.full(p, 0.12), np.full(p, -0.12)]
    spreads = [0.01, 0.25, 0.02]  # a tight class, a wide one (a category), a tight one
    train = _groups(rng, spreads, means, 15, p)
    test = _groups(rng, spreads, means, 200, p)
    rda = fit_rda_lognormal(train)
    assert rda[0].pooling < 0.5
    # each class's variance follows its own spread
    sd = [np.sqrt(np.diag(f.cov)).mean() for f in rda]
    assert sd[1] > 4 * sd[0] and sd[1] > 4 * sd[2]

    def accuracy(fits):
        hits = 0
        for k, x in enumerate(test):
            s = np.stack([f.logpdf(x) for f in fits], axis=1)
            hits += int(np.sum(s.argmax(axis=1) == k))
        return hits / sum(len(x) for x in test)

    assert accuracy(rda) > accuracy(fit_pooled_lognormal(train)) + 0.05


def test_classifier_default_chooses_pooling_and_round_trips(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    params = dict(n_eigs=8, n_samples=80, eigen_model="pooled", terms="eigenvalues")
    clf = RMVMClassifier(**params).fit(spectra, labels)
    assert clf.pooling is None and 0 < clf.models_[0].eigen.pooling <= 1
    fixed = RMVMClassifier(**params, pooling=0.05).fit(spectra, labels)
    assert all(m.eigen.pooling == 0.05 for m in fixed.models_)
    assert not np.allclose(fixed.models_[0].eigen.cov, fixed.models_[1].eigen.cov)
    back = load_model(save_model(fixed, tmp_path / "m.rmvm"))
    assert back.pooling == 0.05 and back.models_[1].eigen.pooling == 0.05
    np.testing.assert_array_equal(back.decision_function(spectra),
                                  fixed.decision_function(spectra))
    with pytest.raises(ValueError, match="pooling"):
        RMVMClassifier(pooling=0.0).check_params()
    with pytest.raises(ValueError, match="pooling"):
        RMVMClassifier(pooling=1.5).check_params()
