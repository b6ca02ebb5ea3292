"""Pooled eigenvalue model, Gamma-term weight and the few-shot split."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from rmvm.classifier import RMVMClassifier
from rmvm.evaluation.protocol import few_shot_split
from rmvm.persistence import load_model, save_model
from rmvm.stats import (
    MixtureLogNormalFit,
    PooledLogNormalFit,
    fit_mixture_lognormal,
    fit_pooled_lognormal,
)


def _groups(rng, cov, means, n):
    return [np.exp(rng.multivariate_normal(m, cov, size=n)) for m in means]


def test_pooled_fit_recovers_shared_covariance_and_means():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 4))
    cov = 0.01 * (a @ a.T + 0.5 * np.eye(4))
    means = [np.log([2.0, 5.0, 9.0, 14.0]) + 0.3 * k for k in range(5)]
    fits = fit_pooled_lognormal(_groups(rng, cov, means, 4000), shrinkage=0.0)
    assert len(fits) == 5
    for fit, m in zip(fits, means, strict=True):
        np.testing.assert_allclose(fit.mu, m, atol=0.01)
        assert fit.cov is fits[0].cov  # one shared matrix
    np.testing.assert_allclose(fits[0].cov, cov, rtol=0.08, atol=2e-4)


def test_ledoit_wolf_shrinkage_is_small_for_plenty_of_data_and_large_for_little():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(6, 6))
    cov = 0.01 * (a @ a.T + np.eye(6))
    means = [np.zeros(6) + k for k in range(3)]
    many = fit_pooled_lognormal(_groups(rng, cov, means, 2000))[0].shrinkage
    few = fit_pooled_lognormal(_groups(rng, cov, means, 3))[0].shrinkage
    assert 0.0 <= many < 0.05 < few <= 1.0


def test_pooled_logpdf_is_the_multivariate_lognormal_density():
    rng = np.random.default_rng(2)
    cov = np.array([[0.02, 0.01], [0.01, 0.03]])
    fit = PooledLogNormalFit(np.log([3.0, 7.0]), cov, 0.0)
    lam = np.exp(rng.multivariate_normal(fit.mu, cov, size=5))
    expected = multivariate_normal(fit.mu, cov).logpdf(np.log(lam)) - np.log(lam).sum(axis=1)
    np.testing.assert_allclose(fit.logpdf(lam), expected, rtol=1e-12)
    assert fit.logpdf(lam[0]) == pytest.approx(expected[0], rel=1e-12)
    np.testing.assert_allclose(fit.sigma, np.sqrt([0.02, 0.03]))
    with pytest.raises(ValueError, match="the model has 2"):
        fit.logpdf(np.ones(3))


def test_pooled_fit_with_one_mesh_per_class_and_identical_meshes_stays_finite():
    one = fit_pooled_lognormal([np.array([[1.0, 2.0, 3.0]]), np.array([[2.0, 3.0, 4.0]])])
    # one mesh per class: the mean variance of the class means (ddof 1), isotropic
    v = np.mean(np.log([2.0, 1.5, 4.0 / 3.0]) ** 2 / 2.0)
    np.testing.assert_allclose(one[0].cov, v * np.eye(3), rtol=1e-12)
    alone = fit_pooled_lognormal([np.array([[1.0, 2.0, 3.0]])])
    np.testing.assert_allclose(alone[0].cov, 1e-4 * np.eye(3))  # min_sigma**2: nothing more
    same = fit_pooled_lognormal([np.tile([1.0, 2.0, 3.0], (4, 1)),
                                 np.tile([2.0, 3.0, 4.0], (3, 1))])
    assert np.all(np.isfinite(same[0].logpdf(np.array([1.0, 2.0, 3.0]))))
    assert np.linalg.eigvalsh(same[0].cov).min() > 0
    with pytest.raises(ValueError, match="positive"):
        fit_pooled_lognormal([np.array([[1.0, -2.0]])])


def test_one_mesh_per_class_gives_cautious_posteriors_and_the_same_nearest_class():
    """Classes of one training mesh: within-class sd 0.05 and class means 0.05 apart (log
    units, p = 10). The floor ``min_sigma = 0.01`` would be five times too narrow and give
    wrong answers with p >= 0.99; the spread of the class means bounds the within-class
    spread from above, so the posteriors are cautious, and the nearest class is the same."""
    rng = np.random.default_rng(7)
    p, n_classes, within = 10, 6, 0.05
    wrong_sure, floor_wrong_sure, n_wrong = 0, 0, 0
    for _ in range(50):
        centres = rng.normal(scale=0.05, size=(n_classes, p)) + np.log(np.arange(1, p + 1))
        train = [np.exp(c + rng.normal(scale=within, size=(1, p))) for c in centres]
        fits = fit_pooled_lognormal(train)
        floor = [PooledLogNormalFit(f.mu, 1e-4 * np.eye(p), 1.0) for f in fits]
        for truth, c in enumerate(centres):
            lam = np.exp(c + rng.normal(scale=within, size=p))
            for models, counter in ((fits, "new"), (floor, "floor")):
                logp = np.array([m.logpdf(lam) for m in models])
                post = np.exp(logp - logp.max())
                post /= post.sum()
                if counter == "new":
                    wrong = post.argmax() != truth
                    n_wrong += wrong
                    wrong_sure += wrong and post.max() >= 0.99
                    nearest = np.argmin([np.sum((np.log(lam) - m.mu) ** 2) for m in fits])
                    assert post.argmax() == nearest  # isotropic: the Euclidean nearest class
                else:
                    floor_wrong_sure += post.argmax() != truth and post.max() >= 0.99
    assert n_wrong > 50  # a hard task: many wrong answers either way
    assert floor_wrong_sure > 0.5 * n_wrong  # the floor is sure of most of them
    assert wrong_sure <= 0.02 * n_wrong


def test_few_shot_split_is_seeded_and_stratified():
    labels = np.repeat(["a", "b", "c"], [5, 4, 6])
    train, test = few_shot_split(labels, 3, np.random.default_rng(0))
    assert sorted(np.concatenate([train, test]).tolist()) == list(range(15))
    for c in "abc":
        assert int(np.sum(labels[train] == c)) == 3
    again = few_shot_split(labels, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(again[0], train)
    other = few_shot_split(labels, 3, np.random.default_rng(1))
    assert not np.array_equal(other[0], train)
    with pytest.raises(ValueError, match="class 'b' has 4 meshes"):
        few_shot_split(labels, 4, np.random.default_rng(0))


def test_classifier_pooled_model_weight_and_round_trip(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 3 != 0]
    test = [spectra[i] for i in range(len(labels)) if i % 3 == 0]
    params = dict(n_eigs=8, n_samples=80, eigen_model="pooled", vector_weight=1.0,
                  cascade=None)  # every class scored in full: the terms add up
    clf = RMVMClassifier(**params).fit([spectra[i] for i in train], [labels[i] for i in train])
    assert all(isinstance(m.eigen, PooledLogNormalFit) for m in clf.models_)
    assert clf.models_[0].eigen.cov is clf.models_[1].eigen.cov
    both = clf.decision_function(test)
    eig = clf.set_params(terms="eigenvalues").decision_function(test)
    vec = clf.set_params(terms="eigenvectors").decision_function(test)
    np.testing.assert_allclose(both, eig + vec, rtol=1e-12)
    clf.set_params(terms="both", vector_weight=0.25)
    np.testing.assert_allclose(clf.decision_function(test), eig + 0.25 * vec, rtol=1e-12)
    path = save_model(clf, tmp_path / "m.rmvm")
    back = load_model(path).set_params(cascade=None)  # not saved: an execution parameter
    assert back.eigen_model == "pooled" and back.vector_weight == 0.25
    np.testing.assert_array_equal(back.decision_function(test), clf.decision_function(test))
    with pytest.raises(ValueError, match="eigen_model"):
        RMVMClassifier(eigen_model="gaussian").fit(test, ["x"] * len(test))


def test_mixture_logpdf_is_the_mean_of_kernel_densities():
    rng = np.random.default_rng(4)
    groups = [np.exp(rng.normal(loc, 0.05, size=(6, 3))) for loc in (0.0, 1.0)]
    extra = [np.exp(rng.normal(0.5, 0.05, size=(2, 3))), None]
    fits = fit_mixture_lognormal(groups, extra)
    pooled = fit_pooled_lognormal(groups)
    np.testing.assert_array_equal(fits[0].cov, pooled[0].cov)  # the kernel: clean covariance
    assert fits[0].centres.shape == (8, 3) and fits[1].centres.shape == (6, 3)
    lam = np.exp(rng.normal(0.3, 0.2, size=(4, 3)))
    for fit in fits:
        dens = np.mean([multivariate_normal(c, fit.cov).pdf(np.log(lam))
                        for c in fit.centres], axis=0)
        np.testing.assert_allclose(fit.logpdf(lam),
                                   np.log(dens) - np.log(lam).sum(axis=1), rtol=1e-10)
        assert fit.logpdf(lam[0]) == pytest.approx(fit.logpdf(lam)[0])
    # one centre is the pooled log-normal centred there
    single = MixtureLogNormalFit(np.log(groups[0][:1]), pooled[0].cov, pooled[0].shrinkage)
    at = PooledLogNormalFit(np.log(groups[0][0]), pooled[0].cov, pooled[0].shrinkage)
    np.testing.assert_allclose(single.logpdf(lam), at.logpdf(lam), rtol=1e-12)
    with pytest.raises(ValueError, match="extra has 1 groups"):
        fit_mixture_lognormal(groups, extra[:1])


def test_classifier_mixture_uses_extra_spectra_as_centres_only(synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 4 != 3]
    test = [i for i in range(len(labels)) if i % 4 == 3]
    xs, ys = [spectra[i] for i in train], [labels[i] for i in train]
    plain = RMVMClassifier(n_eigs=10, n_samples=120, eigen_model="mixture").fit(xs, ys)
    more = RMVMClassifier(n_eigs=10, n_samples=120, eigen_model="mixture").fit(
        xs, ys, extra_X=[spectra[i] for i in test], extra_y=[labels[i] for i in test])
    for a, b in zip(plain.models_, more.models_, strict=True):
        assert b.eigen.centres.shape[0] == a.eigen.centres.shape[0] + 1
        np.testing.assert_array_equal(a.eigen.cov, b.eigen.cov)
        np.testing.assert_array_equal(a.centroid.values, b.centroid.values)
        assert a.gamma == b.gamma
    # a test mesh that is a centre of its own class scores at least as high there
    own = more.set_params(terms="eigenvalues").decision_function(
        [spectra[i] for i in test])
    assert list(np.argmax(own, axis=1)) == [0, 1, 2]
    assert list(plain.predict([spectra[i] for i in test])) == [labels[i] for i in test]
    with pytest.raises(ValueError, match="mixture' only"):
        RMVMClassifier(n_eigs=10).fit(xs, ys, extra_X=xs[:1], extra_y=ys[:1])
    with pytest.raises(ValueError, match="not in y"):
        RMVMClassifier(n_eigs=10, eigen_model="mixture").fit(xs, ys, extra_X=xs[:1],
                                                             extra_y=["nope"])
    with pytest.raises(ValueError, match="both extra_X and extra_y"):
        RMVMClassifier(n_eigs=10, eigen_model="mixture").fit(xs, ys, extra_X=xs[:1])
    other = [type(s)(s.eigenvalues, s.eigenvectors, s.mass, s.order,
                     dict(s.settings, laplacian="belkin"), s.faces_digest, s.source)
             for s in xs[:1]]
    with pytest.raises(ValueError, match="extra spectra were computed with other settings"):
        RMVMClassifier(n_eigs=10, eigen_model="mixture").fit(xs, ys, extra_X=other,
                                                             extra_y=ys[:1])
    with pytest.raises(ValueError, match=r"training spectrum 0 \(class-0/0\)"):
        RMVMClassifier(n_eigs=10, eigen_model="mixture").fit(other + xs[1:], ys)
