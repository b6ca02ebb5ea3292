import numpy as np
import pytest

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache, spectrum_key
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import spectrum_settings


@pytest.fixture()
def files(synthetic_manifest, tmp_path):
    paths = sorted(synthetic_manifest.parent.glob("*/*.off"))[:3]
    bad = tmp_path / "broken.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")  # truncated
    return [paths[0], bad, paths[1], paths[2]]


def test_batch_reports_the_bad_file_and_keeps_the_rest(files, tmp_path):
    res = compute_spectra(files, n_eigs=8, cache=SpectrumCache(tmp_path / "c"))
    assert res.ok == [0, 2, 3]
    assert list(res.failures) == [1]
    assert "broken.off" in res.failures[1]
    assert res.spectra[1] is None


def test_second_run_hits_the_cache_with_identical_results(files, tmp_path):
    cache = SpectrumCache(tmp_path / "c")
    good = [files[0], files[2]]
    first = compute_spectra(good, n_eigs=8, cache=cache)
    assert first.n_cached == 0
    second = compute_spectra(good, n_eigs=8, cache=cache)
    assert second.n_cached == 2
    for a, b in zip(first.spectra, second.spectra, strict=True):
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
        np.testing.assert_array_equal(a.sample, b.sample)
        assert a.settings == b.settings and a.faces_digest == b.faces_digest
    # any other setting is another entry
    third = compute_spectra(good, n_eigs=9, cache=cache)
    assert third.n_cached == 0


def test_parallel_equals_serial(files, tmp_path):
    good = [files[0], files[2], files[3]]
    serial = compute_spectra(good, n_eigs=8)
    parallel = compute_spectra(good, n_eigs=8, jobs=2)
    for a, b in zip(serial.spectra, parallel.spectra, strict=True):
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)


def test_key_depends_on_content_and_settings(files):
    mesh = load_mesh(files[0])
    s = spectrum_settings("cotangent", 8)
    k = spectrum_key(mesh, s, 1000)
    assert k == spectrum_key(load_mesh(files[0]), s, 1000)
    assert k != spectrum_key(mesh, spectrum_settings("belkin", 8), 1000)
    assert k != spectrum_key(mesh, spectrum_settings("belkin", 8, {"t": 1e-3}), 1000)
    assert k != spectrum_key(mesh, s, 500)
    assert k != spectrum_key(load_mesh(files[2]), s, 1000)


def test_corrupt_entry_is_recomputed(files, tmp_path):
    cache = SpectrumCache(tmp_path / "c")
    compute_spectra([files[0]], n_eigs=8, cache=cache)
    entry = next((tmp_path / "c").rglob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:100])
    again = compute_spectra([files[0]], n_eigs=8, cache=cache)
    assert again.n_cached == 0 and again.ok == [0]
    assert compute_spectra([files[0]], n_eigs=8, cache=cache).n_cached == 1
    assert not list((tmp_path / "c").rglob("*.tmp"))
