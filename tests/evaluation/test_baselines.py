import math

import numpy as np
import pytest
from helpers import bumpy_ellipsoid, permuted
from sklearn.exceptions import NotFittedError

from rmvm.evaluation.baselines import (
    HKSDescriptor,
    ShapeDNA,
    WKSDescriptor,
    heat_kernel_signature,
    hks_times,
    pool_signature,
    wave_kernel_signature,
    wks_energies,
)
from rmvm.evaluation.registry import available_methods, make_method
from rmvm.mesh import mesh_from_arrays
from rmvm.spectrum import Spectrum, compute_spectrum

NAMES = ("shapedna", "hks", "wks")
CLASSES = {"shapedna": ShapeDNA, "hks": HKSDescriptor, "wks": WKSDescriptor}


def _hand_spectrum(eigenvalues=(2.0, 5.0)):
    """4 vertices of mass 1/4; phi_1 = sqrt2 (1, 0, -1, 0), phi_2 = sqrt2 (0, 1, 0, -1).

    Mass-orthonormal, orthogonal to the constant, and phi_i^2 is 2 on the support of mode
    i: h_t = 1 + 2 exp(-lambda_1 t) at vertices 0 and 2, 1 + 2 exp(-lambda_2 t) at 1, 3.
    """
    r = math.sqrt(2.0)
    phi = np.array([[r, 0.0], [0.0, r], [-r, 0.0], [0.0, -r]])
    return Spectrum(np.asarray(eigenvalues, dtype=float), phi, np.full(4, 0.25),
                    np.arange(4), {"laplacian": "hand", "n_eigs": 2})


def _split(spectra, labels):
    """Train on the first 3 poses of each class, test on the 4th (ordered class, pose)."""
    labels = np.asarray(labels)
    test = np.array([np.flatnonzero(labels == c)[-1] for c in np.unique(labels)])
    train = np.setdiff1d(np.arange(len(labels)), test)
    return ([spectra[i] for i in train], labels[train], [spectra[i] for i in test],
            labels[test])


@pytest.fixture(scope="module")
def ellipsoid_spectra():
    """A bumpy ellipsoid, the same mesh with permuted vertices, and a scaled copy."""
    mesh = bumpy_ellipsoid(subdivisions=3)
    shuffled, _ = permuted(mesh)
    scaled = mesh_from_arrays(mesh.vertices * 3.7 + 1.0, mesh.faces, source="scaled")
    return [compute_spectrum(m, n_eigs=10) for m in (mesh, shuffled, scaled)]


@pytest.mark.parametrize("name", NAMES)
def test_registered_and_made_with_rmvm_parameters(name):
    assert name in available_methods()
    method = make_method(name, n_eigs=10, n_samples=100, matching="sampled")
    assert isinstance(method, CLASSES[name])
    assert method.n_eigs == 10 and method.name == name
    assert make_method(name).n_eigs == 20


@pytest.mark.parametrize("name", NAMES)
def test_fit_predict_shapes_and_held_out_poses(name, synthetic_spectra):
    train_x, train_y, test_x, test_y = _split(*synthetic_spectra)
    method = make_method(name, n_eigs=10).fit(train_x, train_y)
    assert list(method.classes_) == sorted(set(train_y))
    scores = method.decision_function(test_x)
    assert scores.shape == (3, 3) and np.all(np.isfinite(scores))
    assert np.all(scores <= 0)  # minus distances
    predicted = method.classes_[np.argmax(scores, axis=1)]
    assert np.sum(predicted == test_y) >= 2
    desc = method.descriptors(test_x)
    assert desc.shape[0] == 3
    assert np.allclose(-method.descriptor_distance(desc, method.class_means_), scores)


@pytest.mark.parametrize("name", NAMES)
def test_descriptors_invariant_to_vertex_order_and_scale(name, synthetic_spectra,
                                                          ellipsoid_spectra):
    method = make_method(name, n_eigs=10).fit(*synthetic_spectra)
    base, shuffled, scaled = method.descriptors(ellipsoid_spectra)
    assert np.allclose(shuffled, base, rtol=1e-6, atol=1e-6)
    assert np.allclose(scaled, base, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_clone_is_unfitted_with_equal_params(name, synthetic_spectra):
    method = make_method(name, n_eigs=10).fit(*synthetic_spectra)
    copy = method.clone()
    assert type(copy) is type(method) and copy is not method
    assert copy.get_params() == method.get_params()
    assert not hasattr(copy, "classes_") and not hasattr(copy, "class_means_")
    with pytest.raises(NotFittedError):
        copy.decision_function(synthetic_spectra[0][:1])


def test_shapedna_descriptor_transforms(synthetic_spectra):
    spectra = synthetic_spectra[0][:2]
    lam = np.array([s.eigenvalues[:5] for s in spectra])
    # No fit needed: the descriptor is the (transformed) eigenvalue sequence.
    assert np.allclose(ShapeDNA(n_eigs=5).descriptors(spectra), np.log(lam))
    assert np.allclose(ShapeDNA(5, "index").descriptors(spectra), lam / np.arange(1, 6))
    assert np.allclose(ShapeDNA(5, "raw").descriptors(spectra), lam)
    with pytest.raises(ValueError, match="eigenpairs"):
        ShapeDNA(n_eigs=13).descriptors(spectra)
    with pytest.raises(ValueError, match="transform"):
        ShapeDNA(transform="cube")


def test_hks_closed_form_and_time_grid():
    spec = _hand_spectrum((2.0, 5.0))
    t = np.array([0.01, 0.3, 2.0])
    h = heat_kernel_signature(spec, t)
    a, b = 1 + 2 * np.exp(-2.0 * t), 1 + 2 * np.exp(-5.0 * t)
    assert np.allclose(h, [a, b, a, b])
    assert np.allclose(heat_kernel_signature(spec, t, include_constant=False),
                       [a - 1, b - 1, a - 1, b - 1])
    # Mass-weighted moments of log h: half the mass at each value.
    pooled = pool_signature(np.log(h), spec.mass)
    assert np.allclose(pooled, np.r_[(np.log(a) + np.log(b)) / 2,
                                     np.abs(np.log(a) - np.log(b)) / 2])
    times = hks_times(2.0, 5.0, 16)
    assert times[0] == pytest.approx(4 * math.log(10) / 5.0)
    assert times[-1] == pytest.approx(4 * math.log(10) / 2.0)
    assert np.allclose(np.diff(np.log(times)), np.log(times[1] / times[0]))


def test_wks_closed_form_grid_and_normalisation(synthetic_spectra):
    spec = _hand_spectrum((2.0, 5.0))
    e, sigma = np.array([0.5, 1.2]), 0.4
    w = np.exp(-(e[None, :] - np.log([[2.0], [5.0]])) ** 2 / (2 * sigma**2))  # (2, E)
    first, second = 2 * w[0] / w.sum(0), 2 * w[1] / w.sum(0)
    assert np.allclose(wave_kernel_signature(spec, e, sigma), [first, second, first, second])
    energies, sigma = wks_energies(3.0, 200.0, 100)
    delta = (math.log(200.0) - math.log(3.0)) / 100
    assert sigma == pytest.approx(7 * delta)
    assert energies[0] == pytest.approx(math.log(3.0) + 2 * sigma)
    assert energies[-1] == pytest.approx(math.log(200.0) - 2 * sigma)
    with pytest.raises(ValueError, match="n_energies"):
        wks_energies(3.0, 200.0, 28)
    # Mass-orthonormal eigenvectors: every energy column has mass-weighted mean 1.
    real = synthetic_spectra[0][0]
    energies, sigma = wks_energies(real.eigenvalues[0], real.eigenvalues[-1], 50)
    wks = wave_kernel_signature(real, energies, sigma)
    assert wks.shape == (real.n_vertices, 50) and np.all(wks >= 0)
    assert np.allclose(real.mass @ wks / real.mass.sum(), 1.0)


def test_histogram_pooling_sums_to_one_per_feature():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(50, 3))
    mass = rng.random(50)
    hist = pool_signature(values, mass, "histogram", (np.full(3, -1.0), np.full(3, 1.0)), 4)
    assert hist.shape == (12,)
    assert np.allclose(hist.reshape(3, 4).sum(axis=1), 1.0)
    # Values beyond the edges go to the end bins.
    expected_first = mass[values[:, 0] < -0.5].sum() / mass.sum()
    assert hist[0] == pytest.approx(expected_first)
    with pytest.raises(ValueError, match="edges"):
        pool_signature(values, mass, "histogram")


@pytest.mark.parametrize("cls", [HKSDescriptor, WKSDescriptor])
@pytest.mark.parametrize("pooling", ["moments", "histogram"])
def test_signature_standardisation_learnt_from_training_set(cls, pooling, synthetic_spectra):
    spectra, labels = synthetic_spectra
    train_x, train_y, test_x, _ = _split(spectra, labels)
    with pytest.raises(NotFittedError):
        cls(n_eigs=10, pooling=pooling).descriptors(test_x)
    method = cls(n_eigs=10, pooling=pooling).fit(train_x, train_y)
    x = method.descriptors(train_x)
    assert x.shape == (9, method.feature_mean_.size)
    assert np.allclose(x.mean(axis=0), 0.0, atol=1e-9)
    varying = method.feature_scale_ != 1.0
    assert np.allclose(x[:, varying].std(axis=0), 1.0)
    frozen = method.feature_mean_.copy()
    method.decision_function(test_x)  # scoring must not touch the training statistics
    assert np.array_equal(method.feature_mean_, frozen)


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError):
        HKSDescriptor(pooling="max")
    with pytest.raises(ValueError):
        WKSDescriptor(n_energies=20)
    with pytest.raises(ValueError):
        ShapeDNA(n_eigs=0)
    with pytest.raises(ValueError, match="labels"):
        ShapeDNA().fit([], ["a"])


def test_hks_of_a_mesh_with_filled_holes_keeps_the_constant_mode_of_the_closed_surface():
    """With holes filled, a normalised spectrum's mass sums to less than 1, but its heat
    kernel's constant term is the closed unit-area surface's, 1: the large-time HKS of a
    sphere with holes is that of the sphere (it was 1 / mass.sum(), which moved every
    vertex's log signature and sent the HKS baseline to chance on damaged meshes)."""
    import trimesh

    from rmvm.mesh import mesh_from_arrays
    from rmvm.signatures import heat_kernel_signature, surface_area
    from rmvm.spectrum import compute_spectrum

    s = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    keep = np.linalg.norm(v[f].mean(axis=1) - [1.0, 0, 0], axis=1) > 0.4
    holed = compute_spectrum(mesh_from_arrays(v, f[keep]), n_eigs=10)
    closed = compute_spectrum(mesh_from_arrays(v, f), n_eigs=10)
    assert holed.mass.sum() < 0.99 and surface_area(holed) == 1.0
    big_t = [10.0]  # every non-constant mode has decayed: h = 1 / area
    np.testing.assert_allclose(heat_kernel_signature(holed, big_t), 1.0, rtol=1e-9)
    np.testing.assert_allclose(heat_kernel_signature(closed, big_t), 1.0, rtol=1e-9)
