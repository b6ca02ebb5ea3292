"""``rmvm check --model``: a mesh compared with the classes of a fitted model."""

from __future__ import annotations

import contextlib
import io
import json

import pytest
import trimesh

from rmvm.cli import main
from rmvm.mesh_io import load_mesh
from rmvm.synthetic import write_collection
from rmvm.transforms import apply_transform


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A model of 3 synthetic classes, a training mesh, and a copy of it with 30 % of its
    area cut away (partiality:4)."""
    root = tmp_path_factory.mktemp("check-model")
    manifest = write_collection(root / "meshes", 3, 5, n_vertices=(300, 400), seed=3)
    model = root / "m.rmvm"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["fit", str(manifest.parent), "-o", str(model), "--no-progress"]) == 0
    whole = root / "meshes" / "class-1" / "class-1_pose0.off"
    cut = apply_transform(load_mesh(whole), "partiality:4", seed=0)
    cut_path = root / "cut.off"
    trimesh.Trimesh(cut.vertices, cut.faces, process=False).export(cut_path)
    return model, whole, cut_path


def _check(argv: list[str]) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["check", *argv, "--no-progress"])
    return code, buf.getvalue()


def test_a_whole_training_mesh_is_near_its_class_and_a_cut_one_is_flagged(fitted):
    model, whole, cut = fitted
    code, text = _check([str(whole), str(cut), "--model", str(model), "--json"])
    assert code == 0
    rows = {row["path"]: row["model"] for row in json.loads(text)["meshes"]}
    clean, damaged = rows[str(whole)], rows[str(cut)]
    assert clean["predicted"] == "class-1"
    assert not clean["low_confidence"] and clean["damaged"] < 0.5 and clean["p_value"] > 0.01
    assert damaged["damaged"] >= 0.5  # the damaged part of the class model explains it
    assert damaged["low_confidence"] and damaged["p_value"] < 1e-6  # far from every class
    assert damaged["distance"] > 3 * clean["distance"]


def test_the_text_output_says_why_not_to_trust_a_cut_mesh(fitted):
    model, whole, cut = fitted
    code, text = _check([str(whole), str(cut), "--model", str(model)])
    assert code == 0
    lines = text.splitlines()
    verdicts = [line for line in lines if line.startswith("  model: nearest class")]
    assert len(verdicts) == 2
    assert "low confidence" not in verdicts[0]
    assert "low confidence" in verdicts[1] and "far from every class" in verdicts[1]
    assert "damaged mesh" in verdicts[1]


def test_an_unusable_mesh_has_no_verdict_and_the_others_keep_theirs(fitted, tmp_path):
    model, whole, _ = fitted
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")  # truncated
    code, text = _check([str(bad), str(whole), "--model", str(model), "--json"])
    assert code == 3
    rows = {row["path"]: row for row in json.loads(text)["meshes"]}
    assert rows[str(bad)]["model"] is None
    assert rows[str(whole)]["model"]["predicted"] == "class-1"
