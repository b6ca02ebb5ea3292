"""The report of a run (``rmvm evaluate --report``): its explain view is the run's example
mesh explained by the fold model that tested it, kept by the run (no other fit)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rmvm.cache import SpectrumCache
from rmvm.evaluation import kfold_splits, run_evaluation
from rmvm.evaluation.run import CLEAN, example_members
from rmvm.spectrum import SpectrumSettings

pytest.importorskip("matplotlib")

PARAMS = {"n_eigs": 10, "matching": "sampled", "n_samples": 100, "eigen_model": "pooled"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 4-fold run of rmvm and an eigenvalue-only method on 3 classes x 4 poses."""
    from rmvm.synthetic import write_collection

    root = tmp_path_factory.mktemp("run-report")
    manifest = write_collection(root / "collection", n_classes=3, n_poses=4, seed=0,
                                n_vertices=(400, 600))
    return run_evaluation(manifest, methods=["rmvm-eigenvalues", "rmvm"], params=PARAMS,
                          folds=4, seed=2, settings=SpectrumSettings("cotangent", 10),
                          cache=SpectrumCache(root / "cache"))


def test_the_run_keeps_the_fold_model_that_tested_the_example_mesh(run):
    """The first mesh of the first class, with the model of the method that can explain it
    (not the eigenvalue-only one) from the fold that tested it: its scores of that mesh
    are the run's out-of-fold scores."""
    from rmvm import explain
    from rmvm.classifier import log_posteriors

    kept = run.example_model
    members = example_members(run.labels)
    assert kept is not None and kept.index == members[0] == 0
    assert (kept.method, kept.repeat, kept.n_folds) == ("rmvm", 0, 4)
    _, test = kfold_splits(run.labels, 4, np.random.default_rng(2))[kept.fold]
    assert kept.index in test
    # trained on the other folds: three meshes per class
    assert [len(m.train_distances) for m in kept.classifier.models_] == [3, 3, 3]
    e = explain(run.spectra[kept.index], kept.classifier, run.labels[kept.index])
    oof = run.results[CLEAN]["rmvm"].oof_scores[0, kept.index]  # log-posteriors
    got = log_posteriors(e.scores[None, :], kept.classifier.log_prior_)[0]
    np.testing.assert_allclose(got, oof, rtol=0, atol=1e-9)


def test_example_members_are_the_first_class():
    np.testing.assert_array_equal(example_members(["b", "a", "b", "a"]), [1, 3])
    np.testing.assert_array_equal(example_members(["10", "9", "10"]), [0, 2])  # as strings
    assert example_members([]).size == 0


def test_no_model_is_kept_without_an_eigenvector_term(tmp_path):
    from rmvm.synthetic import write_collection

    manifest = write_collection(tmp_path / "c", n_classes=2, n_poses=3, seed=0,
                                n_vertices=(300, 400))
    only = run_evaluation(manifest, methods=["rmvm-eigenvalues"], params=PARAMS, folds=3,
                          settings=SpectrumSettings("cotangent", 10))
    assert only.example_model is None


def test_the_report_explains_the_example_mesh(run, tmp_path):
    """``explain.png``, the explain section and ``results.json`` describe the first mesh
    of the first class against its own class, by the fold model."""
    from rmvm import RMVMClassifier, explain
    from rmvm.evaluation.run_report import write_run_report
    from rmvm.mesh_io import load_mesh

    write_run_report(run, tmp_path, classifier=RMVMClassifier(**PARAMS))
    kept = run.example_model
    assert kept is not None
    results = json.loads((tmp_path / "results.json").read_text())
    shown = results["explanation"]
    name = run.paths[kept.index].name
    assert shown["mesh"] == name and shown["label"] == run.labels[kept.index]
    assert f"fold {kept.fold + 1} of 4 of repeat 1" in shown["context"]
    again = explain(load_mesh(run.paths[kept.index]), kept.classifier,
                    run.labels[kept.index])
    assert shown["d2"] == again.d2
    assert shown["residual"]["median"] == float(np.median(again.residual))
    assert "explain.png" in results["figures"]
    assert (tmp_path / "explain.png").read_bytes()[:4] == b"\x89PNG"
    text = (tmp_path / "index.html").read_text(encoding="utf-8")
    assert '<section id="explain">' in text and 'data-file="explain.png"' in text
    # the explained mesh is A of the correspondence example: coloured there
    start = text.index('id="rmvm-meshes">') + len('id="rmvm-meshes">')
    data = json.loads(text[start: text.index("</script>", start)])
    a, b = data["meshes"]
    assert "explain" in a["colourings"] and "explain" not in b["colourings"]
    np.testing.assert_array_equal(a["values"]["explain"],
                                  again.residual[np.asarray(a["source"])])
    assert f"residual of {name} (mesh A)" in data["legends"]["explain"]["text"]


def test_the_report_bar_counts_and_names_each_stage(run, tmp_path, capsys):
    """Without ground truth (no curves) the bar has three steps: illustrations, explain
    view, figures and files, each named while it runs."""
    from rmvm import RMVMClassifier
    from rmvm.evaluation.run_report import write_run_report

    write_run_report(run, tmp_path, classifier=RMVMClassifier(**PARAMS), progress=True)
    err = capsys.readouterr().err
    assert "3/3" in err and "4/" not in err
    for stage in ("illustrations", "explain view", "figures and files"):
        assert stage in err, err
