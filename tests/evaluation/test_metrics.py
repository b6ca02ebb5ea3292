"""Calibration metrics: known answers (Guo et al. 2017's expected calibration error)."""

import numpy as np
import pytest

from rmvm.evaluation.metrics import (
    expected_calibration_error,
    reliability_diagram,
    top_class,
)


def test_calibrated_predictions_have_an_ece_near_zero():
    # Confidence c is right with probability c: ECE -> 0 as n grows (sampling error only).
    rng = np.random.default_rng(0)
    conf = rng.uniform(0.3, 1.0, size=200_000)
    right = rng.uniform(size=conf.size) < conf
    assert expected_calibration_error(conf, right) < 0.005


def test_exactly_calibrated_bins_give_zero():
    # 10 predictions at 0.6, 6 right (bin (0.5, 0.6]); 10 at 0.9, 9 right (an edge belongs
    # to the bin below: (0.8, 0.9]).
    conf = np.r_[np.full(10, 0.6), np.full(10, 0.9)]
    right = np.r_[np.arange(10) < 6, np.arange(10) < 9]
    rel = reliability_diagram(conf, right)
    assert rel.ece == pytest.approx(0.0, abs=1e-12)
    assert rel.counts.tolist() == [0, 0, 0, 0, 0, 10, 0, 0, 10, 0]
    np.testing.assert_allclose(rel.accuracy[[5, 8]], [0.6, 0.9])
    assert np.isnan(rel.confidence[0]) and np.isnan(rel.accuracy[9])


def test_always_certain_is_off_by_the_error_rate():
    # p = 1 for every mesh, 3 of 10 wrong: ECE = |0.7 - 1| = 0.3.
    conf = np.ones(10)
    right = np.arange(10) >= 3
    assert expected_calibration_error(conf, right) == pytest.approx(0.3)
    # always certain and always wrong: ECE 1
    assert expected_calibration_error(np.ones(4), np.zeros(4, bool)) == pytest.approx(1.0)


def test_ece_weights_the_bins_by_their_counts():
    # 3 at 0.95 all right (gap 0.05), 1 at 0.25 wrong (gap 0.25): (3*0.05 + 0.25) / 4 = 0.1
    conf = np.array([0.95, 0.95, 0.95, 0.25])
    right = np.array([True, True, True, False])
    assert expected_calibration_error(conf, right) == pytest.approx(0.1)
    # zero confidence falls in the first bin, not outside
    rel = reliability_diagram(np.array([0.0]), np.array([False]))
    assert rel.counts[0] == 1 and rel.ece == 0.0
    assert reliability_diagram(conf, right, n_bins=1).ece == pytest.approx(abs(0.75 - 0.775))


def test_top_class_and_input_checks():
    p = np.array([[0.2, 0.8], [0.6, 0.4], [0.5, 0.5]])
    conf, right = top_class(p, np.array([1, 1, 0]))
    np.testing.assert_allclose(conf, [0.8, 0.6, 0.5])
    assert right.tolist() == [True, False, True]
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        reliability_diagram(np.array([1.2]), np.array([True]))
    with pytest.raises(ValueError, match="outcomes"):
        reliability_diagram(np.array([0.5, 0.5]), np.array([True]))
    assert np.isnan(expected_calibration_error(np.zeros(0), np.zeros(0, bool)))
    d = reliability_diagram(np.array([0.95]), np.array([True])).to_dict()
    assert d["counts"][-1] == 1 and d["accuracy"][0] is None
    assert d["ece"] == pytest.approx(0.05)
