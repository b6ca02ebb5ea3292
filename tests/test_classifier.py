import dataclasses

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from rmvm.classifier import RMVMClassifier


@pytest.fixture(scope="module")
def fitted(synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 4 != 3]
    test = [i for i in range(len(labels)) if i % 4 == 3]
    clf = RMVMClassifier(n_eigs=10, n_samples=120).fit([spectra[i] for i in train],
                                                        [labels[i] for i in train])
    return clf, [spectra[i] for i in test], [labels[i] for i in test]


def test_sklearn_conventions():
    clf = RMVMClassifier(n_eigs=7, matching="exact")
    assert clf.get_params()["n_eigs"] == 7
    twin = clone(clf)
    assert twin.get_params() == clf.get_params()
    assert not hasattr(clf, "classes_")
    with pytest.raises(NotFittedError):
        clf.predict([])


def test_fit_predict_on_held_out_poses(fitted):
    clf, test, truth = fitted
    assert list(clf.classes_) == ["class-0", "class-1", "class-2"]
    assert len(clf.models_) == 3
    pred = clf.predict(test)
    assert list(pred) == truth
    scores = clf.decision_function(test)
    assert scores.shape == (3, 3) and np.all(np.isfinite(scores))
    proba = clf.predict_proba(test)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    np.testing.assert_array_equal(np.argmax(proba, 1), np.argmax(scores, 1))


def test_rank_puts_the_class_first(fitted):
    clf, test, truth = fitted
    order, scores = clf.rank(test, "class-1")
    assert truth[order[0]] == "class-1"
    assert scores.shape == (3,) and set(order.tolist()) == {0, 1, 2}
    with pytest.raises(ValueError, match="unknown class"):
        clf.rank(test, "nope")


def test_terms_are_separate(synthetic_spectra):
    spectra, labels = synthetic_spectra
    parts = {c: RMVMClassifier(n_eigs=10, n_samples=120, terms=c, cascade=None)
             .fit(spectra, labels).decision_function(spectra[:2])
             for c in ("both", "eigenvalues", "eigenvectors")}
    clf = RMVMClassifier(n_eigs=10, n_samples=120, cascade=None).fit(spectra, labels)
    w = clf.vector_weight_  # the Gamma term's weight in the full score: chosen by default
    assert clf.vector_weight == "auto" and clf.weight_choice_ is not None
    assert w == clf.weight_choice_.weight
    np.testing.assert_allclose(parts["both"], parts["eigenvalues"] + w * parts["eigenvectors"],
                               rtol=1e-10)


def test_refuses_spectra_with_other_settings(fitted, synthetic_spectra):
    clf, test, _ = fitted
    other = test[0]
    changed = type(other)(other.eigenvalues, other.eigenvectors, other.mass, other.order,
                          dict(other.settings, laplacian="belkin"), other.faces_digest)
    with pytest.raises(ValueError, match="computed with settings"):
        clf.predict([changed])
    with pytest.raises(ValueError, match="needs n_eigs=10"):
        clf.predict([other.truncated(5)])
    with pytest.raises(TypeError, match="expected a Spectrum or a Mesh"):
        clf.predict(["mesh.off"])


def test_fit_errors(synthetic_spectra):
    spectra, labels = synthetic_spectra
    with pytest.raises(ValueError, match="labels"):
        RMVMClassifier(n_eigs=10).fit(spectra, labels[:-1])
    with pytest.raises(ValueError, match="terms"):
        RMVMClassifier(terms="neither").fit(spectra, labels)


def test_one_class_fit_is_refused(synthetic_spectra):
    # A one-class model would give every mesh posterior 1: refused, before any matching.
    spectra, labels = synthetic_spectra
    one = [s for s, lab in zip(spectra, labels, strict=True) if lab == labels[0]]
    with pytest.raises(ValueError, match="at least 2 classes, got 1 .*posterior is 1"):
        RMVMClassifier(n_eigs=10).fit(one, [labels[0]] * len(one))
    # the report's illustration still fits the model of one class alone
    clf = RMVMClassifier(n_eigs=10, n_samples=100)._fit(
        one, [labels[0]] * len(one), extra_X=None, extra_y=None, damage=None, min_classes=1)
    assert list(clf.classes_) == [labels[0]] and len(clf.models_) == 1


def test_one_mesh_per_class_bounds_the_spread_by_the_classes(synthetic_spectra, caplog):
    """With one training mesh per class nothing measures the spread within a class: the
    fit warns, and the shared Gamma term is the exponential whose mean is the distance of
    each class's mesh to the next class's centroid (a class's own mesh is at distance 0,
    which would make the term certain). The eigenvalue model is isotropic, with the mean
    variance of the class means."""
    spectra, labels = synthetic_spectra
    first = [labels.index(c) for c in sorted(set(labels))]
    train = [spectra[i].truncated(10) for i in first]
    with caplog.at_level("WARNING", logger="rmvm.classifier"):
        clf = RMVMClassifier(n_eigs=10, n_samples=100, eigen_model="pooled").fit(
            train, [labels[i] for i in first])
    assert "every class has one training mesh" in caplog.text
    models, matcher = clf.models_, clf.matcher()
    bound = np.mean([models[(i + 1) % 3].distance(s, matcher) for i, s in enumerate(train)])
    for m in models:
        assert (m.gamma.shape, m.gamma.scale) == (1.0, pytest.approx(bound, rel=1e-12))
    logs = np.log(np.stack([s.eigenvalues[:10] for s in train]))
    np.testing.assert_allclose(models[0].eigen.cov,
                               np.var(logs, axis=0, ddof=1).mean() * np.eye(10), rtol=1e-12)
    rest = [i for i in range(len(labels)) if i not in first]
    proba = clf.predict_proba([spectra[i] for i in rest])
    # every held-out pose right (the degenerate Gamma of a zero distance got 7 of 9 right,
    # each with posterior exactly 1), and no posterior rounds to certainty
    assert list(clf.classes_[proba.argmax(axis=1)]) == [labels[i] for i in rest]
    assert 1.0 - proba.max() > 1e-6
    caplog.clear()
    with caplog.at_level("WARNING", logger="rmvm.classifier"):
        RMVMClassifier(n_eigs=10, terms="eigenvalues", eigen_model="lognormal").fit(
            train, [labels[i] for i in first])
    assert "with eigen_model='lognormal' nothing bounds it" in caplog.text


def test_refined_strategy_classifies_held_out_poses(synthetic_spectra):
    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 4 != 3]
    test = [i for i in range(len(labels)) if i % 4 == 3]
    clf = RMVMClassifier(n_eigs=10, n_samples=120, matching="refined",
                         terms="eigenvectors").fit([spectra[i] for i in train],
                                                        [labels[i] for i in train])
    assert clf.matcher().name == "refined" and clf.matcher().n_samples == 120
    assert all(m.centroid.n_points > 120 for m in clf.models_)
    assert list(clf.predict([spectra[i] for i in test])) == [labels[i] for i in test]
    with pytest.raises(ValueError, match="matching must be one of"):
        RMVMClassifier(n_eigs=10, matching="greedy").fit(spectra, labels)


def test_refine_parameters_from_the_command_line(tmp_path):
    from rmvm.cli import build_parser
    from rmvm.cli._common import apply_preset, classifier_from_args, close_backend

    for extra, expected in (([], (1000, 10)),
                            (["--n-refine", "400", "--refine-iter", "4"], (400, 4))):
        args = build_parser().parse_args(["fit", str(tmp_path), "-o", str(tmp_path / "m"),
                                          *extra])
        apply_preset(args)
        clf = classifier_from_args(args)
        close_backend(args)
        assert (clf.n_refine, clf.refine_iter) == expected
        assert clf.matcher().params()["n_refine"] == expected[0]
        assert clf.matcher().params()["refine_iter"] == expected[1]


def test_evaluated_rmvm_method_forwards_the_refine_parameters():
    from rmvm.evaluation.registry import make_method

    method = make_method("rmvm", n_eigs=10, n_refine=400, refine_iter=4)
    copy = method.clone()
    clf = RMVMClassifier(**{k: v for k, v in copy.get_params().items()
                            if k not in ("augment", "scores", "damage")})
    assert clf.matcher().params() == {"max_iter": 5, "n_samples": 300, "n_refine": 400,
                                      "refine_iter": 4}


@pytest.fixture(scope="module")
def belkin_spectra():
    """6 spectra of 2 classes by the Belkin operator (t = 0.002 on the unit-area mesh), p = 20."""
    from rmvm.mesh import mesh_from_arrays
    from rmvm.spectrum import SpectrumSettings, compute_spectrum
    from rmvm.synthetic import make_collection

    settings = SpectrumSettings("belkin", 20, {"t": 0.002})
    shapes = make_collection(n_classes=2, n_poses=3, seed=0, n_vertices=(300, 400))
    spectra = [compute_spectrum(mesh_from_arrays(s.vertices, s.faces,
                                                 source=f"{s.label}/{s.pose}"), settings)
               for s in shapes]
    return spectra, [s.label for s in shapes], settings


def test_refuses_training_spectra_of_another_operator(belkin_spectra):
    """The default classifier (cotangent) used to write a model saying cotangent next to
    belkin ``spectrum_settings_``; it must refuse them, naming the spectrum and both."""
    spectra, labels, _ = belkin_spectra
    with pytest.raises(ValueError, match=r"training spectrum 0 \(class-0/0\) was computed "
                       r"with settings \{'laplacian': 'belkin'.*the classifier's are "
                       r"\{'laplacian': 'cotangent'"):
        RMVMClassifier().fit(spectra, labels)
    with pytest.raises(ValueError, match=r"training spectrum 0 .*'laplacian_params': \{\}"):
        RMVMClassifier(laplacian="belkin", n_eigs=8).fit(spectra, labels)  # t differs
    with pytest.raises(ValueError, match=r"'laplacian_params': \{'t': 0.003\}"):
        RMVMClassifier(laplacian="belkin", n_eigs=8,
                       laplacian_params={"t": 0.003}).fit(spectra, labels)
    unnormalised = [type(s)(s.eigenvalues, s.eigenvectors, s.mass, s.order,
                            dict(s.settings, normalize=False), s.faces_digest, s.source)
                    for s in spectra]
    with pytest.raises(ValueError, match=r"training spectrum 0 .*'normalize': False"):
        RMVMClassifier(laplacian="belkin", n_eigs=8,
                       laplacian_params={"t": 0.002}).fit(unnormalised, labels)
    mixed = spectra[:5] + [unnormalised[5]]
    with pytest.raises(ValueError, match=r"training spectrum 5 \(class-1/2\)"):
        RMVMClassifier(laplacian="belkin", n_eigs=8,
                       laplacian_params={"t": 0.002}).fit(mixed, labels)


def test_fits_spectra_of_its_own_settings_and_records_them(belkin_spectra):
    spectra, labels, settings = belkin_spectra
    clf = RMVMClassifier(laplacian="belkin", n_eigs=6, laplacian_params={"t": 0.002},
                         matching="sampled", n_samples=80).fit(spectra, labels)
    assert clf.spectrum_settings() == settings.replace(n_eigs=6)  # more eigenpairs: cut
    assert clf.spectrum_settings_ == dict(spectra[0].settings, n_eigs=6)
    assert list(clf.predict(spectra)) == labels
    assert clone(clf).get_params()["laplacian_params"] == {"t": 0.002}


def test_spectrum_settings_of_the_parameters():
    from rmvm.spectrum import SpectrumSettings

    assert RMVMClassifier().spectrum_settings() == SpectrumSettings()
    clf = RMVMClassifier(laplacian="belkin-geodesic", n_eigs=12,
                         laplacian_params={"distance": "graph", "rho": 2.0})
    assert clf.spectrum_settings() == SpectrumSettings("belkin-geodesic", 12,
                                                       {"rho": 2.0, "distance": "graph"})
    with pytest.raises(ValueError, match="unknown Laplacian operator 'fem'"):
        RMVMClassifier(laplacian="fem").spectrum_settings()


@pytest.mark.parametrize(("params", "match"), [
    ({"n_eigs": 0}, "n_eigs must be at least 1"),
    ({"laplacian": "nope"}, "unknown Laplacian operator"),
    ({"matching": "greedy"}, "matching must be one of"),
    ({"n_samples": 1}, "n_samples must be at least 2"),
    ({"n_refine": 100}, r"n_refine \(100\) must be at least n_samples \(300\)"),
    ({"refine_iter": -1}, "refine_iter must be non-negative"),
    ({"shrinkage": 1.5}, r"shrinkage must be in \[0, 1\]"),
    ({"shrinkage": float("nan")}, r"shrinkage must be in \[0, 1\]"),
    ({"vector_weight": -1.0}, "vector_weight must be .auto. or a finite number >= 0"),
    ({"vector_weight": "heavy"}, "vector_weight must be .auto. or a finite number >= 0"),
    ({"vector_weight": float("inf")}, "vector_weight must be .auto. or a finite number >= 0"),
])
def test_check_params_refuses_bad_values_before_any_work(params, match):
    clf = RMVMClassifier(**params)
    with pytest.raises(ValueError, match=match):
        clf.check_params()
    with pytest.raises(ValueError, match=match):  # fit checks them before looking at X
        clf.fit([], [])


def test_check_params_accepts_the_presets_and_the_bounds():
    from rmvm.presets import PRESETS, preset_params

    for name in PRESETS:
        RMVMClassifier(**preset_params(name)).check_params()
    for params in ({"shrinkage": 0.0, "vector_weight": 0.0}, {"shrinkage": 1.0},
                   {"refine_iter": 0, "n_refine": 300}, {"matching": "exact", "n_samples": 1}):
        RMVMClassifier(**params).check_params()


def test_confidence_flags_damaged_and_far_meshes(synthetic_spectra):
    from rmvm.stats import DamageMixtureFit

    spectra, labels = synthetic_spectra
    # displacements: the first eigenvalues raised by 30 %, as a cut would
    shift = np.zeros((4, 12))
    shift[:, :4] = np.log(1.3) + 0.01 * np.arange(4)[:, None]
    clf = RMVMClassifier(n_eigs=12, matching="sampled", n_samples=60, terms="eigenvalues")
    clf.fit(spectra, labels, damage=[shift] * len(spectra))
    assert isinstance(clf.models_[0].eigen, DamageMixtureFit)
    clean = clf.confidence(spectra)
    assert list(clean["predicted"]) == labels  # the training meshes themselves
    assert np.all(clean["damaged"] < 0.5) and np.all(clean["p_value"] > 1e-3)
    damaged = dataclasses.replace(spectra[0], eigenvalues=spectra[0].eigenvalues
                                  * np.exp(shift[1]))
    far = dataclasses.replace(spectra[0], eigenvalues=spectra[0].eigenvalues * 3.0)
    conf = clf.confidence([damaged, far])
    assert conf["predicted"][0] == labels[0] and conf["damaged"][0] > 0.5
    assert conf["p_value"][1] < 1e-3 and conf["low_confidence"][1]
