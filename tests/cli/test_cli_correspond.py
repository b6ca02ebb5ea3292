"""``rmvm correspond``: the map file, the coloured PLY pair, the JSON summary, bad meshes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from rmvm.cli import EXIT_ERROR, main
from rmvm.synthetic import make_collection


def _meshes(tmp_path: Path) -> tuple[Path, Path]:
    shapes = make_collection(n_classes=1, n_poses=2, seed=0, n_vertices=(700, 800))
    paths = []
    for i, s in enumerate(shapes):
        path = tmp_path / f"pose{i}.off"
        trimesh.Trimesh(s.vertices, s.faces, process=False).export(path)
        paths.append(path)
    return paths[0], paths[1]


def test_map_file_ply_pair_and_json(capsys, tmp_path: Path) -> None:
    a, b = _meshes(tmp_path)
    n_a = len(trimesh.load(a, process=False).vertices)
    n_b = len(trimesh.load(b, process=False).vertices)
    out_map = tmp_path / "out" / "map.txt"
    code = main(["correspond", str(a), str(b), "-o", str(out_map), "--ply",
                 str(tmp_path / "ply"), "--json", "--no-progress", "--n-eigs", "30"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    mapping = np.loadtxt(out_map, dtype=np.int64)
    assert mapping.shape == (n_a,)
    assert mapping.min() >= 0 and mapping.max() < n_b
    assert summary["n_source"] == n_a and summary["n_target"] == n_b
    assert summary["output"] == str(out_map) and -1 <= summary["orientation"] <= 1
    source = trimesh.load(tmp_path / "ply" / "source.ply", process=False)
    target = trimesh.load(tmp_path / "ply" / "target.ply", process=False)
    assert len(source.vertices) == n_a and len(target.vertices) == n_b
    # corresponding vertices share a colour
    assert np.array_equal(source.visual.vertex_colors, target.visual.vertex_colors[mapping])
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_the_map_does_not_depend_on_jobs(tmp_path: Path) -> None:
    a, b = _meshes(tmp_path)
    maps = []
    for jobs in ("1", "2"):
        path = tmp_path / f"map{jobs}.txt"
        assert main(["correspond", str(a), str(b), "-o", str(path), "--jobs", jobs,
                     "--no-progress", "--n-eigs", "30"]) == 0
        maps.append(np.loadtxt(path, dtype=np.int64))
    np.testing.assert_array_equal(maps[0], maps[1])


def test_an_unreadable_mesh_is_one_line_exit_1(capsys, tmp_path: Path) -> None:
    a, _ = _meshes(tmp_path)
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n")
    code = main(["correspond", str(a), str(bad), "-o", str(tmp_path / "m.txt")])
    err = capsys.readouterr().err
    assert code == EXIT_ERROR
    assert err.startswith("rmvm: error: ") and err.count("\n") == 1 and "bad.off" in err
    assert not (tmp_path / "m.txt").exists()
