"""``rmvm.explain``: the per-vertex residual against a class centroid and the eigenvalue
terms, with known answers (own class against another, a local bump, the score's own terms,
the PLY round trip, the eigenvalue split of each eigenvalue model)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import trimesh

from rmvm.classifier import RMVMClassifier
from rmvm.explanation import (
    eigenvalue_terms,
    explain,
    plot_explanation,
    residual_colours,
    write_ply,
)
from rmvm.geometry import vertex_normals
from rmvm.mesh import Mesh, mesh_from_arrays
from rmvm.stats import (
    DamageMixtureFit,
    LogNormalFit,
    MixtureLogNormalFit,
    PooledLogNormalFit,
    clean_mahalanobis2,
)
from rmvm.synthetic import make_collection

P = 12


def blob(cls: int, seed: int, *, permute: bool = False) -> Mesh:
    """A bumpy ellipsoid of class ``cls`` (where its four bumps sit), instance ``seed`` (a
    small random stretch); one icosphere triangulation for all unless ``permute`` (then each
    instance has its own vertex order: no vertex correspondence)."""
    rng = np.random.default_rng([cls, seed])
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(sphere.vertices, dtype=np.float64)
    f = np.asarray(sphere.faces, dtype=np.int64)
    centres = np.random.default_rng([cls, 99]).normal(size=(4, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    bump = sum(0.25 * np.exp(-np.sum((v - c) ** 2, axis=1) / 0.3) for c in centres)
    scale = 1.0 + bump + 0.02 * rng.standard_normal() * v[:, 0]
    v = v * scale[:, None] * np.array([1.6, 1.0, 0.7]) * (1.0 + 0.03 * rng.standard_normal(3))
    if permute:
        perm = rng.permutation(len(v))
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(len(v))
        v, f = v[perm], inverse[f]
    return mesh_from_arrays(v, f, source=f"blob-{cls}-{seed}")


def bumped(mesh: Mesh, centre: int, amplitude: float, radius: float = 0.4
           ) -> tuple[Mesh, np.ndarray]:
    """``mesh`` with the vertices within ``radius`` of vertex ``centre`` pushed outward along
    their normals (a smooth bump of height ``amplitude``), and the mask of that region."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    d = np.linalg.norm(v - v[centre], axis=1)
    region = d < radius
    w = np.exp(-2.0 * (d / radius) ** 2) * region
    return mesh_from_arrays(v + amplitude * w[:, None] * vertex_normals(v, f), f), region


def _fit(permute: bool, matching: str = "refined") -> RMVMClassifier:
    meshes = [blob(c, s, permute=permute) for c in range(2) for s in range(4)]
    labels = [f"c{c}" for c in range(2) for _ in range(4)]
    extra = {"n_refine": 400} if matching == "refined" else {}
    clf = RMVMClassifier(n_eigs=P, eigen_model="pooled", matching=matching, n_samples=150,
                         **extra)
    return clf.fit(meshes, labels)


@pytest.fixture(scope="module")
def matched() -> RMVMClassifier:
    """Two classes whose meshes are not in vertex correspondence (the matching path)."""
    return _fit(permute=True)


@pytest.fixture(scope="module")
def shared() -> RMVMClassifier:
    """Two classes learnt in vertex correspondence (one triangulation)."""
    return _fit(permute=False)


def _overlap(residual: np.ndarray, region: np.ndarray) -> float:
    """Share of the ``region.sum()`` vertices of largest residual that lie in ``region``."""
    k = int(region.sum())
    return float(np.isin(np.argsort(-residual, kind="stable")[:k],
                         np.flatnonzero(region)).mean())


@pytest.mark.parametrize("fixture", ["matched", "shared"])
def test_own_class_has_lower_residual_than_another_class(request, fixture) -> None:
    clf = request.getfixturevalue(fixture)
    permute = fixture == "matched"
    training = explain(blob(0, 0, permute=permute), clf, "c0")  # a training mesh, own class
    other = explain(blob(1, 0, permute=permute), clf, "c0")  # a mesh of the other class
    held_out = explain(blob(0, 10, permute=permute), clf)  # predicted: its own class
    assert held_out.label == held_out.predicted == "c0"
    assert training.alignment == ("matching" if permute else "correspondence")
    for own in (training, held_out):
        assert np.median(own.residual) < 0.7 * np.median(other.residual)
        assert own.d2 < other.d2


def test_the_terms_are_the_score(matched) -> None:
    mesh = blob(0, 10, permute=True)
    e = explain(mesh, matched, "c1")
    j = list(matched.classes_).index("c1")
    # the exhaustive score: with the default cascade, c1 (not the top class) would get
    # only a bound; explain scores every class in full whatever the cascade
    score = copy.copy(matched).set_params(cascade=None).decision_function([mesh])[0, j]
    assert e.scores[j] == pytest.approx(score, rel=1e-12)
    assert e.eigenvalue_term + e.vector_weight * e.eigenvector_term == pytest.approx(
        score, rel=1e-9, abs=1e-9)
    assert e.d2 == matched.models_[j].distance(e.spectrum, matched.matcher())
    assert e.posteriors.sum() == pytest.approx(1.0)
    assert e.probability == e.posteriors[j] and e.label == "c1" and e.predicted == "c0"
    assert e.residual.shape == (mesh.n_vertices,) and np.all(e.residual >= 0)
    assert e.samples.shape == (400,) and e.nearest.max() < e.centroid_vertices.size


def test_correspondence_residual_sums_to_d2(shared) -> None:
    e = explain(blob(0, 10), shared, "c0")
    assert e.alignment == "correspondence"
    mass = e.spectrum.mass
    assert float(mass @ e.residual**2) == pytest.approx(e.d2, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("centre", [173, 327, 543])
def test_a_bump_lights_up_where_it_is_in_correspondence(shared, centre) -> None:
    mesh, region = bumped(blob(0, 10), centre, 0.1)
    e = explain(mesh, shared, "c0")
    chance = region.mean()
    assert chance < 0.05
    assert _overlap(e.residual, region) >= 0.45  # > 9 times chance
    assert e.residual[region].mean() > 1.5 * e.residual[~region].mean()


@pytest.mark.parametrize("centre", [173, 327, 543])
def test_a_bump_lights_up_where_it_is_when_matched(matched, centre) -> None:
    """Without vertex correspondence the closest points of the embedding localise a bump
    less sharply (the centroid's 400 points leave a floor), but still well above chance."""
    mesh, region = bumped(blob(0, 10, permute=True), centre, 0.3)
    e = explain(mesh, matched, "c0")
    assert _overlap(e.residual, region) >= 4 * region.mean()
    assert e.residual[region].mean() > 1.2 * e.residual[~region].mean()


def test_sampled_matching_and_spectrum_input() -> None:
    shapes = make_collection(n_classes=2, n_poses=3, seed=0, n_vertices=(300, 350))
    meshes = [mesh_from_arrays(s.vertices, s.faces) for s in shapes]
    clf = RMVMClassifier(n_eigs=8, eigen_model="lognormal", matching="sampled",
                         n_samples=60).fit(meshes[:-1], [s.label for s in shapes[:-1]])
    e = explain(meshes[-1], clf)
    assert e.samples.shape == (60,) and e.residual.shape == (meshes[-1].n_vertices,)
    alone = explain(e.spectrum, clf)
    assert alone.mesh is None and np.array_equal(alone.residual, e.residual)
    with pytest.raises(ValueError, match="spectrum alone"):
        write_ply(alone, "never.ply")
    with pytest.raises(ValueError, match="unknown class"):
        explain(e.spectrum, clf, "no-such-class")


def test_decimated_meshes_take_their_nearest_vertex() -> None:
    meshes = [blob(c, s, permute=True) for c in range(2) for s in range(3)]
    clf = RMVMClassifier(n_eigs=8, eigen_model="pooled", matching="sampled", n_samples=80,
                         max_vertices=300).fit(meshes, [f"c{c}" for c in range(2)
                                                        for _ in range(3)])
    mesh = blob(0, 10, permute=True)
    e = explain(mesh, clf)
    assert e.spectrum.n_vertices <= 300 < mesh.n_vertices
    assert e.vertex_map is not None and e.vertex_map.shape == (mesh.n_vertices,)
    assert np.array_equal(e.residual, e.spectrum_residual[e.vertex_map])


def test_eigenvalues_only_models_are_refused() -> None:
    clf = RMVMClassifier(n_eigs=P, terms="eigenvalues", eigen_model="pooled").fit(
        [blob(c, s) for c in range(2) for s in range(2)], ["c0", "c0", "c1", "c1"])
    with pytest.raises(ValueError, match="terms='eigenvalues'"):
        explain(blob(0, 3), clf)


# ----------------------------------------------------------------------------- eigenvalues


def test_lognormal_terms_are_half_squared_z() -> None:
    rng = np.random.default_rng(0)
    fit = LogNormalFit(rng.normal(size=6), rng.uniform(0.05, 0.2, size=6))
    lam = np.exp(fit.mu + fit.sigma * np.array([0.0, 3.0, -1.0, 0.5, -4.0, 1.0]))
    t = eigenvalue_terms(fit, lam)
    assert np.allclose(t.z, [0.0, 3.0, -1.0, 0.5, -4.0, 1.0])
    assert np.allclose(t.contribution, -0.5 * t.z**2)
    assert list(t.top(2)) == [4, 1] and t.component == "lognormal"
    assert t.responsibility == pytest.approx(1.0) and np.allclose(t.expected, np.exp(fit.mu))
    constant = -np.log(fit.sigma).sum() - 3 * np.log(2 * np.pi) - np.log(lam).sum()
    assert t.log_density == pytest.approx(float(fit.logpdf(lam)))
    assert t.contribution.sum() + constant == pytest.approx(t.log_density)


def test_pooled_terms_sum_to_the_mahalanobis_form() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 5))
    cov = 0.01 * (a @ a.T + 5 * np.eye(5))
    fit = PooledLogNormalFit(rng.normal(size=5), cov, 0.1)
    lam = np.exp(fit.mu + rng.normal(scale=0.2, size=5))
    t = eigenvalue_terms(fit, lam)
    assert t.contribution.sum() == pytest.approx(-0.5 * clean_mahalanobis2(fit, lam)[0])
    assert np.all(np.sign(t.z) == np.sign(np.log(lam) - fit.mu))


def test_the_dominant_component_of_a_mixture_is_reported() -> None:
    rng = np.random.default_rng(2)
    mu, cov = rng.normal(size=4), 1e-4 * np.eye(4)
    shifts = np.array([[0.5, 0.0, 0.0, 0.0], [0.0, -0.5, 0.0, 0.0]])
    damage = DamageMixtureFit(mu, shifts, cov, 6.0, 0.5, 0.0)
    t = eigenvalue_terms(damage, np.exp(mu + shifts[1]))  # a "damaged" spectrum
    assert (t.component, t.component_index) == ("damaged", 1)
    assert np.allclose(t.log_ratio, 0.0) and t.responsibility > 0.99
    clean = eigenvalue_terms(damage, np.exp(mu))
    assert (clean.component, clean.component_index) == ("clean", -1)
    mixture = MixtureLogNormalFit(mu + shifts, cov, 0.0)
    t = eigenvalue_terms(mixture, np.exp(mu + shifts[0] + 0.01))
    assert (t.component, t.component_index) == ("centre", 0)
    assert t.log_density == pytest.approx(float(mixture.logpdf(np.exp(mu + shifts[0] + 0.01))))


# ----------------------------------------------------------------------------- outputs


def test_ply_round_trip_and_colour_scale(matched, tmp_path) -> None:
    mesh = blob(1, 10, permute=True)
    e = explain(mesh, matched)
    path = write_ply(e, tmp_path / "sub" / "explain.ply")
    back = trimesh.load(path, process=False)
    assert len(back.vertices) == mesh.n_vertices and len(back.faces) == mesh.n_faces
    colours = np.asarray(back.visual.vertex_colors)
    assert colours.shape == (mesh.n_vertices, 4) and colours.dtype == np.uint8
    assert np.array_equal(colours, residual_colours(e.residual))
    hot, cold = e.hot_vertices(1)[0], int(np.argmin(e.residual))
    assert colours[hot, 1] < colours[cold, 1]  # YlOrRd: less green, redder, when larger
    scale = residual_colours(np.array([0.0, 0.5, 1.0, 2.0]), vmax=1.0)
    assert scale[0, :3].tolist() == [255, 255, 204] and scale[2, :3].tolist() == [128, 0, 38]
    assert np.array_equal(scale[2], scale[3])  # clipped at vmax
    with pytest.raises(ValueError, match="vmax"):
        residual_colours(e.residual, vmax=0.0)


def test_png_and_its_missing_extra(matched, tmp_path, monkeypatch) -> None:
    pytest.importorskip("matplotlib")
    e = explain(blob(0, 10, permute=True), matched)
    path = plot_explanation(e, tmp_path / "explain.png", top=4)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError, match=r"pip install 'rmvm\[report\]'"):
        plot_explanation(e, tmp_path / "never.png")


def test_summary_is_plain_numbers(matched) -> None:
    import json

    s = explain(blob(0, 10, permute=True), matched).summary(top=3)
    json.dumps(s)  # JSON-ready
    assert [row["k"] for row in s["top_eigenvalues"]] == sorted(
        (row["k"] for row in s["top_eigenvalues"]),
        key=lambda k: -abs(next(r["contribution"] for r in s["top_eigenvalues"]
                                if r["k"] == k)))
    assert len(s["top_eigenvalues"]) == 3 and 1 <= s["top_eigenvalues"][0]["k"] <= P
    assert set(s["residual"]) == {"mean", "median", "p95", "max", "mean_squared"}
    assert s["label"] == s["predicted"] == "c0" and s["alignment"] == "matching"
