"""The weight of the eigenvector term chosen from the training meshes (rmvm.weighting)."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from rmvm.classifier import RMVMClassifier
from rmvm.matching import Embedding
from rmvm.model import ClassModel
from rmvm.persistence import load_model, save_model
from rmvm.stats import GammaFit, PooledLogNormalFit
from rmvm.weighting import (
    DEPARTED_WEIGHT,
    FALLBACK_WEIGHT,
    HELD_OUT_PER_CLASS,
    ROUGHNESS_FACTOR,
    TIE,
    VECTOR_WEIGHT_GRID,
    choose_vector_weight,
    mesh_weights,
    topology_of,
    weight_queries,
)

P = 4


def _classes(n_per_class, spread=0.05, seed=0):
    """Class models with eigenvalue means 1 apart in log space, and their members.

    Member ``i`` of class ``k`` has ``log lambda = k + spread * offsets[i]``; the member
    nearest the class mean is the reference mesh.
    """
    rng = np.random.default_rng(seed)
    models, members = [], []
    for k, n in enumerate(n_per_class):
        logs = k + spread * rng.standard_normal((n, P))
        spectra = [SimpleNamespace(eigenvalues=np.exp(row), label=f"c{k}", i=i)
                   for i, row in enumerate(logs)]
        eigen = PooledLogNormalFit(logs.mean(axis=0), np.eye(P) * 0.25, 0.0)
        dummy = Embedding(np.eye(3, P), np.ones(3), np.arange(3))
        models.append(ClassModel(f"c{k}", dummy, "", eigen, GammaFit(4.0, 0.25),
                                 np.full(n, 1.0), 1, True))
        members.append(spectra)
    return models, members


def _log_prior(models):
    return np.full(len(models), -np.log(len(models)))


def _distances(other):
    """A ``distances`` function giving every other class the squared distance ``other``;
    it records the pairs it was asked for."""
    asked = []

    def run(pairs):
        asked.extend((s.label, s.i, tuple(js)) for s, js in pairs)
        return [[other] * len(js) for _, js in pairs]
    run.asked = asked
    return run


def test_queries_leave_out_the_reference_mesh_and_pick_the_nearest_classes():
    models, members = _classes([5, 5, 5, 5, 1])
    queries = weight_queries(models, members, _log_prior(models), per_class=3, neighbours=2)
    for k in range(4):
        logs = np.log(np.stack([s.eigenvalues for s in members[k]]))
        ref = int(np.argmin(((logs - logs.mean(axis=0)) ** 2).sum(axis=1)))
        mine = [(i, js) for kk, i, js in queries if kk == k]
        assert len(mine) == 3 and ref not in [i for i, _ in mine]
        # means at 0, 1, 2, 3, 4: the two nearest other classes by eigenvalue density
        nearest = sorted((j for j in range(5) if j != k), key=lambda j: (abs(j - k), j))[:2]
        assert all(sorted(js) == sorted(nearest) for _, js in mine)
    assert not [q for q in queries if q[0] == 4]  # one mesh: nothing to hold out


def test_an_eigenvector_term_that_separates_the_classes_gets_weight():
    models, members = _classes([4, 4, 4])
    # own class: 1.0 * (4/3)^0.75 (the leave-one-out scaling), near the Gamma's mode
    # 0.75; the other classes sit far out in its tail: every larger weight does better,
    # and the smallest that is within TIE of the best is kept
    choice = choose_vector_weight(models, members, _distances(8.0), _log_prior(models))
    assert choice.n_held_out == 3 * HELD_OUT_PER_CLASS
    assert choice.n_matched == 3 * HELD_OUT_PER_CLASS * 2  # two other classes
    assert np.all(np.diff(choice.objective) >= 0) and choice.objective[0] == -np.log(3.0)
    ties = [w for w, o in zip(choice.grid, choice.objective, strict=True)
            if o >= choice.objective.max() - TIE]
    assert choice.weight == min(ties) >= 0.5


def test_the_objective_is_the_held_out_log_posterior_of_the_weighted_term():
    # Every other held-out mesh has one neighbour class nearer than its own (a term that
    # is right on half the meshes): the best weight is then finite.
    models, members = _classes([4, 4, 4])
    gamma = models[0].gamma

    def run(pairs):
        return [[0.9 if (s.i % 2 == 0 and n == 0) else 3.0 for n, _ in enumerate(js)]
                for s, js in pairs]
    grid = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
    choice = choose_vector_weight(models, members, run, _log_prior(models), grid=grid,
                                  loo_power=1.0)  # the own class at 1.0 * 4/3
    queries = weight_queries(models, members, _log_prior(models))
    v = np.array([[gamma.logpdf(4.0 / 3.0)]
                  + [gamma.logpdf(0.9 if (i % 2 == 0 and n == 0) else 3.0)
                     for n, _ in enumerate(js)] for _, i, js in queries])
    expected = [np.mean(w * v[:, 0] - np.log(np.exp(w * v).sum(axis=1))) for w in grid]
    np.testing.assert_allclose(choice.objective, expected, rtol=1e-12)
    best = int(np.argmax(expected))
    assert 0 < best < len(grid) - 1 and choice.weight == grid[best]


def test_no_class_of_two_keeps_the_fallback_and_matches_nothing():
    models, members = _classes([1, 1, 1])
    run = _distances(8.0)
    choice = choose_vector_weight(models, members, run, _log_prior(models))
    assert choice.weight == FALLBACK_WEIGHT and choice.n_held_out == 0 and not run.asked


def test_bad_grid_and_counts_are_refused():
    models, members = _classes([3, 3])
    with pytest.raises(ValueError, match="grid"):
        choose_vector_weight(models, members, _distances(1.0), _log_prior(models), grid=())
    with pytest.raises(ValueError, match="grid"):
        choose_vector_weight(models, members, _distances(1.0), _log_prior(models),
                             grid=(-1.0, 1.0))
    with pytest.raises(ValueError, match="at least 1"):
        weight_queries(models, members, _log_prior(models), per_class=0)
    with pytest.raises(ValueError, match="groups of members"):
        weight_queries(models, members[:1], _log_prior(models))


def test_the_classifier_chooses_saves_and_reloads_its_weight(synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    params = dict(n_eigs=8, n_samples=80, cascade=None)
    assert RMVMClassifier().vector_weight == "auto"  # the default
    clf = RMVMClassifier(**params, vector_weight="auto").fit(spectra, labels)
    assert clf.vector_weight == "auto" and clf.weight_choice_ is not None
    assert clf.vector_weight_ == clf.weight_choice_.weight in VECTOR_WEIGHT_GRID
    both = clf.decision_function(spectra[:3])
    eig = clf.set_params(terms="eigenvalues").decision_function(spectra[:3])
    vec = clf.set_params(terms="eigenvectors").decision_function(spectra[:3])
    np.testing.assert_allclose(both, eig + clf.set_params(terms="both").vector_weight_ * vec,
                               rtol=1e-10)
    back = load_model(save_model(clf, tmp_path / "m.rmvm")).set_params(cascade=None)
    assert back.vector_weight == "auto" and back.vector_weight_ == clf.vector_weight_
    np.testing.assert_array_equal(back.decision_function(spectra[:3]), both)
    # A number set after fitting is used as it is; "auto" set after a fit with a number
    # has nothing chosen to use.
    assert clf.set_params(vector_weight=0.25).vector_weight_ == 0.25
    fixed = RMVMClassifier(**params, vector_weight=1.0).fit(spectra, labels)
    assert fixed.weight_choice_ is None
    with pytest.raises(ValueError, match="fit again"):
        _ = fixed.set_params(vector_weight="auto").vector_weight_


def _with_topology(spectrum, loops, nonmanifold, genus, rough=10.0):
    shape = {"boundary_loops": loops, "nonmanifold_edges": nonmanifold, "genus": genus}
    return dataclasses.replace(spectrum, info={**spectrum.info, "topology": shape,
                                               "roughness": rough})


def test_a_mesh_of_a_topology_no_training_mesh_has_gets_at_most_the_capped_weight(
        synthetic_spectra):
    spectra, _ = synthetic_spectra
    closed = _with_topology(spectra[0], 0, 0, 0)
    cut = _with_topology(spectra[0], 2, 0, 0)
    glued = _with_topology(spectra[0], 0, 7, None)
    handle = _with_topology(spectra[0], 0, 0, 1)
    assert topology_of(closed) == (0, False, 0) and topology_of(glued) == (0, True, None)
    unknown = dataclasses.replace(spectra[0], info={})
    assert topology_of(unknown) is None  # records none
    known = [(0, False, 0), (2, False, 0)]
    np.testing.assert_array_equal(
        mesh_weights(2.0, known, [closed, cut, glued, handle, unknown]),
        [2.0, 2.0, DEPARTED_WEIGHT, DEPARTED_WEIGHT, DEPARTED_WEIGHT])
    # a chosen weight below the cap is kept for every mesh; None is a topology like another
    np.testing.assert_array_equal(mesh_weights(0.25, known, [closed, glued]), [0.25, 0.25])
    np.testing.assert_array_equal(mesh_weights(4.0, [None], [unknown, closed]),
                                  [4.0, DEPARTED_WEIGHT])
    # rougher than ROUGHNESS_FACTOR times the roughest training mesh: capped too
    smooth = _with_topology(spectra[0], 0, 0, 0, rough=12.0)
    rough = _with_topology(spectra[0], 0, 0, 0, rough=12.0 * ROUGHNESS_FACTOR + 0.1)
    edge = _with_topology(spectra[0], 0, 0, 0, rough=12.0 * ROUGHNESS_FACTOR)
    np.testing.assert_array_equal(mesh_weights(2.0, known, [smooth, edge, rough], 12.0),
                                  [2.0, 2.0, DEPARTED_WEIGHT])
    np.testing.assert_array_equal(mesh_weights(2.0, known, [rough, closed], None), [2.0, 2.0])


def test_the_classifier_caps_the_weight_of_a_cut_mesh_and_saves_the_topologies(
        synthetic_spectra, tmp_path):
    spectra, labels = synthetic_spectra
    train = [_with_topology(s, 0, 0, 0, rough=8.0 + i / 4) for i, s in enumerate(spectra)]
    clf = RMVMClassifier(n_eigs=8, n_samples=80, cascade=None).fit(train, labels)
    assert clf.topologies_ == [(0, False, 0)]
    assert clf.roughness_ == 8.0 + (len(spectra) - 1) / 4
    clf.weight_choice_ = dataclasses.replace(clf.weight_choice_, weight=2.0)
    test = [train[0], _with_topology(spectra[0], 1, 0, 0), _with_topology(spectra[1], 0, 3, None),
            _with_topology(spectra[2], 0, 0, 0, rough=30.0)]
    weights = np.array([2.0, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(clf.mesh_weights(test), weights)
    both = clf.decision_function(test)
    eig = clf.set_params(terms="eigenvalues").decision_function(test)
    vec = clf.set_params(terms="eigenvectors").decision_function(test)
    clf.set_params(terms="both")
    np.testing.assert_allclose(both, eig + weights[:, None] * vec, rtol=1e-10)
    # the cascade bounds each mesh with its own weight: the same top class
    np.testing.assert_array_equal(clf.set_params(cascade=1e-3).predict(test),
                                  clf.classes_[np.argmax(both + clf.log_prior_, axis=1)])
    back = load_model(save_model(clf, tmp_path / "m.rmvm")).set_params(cascade=None)
    assert back.topologies_ == [(0, False, 0)] and back.roughness_ == clf.roughness_
    np.testing.assert_array_equal(back.decision_function(test), both)
    # a fixed weight is used as it is, whatever the topology
    assert (clf.set_params(vector_weight=2.0).mesh_weights(test) == 2.0).all()
