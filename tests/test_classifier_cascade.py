"""The cascade of ``RMVMClassifier`` (``cascade=``, ``cascade_scores``): the same top class
as exhaustive scoring, the same scores where it matched, upper bounds elsewhere, the pruned
posterior mass within its tolerance, and fewer matchings."""

from __future__ import annotations

import numpy as np
import pytest

from rmvm.classifier import DEFAULT_CASCADE, RMVMClassifier, posteriors
from rmvm.mesh import mesh_from_arrays
from rmvm.model import ClassModel
from rmvm.spectrum import compute_spectrum
from rmvm.synthetic import make_collection

SMALL = {"n_eigs": 10, "n_samples": 80, "n_refine": 160}


@pytest.fixture(scope="module")
def many_classes():
    """A fitted classifier over 8 synthetic classes (2 training poses each) and the 3 other
    poses of every class."""
    shapes = make_collection(n_classes=8, n_poses=5, seed=3, n_vertices=(300, 400))
    spectra = [compute_spectrum(mesh_from_arrays(s.vertices, s.faces,
                                                 source=f"{s.label}/{s.pose}"), n_eigs=12)
               for s in shapes]
    labels = [s.label for s in shapes]
    train = [i for i in range(len(shapes)) if shapes[i].pose < 2]
    test = [i for i in range(len(shapes)) if shapes[i].pose >= 2]
    clf = RMVMClassifier(**SMALL).fit([spectra[i] for i in train], [labels[i] for i in train])
    return clf, [spectra[i].truncated(SMALL["n_eigs"]) for i in test], \
        [labels[i] for i in test]


@pytest.fixture(scope="module")
def exhaustive(many_classes):
    """The exhaustive scores of the test poses."""
    clf, test, _ = many_classes
    scores = clf.set_params(cascade=None).decision_function(test)
    clf.set_params(cascade=DEFAULT_CASCADE)
    return scores


@pytest.mark.parametrize("tol", [1.0, 1e-1, DEFAULT_CASCADE, 1e-8])
def test_cascade_agrees_with_exhaustive_within_its_bound(many_classes, exhaustive, tol):
    clf, test, _ = many_classes
    result = clf.set_params(cascade=tol).cascade_scores(test)
    joint_c, joint_e = result.scores + clf.log_prior_, exhaustive + clf.log_prior_
    # the top class: identical on every mesh
    np.testing.assert_array_equal(np.argmax(joint_c, 1), np.argmax(joint_e, 1))
    np.testing.assert_array_equal(clf.predict(test), clf.classes_[np.argmax(joint_e, 1)])
    # matched classes: the exhaustive score, bit for bit; the others: an upper bound
    assert result.matched.any(axis=1).all()
    np.testing.assert_array_equal(result.scores[result.matched], exhaustive[result.matched])
    assert np.all(result.scores[~result.matched] >= exhaustive[~result.matched])
    # the pruned posterior mass: at most its bound, which is at most tol
    p_exh = posteriors(exhaustive, clf.log_prior_)
    true_mass = np.where(result.matched, 0.0, p_exh).sum(axis=1)
    assert np.all(true_mass <= result.pruned_mass + 1e-15)
    assert np.all(result.pruned_mass <= tol)
    assert np.all(result.pruned_mass[result.matched.all(axis=1)] == 0)
    # every posterior within tol of the exhaustive one
    p_cascade = clf.set_params(cascade=tol).predict_proba(test)
    assert np.abs(p_cascade - p_exh).max() <= tol
    np.testing.assert_allclose(p_cascade.sum(axis=1), 1.0)
    clf.set_params(cascade=DEFAULT_CASCADE)


def test_cascade_matches_fewer_classes(many_classes):
    clf, test, truth = many_classes
    result = clf.set_params(cascade=DEFAULT_CASCADE).cascade_scores(test)
    n_classes = len(clf.classes_)
    assert result.n_matched.dtype == np.int64 and result.n_matched.shape == (len(test),)
    assert result.n_matched.min() >= 1
    assert result.n_matched.sum() < 0.5 * len(test) * n_classes
    assert list(clf.predict(test)) == truth  # and it still classifies
    # a tighter tolerance never matches fewer classes
    tight = clf.set_params(cascade=1e-12).cascade_scores(test)
    loose = clf.set_params(cascade=1.0).cascade_scores(test)
    assert np.all(tight.n_matched >= result.n_matched)
    assert np.all(result.n_matched >= loose.n_matched)


def test_matchings_counted_are_the_matchings_made(many_classes, monkeypatch):
    """``n_matched`` counts the full scores computed (serially, where they can be counted);
    exhaustive scoring computes every one."""
    clf, test, _ = many_classes
    calls = []
    original = ClassModel.score

    def counting(self, *args, **kwargs):
        calls.append(self.label)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(ClassModel, "score", counting)
    result = clf.set_params(cascade=DEFAULT_CASCADE, n_jobs=1).cascade_scores(test)
    assert len(calls) == int(result.n_matched.sum())
    calls.clear()
    clf.set_params(cascade=None).decision_function(test)
    assert len(calls) == len(test) * len(clf.classes_)
    clf.set_params(cascade=DEFAULT_CASCADE)


def test_exhaustive_when_off_or_for_one_term(many_classes, exhaustive):
    clf, test, _ = many_classes
    off = clf.set_params(cascade=None).cascade_scores(test)
    assert off.matched.all() and np.all(off.pruned_mass == 0)
    np.testing.assert_array_equal(off.scores, exhaustive)
    for terms in ("eigenvalues", "eigenvectors"):
        one = clf.set_params(cascade=DEFAULT_CASCADE, terms=terms).cascade_scores(test)
        assert one.matched.all()
        np.testing.assert_array_equal(one.scores, clf._score(test, clf.models_))
    clf.set_params(terms="both")
    empty = clf.set_params(cascade=DEFAULT_CASCADE).cascade_scores([])
    assert empty.scores.shape == (0, len(clf.classes_)) and empty.n_matched.shape == (0,)


def test_empirical_priors_enter_the_bounds(many_classes, exhaustive):
    """With unequal priors the top class is the largest score plus log prior."""
    clf, test, _ = many_classes
    prior = clf.log_prior_.copy()
    try:
        weights = np.linspace(1, 8, len(prior))
        clf.log_prior_ = np.log(weights / weights.sum())
        result = clf.set_params(cascade=DEFAULT_CASCADE).cascade_scores(test)
        np.testing.assert_array_equal(np.argmax(result.scores + clf.log_prior_, 1),
                                      np.argmax(exhaustive + clf.log_prior_, 1))
        p_exh = posteriors(exhaustive, clf.log_prior_)
        assert np.abs(posteriors(result.scores, clf.log_prior_) - p_exh).max() \
            <= DEFAULT_CASCADE
    finally:
        clf.log_prior_ = prior


def test_parallel_cascade_is_the_serial_one(many_classes):
    clf, test, _ = many_classes
    serial = clf.set_params(cascade=DEFAULT_CASCADE, n_jobs=1).cascade_scores(test)
    par = clf.set_params(n_jobs=2).cascade_scores(test)
    clf.set_params(n_jobs=1)
    np.testing.assert_array_equal(par.scores, serial.scores)
    np.testing.assert_array_equal(par.matched, serial.matched)
    np.testing.assert_array_equal(par.pruned_mass, serial.pruned_mass)


@pytest.mark.parametrize("bad", [0, 0.0, -1e-3, 1.5, float("nan"), float("inf"), True, "x"])
def test_bad_cascade_values_are_refused(bad):
    with pytest.raises(ValueError, match="cascade must be None"):
        RMVMClassifier(cascade=bad).check_params()


def test_refused_when_scoring_too(many_classes):
    clf, test, _ = many_classes
    with pytest.raises(ValueError, match="cascade must be None"):
        clf.set_params(cascade=2.0).decision_function(test)
    clf.set_params(cascade=DEFAULT_CASCADE)


def test_cascade_is_not_saved(many_classes, tmp_path):
    from rmvm.persistence import load_model, save_model

    clf, test, _ = many_classes
    path = save_model(clf.set_params(cascade=None), tmp_path / "m.rmvm")
    loaded = load_model(path)
    assert loaded.cascade == DEFAULT_CASCADE  # an execution parameter: the default
    np.testing.assert_array_equal(loaded.decision_function(test),
                                  clf.set_params(cascade=DEFAULT_CASCADE).decision_function(test))


def test_real_meshes(data_dir):
    """Four FAUST subjects and four TOSCA shapes (two poses to fit, one to score), at a low
    working resolution: the same top class as exhaustive scoring, fewer matchings."""
    import csv

    rows = []
    for name, labels in (("faust_5k", ["00", "01", "02", "03"]),
                         ("tosca_5k", ["cat", "dog", "horse", "centaur"])):
        with open(data_dir / name / "labels.csv", newline="") as fh:
            seen: dict[str, int] = {}
            for row in csv.DictReader(fh):
                if row["label"] in labels and seen.get(row["label"], 0) < 3:
                    seen[row["label"]] = seen.get(row["label"], 0) + 1
                    rows.append((data_dir / name / row["path"], f"{name}:{row['label']}",
                                 seen[row["label"]] <= 2))
    params = {**SMALL, "max_vertices": 400, "eigen_model": "pooled"}
    clf = RMVMClassifier(**params)
    spectra = [compute_spectrum(_load(path), clf.spectrum_settings()) for path, _, _ in rows]
    train = [i for i, r in enumerate(rows) if r[2]]
    test = [spectra[i] for i, r in enumerate(rows) if not r[2]]
    clf.fit([spectra[i] for i in train], [rows[i][1] for i in train])
    exhaustive = clf.set_params(cascade=None).decision_function(test)
    result = clf.set_params(cascade=DEFAULT_CASCADE).cascade_scores(test)
    np.testing.assert_array_equal(np.argmax(result.scores + clf.log_prior_, 1),
                                  np.argmax(exhaustive + clf.log_prior_, 1))
    np.testing.assert_array_equal(result.scores[result.matched], exhaustive[result.matched])
    assert np.all(result.scores[~result.matched] >= exhaustive[~result.matched])
    p_exh = posteriors(exhaustive, clf.log_prior_)
    assert np.all(np.where(result.matched, 0.0, p_exh).sum(axis=1) <= DEFAULT_CASCADE)
    assert result.n_matched.sum() < len(test) * len(clf.classes_)


def _load(path):
    from rmvm.mesh_io import load_mesh

    return load_mesh(path)
