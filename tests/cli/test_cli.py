import json

import numpy as np
import pytest

from rmvm.cli import EXIT_ERROR, EXIT_PARTIAL, EXIT_USAGE, main
from rmvm.parallel import available_cores


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def model_file(synthetic_manifest, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.rmvm"
    code = main(["fit", str(synthetic_manifest), "-o", str(path), "-p", "10", "--n-samples",
                 "100", "--no-cache", "--json"])
    assert code == 0
    return path


def test_fit_predict_retrieve(capsys, model_file, synthetic_manifest):
    code, out, _ = _run(capsys, "predict", str(model_file), str(synthetic_manifest),
                        "--no-cache", "--json")
    assert code == 0
    res = json.loads(out)
    assert len(res["predictions"]) == 12 and res["accuracy"] == 100.0
    row = res["predictions"][0]
    assert {"low_confidence", "distance", "p_value", "damaged"} <= set(row)
    assert all(r["correct"] is (r["label"] == r["predicted"]) for r in res["predictions"])
    assert {r["label"] for r in res["predictions"]} == {"class-0", "class-1", "class-2"}
    assert 0.0 <= row["damaged"] <= 1.0 and 0.0 <= row["p_value"] <= 1.0


def test_predict_cascade_options(capsys, model_file, synthetic_manifest):
    """``--no-cascade`` scores every class; the default cascade and ``--cascade 1`` give
    the same predictions, with the unmatched classes listed under ``bounded``."""
    runs = {}
    for flags in ((), ("--cascade", "1"), ("--no-cascade",)):
        code, out, _ = _run(capsys, "predict", str(model_file), str(synthetic_manifest),
                            "--no-cache", "--json", *flags)
        assert code == 0
        runs[flags] = json.loads(out)["predictions"]
    exhaustive = runs[("--no-cascade",)]
    assert all(r["bounded"] == [] for r in exhaustive)
    for flags in ((), ("--cascade", "1")):
        for r, e in zip(runs[flags], exhaustive, strict=True):
            assert r["predicted"] == e["predicted"]
            assert r["predicted"] not in r["bounded"]
            for label, score in r["scores"].items():
                if label in r["bounded"]:
                    assert score >= e["scores"][label]
                else:
                    assert score == e["scores"][label]
    assert any(r["bounded"] for r in runs[("--cascade", "1")])


def test_predict_flags_a_damaged_mesh(capsys, model_file, synthetic_manifest, tmp_path):
    import trimesh

    from rmvm.mesh_io import load_mesh
    from rmvm.transforms import apply_transform

    good = sorted(synthetic_manifest.parent.glob("class-0/*.off"))[0]
    cut = tmp_path / "cut.off"
    damaged = apply_transform(load_mesh(good), "partiality:5")
    trimesh.Trimesh(damaged.vertices, damaged.faces, process=False).export(cut)
    code, out, _ = _run(capsys, "predict", str(model_file), str(good), str(cut), "--no-cache",
                        "--json")
    assert code == 0
    clean_row, cut_row = json.loads(out)["predictions"]
    assert clean_row["damaged"] < 0.5 and not clean_row["low_confidence"]
    assert cut_row["damaged"] > 0.5 or cut_row["low_confidence"]
    code, out, _ = _run(capsys, "predict", str(model_file), str(cut), "--no-cache")
    assert "low confidence" in out or "note:" in out
    code, out, _ = _run(capsys, "retrieve", str(model_file), str(synthetic_manifest),
                        "--label", "class-2", "--top", "4", "--no-cache", "--json")
    assert code == 0
    ranking = json.loads(out)["ranking"]
    assert [r["label"] for r in ranking] == ["class-2"] * 4
    code, _, err = _run(capsys, "retrieve", str(model_file), str(synthetic_manifest),
                        "--label", "nope", "--no-cache")
    assert code == EXIT_ERROR and "unknown class 'nope'" in err


def test_evaluate_json(capsys, synthetic_manifest, tmp_path):
    code, out, _ = _run(capsys, "evaluate", str(synthetic_manifest), "-p", "10", "--folds", "4",
                        "--n-samples", "100", "--cache", str(tmp_path / "c"), "--json")
    assert code == 0
    res = json.loads(out)
    assert isinstance(res["map"], float) and isinstance(res["accuracy"], float)
    assert res["map"] >= 90 and len(res["confusion"]) == 3
    code, out, _ = _run(capsys, "evaluate", str(synthetic_manifest), "-p", "10", "--folds", "4",
                        "--n-samples", "100", "--cache", str(tmp_path / "c"), "--json")
    assert json.loads(out)["n_cached"] == 12
    # the text says which weight of the eigenvector term each fold's fit chose
    weights = res["results"][0]["vector_weights"]
    assert len(weights) == 4
    code, out, _ = _run(capsys, "evaluate", str(synthetic_manifest), "-p", "10", "--folds", "4",
                        "--n-samples", "100", "--cache", str(tmp_path / "c"))
    line = next(ln for ln in out.splitlines() if "eigenvector term per fit" in ln)
    values, counts = np.unique(weights, return_counts=True)
    assert line == "rmvm: weight of the eigenvector term per fit: " + ", ".join(
        f"{v:g} ({c} fit{'s' if c > 1 else ''})" for v, c in zip(values, counts, strict=True))


def test_bad_inputs_give_one_line_and_exit_codes(capsys, model_file, synthetic_manifest,
                                                 tmp_path):
    good = next(synthetic_manifest.parent.glob("class-0/*.off"))
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"\x00garbage")
    code, out, err = _run(capsys, "predict", str(model_file), str(good), str(bad), "--no-cache",
                          "--json")
    assert code == EXIT_PARTIAL
    res = json.loads(out)
    assert len(res["predictions"]) == 1 and res["failures"][0]["path"] == str(bad)
    assert "bad.ply" in err
    code, _, err = _run(capsys, "predict", str(model_file), str(good), str(bad), "--no-cache",
                        "--strict")
    assert code == EXIT_ERROR and "--strict" in err
    code, _, err = _run(capsys, "predict", str(tmp_path / "none.rmvm"), str(good))
    assert code == EXIT_ERROR and err.count("\n") == 1 and "no such model file" in err
    code, _, err = _run(capsys, "evaluate", str(tmp_path / "missing.csv"))
    assert code == EXIT_ERROR and "missing.csv" in err
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--folds", "many"])
    assert exc.value.code == EXIT_USAGE
    capsys.readouterr()
    code, _, err = _run(capsys, "evaluate")
    assert code == EXIT_USAGE and "give a DATASET" in err and err.count("\n") == 1


def test_spectrum_and_info(capsys, synthetic_manifest, tmp_path):
    good = sorted(synthetic_manifest.parent.glob("class-1/*.off"))[:2]
    code, out, _ = _run(capsys, "spectrum", *map(str, good), "-p", "6", "--no-cache",
                        "--out", str(tmp_path / "ev.npz"), "--json")
    assert code == 0
    rows = json.loads(out)["spectra"]
    assert len(rows) == 2 and len(rows[0]["eigenvalues"]) == 6
    assert (tmp_path / "ev.npz").is_file()
    code, out, _ = _run(capsys, "info", "--json")
    info = json.loads(out)
    assert code == 0 and info["defaults"]["laplacian"] == "cotangent"
    assert info["jobs"] == available_cores()  # the default of --jobs


def test_spectrum_max_vertices_decimates_and_is_checked(capsys, synthetic_manifest, tmp_path):
    mesh = str(sorted(synthetic_manifest.parent.glob("class-1/*.off"))[0])
    code, out, _ = _run(capsys, "spectrum", mesh, "-p", "6", "--no-cache", "--json")
    full = json.loads(out)["spectra"][0]["n_vertices"]
    code, out, _ = _run(capsys, "spectrum", mesh, "-p", "6", "--no-cache", "--json",
                        "--max-vertices", str(full - 50))
    assert code == 0 and 0 < json.loads(out)["spectra"][0]["n_vertices"] <= full - 50
    code, _, err = _run(capsys, "spectrum", mesh, "--max-vertices", "50")
    assert code == 2 and "--max-vertices must be at least 100" in err


def test_demo_runs_end_to_end(capsys, tmp_path):
    code, out, _ = _run(capsys, "demo", "--classes", "3", "--poses", "4", "--n-samples", "100",
                        "-p", "10", "--keep", str(tmp_path / "demo"), "--json")
    assert code == 0
    res = json.loads(out)
    assert res["reload_identical"] is True and res["map"] >= 90
    assert (tmp_path / "demo" / "demo-model.rmvm").is_file()


def test_evaluate_methods_transforms_and_report(capsys, synthetic_manifest, tmp_path):
    report = tmp_path / "report"
    code, out, _ = _run(capsys, "evaluate", str(synthetic_manifest), "-p", "10", "--folds", "4",
                        "--n-samples", "100", "--cache", str(tmp_path / "c"),
                        "--methods", "rmvm,shapedna,hks", "--transform", "noise:1-2",
                        "--report", str(report), "--json")
    assert code == 0
    res = json.loads(out)
    rows = {(r["test_set"], r["method"]): r for r in res["results"]}
    assert set(rows) == {(t, m) for t in ("clean", "noise:1", "noise:2")
                         for m in ("rmvm", "shapedna", "hks")}
    for r in rows.values():
        assert 0 <= r["map"] <= 100 and set(r["retrieval"]) >= {"nn", "ft", "st", "dcg", "map"}
    assert rows["clean", "rmvm"]["map"] == res["map"]
    assert (res["method"], res["test_set"]) == ("rmvm", "clean")  # whose top-level figures
    summary = (report / "summary.md").read_text()
    assert "rmvm [noise:2]" in summary and (report / "results.json").is_file()
    row = next(line for line in summary.splitlines() if line.startswith("| hks |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # mesh-as-query columns filled in; ECE blank (hks has no posteriors)
    assert len(cells) == 9 and cells[3] == "" and all(cells[:3] + cells[4:]), row
    rmvm_row = next(line for line in summary.splitlines() if line.startswith("| rmvm |"))
    ece = float(rmvm_row.strip("|").split("|")[3])
    assert ece == pytest.approx(rows["clean", "rmvm"]["ece"], abs=0.05)
    for png in ("pr_curves.png", "densities.png", "correspondence.png", "per_class_ap.png",
                "explain.png"):
        assert (report / png).stat().st_size > 1000
    page = (report / "index.html").read_text(encoding="utf-8")  # tested in test_report_html
    assert 'id="per-test-set"' in page and 'id="rmvm-meshes"' in page
    assert "noise:2" in page and "matched position" in page
    assert '<section id="explain">' in page and "by the rmvm model of that fold" in page
    code, _, err = _run(capsys, "evaluate", str(synthetic_manifest), "--methods", "nope")
    assert code == EXIT_USAGE and "unknown method 'nope'" in err
    code, _, err = _run(capsys, "evaluate", str(synthetic_manifest), "--transform", "melt:2")
    assert code == EXIT_USAGE and "melt" in err


def test_evaluate_with_augmentation_copies_and_posterior_scores(capsys, synthetic_manifest,
                                                                 tmp_path):
    common = ["evaluate", str(synthetic_manifest), "-p", "10", "--folds", "4", "--n-samples",
              "100", "--cache", str(tmp_path / "c"), "--methods", "rmvm-eigenvalues", "--json"]
    mixture = ["--eigen-model", "mixture"]
    code, out, _ = _run(capsys, *common, *mixture, "--augment-copies", "2", "--augment",
                        "noise", "--scores", "posterior")
    assert code == 0
    res = json.loads(out)
    assert 0 <= res["map"] <= 100 and res["results"][0]["accuracy"] >= 90
    # 2 copies of each of the 12 meshes
    code, out, err = _run(capsys, "-v", *common, *mixture, "--augment-copies", "2",
                          "--augment", "noise")
    assert code == 0 and "24 augmentation copies of 12 meshes" in err
    code, _, err = _run(capsys, *common, "--augment-copies", "1")
    assert code == EXIT_USAGE and "--eigen-model mixture" in err
    # fit: the copies become centres of the saved mixture model
    model = tmp_path / "m.rmvm"
    code, _, _ = _run(capsys, "fit", str(synthetic_manifest), "-o", str(model), "-p", "10",
                      "--n-samples", "100", "--cache", str(tmp_path / "c"), *mixture,
                      "--augment-copies", "2", "--augment", "noise", "--json")
    assert code == 0
    from rmvm.persistence import load_model
    assert [m.eigen.centres.shape[0] for m in load_model(model).models_] == [12, 12, 12]
    code, _, err = _run(capsys, *common, *mixture, "--augment-copies", "1", "--augment", "melt")
    assert code == EXIT_USAGE and "melt" in err
    with pytest.raises(SystemExit) as exc:
        main([*common, *mixture, "--augment-copies", "-2"])
    assert exc.value.code == EXIT_USAGE and "must be 0 or more" in capsys.readouterr().err


def test_cross_collection(capsys, synthetic_manifest, tmp_path):
    import csv

    rows = list(csv.DictReader(synthetic_manifest.open()))
    root = synthetic_manifest.parent
    for name, keep in (("train.csv", lambda r: r["pose"] != "3"),
                       ("test.csv", lambda r: r["pose"] == "3")):
        with (root / name).open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=["path", "label"])
            w.writeheader()
            w.writerows({"path": r["path"], "label": r["label"]} for r in rows if keep(r))
    code, out, _ = _run(capsys, "evaluate", "--train", str(root / "train.csv"), "--test",
                        str(root / "test.csv"), "-p", "10", "--n-samples", "100",
                        "--no-cache", "--json")
    assert code == 0
    res = json.loads(out)
    assert res["accuracy"] == 100.0 and res["results"][0]["n_queries"] == 3
    code, _, err = _run(capsys, "evaluate", "--train", str(root / "train.csv"))
    assert code == EXIT_USAGE and "--train A --test B" in err
