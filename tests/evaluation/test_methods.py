"""``RMVMMethod``: the classifier as an evaluated method scores exhaustively, whatever its
``cascade`` parameter, so that an evaluation's figures do not depend on it."""

from __future__ import annotations

import numpy as np

from rmvm.classifier import DEFAULT_CASCADE, RMVMClassifier, log_posteriors
from rmvm.evaluation import evaluate
from rmvm.evaluation.methods import RMVMMethod


def test_rmvm_method_scores_every_class(synthetic_spectra):
    spectra, labels = synthetic_spectra
    method = RMVMMethod(n_eigs=10, n_samples=100, cascade=DEFAULT_CASCADE)
    method.fit(spectra[::2], labels[::2])
    assert method.classifier_.cascade is None
    assert method.get_params()["cascade"] == DEFAULT_CASCADE  # its parameters as given
    scores = method.decision_function(spectra[1::2])
    clf = method.classifier_
    exhaustive = clf._score(clf._spectra(spectra[1::2]), clf.models_)
    np.testing.assert_array_equal(scores, log_posteriors(exhaustive, clf.log_prior_))


def test_evaluation_does_not_depend_on_the_cascade(synthetic_spectra):
    spectra, labels = synthetic_spectra
    runs = [evaluate(spectra, labels, classifier=RMVMClassifier(n_eigs=10, n_samples=100,
                                                                cascade=tol),
                     n_folds=4, seed=2) for tol in (None, DEFAULT_CASCADE, 1.0)]
    for other in runs[1:]:
        assert other.map == runs[0].map
        np.testing.assert_array_equal(other.confusion, runs[0].confusion)
        np.testing.assert_array_equal(other.oof_scores, runs[0].oof_scores)
