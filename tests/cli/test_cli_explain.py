"""``rmvm explain``: the coloured PLY, the PNG, the residual file, the JSON and text
summaries, and bad inputs as one line with exit code 1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rmvm.classifier import RMVMClassifier
from rmvm.cli import EXIT_ERROR, main
from rmvm.mesh import mesh_from_arrays
from rmvm.persistence import save_model
from rmvm.synthetic import make_collection


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path, Path]:
    """A model of two synthetic classes, and a held-out mesh of each (OFF files)."""
    folder = tmp_path_factory.mktemp("explain")
    shapes = make_collection(n_classes=2, n_poses=4, seed=0, n_vertices=(300, 350))
    train = [s for s in shapes if s.pose < 3]
    clf = RMVMClassifier(n_eigs=8, eigen_model="pooled", matching="sampled", n_samples=80)
    clf.fit([mesh_from_arrays(s.vertices, s.faces) for s in train], [s.label for s in train])
    model = save_model(clf, folder / "m.rmvm")
    paths = []
    for s in shapes:
        if s.pose == 3:
            path = folder / f"{s.label}.off"
            trimesh.Trimesh(s.vertices, s.faces, process=False).export(path)
            paths.append(path)
    return model, paths[0], paths[1]


def test_ply_png_residual_and_json(capsys, tmp_path, files) -> None:
    pytest.importorskip("matplotlib")
    model, mesh, _ = files
    n = len(trimesh.load(mesh, process=False).vertices)
    out = tmp_path / "out"
    code = main(["explain", str(mesh), str(model), "-o", str(out), "--json", "--top", "3"])
    assert code == 0
    s = json.loads(capsys.readouterr().out)
    assert s["label"] == s["predicted"] == "class-0" and 0.5 < s["probability"] <= 1
    assert s["n_vertices"] == n and s["alignment"] == "matching"
    assert len(s["top_eigenvalues"]) == 3
    assert set(s["top_eigenvalues"][0]) == {"k", "eigenvalue", "expected", "relative", "z",
                                            "contribution"}
    assert sum(s["posteriors"].values()) == pytest.approx(1.0)
    assert s["colour_map"]["name"] == "YlOrRd" and s["colour_map"]["vmax"] > 0
    assert s["outputs"] == [str(out / "explain.ply"), str(out / "explain.png"),
                            str(out / "residual.txt")]
    ply = trimesh.load(out / "explain.ply", process=False)
    assert len(ply.vertices) == n
    colours = np.asarray(ply.visual.vertex_colors)
    assert colours.shape == (n, 4) and colours.min() >= 0 and colours.max() <= 255
    residual = np.loadtxt(out / "residual.txt")
    assert residual.shape == (n,) and residual.max() == pytest.approx(s["residual"]["max"],
                                                                      rel=1e-5)
    assert (out / "explain.png").read_bytes()[:4] == b"\x89PNG"


def test_text_summary_with_a_label_and_a_fixed_scale(capsys, tmp_path, files,
                                                     monkeypatch) -> None:
    model, mesh, _ = files
    monkeypatch.chdir(tmp_path)
    code = main(["explain", str(mesh), str(model), "--label", "class-1", "--vmax", "2",
                 "--no-png"])
    assert code == 0
    text = capsys.readouterr().out
    assert "against class class-1 (predicted class-0" in text
    assert "eigenvalues that weigh most" in text and "lambda_" in text
    assert "(YlOrRd, 0 to 2)" in text
    assert (tmp_path / "explain-class-0" / "explain.ply").is_file()  # the default folder
    assert not (tmp_path / "explain-class-0" / "explain.png").exists()


@pytest.mark.parametrize("case", ["unknown label", "bad mesh", "not a model",
                                  "no matplotlib"])
def test_bad_inputs_are_one_line_exit_1(capsys, tmp_path, files, case, monkeypatch) -> None:
    model, mesh, _ = files
    argv = ["explain", str(mesh), str(model), "-o", str(tmp_path / "o")]
    expected = ""
    if case == "unknown label":
        argv += ["--label", "nope"]
        expected = "unknown class 'nope'; the model has class-0, class-1"
    elif case == "bad mesh":
        bad = tmp_path / "bad.off"
        bad.write_text("OFF\n3 1 0\n0 0 0\n")
        argv[1], expected = str(bad), "bad.off"
    elif case == "not a model":
        fake = tmp_path / "fake.rmvm"
        fake.write_text("hi\n")
        argv[2], expected = str(fake), "not an rmvm model file"
    else:
        import sys

        monkeypatch.setitem(sys.modules, "matplotlib", None)
        expected = "pip install 'rmvm[report]', or pass --no-png"
    code = main(argv)
    err = capsys.readouterr().err
    assert code == EXIT_ERROR
    assert err.startswith("rmvm: error: ") and err.count("\n") == 1, err
    assert expected in err
    assert not (tmp_path / "o").exists()
