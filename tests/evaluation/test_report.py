"""Evaluation reports: the optional-import helper, precision-recall averaging, figures, files."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rmvm._imports import import_optional
from rmvm.evaluation.report import (
    STANDARD_RECALL_LEVELS,
    CorrespondenceExample,
    DensityExample,
    MethodSummary,
    QueryRecord,
    correspondence_table,
    interpolated_precision,
    plot_confusion,
    plot_correspondence,
    plot_correspondence_curves,
    plot_densities,
    plot_per_class_ap,
    plot_precision_recall,
    precision_recall_curves,
    write_report,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CLASSES = ["00", "01", "02", "03"]


# ---------------------------------------------------------------- helpers (no real data)


def _records(method: str, n_repeats: int, noise: float, seed: int) -> list[QueryRecord]:
    """Rankings of 4 class models over 4 classes x 3 test meshes, per repeat."""
    rng = np.random.default_rng(seed)
    truth = np.repeat(np.arange(len(CLASSES)), 3)
    out = []
    for r in range(n_repeats):
        for q, c in enumerate(CLASSES):
            relevant = truth == q
            scores = relevant.astype(float) + noise * rng.normal(size=truth.size)
            out.append(QueryRecord(method, r, c, scores, relevant))
    return out


def _summary(method: str, seed: int, retrieval: dict | None = None) -> MethodSummary:
    rng = np.random.default_rng(seed)
    C = len(CLASSES)
    confusion = rng.integers(0, 3, size=(C, C)) + np.diag(rng.integers(5, 9, size=C))
    ap = rng.uniform(60, 100, size=C)
    return MethodSummary(
        method=method, map=float(ap.mean()), map_std=1.25, accuracy=83.5, accuracy_std=2.5,
        classes=list(CLASSES), confusion=confusion, ap_per_class=ap,
        ap_per_class_std=rng.uniform(0, 5, size=C), retrieval=retrieval,
        per_repeat=[{"seed": r, "map": float(ap.mean()) + 2 * r - 1} for r in range(2)],
    )


def _density(seed: int = 0) -> DensityExample:
    rng = np.random.default_rng(seed)
    p, n = 6, 9
    mu = np.log(np.linspace(5.0, 40.0, p))
    sigma = np.full(p, 0.05)
    lam = np.exp(mu + sigma * rng.normal(size=(n, p)))
    return DensityExample("03", 3.0, 0.02, rng.gamma(3.0, 0.02, size=n), mu, sigma, lam)


def _sphere(subdivisions: int = 2):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices) * np.array([0.4, 1.0, 0.3])  # tall, y-up
    return v, np.asarray(s.faces)


def _correspondence() -> CorrespondenceExample:
    v, f = _sphere()
    values = v[:, 1] * 2.0
    values_b = values.copy()
    values_b[:5] = np.nan  # unmatched vertices are drawn grey
    return CorrespondenceExample(v, f, values, v * 1.1 + 0.2, f, values_b, "synthetic")


def _curves():
    """Two strategies' correspondence results with known curves: errors 0.01 and 0.1."""
    from rmvm.evaluation.correspondence import (
        DEFAULT_RADII,
        CorrespondenceResult,
        PairCorrespondence,
        error_curve,
    )

    def result(name, error, sym):
        pair = PairCorrespondence(
            query=0, target=1, label="a", curve=error_curve(np.full(10, error)),
            symmetric_curve=error_curve(np.full(10, sym)), n_evaluated=10,
            mean_error=error, flip_fraction=0.0, d2=1.0,
            references={"random": error_curve(np.linspace(0, 1, 10))})
        return CorrespondenceResult(name, {}, DEFAULT_RADII, [pair, pair])

    return [result("sampled", 0.1, 0.1), result("sampled+dense", 0.01, 0.005)]


def _check_png(path, min_w: int = 200, min_h: int = 150) -> np.ndarray:
    from matplotlib.image import imread

    assert path.exists() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert img.shape[0] >= min_h and img.shape[1] >= min_w
    assert img[..., :3].std() > 0.01  # not a blank canvas
    return img


# ---------------------------------------------------------------- optional imports


def test_import_optional_returns_module_and_hints_the_extra():
    import math

    assert import_optional("math", "report") is math
    with pytest.raises(ImportError, match=re.escape("pip install 'rmvm[report]'")) as info:
        import_optional("no_such_module_xyz", "report")
    assert "no_such_module_xyz" in str(info.value)
    assert isinstance(info.value.__cause__, ImportError)


def test_report_module_imports_matplotlib_lazily(monkeypatch, tmp_path):
    """A fresh copy of the package (all its modules) loads and computes without matplotlib;
    figures then fail with the install hint."""
    import importlib
    import sys

    import rmvm.evaluation
    import rmvm.evaluation.report as report

    for name in list(sys.modules):
        if name.split(".")[0] in ("matplotlib", "mpl_toolkits"):
            monkeypatch.setitem(sys.modules, name, None)  # makes `import name` fail
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    for name in list(sys.modules):  # the originals are put back after the test
        if name == report.__name__ or name.startswith(report.__name__ + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(rmvm.evaluation, "report", report)  # restored after the fresh import
    fresh = importlib.import_module(report.__name__)
    assert fresh is not report
    np.testing.assert_array_equal(fresh.interpolated_precision([2, 1], [True, False]),
                                  np.ones(11))
    with pytest.raises(ImportError, match=re.escape("pip install 'rmvm[report]'")):
        fresh.plot_confusion(tmp_path / "c.png", _summary("m", 0))
    with pytest.raises(ImportError, match=re.escape("pip install 'rmvm[report]'")):
        fresh.write_report(tmp_path / "r", [], [], title="t", settings={})
    assert not (tmp_path / "r").exists()


# ---------------------------------------------------------------- precision-recall


def test_interpolated_precision_perfect_ranking_is_one():
    rng = np.random.default_rng(0)
    for n_pos in (1, 3, 7):
        relevant = np.zeros(12, dtype=bool)
        relevant[rng.choice(12, n_pos, replace=False)] = True
        scores = np.where(relevant, 10.0, 0.0) + rng.uniform(0, 1, size=12)
        np.testing.assert_array_equal(interpolated_precision(scores, relevant), np.ones(11))


def test_interpolated_precision_known_values():
    # relevant at ranks 1, 3, 6 of 6: (R, P) = (1/3, 1), (1/3, 1/2), (2/3, 2/3), (2/3, 1/2),
    # (2/3, 2/5), (1, 1/2)  ->  1 up to recall 1/3, 2/3 up to 2/3, then 1/2
    scores = np.array([6, 5, 4, 3, 2, 1], dtype=float)
    relevant = np.array([1, 0, 1, 0, 0, 1], dtype=bool)
    expected = np.array([1, 1, 1, 1, 2 / 3, 2 / 3, 2 / 3, 1 / 2, 1 / 2, 1 / 2, 1 / 2])
    np.testing.assert_allclose(interpolated_precision(scores, relevant), expected)
    # item order does not matter, only scores
    perm = np.array([3, 0, 5, 1, 4, 2])
    np.testing.assert_allclose(interpolated_precision(scores[perm], relevant[perm]), expected)
    # custom levels; exactly at a recall value the point counts
    np.testing.assert_allclose(
        interpolated_precision(scores, relevant, [0.0, 1 / 3, 0.5, 2 / 3, 1.0]),
        [1, 1, 2 / 3, 2 / 3, 1 / 2])


def test_interpolated_precision_ties_form_one_threshold():
    # one positive tied with three negatives at the top: precision 1/4 at recall 1/2
    scores = np.array([5, 5, 5, 5, 1, 0], dtype=float)
    relevant = np.array([0, 1, 0, 0, 1, 0], dtype=bool)
    # thresholds: (R 1/2, P 1/4), (R 1, P 2/5), (R 1, P 1/3)
    np.testing.assert_allclose(interpolated_precision(scores, relevant, [0, 0.5, 0.6, 1]),
                               [0.4, 0.4, 0.4, 0.4])
    with pytest.raises(ValueError):
        interpolated_precision([1, 2], [False, False])
    with pytest.raises(ValueError):
        interpolated_precision([1, 2, 3], [True, False])


def test_precision_recall_curves_average_within_then_over_repeats():
    s = np.array([3.0, 2.0, 1.0])
    perfect = np.array([1, 0, 0], dtype=bool)  # precision 1 everywhere
    worst = np.array([0, 0, 1], dtype=bool)  # precision 1/3 everywhere
    records = [
        QueryRecord("m", 0, "a", s, perfect), QueryRecord("m", 0, "b", s, perfect),
        QueryRecord("m", 1, "a", s, perfect), QueryRecord("m", 1, "b", s, worst),
        QueryRecord("m", 1, "c", s, np.zeros(3, bool)),  # no positive: skipped
        QueryRecord("other", 0, "a", s, perfect),
    ]
    curves = precision_recall_curves(records)
    assert list(curves) == ["m", "other"]
    c = curves["m"]
    # repeat 0: 1; repeat 1: (1 + 1/3) / 2 = 2/3  ->  mean 5/6, std 1/6
    np.testing.assert_allclose(c.precision, np.full(11, 5 / 6))
    np.testing.assert_allclose(c.precision_std, np.full(11, 1 / 6))
    assert (c.n_repeats, c.n_queries) == (2, 4)
    assert c.map == pytest.approx(100 * (3 + 1 / 3) / 4)
    np.testing.assert_array_equal(c.levels, STANDARD_RECALL_LEVELS)
    np.testing.assert_allclose(curves["other"].precision_std, 0.0)


def test_curve_map_matches_the_protocols_average_precision():
    from rmvm.evaluation.metrics import average_precision

    rng = np.random.default_rng(3)
    records = []
    for q in range(30):
        relevant = rng.random(15) < 0.3
        relevant[q % 15] = True
        scores = np.round(rng.normal(size=15) + relevant, 1)  # rounding makes ties
        records.append(QueryRecord("m", q % 3, str(q), scores, relevant))
    expected = np.mean([average_precision(r.relevant, r.scores) for r in records])
    assert precision_recall_curves(records)["m"].map == pytest.approx(100 * expected)


# ---------------------------------------------------------------- figures


def test_plot_functions_write_valid_pngs(tmp_path):
    records = _records("rmvm", 3, 0.6, 0) + _records("baseline", 3, 1.2, 1)
    summaries = [_summary("rmvm", 0), _summary("baseline", 1)]
    paths = [
        plot_precision_recall(tmp_path / "pr.png", records),
        plot_confusion(tmp_path / "conf.png", summaries[0]),
        plot_per_class_ap(tmp_path / "ap.png", summaries),
        plot_densities(tmp_path / "dens.png", _density(), indices=(0, 2, 5, 99)),
        plot_correspondence(tmp_path / "sub" / "corr.png", _correspondence()),
        plot_correspondence_curves(tmp_path / "curves.png", _curves(), title="t"),
    ]
    for p in paths:
        _check_png(p)
    # the densities figure has 4 panels (Gamma + 3 valid indices): wider than tall
    h, w = _check_png(paths[3]).shape[:2]
    assert w > 3 * h
    with pytest.raises(ValueError, match="no correspondence"):
        plot_correspondence_curves(tmp_path / "none.png", [])


def test_correspondence_table_known_values():
    text = correspondence_table(_curves(), radii=(0.02, 0.1))
    lines = text.splitlines()
    assert lines[0] == ("| strategy | pairs | vertices/pair | r = 0.02 | r = 0.1 | AUC | "
                        "AUC, mirror partner counted |")
    # error e on the grid 0..0.25 by 0.005: the curve steps from 0 to 1 at r = e, so the
    # trapezoid AUC is (0.25 - e + 0.0025) / 0.25: 0.61 for e = 0.1, 0.97 for 0.01, 0.99
    # for 0.005
    assert lines[2] == "| sampled | 2 | 10 | 0.000 | 1.000 | 0.610 | 0.610 |"
    assert lines[3] == "| sampled+dense | 2 | 10 | 1.000 | 1.000 | 0.970 | 0.990 |"


def test_plots_handle_long_labels_gamma_shape_below_one_and_no_variation(tmp_path):
    long = MethodSummary("a|b", 50.0, 0.0, 40.0, 0.0, ["class-number-one", "class-number-two"],
                         np.array([[3, 1], [0, 0]]), np.array([50.0, np.nan]),
                         np.array([0.0, np.nan]))
    _check_png(plot_confusion(tmp_path / "c.png", long))
    _check_png(plot_per_class_ap(tmp_path / "a.png", [long]))
    d = _density()
    skewed = DensityExample("x", 0.6, 0.05, d.train_distances, d.mu, d.sigma,
                            d.train_eigenvalues)
    _check_png(plot_densities(tmp_path / "d.png", skewed))
    v, f = _sphere(1)
    flat = CorrespondenceExample(v, f, np.ones(len(v)), v, f, np.full(len(v), np.nan), "flat")
    _check_png(plot_correspondence(tmp_path / "f.png", flat))
    with pytest.raises(ValueError):
        plot_precision_recall(tmp_path / "none.png",
                              [QueryRecord("m", 0, "a", np.ones(2), np.zeros(2, bool))])


# ---------------------------------------------------------------- the report


def test_write_report_files_round_trip(tmp_path):
    retrieval = {"nn": 97.5, "ft": 88.25, "st": 95.0, "dcg": 96.125, "map": 90.5, "e": 40.0}
    summaries = [_summary("rmvm", 0, retrieval), _summary("shapedna", 1)]
    records = _records("rmvm", 2, 0.5, 0) + _records("shapedna", 2, 1.5, 1)
    settings = {"dataset": tmp_path / "labels.csv", "folds": 5, "repeats": 2,
                "seed": np.int64(0), "laplacian": {"name": "cotangent", "t": None}}
    extra = {"Timing": "| step | s |\n|---|---|\n| fit | 1.5 |\n"}
    md_path = write_report(tmp_path / "report", summaries, records, title="FAUST evaluation",
                           settings=settings, density=_density(),
                           correspondence=_correspondence(), correspondence_curves=_curves(),
                           extra_tables=extra)
    out = tmp_path / "report"
    assert md_path == out / "summary.md"

    results = json.loads((out / "results.json").read_text())
    assert results["title"] == "FAUST evaluation"
    assert results["settings"]["folds"] == 5
    assert results["settings"]["dataset"] == str(tmp_path / "labels.csv")
    assert results["settings"]["laplacian"] == {"name": "cotangent", "t": None}
    assert results["best_method"] == max(summaries, key=lambda s: s.map).method
    for s, d in zip(summaries, results["methods"], strict=True):
        assert d["method"] == s.method
        assert d["map"] == pytest.approx(s.map) and d["map_std"] == pytest.approx(s.map_std)
        assert d["accuracy"] == pytest.approx(s.accuracy)
        assert d["confusion"] == np.asarray(s.confusion).tolist()
        assert list(d["ap_per_class"]) == CLASSES
        np.testing.assert_allclose(list(d["ap_per_class"].values()), s.ap_per_class)
        np.testing.assert_allclose(list(d["ap_per_class_std"].values()), s.ap_per_class_std)
        assert d["per_repeat"] == s.per_repeat
    assert results["methods"][0]["retrieval"] == retrieval
    assert results["methods"][1]["retrieval"] is None
    pr = results["precision_recall"]["rmvm"]
    assert len(pr["precision"]) == 11 and pr["n_repeats"] == 2 and pr["n_queries"] == 8
    assert "figure_errors" not in results

    md = md_path.read_text()
    assert md.startswith("# FAUST evaluation\n")
    assert "**folds**: 5" in md
    assert ("| method | mAP ± std | accuracy ± std | ECE | NN | FT | ST | DCG | mesh-as-query "
            "mAP |" in md)
    s0, s1 = summaries
    assert (f"| rmvm | {s0.map:.1f} ± 1.2 | 83.5 ± 2.5 |  | 97.5 | 88.2 | 95.0 | 96.1 | 90.5 |"
            in md)
    assert f"| shapedna | {s1.map:.1f} ± 1.2 | 83.5 ± 2.5 |  |  |  |  |  |  |" in md
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {"pr_curves.png", "per_class_ap.png", "confusion_rmvm.png", "confusion_shapedna.png",
            "densities.png", "correspondence.png", "correspondence_curves.png"} <= set(links)
    assert "## Correspondence quality" in md
    assert "| sampled+dense | 2 | 10 | 1.000 | 1.000 | 1.000 | 1.000 | 0.970 | 0.990 |" in md
    curves = results["correspondence_curves"]
    assert set(curves) == {"sampled", "sampled+dense"}
    assert curves["sampled"]["auc"] == pytest.approx(0.61)
    assert len(curves["sampled"]["mean_curve"]) == len(curves["sampled"]["radii"]) == 51
    for link in links:
        _check_png(out / link)
    assert set(results["figures"]) == set(links)
    assert "## Timing\n\n| step | s |\n|---|---|\n| fit | 1.5 |" in md


def test_write_report_many_methods_one_confusion_and_no_records(tmp_path):
    summaries = [_summary(f"m{i}", i) for i in range(4)]
    write_report(tmp_path, summaries, [], title="t", settings={})
    best = max(summaries, key=lambda s: s.map).method
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == sorted([f"confusion_{best}.png", "per_class_ap.png"])
    md = (tmp_path / "summary.md").read_text()
    assert "pr_curves.png" not in md and all(f"| m{i} | " in md for i in range(4))
    assert json.loads((tmp_path / "results.json").read_text())["precision_recall"] == {}


def test_method_summary_from_result_duck_types():
    class Result:
        map, map_std, accuracy, accuracy_std = 91.0, 1.0, 88.0, 2.0
        classes = ["a", "b"]
        confusion = np.array([[2, 0], [1, 1]])
        ap_per_class = np.array([90.0, 92.0])
        per_repeat = [{"seed": 0, "map": 91.0}]
        method = "rmvm"

    s = MethodSummary.from_result(Result(), retrieval={"NN": 1.0})
    assert s.method == "rmvm" and s.retrieval == {"NN": 1.0}
    np.testing.assert_array_equal(s.ap_per_class_std, [0.0, 0.0])
    assert s.to_dict()["ap_per_class"] == {"a": 90.0, "b": 92.0}

    class Outcome:
        repeat, query, scores, relevant = 0, "a", [2.0, 1.0], [True, False]

    (rec,) = QueryRecord.from_outcomes("rmvm", [Outcome()])
    assert rec.method == "rmvm" and rec.relevant.dtype == bool
