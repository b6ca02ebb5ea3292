"""The library entry point of ``rmvm evaluate`` (rmvm.evaluation.run) and its pieces."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rmvm.cache import SpectrumCache
from rmvm.cli import main
from rmvm.cli._common import _rounded
from rmvm.evaluation import (
    Augmentation,
    AugmentationError,
    EvaluationError,
    EvaluationRun,
    run_evaluation,
)
from rmvm.evaluation.augment import augmentation_plan, augmentation_strengths, copy_seed
from rmvm.evaluation.run import CLEAN
from rmvm.spectrum import SpectrumSettings

TIMINGS = ("fit_seconds", "score_seconds")
PARAMS = {"n_eigs": 10, "matching": "sampled", "n_samples": 100}


def _untimed(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMINGS}


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    from rmvm.synthetic import write_collection

    root = tmp_path_factory.mktemp("run")
    return write_collection(root / "collection", n_classes=3, n_poses=4, seed=0,
                            n_vertices=(400, 600)), root / "cache"


def test_run_evaluation_gives_what_the_cli_prints(collection, capsys):
    manifest, cache = collection
    code = main(["evaluate", str(manifest), "-p", "10", "--folds", "4", "--n-samples", "100",
                 "--matching", "sampled", "--methods", "rmvm,shapedna", "--transform",
                 "noise:1", "--cache", str(cache), "--json", "--no-progress"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    run = run_evaluation(manifest, methods=["rmvm", "shapedna"], params=PARAMS,
                         transforms=["noise:1"], folds=4,
                         settings=SpectrumSettings("cotangent", 10),
                         cache=SpectrumCache(cache), name=str(manifest))
    assert isinstance(run, EvaluationRun)
    assert run.test_sets == [CLEAN, "noise:1"] and run.methods == ["rmvm", "shapedna"]
    rows = _rounded(json.loads(json.dumps(run.rows())))  # the CLI prints 12 digits
    assert [_untimed(r) for r in rows] == [_untimed(r) for r in printed["results"]]
    assert run.name == printed["dataset"] and run.n_meshes == printed["n_meshes"] == 24
    assert run.n_cached == 24 and run.failures == printed["failures"] == []
    noisy = run.results["noise:1"]["rmvm"]
    assert noisy.map == next(r["map"] for r in printed["results"]
                             if (r["test_set"], r["method"]) == ("noise:1", "rmvm"))
    assert set(run.retrieval["noise:1"]["shapedna"]) >= {"nn", "ft", "st", "dcg", "map"}
    assert len(run.spectra) == len(run.labels) == len(run.paths) == 12
    assert run.dataset is not None and len(run.dataset) == 12


def test_run_evaluation_errors_are_value_errors(collection):
    manifest, cache = collection
    kw = {"params": PARAMS, "folds": 4, "settings": SpectrumSettings("cotangent", 10),
          "cache": SpectrumCache(cache)}
    with pytest.raises(EvaluationError, match="melt"):
        run_evaluation(manifest, methods=["rmvm-eigenvalues"], transforms=["melt:2"], **kw)
    with pytest.raises(EvaluationError, match="not enough to train"):
        run_evaluation(manifest, methods=["rmvm-eigenvalues"], train_per_class=4, **kw)
    with pytest.raises(AugmentationError, match="mixture") as info:
        run_evaluation(manifest, methods=["rmvm-eigenvalues"], augment=Augmentation(1), **kw)
    assert info.value.reason == "eigen_model" and isinstance(info.value, ValueError)
    with pytest.raises(AugmentationError, match="melt") as info:
        run_evaluation(manifest, methods=["rmvm-eigenvalues"],
                       augment=Augmentation(1, "melt"),
                       **{**kw, "params": {**PARAMS, "eigen_model": "mixture"}})
    assert info.value.reason == "transform"


def test_augmentation_plan_is_the_seeded_draw():
    draws = augmentation_strengths(7, 3, seed=2)
    assert draws.shape == (32, 7) and draws.min() >= 1 and draws.max() <= 5
    # the strengths of a copy do not depend on how many copies are drawn
    assert np.array_equal(augmentation_strengths(7, 40, seed=2)[:32], draws)
    rows = [0, 2, 3, 6]
    plan = augmentation_plan(7, 3, seed=2, rows=rows)
    assert [g.copy for g in plan] == sorted(g.copy for g in plan)
    for c in range(3):
        groups = [g for g in plan if g.copy == c]
        assert sorted(int(i) for g in groups for i in g.rows) == rows
        assert all(g.seed == copy_seed(2, c) == 3 + c for g in groups)
        assert all(np.all(draws[c, g.rows] == g.strength) for g in groups)
    fixed = augmentation_plan(7, 2, seed=2, strength=4)
    assert [(g.copy, g.strength, g.rows.tolist()) for g in fixed] == [
        (0, 4, list(range(7))), (1, 4, list(range(7)))]
