import io
import json
import zipfile

import numpy as np
import pytest

from rmvm._errors import ModelFileError
from rmvm._version import __version__
from rmvm.classifier import RMVMClassifier
from rmvm.persistence import FORMAT_VERSION, load_model, save_model


@pytest.fixture(scope="module")
def model(synthetic_spectra):
    spectra, labels = synthetic_spectra
    return RMVMClassifier(n_eigs=10, n_samples=100, matching="sampled").fit(spectra, labels)


def test_round_trip_gives_identical_scores(model, synthetic_spectra, tmp_path):
    spectra, _ = synthetic_spectra
    path = save_model(model, tmp_path / "m.rmvm")
    loaded = load_model(path)
    assert loaded.get_params() == model.get_params()
    np.testing.assert_array_equal(loaded.classes_, model.classes_)
    np.testing.assert_array_equal(loaded.decision_function(spectra),
                                  model.decision_function(spectra))
    with zipfile.ZipFile(path) as zf:  # plain arrays and JSON, nothing pickled
        assert all(name.endswith(".npy") for name in zf.namelist())


def test_refined_model_round_trip(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    model = RMVMClassifier(n_eigs=10, n_samples=100, matching="refined").fit(spectra, labels)
    path = save_model(model, tmp_path / "r.rmvm")
    with zipfile.ZipFile(path) as zf:  # older readers would score it with another d2
        meta = json.loads(np.load(io.BytesIO(zf.read("__meta__.npy"))).tobytes())
        assert meta["format_version"] == FORMAT_VERSION == 9
    loaded = load_model(path)
    assert loaded.matcher().name == "refined"
    assert loaded.models_[0].centroid.n_points == model.models_[0].centroid.n_points > 100
    for a, b in zip(loaded.models_, model.models_, strict=True):
        np.testing.assert_array_equal(a.centroid.vertices, b.centroid.vertices)
    np.testing.assert_array_equal(loaded.decision_function(spectra[:3]),
                                  model.decision_function(spectra[:3]))


REFIT = "refit the model with this one \\(rmvm fit"


def test_refine_parameters_reach_the_matcher_and_round_trip(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    clf = RMVMClassifier(n_eigs=10, n_samples=60, n_refine=150, refine_iter=3)
    assert clf.matcher().params() == {"max_iter": 5, "n_samples": 60, "n_refine": 150,
                                      "refine_iter": 3}
    clf.fit(spectra[:6], labels[:6])
    # the centroids live on n_refine rows, the training spectra's farthest-point vertices
    assert clf.models_[0].centroid.n_points == 150
    path = save_model(clf, tmp_path / "r.rmvm")
    loaded = load_model(path)
    assert (loaded.n_refine, loaded.refine_iter) == (150, 3)
    assert loaded.matcher().params() == clf.matcher().params()
    np.testing.assert_array_equal(loaded.decision_function(spectra[:2]),
                                  clf.decision_function(spectra[:2]))


def test_files_of_an_older_format_are_refused(model, tmp_path):
    """Files of older formats (here: one without a ``matching`` parameter, format 4 or
    older) are refused with a message to refit; the current one loads."""
    path = save_model(model, tmp_path / "m.rmvm")
    older = tmp_path / "older.rmvm"

    def drop_matching(meta):
        meta["params"].pop("matching")
        meta["format_version"] = 4
        return meta

    _rewrite(path, older, edit_meta=drop_matching)
    with pytest.raises(ModelFileError, match=f"older.rmvm: model format version 4 .*{REFIT}"
                       ) as info:
        load_model(older)
    # the message names the rmvm that wrote the file, and asks for a refit, not an upgrade
    assert f"written by rmvm {__version__}; refit" in str(info.value)
    assert "upgrade" not in str(info.value)
    assert load_model(path).matching == model.matching


def _rewrite(src, dst, edit_meta=None, drop=None, replace=None):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if drop and name == drop:
                continue
            if name == "__meta__.npy" and edit_meta:
                arr = np.load(io.BytesIO(data))
                meta = edit_meta(json.loads(arr.tobytes()))
                buf = io.BytesIO()
                np.save(buf, np.frombuffer(json.dumps(meta).encode(), np.uint8))
                data = buf.getvalue()
            if replace and name in replace:
                buf = io.BytesIO()
                np.save(buf, replace[name], allow_pickle=True)
                data = buf.getvalue()
            zout.writestr(name, data)


def test_bad_files_give_clear_errors(model, tmp_path):
    good = save_model(model, tmp_path / "good.rmvm")
    with pytest.raises(ModelFileError, match="no such model file"):
        load_model(tmp_path / "missing.rmvm")
    truncated = tmp_path / "trunc.rmvm"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ModelFileError, match="trunc.rmvm: not a readable rmvm model "
                       r"\(truncated .npz archive") as info:
        load_model(truncated)
    assert "pickle" not in str(info.value)
    truncated.write_bytes(good.read_bytes()[:-30])  # only the end of the archive missing
    with pytest.raises(ModelFileError, match=r"\(truncated .npz archive"):
        load_model(truncated)
    future = tmp_path / "future.rmvm"
    _rewrite(good, future, edit_meta=lambda m: {**m, "format_version": FORMAT_VERSION + 1})
    newer = FORMAT_VERSION + 1
    with pytest.raises(ModelFileError, match=f"format version {newer} is not supported"):
        load_model(future)
    with pytest.raises(ModelFileError, match=REFIT):
        load_model(future)
    _rewrite(good, future, edit_meta=lambda m: {**m, "format_version": FORMAT_VERSION + 1,
                                                "rmvm_version": "9.9"})
    with pytest.raises(ModelFileError, match=r"written by rmvm 9\.9, which is newer; upgrade "
                       f"rmvm to read it, or {REFIT}"):
        load_model(future)
    garbage = tmp_path / "garbage.rmvm"
    garbage.write_bytes(b"not a model at all\n" * 20)
    with pytest.raises(ModelFileError, match=r"garbage.rmvm: not an rmvm model file "
                       r"\(not an .npz archive\)$") as info:
        load_model(garbage)
    assert "pickle" not in str(info.value)
    bad_ids = tmp_path / "bad_ids.rmvm"
    _rewrite(good, bad_ids, replace={"c0.vertices.npy": -np.ones(100, dtype=np.int64)})
    with pytest.raises(ModelFileError, match="vertex ids"):
        load_model(bad_ids)
    other = tmp_path / "other.rmvm"
    _rewrite(good, other, edit_meta=lambda m: {**m, "format": "something"})
    with pytest.raises(ModelFileError, match="not an rmvm model file"):
        load_model(other)
    missing = tmp_path / "missing_array.rmvm"
    _rewrite(good, missing, drop="c0.mu.npy")
    with pytest.raises(ModelFileError, match="incomplete or inconsistent"):
        load_model(missing)
    pickled = tmp_path / "pickled.rmvm"
    _rewrite(good, pickled, replace={"c0.mu.npy": np.array([object()], dtype=object)})
    with pytest.raises(ModelFileError, match="holds pickled Python objects") as info:
        load_model(pickled)
    assert "allow_pickle" not in str(info.value)
    tampered = tmp_path / "tampered.rmvm"
    _rewrite(good, tampered, replace={"c0.sigma.npy": -np.ones(10)})
    with pytest.raises(ModelFileError, match="non-positive sigma"):
        load_model(tampered)


def test_save_requires_a_fitted_model(tmp_path):
    with pytest.raises(ValueError, match="not fitted"):
        save_model(RMVMClassifier(), tmp_path / "x.rmvm")


def test_version_1_to_4_files_are_refused_with_a_message_to_refit(synthetic_spectra, tmp_path):
    """Files written before the pooled model (format 1: no ``cov``, no new parameters) are
    refused with a message to refit (0.x reads its current format only)."""
    spectra, labels = synthetic_spectra
    old = RMVMClassifier(n_eigs=10, n_samples=100, eigen_model="lognormal",
                         gamma_model="class", vector_weight=1.0).fit(spectra, labels)
    new_file = save_model(old, tmp_path / "v2.rmvm")
    legacy = tmp_path / "v1.rmvm"
    drop_new = ("eigen_model", "shrinkage", "gamma_model", "vector_weight")
    _rewrite(new_file, legacy, edit_meta=lambda m: {
        **m, "format_version": 1,
        "params": {k: v for k, v in m["params"].items() if k not in drop_new}})
    with pytest.raises(ModelFileError, match=f"v1.rmvm: model format version 1 .*{REFIT}"):
        load_model(legacy)
    for version in (2, 3, 4, "5", 5.0, True, None):
        stale = tmp_path / "stale.rmvm"
        _rewrite(new_file, stale, edit_meta=lambda m, v=version: {**m, "format_version": v})
        with pytest.raises(ModelFileError, match=REFIT):
            load_model(stale)
    np.testing.assert_array_equal(load_model(new_file).decision_function(spectra),
                                  old.decision_function(spectra))


def test_pooled_model_files_hold_the_covariance(model, tmp_path):
    path = save_model(model, tmp_path / "pooled.rmvm")
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(np.load(io.BytesIO(zf.read("__meta__.npy"))).tobytes())
        assert meta["format_version"] == FORMAT_VERSION  # one format for every model
        assert "c0.cov.npy" in zf.namelist()


def test_mixture_model_round_trip(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 4 != 3]
    test = [spectra[i] for i in range(len(labels)) if i % 4 == 3]
    clf = RMVMClassifier(n_eigs=10, n_samples=120, eigen_model="mixture",
                         matching="sampled").fit(
        [spectra[i] for i in train], [labels[i] for i in train],
        extra_X=test[:1], extra_y=[labels[3]])
    path = save_model(clf, tmp_path / "mixture.rmvm")
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(np.load(io.BytesIO(zf.read("__meta__.npy"))).tobytes())
        assert meta["format_version"] == FORMAT_VERSION
        assert "c0.centres.npy" in zf.namelist()
    loaded = load_model(path)
    assert [m.eigen.centres.shape[0] for m in loaded.models_] == [4, 3, 3]
    np.testing.assert_array_equal(loaded.decision_function(test), clf.decision_function(test))


def test_max_vertices_is_saved_with_the_model_and_unset_is_left_out(model, tmp_path):
    from rmvm.mesh import mesh_from_arrays
    from rmvm.spectrum import SpectrumSettings, compute_spectrum
    from rmvm.synthetic import make_collection

    shapes = make_collection(n_classes=2, n_poses=3, seed=0, n_vertices=(400, 600))
    settings = SpectrumSettings(n_eigs=8, max_vertices=450)
    spectra = [compute_spectrum(mesh_from_arrays(s.vertices, s.faces), settings)
               for s in shapes]
    labels = [s.label for s in shapes]
    assert max(s.n_vertices for s in spectra) <= 450
    with pytest.raises(ValueError, match="max_vertices"):  # another working resolution
        RMVMClassifier(n_eigs=8, matching="sampled", n_samples=100).fit(spectra, labels)
    clf = RMVMClassifier(n_eigs=8, matching="sampled", n_samples=100, max_vertices=450)
    clf.fit(spectra, labels)
    loaded = load_model(save_model(clf, tmp_path / "mv.rmvm"))
    assert loaded.max_vertices == 450
    assert loaded.spectrum_settings_["max_vertices"] == 450
    assert SpectrumSettings.from_dict(loaded.spectrum_settings_) == settings.replace(
        sample_size=SpectrumSettings.sample_size)
    np.testing.assert_array_equal(loaded.decision_function(spectra),
                                  clf.decision_function(spectra))
    with zipfile.ZipFile(save_model(model, tmp_path / "m.rmvm")) as zf:
        meta = json.loads(np.load(io.BytesIO(zf.read("__meta__.npy"))).tobytes())
    assert "max_vertices" not in meta["params"]
    assert "max_vertices" not in meta["spectrum_settings"]
