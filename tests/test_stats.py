import numpy as np
import pytest
from scipy import stats as sst

from rmvm.stats import MAX_SHAPE, fit_gamma, fit_lognormal


@pytest.mark.parametrize("k,theta", [(0.7, 2.0), (3.0, 0.5), (12.0, 0.01)])
def test_gamma_mle_recovers_parameters(k, theta):
    x = np.random.default_rng(42).gamma(k, theta, size=10_000)
    fit = fit_gamma(x)
    assert fit.shape == pytest.approx(k, rel=0.02)
    assert fit.scale == pytest.approx(theta, rel=0.02)
    assert fit.newton_steps >= 1


def test_gamma_mle_matches_scipy_and_is_a_stationary_point():
    x = np.random.default_rng(3).gamma(2.5, 1.3, size=500)
    fit = fit_gamma(x)
    k_ref, _, th_ref = sst.gamma.fit(x, floc=0)
    assert fit.shape == pytest.approx(k_ref, rel=1e-4)
    assert fit.scale == pytest.approx(th_ref, rel=1e-4)
    # the log-likelihood is maximal: nudging either parameter lowers it
    ll = fit.logpdf(x).sum()
    for dk, dt in [(1.01, 1), (0.99, 1), (1, 1.01), (1, 0.99)]:
        other = type(fit)(fit.shape * dk, fit.scale * dt)
        assert other.logpdf(x).sum() < ll


def test_gamma_logpdf_matches_scipy():
    fit = fit_gamma(np.random.default_rng(0).gamma(4.0, 0.2, size=200))
    x = np.array([0.1, 0.5, 2.0])
    expected = sst.gamma.logpdf(x, fit.shape, scale=fit.scale)
    np.testing.assert_allclose(fit.logpdf(x), expected, rtol=1e-10)


def test_gamma_degenerate_cases():
    one = fit_gamma([0.3])
    assert (one.shape, one.scale) == (1.0, 0.3)
    equal = fit_gamma([0.2, 0.2, 0.2])
    assert equal.shape == MAX_SHAPE
    assert equal.shape * equal.scale == pytest.approx(0.2)
    zeros = fit_gamma([0.0, 0.0])
    assert np.isfinite(zeros.logpdf(0.0)) and np.isfinite(zeros.logpdf(1.0))
    with pytest.raises(ValueError, match="at least one"):
        fit_gamma([])
    with pytest.raises(ValueError, match="non-finite"):
        fit_gamma([1.0, np.nan])


def test_lognormal_fit_and_density():
    rng = np.random.default_rng(5)
    mu, sigma = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.05])
    lam = np.exp(rng.normal(mu, sigma, size=(5000, 3)))
    fit = fit_lognormal(lam)
    np.testing.assert_allclose(fit.mu, mu, atol=0.01)
    np.testing.assert_allclose(fit.sigma, sigma, rtol=0.03)
    point = np.exp(mu)
    expected = sum(sst.lognorm.logpdf(point[i], fit.sigma[i], scale=np.exp(fit.mu[i]))
                   for i in range(3))
    assert fit.logpdf(point) == pytest.approx(expected, rel=1e-10)
    assert fit.logpdf(lam[:4]).shape == (4,)


def test_lognormal_floor_and_errors():
    fit = fit_lognormal(np.array([[1.0, 2.0]]), min_sigma=0.05)
    np.testing.assert_allclose(fit.sigma, [0.05, 0.05])
    assert np.isfinite(fit.logpdf([1.0, 2.0]))
    with pytest.raises(ValueError, match="positive"):
        fit_lognormal(np.array([[1.0, -2.0]]))
    with pytest.raises(ValueError, match="model has 2"):
        fit.logpdf([1.0, 2.0, 3.0])


# ----------------------------------------------------------------------------- damage mixture


def _damage_groups(seed: int = 0):
    rng = np.random.default_rng(seed)
    base = np.log(np.arange(1.0, 7.0))
    return [np.exp(base + 0.2 * c + 0.01 * rng.standard_normal((5, 6))) for c in range(3)]


def test_damage_mixture_without_damage_is_the_pooled_model():
    from rmvm.stats import fit_damage_mixture, fit_pooled_lognormal

    groups = _damage_groups()
    probe = np.exp(np.log(np.arange(1.0, 7.0)) + 0.1)
    for none in (None, np.zeros((0, 6))):
        fits = fit_damage_mixture(groups, none)
        for f, g in zip(fits, fit_pooled_lognormal(groups), strict=True):
            assert f.weight == 0.0
            np.testing.assert_allclose(f.logpdf(probe), g.logpdf(probe), rtol=1e-12)


def test_damage_mixture_recognises_a_displaced_mesh():
    from rmvm.stats import fit_damage_mixture, fit_pooled_lognormal

    groups = _damage_groups()
    shift = np.array([0.5, -0.3, 0.4, 0.0, 0.2, -0.1])  # far beyond the 1 % pose spread
    damaged = np.exp(np.log(groups[1][0]) + shift)
    pooled = fit_pooled_lognormal(groups)
    fits = fit_damage_mixture(groups, shift[None, :] + 0.01, bandwidth=2.0, weight=0.5)
    scores = [f.logpdf(damaged) for f in fits]
    assert int(np.argmax(scores)) == 1
    assert scores[1] > pooled[1].logpdf(damaged) + 100  # hundreds of sigmas out, for it
    # a clean mesh still goes to its class, at no less than the pooled density + log(1 - w)
    clean = groups[2][0]
    assert int(np.argmax([f.logpdf(clean) for f in fits])) == 2
    assert fits[2].logpdf(clean) >= np.log(0.5) + pooled[2].logpdf(clean) - 1e-9


@pytest.mark.parametrize("kwargs", [{"bandwidth": 0.5}, {"weight": 1.5},
                                    {"displacements": np.zeros((2, 5))},
                                    {"displacements": np.full((2, 6), np.nan)}])
def test_damage_mixture_refuses_bad_arguments(kwargs):
    from rmvm.stats import fit_damage_mixture

    args = {"displacements": np.zeros((2, 6)), **kwargs}
    with pytest.raises(ValueError):
        fit_damage_mixture(_damage_groups(), args.pop("displacements"), **args)


def test_damage_mixture_subsamples_many_displacements():
    from rmvm.stats import fit_damage_mixture

    d = np.random.default_rng(1).normal(0, 0.1, (50, 6))
    fits = fit_damage_mixture(_damage_groups(), d, max_displacements=20)
    assert fits[0].displacements.shape == (20, 6)
    assert fits[0].displacements is fits[2].displacements
    np.testing.assert_array_equal(
        fits[0].displacements, fit_damage_mixture(_damage_groups(), d,
                                                  max_displacements=20)[0].displacements)


def test_row_logsumexp_is_scipys_to_the_bit():
    """The eigenvalue term's log-sum-exp takes SciPy's steps without its dispatch: the same
    bits on rows of one to hundreds of terms, with ties at the maximum and without."""
    from scipy.special import logsumexp

    from rmvm.stats import _logsumexp_rows

    rng = np.random.default_rng(7)
    for m in (1, 2, 3, 31, 256, 3200):
        a = -0.5 * rng.gamma(2.0, 50.0, size=(3, m))
        tied = a.copy()
        tied[:, : (m + 1) // 2] = tied.max(axis=1, keepdims=True)
        for x in (a, tied):
            np.testing.assert_array_equal(_logsumexp_rows(x), logsumexp(x, axis=1))


def test_damage_mixture_caches_its_kernels_out_of_its_pickled_state():
    import pickle

    from rmvm.stats import fit_damage_mixture

    d = np.random.default_rng(2).normal(0, 0.1, (40, 6))
    fit = fit_damage_mixture(_damage_groups(), d)[1]
    probe = _damage_groups()[1][:2]
    first = fit.logpdf(probe)
    assert {"_clean", "_damaged"} <= set(vars(fit))  # whitened once, on first use
    again = pickle.loads(pickle.dumps(fit))
    assert not {"_clean", "_damaged"} & set(vars(again))
    np.testing.assert_array_equal(again.logpdf(probe), first)
    with pytest.raises(ValueError, match="finite"):
        fit.logpdf(np.full(6, np.nan))


def test_pooled_and_mixture_models_cache_their_kernels_out_of_their_pickled_state():
    import pickle

    from rmvm.stats import fit_mixture_lognormal, fit_pooled_lognormal

    groups = _damage_groups()
    probe = groups[1][:2]
    for fit in (fit_pooled_lognormal(groups)[1], fit_mixture_lognormal(groups)[1]):
        first = fit.logpdf(probe)
        assert "_kernels" in vars(fit)  # whitened once, on first use
        again = pickle.loads(pickle.dumps(fit))
        assert "_kernels" not in vars(again)
        np.testing.assert_array_equal(again.logpdf(probe), first)


@pytest.mark.parametrize(("shape", "scale"), [(0.5, 1.0), (1.0, 2.0), (3.0, 0.2), (40.0, 0.05),
                                              (1.0 + 1e-12, 1e-3)])
def test_gamma_max_logpdf_bounds_logpdf_everywhere(shape, scale):
    """The cascade's bound of the eigenvector term: no ``x`` (0 and below the clipping
    included) gives more, and it is reached (at the mode, or at MIN_DISTANCE)."""
    from rmvm.stats import MIN_DISTANCE, GammaFit

    fit = GammaFit(shape, scale)
    top = fit.max_logpdf()
    x = np.concatenate([[0.0, MIN_DISTANCE / 2, MIN_DISTANCE], np.geomspace(1e-9, 1e3, 20001),
                        [max((shape - 1) * scale, 0.0)]])
    assert np.all(fit.logpdf(x) <= top + 1e-12 * (1 + abs(top)))
    assert np.isclose(fit.logpdf(x).max(), top, rtol=1e-9, atol=1e-9)
