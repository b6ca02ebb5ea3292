"""``Spectrum.to_npz`` / ``from_npz``: a plain ``.npz`` with the documented layout."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import bumpy_ellipsoid

from rmvm import SpectrumCache, compute_spectrum
from rmvm._npzio import write_npz_atomic
from rmvm.laplacian import compute_laplacian
from rmvm.spectrum import Spectrum, normalized_vertices

MESH = bumpy_ellipsoid(subdivisions=2)


@pytest.fixture(scope="module")
def spectrum():
    return compute_spectrum(MESH, n_eigs=6)


def test_layout_read_with_numpy_alone(spectrum, tmp_path):
    path = spectrum.to_npz(tmp_path / "sub" / "s.npz")
    assert path == tmp_path / "sub" / "s.npz"
    with np.load(path) as f:  # allow_pickle defaults to False
        assert sorted(f.files) == ["__meta__", "eigenvalues", "eigenvectors", "mass", "order"]
        lam, phi, mass = f["eigenvalues"], f["eigenvectors"], f["mass"]
        meta = json.loads(f["__meta__"].tobytes())
        order = f["order"]
    n = spectrum.n_vertices
    assert lam.shape == (6,) and phi.shape == (n, 6) and mass.shape == (n,)
    assert lam.dtype == phi.dtype == mass.dtype == np.float64 and order.dtype == np.int64
    assert np.all(lam > 0) and np.all(np.diff(lam) >= 0)  # lambda_0 = 0 not stored
    np.testing.assert_allclose(phi.T @ (mass[:, None] * phi), np.eye(6), atol=1e-9)
    assert mass.sum() == pytest.approx(1.0)  # unit area
    # positive sign convention: S phi = lambda A phi with S positive semi-definite
    stiffness = compute_laplacian("cotangent", normalized_vertices(MESH), MESH.faces).stiffness
    np.testing.assert_allclose(phi.T @ (stiffness @ phi), np.diag(lam), atol=1e-8 * lam[-1])
    np.testing.assert_array_equal(order, spectrum.order)
    assert meta["settings"] == spectrum.settings and meta["settings"]["n_eigs"] == 6
    assert set(meta) == {"settings", "faces_digest", "source", "info", "version"}


def test_round_trip(spectrum, tmp_path):
    back = Spectrum.from_npz(spectrum.to_npz(tmp_path / "s.npz"))
    for name in ("eigenvalues", "eigenvectors", "mass", "order"):
        np.testing.assert_array_equal(getattr(back, name), getattr(spectrum, name))
    assert back.settings == spectrum.settings
    assert back.faces_digest == spectrum.faces_digest and back.source == spectrum.source


def test_a_cache_entry_is_a_spectrum_file(spectrum, tmp_path):
    cache = SpectrumCache(tmp_path)
    path = cache.put("ab" + "0" * 62, spectrum)
    np.testing.assert_array_equal(Spectrum.from_npz(path).eigenvectors, spectrum.eigenvectors)
    np.testing.assert_array_equal(cache.get("ab" + "0" * 62).eigenvalues, spectrum.eigenvalues)


def test_other_files_are_refused_with_their_name(tmp_path):
    with pytest.raises(FileNotFoundError):
        Spectrum.from_npz(tmp_path / "missing.npz")
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(ValueError, match=r"text\.npz: not an rmvm spectrum file \(not an"):
        Spectrum.from_npz(text)
    other = write_npz_atomic(tmp_path / "other.npz", {"eigenvalues": np.ones(3)}, {})
    with pytest.raises(ValueError, match=r"other\.npz: not an rmvm spectrum file.*missing"):
        Spectrum.from_npz(other)
