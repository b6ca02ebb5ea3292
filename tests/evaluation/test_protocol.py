import numpy as np
import pytest

from rmvm.classifier import RMVMClassifier
from rmvm.evaluation import average_precision, evaluate, kfold_splits


def test_average_precision_known_values():
    assert average_precision([1, 0, 0], [3, 2, 1]) == 1.0
    assert average_precision([0, 1, 0], [3, 2, 1]) == pytest.approx(0.5)
    # positives at ranks 1 and 3: (1/1 + 2/3) / 2
    assert average_precision([1, 0, 1, 0], [4, 3, 2, 1]) == pytest.approx((1 + 2 / 3) / 2)
    # a positive tied with a negative: one threshold, precision 1/2
    assert average_precision([1, 0], [1.0, 1.0]) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        average_precision([0, 0], [1, 2])


def test_kfold_splits_are_stratified_partitions():
    labels = ["a"] * 10 + ["b"] * 7
    folds = kfold_splits(labels, 5, np.random.default_rng(0))
    tests = np.concatenate([t for _, t in folds])
    assert sorted(tests.tolist()) == list(range(17))
    for train, test in folds:
        assert set(train).isdisjoint(test)
        assert sum(labels[i] == "a" for i in test) == 2
        assert sum(labels[i] == "b" for i in test) in (1, 2)
    again = kfold_splits(labels, 5, np.random.default_rng(0))
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(folds, again, strict=True))


def test_protocol_on_synthetic(synthetic_spectra):
    spectra, labels = synthetic_spectra
    clf = RMVMClassifier(n_eigs=10, n_samples=100)
    res = evaluate(spectra, labels, classifier=clf, n_folds=4, n_repeats=2, seed=3)
    assert res.n_queries == 4 * 3 * 2
    assert res.confusion.sum() == len(labels) * 2
    assert res.accuracy == pytest.approx(100.0 * np.trace(res.confusion) / res.confusion.sum())
    assert 0 <= res.map <= 100 and res.map >= 90
    again = evaluate(spectra, labels, classifier=clf, n_folds=4, n_repeats=2, seed=3)
    assert again.map == res.map and np.array_equal(again.confusion, res.confusion)
    d = res.to_dict()
    assert set(d["ap_per_class"]) == set(labels)


def test_protocol_rejects_degenerate_input(synthetic_spectra):
    spectra, labels = synthetic_spectra
    with pytest.raises(ValueError, match="two classes"):
        evaluate(spectra[:4], ["a"] * 4, n_folds=2)
    with pytest.raises(ValueError, match="labels"):
        evaluate(spectra, labels[:-1])


def test_compare_uses_the_same_folds_and_test_sets_share_fits(synthetic_spectra):
    from rmvm.evaluation.protocol import compare, compare_test_sets
    from rmvm.evaluation.registry import make_method

    spectra, labels = synthetic_spectra
    methods = {"values": make_method("rmvm-eigenvalues", n_eigs=10),
               "full": make_method("rmvm", n_eigs=10, n_samples=100)}
    res = compare(spectra, labels, methods, n_folds=4, seed=1)
    single = evaluate(spectra, labels, classifier=RMVMClassifier(n_eigs=10, n_samples=100),
                      n_folds=4, seed=1)
    assert res["full"].map == single.map
    assert np.array_equal(res["full"].confusion, single.confusion)
    assert res["values"].n_queries == res["full"].n_queries == 12
    # out-of-fold scores: every mesh tested exactly once
    assert not np.isnan(res["full"].oof_scores).any()
    nested = compare_test_sets(spectra, labels, methods, {"a": spectra, "b": spectra[::-1]},
                               n_folds=4, seed=1)
    assert nested["a"]["full"].map == single.map
    assert nested["b"]["values"].map < nested["a"]["values"].map  # test meshes shuffled


def test_cross_collection_split(synthetic_spectra):
    from rmvm.evaluation.protocol import evaluate_split
    from rmvm.evaluation.registry import make_method

    spectra, labels = synthetic_spectra
    train = [i for i in range(len(labels)) if i % 4 != 0]
    test = [i for i in range(len(labels)) if i % 4 == 0]
    res = evaluate_split([spectra[i] for i in train], [labels[i] for i in train],
                         [spectra[i] for i in test], [labels[i] for i in test],
                         {"full": make_method("rmvm", n_eigs=10, n_samples=100)})["full"]
    assert res.n_queries == 3 and res.accuracy == 100.0 and res.map == 100.0
    assert res.oof_scores.shape == (1, 3, 3)
    with pytest.raises(ValueError, match="not in the training"):
        evaluate_split(spectra[:4], labels[:4], spectra[4:8], labels[4:8],
                       {"full": make_method("rmvm", n_eigs=10)})


def test_calibration_of_the_posteriors_and_warnings_name_the_fold(synthetic_spectra, caplog):
    import logging

    from rmvm.evaluation.metrics import reliability_diagram
    from rmvm.evaluation.protocol import compare
    from rmvm.evaluation.registry import make_method
    from rmvm.weighting import VECTOR_WEIGHT_GRID

    spectra, labels = synthetic_spectra
    # fit_iter=1: the centroids cannot converge, so every fold's fit warns
    methods = {"rmvm": make_method("rmvm", n_eigs=10, n_samples=100, fit_iter=1),
               "shapedna": make_method("shapedna", n_eigs=10)}
    with caplog.at_level(logging.WARNING, logger="rmvm"):
        res = compare(spectra, labels, methods, n_folds=4, seed=1)
    # the ECE is that of the out-of-fold posteriors (each mesh tested once)
    oof = res["rmvm"].oof_scores[0]
    post = np.exp(oof)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    classes = res["rmvm"].classes
    right = np.asarray(classes)[np.argmax(oof, axis=1)] == np.asarray(labels)
    expected = reliability_diagram(post.max(axis=1), right)
    got = res["rmvm"].reliability
    assert got is not None and got.counts.sum() == len(labels)
    assert got.ece == pytest.approx(expected.ece, abs=1e-12)
    assert res["rmvm"].ece == pytest.approx(100.0 * expected.ece)
    assert res["rmvm"].to_dict()["ece"] == res["rmvm"].ece
    assert res["shapedna"].reliability is None and res["shapedna"].to_dict()["ece"] is None
    # each fold's chosen weight of the eigenvector term is reported; a descriptor has none
    weights = res["rmvm"].to_dict()["vector_weights"]
    assert len(weights) == 4 and set(weights) <= set(VECTOR_WEIGHT_GRID)
    assert res["shapedna"].vector_weights == []
    messages = [r.getMessage() for r in caplog.records if "did not converge" in r.getMessage()]
    assert messages and all(m.startswith("rmvm, fold ") for m in messages)
    assert {m.split(":")[0] for m in messages} == {f"rmvm, fold {f} of 4" for f in (1, 2, 3, 4)}
    logging.getLogger("rmvm.classifier").warning("after")  # the prefix is gone
    assert caplog.records[-1].getMessage() == "after"


def test_on_fit_sees_every_fit_with_its_fold(synthetic_spectra):
    """``on_fit`` is called once per fold, repeat and method, with that fold's split (the
    folds of :func:`kfold_splits` at seed ``seed + r``) and the method fitted on it (its
    scores are the fold's out-of-fold scores); the results do not depend on it."""
    from rmvm.evaluation.protocol import compare_test_sets
    from rmvm.evaluation.registry import make_method

    spectra, labels = synthetic_spectra
    methods = {"values": make_method("rmvm-eigenvalues", n_eigs=10)}
    seen = []
    with_hook = compare_test_sets(spectra, labels, methods, {"clean": spectra}, n_folds=4,
                                  n_repeats=2, seed=5, on_fit=seen.append)
    plain = compare_test_sets(spectra, labels, methods, {"clean": spectra}, n_folds=4,
                              n_repeats=2, seed=5)
    assert with_hook["clean"]["values"].map == plain["clean"]["values"].map
    assert [(f.repeat, f.fold, f.n_folds, f.method) for f in seen] == [
        (r, k, 4, "values") for r in range(2) for k in range(4)]
    for r in range(2):
        splits = kfold_splits(labels, 4, np.random.default_rng(5 + r))
        for fit, (train, test) in zip(seen[4 * r: 4 * r + 4], splits, strict=True):
            np.testing.assert_array_equal(fit.train, train)
            np.testing.assert_array_equal(fit.test, test)
            # the method handed over is the one that scored the fold
            oof = with_hook["clean"]["values"].oof_scores[r][test]
            np.testing.assert_array_equal(
                fit.fitted.decision_function([spectra[i] for i in test]), oof)
    assert len({id(f.fitted) for f in seen}) == len(seen)  # one fitted clone per fit
