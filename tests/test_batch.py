import hashlib
import json

import numpy as np
import pytest
from helpers import bumpy_ellipsoid

import rmvm.cache
from rmvm._version import __version__
from rmvm.batch import compute_spectra
from rmvm.cache import SPECTRUM_VERSION, SpectrumCache, spectrum_key
from rmvm.laplacian import implementation_version
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import SpectrumSettings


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
        np.testing.assert_array_equal(a.order, b.order)
        assert a.settings == b.settings and a.faces_digest == b.faces_digest
    # any other setting is another entry
    third = compute_spectra(good, n_eigs=9, cache=cache)
    assert third.n_cached == 0
    # a settings object and keyword overrides are the same settings
    assert compute_spectra(good, SpectrumSettings(n_eigs=8), cache=cache).n_cached == 2
    assert compute_spectra(good, SpectrumSettings(n_eigs=9), n_eigs=8, cache=cache).n_cached == 2
    assert compute_spectra(good, n_eigs=8, sample_size=500, cache=cache).n_cached == 0
    with pytest.raises(TypeError, match="jobs"):
        compute_spectra(good, n_eigs=8, jobs=2)  # renamed n_jobs


def test_parallel_equals_serial(files, tmp_path):
    good = [files[0], files[2], files[3]]
    serial = compute_spectra(good, n_eigs=8)
    parallel = compute_spectra(good, n_eigs=8, n_jobs=2)
    for a, b in zip(serial.spectra, parallel.spectra, strict=True):
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)


def test_key_depends_on_content_and_settings(files):
    mesh = load_mesh(files[0])
    s = SpectrumSettings("cotangent", 8)
    k = spectrum_key(mesh, s)
    assert k == spectrum_key(load_mesh(files[0]), s)
    assert k != spectrum_key(mesh, SpectrumSettings("belkin", 8))
    assert k != spectrum_key(mesh, SpectrumSettings("belkin", 8, {"t": 1e-3}))
    assert k != spectrum_key(mesh, s.replace(sample_size=500))
    assert k != spectrum_key(load_mesh(files[2]), s)


#: Keys computed by the code before SpectrumSettings (``spectrum_key(mesh,
#: spectrum_settings(...), sample_size)``) for ``bumpy_ellipsoid(1)``, with the package,
#: operator and pipeline versions pinned as in ``test_keys_are_those_of_the_old_code``.
#: That code did not fill holes: its keys are those of ``fill_holes=False`` (the default,
#: ``True``, is recorded in the settings and gets keys of its own).
OLD_KEYS = [
    (SpectrumSettings(fill_holes=False),
     "7d8f6f79edd25304ecb31cacda386587083144d251935c7fd2644b3ac58ea358"),
    (SpectrumSettings("belkin", 8, {"t": 1e-3, "rho": 3.0}, sample_size=500,
                      fill_holes=False),
     "d709bdb03710bd08d0770b451a06254d3007f12849390e9226715bbf156b9f7c"),
    (SpectrumSettings("belkin-geodesic", 6, {"rho": 2, "distance": "graph"}, False,
                      fill_holes=False),
     "0a9640c02c7b4f3fad1229706a75db8b64ae211565896a660d24a6863a9d438b"),
]


def test_keys_are_those_of_the_old_code(monkeypatch):
    """A cache written before SpectrumSettings still hits: same record, same hash."""
    mesh = bumpy_ellipsoid(1)
    assert mesh.digest() == "0870602817d6b7277d30d930a03db106aa595a4505c2b2a843883a7524f76e5e"
    # today's versions: the record the old code hashed, spelled out
    for settings, _ in OLD_KEYS:
        record = {"mesh": mesh.digest(), "settings": settings.as_dict(),
                  "sample_size": settings.sample_size, "version": __version__,
                  "operator_version": implementation_version(settings.laplacian),
                  "spectrum_version": SPECTRUM_VERSION}
        expected = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()
        assert spectrum_key(mesh, settings) == expected
    # pinned versions: the hashes the old code gave
    monkeypatch.setattr(rmvm.cache, "__version__", "pinned")
    monkeypatch.setattr(rmvm.cache, "SPECTRUM_VERSION", 2)
    monkeypatch.setattr(rmvm.cache, "implementation_version", lambda name: f"op-{name}")
    for settings, key in OLD_KEYS:
        assert spectrum_key(mesh, settings) == key
        assert spectrum_key(mesh, settings.replace(fill_holes=True)) != key


def test_corrupt_entry_is_recomputed(files, tmp_path):
    cache = SpectrumCache(tmp_path / "c")
    compute_spectra([files[0]], n_eigs=8, cache=cache)
    entry = next((tmp_path / "c").rglob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:100])
    again = compute_spectra([files[0]], n_eigs=8, cache=cache)
    assert again.n_cached == 0 and again.ok == [0]
    assert compute_spectra([files[0]], n_eigs=8, cache=cache).n_cached == 1
    assert not list((tmp_path / "c").rglob("*.tmp"))


def test_entry_written_before_the_order_rename_is_read(files, tmp_path):
    """Entries of rmvm 0.1.0 before ``Spectrum.sample`` became ``Spectrum.order`` store the
    farthest-point order as an array named ``sample``; they are hits, not recomputed."""
    from rmvm._npzio import read_npz, write_npz_atomic

    cache = SpectrumCache(tmp_path / "c")
    first = compute_spectra([files[0]], n_eigs=8, cache=cache).spectra[0]
    entry = next((tmp_path / "c").rglob("*.npz"))
    arrays, meta = read_npz(entry)
    arrays["sample"] = arrays.pop("order")
    write_npz_atomic(entry, arrays, meta)
    again = compute_spectra([files[0]], n_eigs=8, cache=cache)
    assert again.n_cached == 1
    assert np.array_equal(again.spectra[0].order, first.order)
    assert np.array_equal(again.spectra[0].eigenvectors, first.eigenvectors)


def test_named_hooks_are_looked_up_before_the_copy_is_made(files, tmp_path, monkeypatch):
    from rmvm import transforms
    from rmvm.transforms import TransformHook, apply_transform

    files = [f for f in files if "broken" not in f.name]
    cache = SpectrumCache(tmp_path / "c")
    hook = TransformHook("noise:2", seed=3)
    first = compute_spectra(files, n_eigs=6, cache=cache, mesh_hook=hook)
    assert first.n_cached == 0 and not first.failures
    mesh = load_mesh(files[0])
    direct = compute_spectra([files[0]], n_eigs=6,
                             mesh_hook=lambda m: apply_transform(m, "noise:2", seed=3))
    np.testing.assert_array_equal(first.spectra[0].eigenvalues, direct.spectra[0].eigenvalues)
    assert first.spectra[0].source == direct.spectra[0].source == hook.source_of(mesh)

    def no_copy(*_args, **_kwargs):
        raise AssertionError("the copy was made again")

    monkeypatch.setattr(transforms, "apply_transform", no_copy)
    again = compute_spectra(files, n_eigs=6, cache=cache, mesh_hook=hook)
    assert again.n_cached == len(files)
    for a, b in zip(first.spectra, again.spectra, strict=True):
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
        assert a.source == b.source
    # another seed or strength is another entry
    assert TransformHook("noise:2", seed=4).token != hook.token != TransformHook("noise:3",
                                                                              seed=3).token


def test_an_entry_without_the_mesh_info_gets_it_once(files, tmp_path):
    """Entries written before spectra recorded their mesh's topology and roughness are hits;
    both are added from the mesh (also of a named hook's copy) and stored, the values
    untouched."""
    from rmvm._npzio import read_npz, write_npz_atomic
    from rmvm.transforms import TransformHook

    cache = SpectrumCache(tmp_path / "c")
    hook = TransformHook("partiality:3", seed=1)
    plain = compute_spectra([files[0]], n_eigs=8, cache=cache).spectra[0]
    cut = compute_spectra([files[0]], n_eigs=8, cache=cache, mesh_hook=hook).spectra[0]
    assert plain.info["topology"] == {"boundary_loops": 0, "nonmanifold_edges": 0, "genus": 0}
    assert cut.info["topology"]["boundary_loops"] >= 1
    assert 5 < plain.info["roughness"] < 30
    for entry in (tmp_path / "c").rglob("*.npz"):
        arrays, meta = read_npz(entry)
        meta["info"].pop("topology")
        meta["info"].pop("roughness")
        write_npz_atomic(entry, arrays, meta)
    for hook_, first in ((None, plain), (hook, cut)):
        again = compute_spectra([files[0]], n_eigs=8, cache=cache, mesh_hook=hook_)
        assert again.n_cached == 1
        assert again.spectra[0].info["topology"] == first.info["topology"]
        assert again.spectra[0].info["roughness"] == first.info["roughness"]
        np.testing.assert_array_equal(again.spectra[0].eigenvectors, first.eigenvectors)
    stored = [read_npz(e)[1]["info"] for e in (tmp_path / "c").rglob("*.npz")]
    assert len(stored) == 2 and all("roughness" in info for info in stored)
