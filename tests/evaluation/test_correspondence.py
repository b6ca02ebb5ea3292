"""Correspondence quality: .vts reader, geodesics, errors, Kim curves, a real FAUST pair."""

from __future__ import annotations

import numpy as np
import pytest

from rmvm._errors import DatasetError
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.evaluation.correspondence import (
    DEFAULT_RADII,
    correspondence_errors,
    curve_auc,
    error_curve,
    evaluate_correspondence,
    geodesic_distances,
    geodesic_graph,
    ground_truth_map,
    load_ground_truth,
    match_vertices,
    read_vts,
    same_class_pairs,
)
from rmvm.matching import (
    Embedding,
    ExactMatcher,
    RefinedMatcher,
    SampledMatcher,
    point_map,
    upsample_map,
)
from rmvm.mesh import mesh_from_arrays
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of


def grid_mesh(n: int = 21, h: float = 0.1):
    """Flat ``n x n`` vertex grid, spacing ``h``, every square split by its (+1, +1) diagonal.

    Vertex ``(i, j)`` (x = i h, y = j h) has index ``i * n + j``.
    """
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vertices = np.stack([i.ravel() * h, j.ravel() * h, np.zeros(n * n)], axis=1)
    idx = (i * n + j)[:-1, :-1].ravel()
    faces = np.concatenate([np.stack([idx, idx + n, idx + n + 1], axis=1),
                            np.stack([idx, idx + n + 1, idx + 1], axis=1)])
    return mesh_from_arrays(vertices, faces), i.ravel(), j.ravel()


def write_lines(path, lines):
    path.write_text("".join(f"{x}\n" for x in lines))
    return path


# ----------------------------------------------------------------------------- .vts reader


def test_read_vts_round_trip_is_zero_based(tmp_path):
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 500, size=200)
    path = write_lines(tmp_path / "a.vts", idx + 1)
    out = read_vts(path, n_vertices=500)
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, idx)


@pytest.mark.parametrize("content, message", [
    ("", "contains no vertex indices"),
    ("1\n2.5\n", "line 2: not an integer"),
    ("1\nabc\n", "line 2: not an integer"),
    ("1 2\n", "line 1: expected one vertex index"),
    ("3\n0\n", "1-based"),
    ("3\n11\n", "exceeds the mesh's 10 vertices"),
])
def test_read_vts_errors_name_the_file(tmp_path, content, message):
    path = tmp_path / "bad.vts"
    path.write_text(content)
    with pytest.raises(DatasetError, match=message) as info:
        read_vts(path, n_vertices=10)
    assert str(path) in str(info.value)


def test_read_vts_missing_file(tmp_path):
    with pytest.raises(DatasetError, match="missing.vts"):
        read_vts(tmp_path / "missing.vts")


def test_ground_truth_follows_removed_vertices(tmp_path):
    # Vertex 1 of the file is unreferenced: load_mesh drops it and renumbers the rest.
    (tmp_path / "corres").mkdir()
    off = tmp_path / "m.off"
    off.write_text("OFF\n5 2 0\n0 0 0\n9 9 9\n1 0 0\n0 1 0\n1 1 0\n3 0 2 3\n3 2 4 3\n")
    write_lines(tmp_path / "corres" / "m.vts", [1, 2, 3, 5])
    write_lines(tmp_path / "corres" / "m.sym.vts", [3, 1, 5, 4])
    mesh = load_mesh(off)
    assert mesh.n_vertices == 4
    gt = load_ground_truth(off, mesh)
    np.testing.assert_array_equal(gt.rows, [0, -1, 1, 3])
    np.testing.assert_array_equal(gt.sym_rows, [1, 0, 3, 2])


def test_ground_truth_missing_file(tmp_path):
    off = tmp_path / "m.off"
    off.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n")
    with pytest.raises(DatasetError, match="m.vts: ground-truth file"):
        load_ground_truth(off)


# ----------------------------------------------------------------------------- geodesics


def test_edge_graph_distances_on_grid_match_the_six_neighbour_formula():
    n, h = 21, 0.1
    mesh, i, j = grid_mesh(n, h)
    src = (n // 2) * n + n // 2
    d = geodesic_distances(geodesic_graph(mesh, normalize=False, refine=False), [src])[0]
    a, b = np.abs(i - n // 2), np.abs(j - n // 2)
    same_sign = np.sign(i - n // 2) * np.sign(j - n // 2) >= 0
    # Steps: (1, 0), (0, 1) and the (1, 1) diagonal: an (a, b) offset of equal signs costs
    # |a - b| + sqrt(2) min(a, b), of opposite signs a + b (zig-zag, up to sqrt(2) x euclid).
    expected = np.where(same_sign, np.abs(a - b) + np.sqrt(2) * np.minimum(a, b), a + b) * h
    np.testing.assert_allclose(d, expected, atol=1e-12)


def test_refined_grid_distances_are_near_euclidean_and_normalised():
    n, h = 21, 0.1
    mesh, i, j = grid_mesh(n, h)
    src = (n // 2) * n + n // 2
    euclid = np.hypot(i - n // 2, j - n // 2) * h / ((n - 1) * h)  # / sqrt(area)
    d = geodesic_distances(mesh, [src])[0]  # normalised, refined
    assert np.all(d >= euclid - 1e-12)  # every link is a surface path
    far = euclid > 0.1
    assert np.max(d[far] / euclid[far]) < 1.09
    axis = (j == n // 2) | (i == n // 2)
    np.testing.assert_allclose(d[axis], euclid[axis], atol=1e-12)
    plain = geodesic_distances(geodesic_graph(mesh, refine=False), [src])[0]
    assert np.max(plain[far] / euclid[far]) > 1.3  # the refinement is what helps


def test_sphere_distances_match_great_circles():
    trimesh = pytest.importorskip("trimesh")
    s = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    mesh = mesh_from_arrays(s.vertices, s.faces)
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1)[:, None]
    src = np.array([0, 100, 400])
    d = geodesic_distances(mesh, src) * np.sqrt(mesh.area)
    great = np.arccos(np.clip(unit[src] @ unit.T, -1.0, 1.0))
    far = great > 0.5
    ratio = d[far] / great[far]
    assert 0.99 < ratio.min() and ratio.max() < 1.06 and abs(ratio.mean() - 1) < 0.03
    nearest = geodesic_distances(mesh, src, min_only=True)
    np.testing.assert_allclose(nearest, (d / np.sqrt(mesh.area)).min(axis=0))


def test_geodesic_sources_out_of_range():
    mesh, _, _ = grid_mesh(5)
    with pytest.raises(ValueError, match="source vertices"):
        geodesic_distances(mesh, [25])


# ----------------------------------------------------------------------------- errors, curves


def test_ground_truth_map_has_zero_error_even_with_several_partners():
    mesh, _, _ = grid_mesh(11)
    rng = np.random.default_rng(1)
    n = mesh.n_vertices
    q_rows = rng.integers(0, n, size=300)  # with repeats: several partners per vertex
    t_rows = rng.integers(0, n, size=300)
    q, t = ground_truth_map(q_rows, t_rows)
    ev, err = correspondence_errors(q, t, q_rows, t_rows, mesh)
    np.testing.assert_array_equal(ev, np.unique(q_rows))
    np.testing.assert_array_equal(err, 0.0)
    curve = error_curve(err)
    assert curve[0] == 1.0 and curve_auc(curve) == 1.0
    # Any other true partner of a repeated vertex counts as correct too.
    rep = np.flatnonzero(q_rows == q_rows[np.argmax(np.bincount(q_rows))])
    assert rep.size > 1
    _, err2 = correspondence_errors([q_rows[rep[-1]]], [t_rows[rep[-1]]], q_rows, t_rows, mesh)
    assert err2[0] == 0.0


def test_shifted_map_gives_a_step_curve():
    n, h, k = 22, 0.1, 3
    mesh, i, j = grid_mesh(n, h)
    ids = np.arange(mesh.n_vertices)
    inside = i + k < n
    # Ground truth is the identity; predict the vertex k columns further along x.
    ev, err = correspondence_errors(ids[inside], ids[inside] + k * n, ids, ids, mesh)
    shift = k * h / ((n - 1) * h)  # 1/7 of sqrt(area), between two grid radii
    np.testing.assert_array_equal(ev, ids[inside])
    np.testing.assert_allclose(err, shift, atol=1e-12)
    radii = DEFAULT_RADII
    curve = error_curve(err, radii)
    np.testing.assert_array_equal(curve, (radii >= shift).astype(float))
    assert curve_auc(curve, radii) == pytest.approx((radii[-1] - shift) / radii[-1], abs=0.01)
    # Vertices without ground truth are not evaluated.
    ev2, _ = correspondence_errors(ids[:5], ids[:5], ids[2:], ids[2:], mesh)
    np.testing.assert_array_equal(ev2, [2, 3, 4])


def test_error_curve_and_auc_known_values():
    radii = np.array([0.0, 0.1, 0.2, 0.3])
    curve = error_curve([0.0, 0.1, 0.2, 0.3], radii)
    np.testing.assert_allclose(curve, [0.25, 0.5, 0.75, 1.0])
    assert curve_auc(curve, radii) == pytest.approx(0.625)
    assert np.isnan(error_curve([], radii)).all()
    with pytest.raises(ValueError):
        curve_auc([1.0], [0.0])


def test_correspondence_errors_bad_input():
    mesh, _, _ = grid_mesh(5)
    ids = np.arange(25)
    with pytest.raises(ValueError, match="same length"):
        correspondence_errors([0, 1], [0], ids, ids, mesh)
    with pytest.raises(ValueError, match="distinct"):
        correspondence_errors([0, 0], [0, 1], ids, ids, mesh)
    with pytest.raises(ValueError, match="predicted"):
        correspondence_errors([0], [25], ids, ids, mesh)
    with pytest.raises(ValueError, match="same length"):
        correspondence_errors([0], [0], ids, ids[:3], mesh)


def test_same_class_pairs_seeded_and_within_class():
    labels = ["a"] * 4 + ["b"] * 3 + ["c"]
    pairs = same_class_pairs(labels, 10, seed=3)
    assert len(pairs) == 10 and len(set(pairs)) == 10
    assert all(i != j and labels[i] == labels[j] for i, j in pairs)
    assert same_class_pairs(labels, 10, seed=3) == pairs
    assert same_class_pairs(labels, 4, seed=3) == pairs[:4]
    assert len(same_class_pairs(labels, None)) == 4 * 3 + 3 * 2


def test_view_vertices_by_strategy(synthetic_spectra):
    spectrum = synthetic_spectra[0][0]
    emb = embedding_of(spectrum)
    exact, sampled = ExactMatcher(), SampledMatcher(n_samples=50)
    refined = RefinedMatcher(n_samples=20, n_refine=60)
    np.testing.assert_array_equal(exact.view(emb).vertices, np.arange(spectrum.n_vertices))
    np.testing.assert_array_equal(sampled.view(emb).vertices, spectrum.order[:50])
    np.testing.assert_array_equal(refined.view(emb).vertices, spectrum.order[:60])
    # a custom view's own vertex ids are used as they are (no guessing from row counts)
    other = synthetic_spectra[0][1]

    class Custom(SampledMatcher):
        def view(self, embedding):
            v = super().view(embedding)
            return Embedding(v.values[::-1], v.mass, v.order, v.vertices[::-1])

    custom = Custom(n_samples=50)
    np.testing.assert_array_equal(custom.view(emb).vertices, spectrum.order[:50][::-1])
    q, t, _ = match_vertices(custom, spectrum, other)
    res = custom.match(custom.view(emb), custom.view(embedding_of(other)))
    np.testing.assert_array_equal(q, spectrum.order[:50][::-1][res.query_rows])
    np.testing.assert_array_equal(t, other.order[:50][::-1][res.target_rows])
    with pytest.raises(ValueError, match="one vertex id per row"):
        Embedding(np.zeros((spectrum.order.size + 1, 2)), np.ones(1), np.arange(1),
                  spectrum.order)


def test_match_vertices_returns_vertex_ids(synthetic_spectra):
    spectra, _ = synthetic_spectra
    m = SampledMatcher(n_samples=40)
    q, t, d2 = match_vertices(m, spectra[0], spectra[1])
    assert q.shape == t.shape == (40,) and d2 >= 0
    assert set(q) == set(spectra[0].order[:40]) and set(t) == set(spectra[1].order[:40])
    qi, ti, d2i = match_vertices(m, spectra[0], spectra[1], start="identity")
    assert qi.shape == (40,) and np.isnan(d2i)
    with pytest.raises(ValueError, match="start"):
        match_vertices(m, spectra[0], spectra[1], start="bogus")


def test_dense_and_pull_back_maps_give_distinct_query_vertices(synthetic_spectra):
    spectra, _ = synthetic_spectra
    a, b = spectra[0], spectra[1]
    m = SampledMatcher(n_samples=40)
    q, t, d2 = match_vertices(m, a, b, dense=True)
    np.testing.assert_array_equal(q, np.arange(a.n_vertices))
    rot = m.match(m.view(embedding_of(a)), m.view(embedding_of(b))).rotation
    np.testing.assert_array_equal(t, point_map(a.eigenvectors @ rot, b.eigenvectors))
    _, ti, _ = match_vertices(m, a, b, start="identity", dense=True)
    np.testing.assert_array_equal(ti, point_map(a.eigenvectors, b.eigenvectors))
    # ZoomOut: matched on the first 6 eigenpairs, map refined with all 12
    q6, t6, _ = match_vertices(m, a, b, dense=True, dense_points=50, n_eigs=6)
    qz, tz, _ = match_vertices(m, a, b, dense=True, dense_points=50, n_eigs=6, upsample=True)
    np.testing.assert_array_equal(q6, a.order[:50])
    np.testing.assert_array_equal(qz, q6)
    rot6 = m.match(m.view(embedding_of(a.truncated(6))),
                   m.view(embedding_of(b.truncated(6)))).rotation
    np.testing.assert_array_equal(t6, point_map(a.eigenvectors[q6, :6] @ rot6,
                                                b.eigenvectors[:, :6]))
    sub = [Embedding(x.eigenvectors[x.order], x.mass[x.order] / x.mass[x.order].sum(),
                     np.arange(x.order.size)) for x in (a, b)]
    big, _ = upsample_map(sub[0], sub[1], rot6)
    assert big.shape == (12, 12)
    np.testing.assert_array_equal(tz, point_map(a.eigenvectors[q6] @ big, b.eigenvectors))
    # refined's pairs repeat query rows: each query view row gets its nearest target row
    r = RefinedMatcher(n_samples=40, n_refine=120)
    q, t, d2 = match_vertices(r, a, b)
    assert q.shape == (120,) and np.unique(q).size == 120 and d2 >= 0
    assert set(q) == set(a.order[:120]) and set(t) <= set(b.order[:120])


# ----------------------------------------------------------------------------- real data


def test_real_faust_pair_sampled(data_dir, tmp_path):
    ds = load_dataset(data_dir / "faust_5k" / "labels.csv")
    sub = ds.subset([0, 1])  # tr_reg_000, tr_reg_001: subject 00, two poses
    assert sub.labels[0] == sub.labels[1]
    res = evaluate_correspondence(sub, SampledMatcher(), pairs=[(0, 1)], seed=0,
                                  cache=SpectrumCache(tmp_path / "cache"))
    pair = res.pairs[0]
    radii = res.radii
    assert 100 < pair.n_evaluated <= 300
    for name in ("curve", "symmetric", "ground_truth", "random", "identity_start",
                 "view_oracle"):
        c = res.mean_curve(name)
        assert np.all(np.diff(c) >= 0) and c.min() >= 0 and c.max() <= 1, name
    gt, rnd, curve = (res.mean_curve(w) for w in ("ground_truth", "random", "curve"))
    np.testing.assert_array_equal(gt, 1.0)
    assert res.auc("ground_truth") == 1.0
    assert res.auc("random") < 0.15 < res.auc("curve")
    assert curve[-1] > rnd[-1] + 0.2
    assert np.all(res.mean_curve("symmetric") >= curve)
    assert res.mean_curve("view_oracle")[np.searchsorted(radii, 0.1)] > 0.95
    assert 0.0 <= pair.flip_fraction <= 1.0


def test_report_has_correspondence_curves_on_a_collection_with_ground_truth(data_dir, tmp_path):
    import contextlib
    import io
    import json

    from rmvm.cli import main as rmvm_main

    root = data_dir / "faust_5k"
    lines = (root / "labels.csv").read_text().splitlines()
    rows = [r.split(",") for r in lines[1:]]
    keep = [r for r in rows if r[1] in {rows[0][1], rows[-1][1]}][:3] + [
        r for r in rows if r[1] == rows[-1][1]][:3]
    manifest = tmp_path / "labels.csv"
    manifest.write_text("\n".join([lines[0], *(",".join([str(root / r[0]), *r[1:]])
                                               for r in keep)]) + "\n")
    report = tmp_path / "report"
    with contextlib.redirect_stdout(io.StringIO()):
        code = rmvm_main(["evaluate", str(manifest), "--folds", "3", "--n-samples", "150",
                          "--cache", str(tmp_path / "cache"), "--report", str(report),
                          "--correspondence-pairs", "2", "--json", "--no-progress"])
    assert code == 0
    results = json.loads((report / "results.json").read_text())
    curves = results["correspondence_curves"]
    assert set(curves) == {"refined", "refined+dense"}  # the default matching
    for c in curves.values():
        assert c["pairs"] == 2
        assert np.all(np.diff(c["mean_curve"]) >= 0) and 0.15 < c["auc"] <= 1.0
    assert curves["refined+dense"]["params"]["dense_points"] == 300
    assert (report / "correspondence_curves.png").stat().st_size > 1000
    assert "## Correspondence quality" in (report / "summary.md").read_text()


def test_the_report_figure_shows_the_dense_orientation_preserving_map(synthetic_manifest):
    """Figure 1 of ``--report`` transfers through :func:`rmvm.correspond` (issue 15), not
    through the classification matching's mirror-blind map."""
    from rmvm import RMVMClassifier, correspond
    from rmvm.batch import compute_spectra
    from rmvm.datasets import load_dataset
    from rmvm.evaluation.run_report import report_examples
    from rmvm.mesh_io import load_mesh

    ds = load_dataset(synthetic_manifest)
    clf = RMVMClassifier(eigen_model="pooled", matching="sampled")
    spectra = compute_spectra(ds.paths, clf.spectrum_settings()).spectra
    _, corr = report_examples(spectra, ds.labels, ds.paths, clf)
    first = [i for i, lab in enumerate(ds.labels) if lab == sorted(set(ds.labels))[0]]
    a, b = (load_mesh(ds.paths[i]) for i in first[:2])
    assert corr is not None and "rmvm.correspond" in corr.title
    np.testing.assert_array_equal(corr.matches_b, correspond(b, a).map)
