"""``index.html`` of a report: the page parses, embeds every figure, holds the numbers of
``results.json``, shows the explain view of a mesh, and its mesh data round-trip (the
explain residual to what :func:`rmvm.explain` gives); the viewer script runs (under node,
if installed) on a stub DOM."""

from __future__ import annotations

import base64
import json
import logging
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from rmvm.evaluation.report import (
    CorrespondenceExample,
    DensityExample,
    ExplainExample,
    MethodSummary,
    QueryRecord,
    write_report,
)
from rmvm.evaluation.report.html import viewer_meshes, write_html

pytest.importorskip("matplotlib")

CLASSES = ["00", "01", "02"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
VOID = {"meta", "img", "br", "hr", "input", "link", "source", "col", "wbr"}


class Page(HTMLParser):
    """What the tests read from a page: tag balance, tables, images, scripts, links."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.problems: list[str] = []
        self.tables: dict[str, list[list[str]]] = {}
        self.images: list[dict[str, str]] = []
        self.scripts: list[tuple[dict[str, str], str]] = []
        self.urls: list[str] = []
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._script: dict[str, str] | None = None
        self._sections: list[str] = []
        self.feed(text)
        self.close()
        if self.stack:
            self.problems.append(f"unclosed: {self.stack}")

    def handle_starttag(self, tag: str, attrs: list) -> None:
        a = {k: v or "" for k, v in attrs}
        self.urls += [a[k] for k in ("src", "href") if k in a]
        if tag in VOID:
            if tag == "img":  # with the section it is in
                self.images.append({**a, "section": "/".join(self._sections)})
            return
        self.stack.append(tag)
        if tag == "section":
            self._sections.append(a.get("id", ""))
        elif tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "script":
            self._script = a

    def handle_endtag(self, tag: str) -> None:
        if not self.stack or self.stack[-1] != tag:
            self.problems.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
            return
        self.stack.pop()
        if tag == "section":
            self._sections.pop()
        elif tag in ("td", "th") and self._cell is not None and self._table is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        if self._script is not None and self.stack and self.stack[-1] == "script":
            self.scripts.append((self._script, data))
            self._script = None

    def body(self, table: str) -> list[list[str]]:
        """The rows of a table without its header."""
        return self.tables[table][1:]


# ---------------------------------------------------------------- inputs (no real data)


def _summary(method: str, seed: int, retrieval: dict | None = None) -> MethodSummary:
    rng = np.random.default_rng(seed)
    C = len(CLASSES)
    confusion = rng.integers(0, 3, size=(C, C)) + np.diag(rng.integers(5, 9, size=C))
    ap = rng.uniform(60, 100, size=C)
    return MethodSummary(
        method=method, map=float(ap.mean()), map_std=1.25, accuracy=float(rng.uniform(70, 99)),
        accuracy_std=2.5, classes=list(CLASSES), confusion=confusion, ap_per_class=ap,
        ap_per_class_std=rng.uniform(0, 5, size=C), retrieval=retrieval,
        ece=None if retrieval is None else 3.25)


def _records(method: str, seed: int) -> list[QueryRecord]:
    rng = np.random.default_rng(seed)
    truth = np.repeat(np.arange(len(CLASSES)), 3)
    return [QueryRecord(method, 0, c, (truth == q) + 0.7 * rng.normal(size=truth.size),
                        truth == q) for q, c in enumerate(CLASSES)]


def _density() -> DensityExample:
    rng = np.random.default_rng(0)
    mu, sigma = np.log(np.linspace(5.0, 40.0, 6)), np.full(6, 0.05)
    return DensityExample("00", 3.0, 0.02, rng.gamma(3.0, 0.02, size=9), mu, sigma,
                          np.exp(mu + sigma * rng.normal(size=(9, 6))))


def _sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices) * np.array([0.4, 1.0, 0.3]), np.asarray(s.faces)


def _correspondence(subdivisions: int = 4, title: str = "pair </script> of spheres"):
    v, f = _sphere(subdivisions)
    w = v * 1.5 + 0.25  # B: A scaled and moved, matched to itself
    values_b = v[:, 1] * 2.0
    values_b[:7] = np.nan
    return CorrespondenceExample(v, f, v[:, 1] * 2.0, w, f, values_b, title,
                                 matches_b=np.arange(len(v))[::-1].copy())


@pytest.fixture(scope="module")
def explained() -> tuple[ExplainExample, object]:
    """A synthetic mesh explained against its class by a classifier fitted without it, and
    that classifier."""
    from rmvm import RMVMClassifier, explain
    from rmvm.mesh import mesh_from_arrays
    from rmvm.synthetic import make_collection

    shapes = make_collection(n_classes=3, n_poses=4, seed=0, n_vertices=(400, 600))
    meshes = [mesh_from_arrays(s.vertices, s.faces, source=f"{s.label}-{s.pose}.off")
              for s in shapes]
    labels = [s.label for s in shapes]
    clf = RMVMClassifier(n_eigs=10, matching="sampled", n_samples=100,
                         eigen_model="pooled").fit(meshes[1:], labels[1:])
    example = ExplainExample(explain(meshes[0], clf, labels[0]), "shape-0.off",
                             "Shape 0 <tested> & explained.")
    return example, clf


def _report(tmp_path: Path, explained: tuple[ExplainExample, object]
            ) -> tuple[Path, dict, Page, CorrespondenceExample]:
    from rmvm.evaluation.correspondence import (
        DEFAULT_RADII,
        CorrespondenceResult,
        PairCorrespondence,
        error_curve,
    )

    pair = PairCorrespondence(query=0, target=1, label="00", curve=error_curve(np.full(10, .1)),
                              symmetric_curve=error_curve(np.full(10, .05)), n_evaluated=10,
                              mean_error=0.1, flip_fraction=0.0, d2=1.0, references={})
    curves = [CorrespondenceResult("sampled", {}, DEFAULT_RADII, [pair])]
    retrieval = {"nn": 97.5, "ft": 88.25, "st": 95.0, "dcg": 96.125, "map": 90.5}
    summaries = [_summary("rmvm", 0, retrieval), _summary("hks", 1),
                 _summary("rmvm [noise:2]", 2, retrieval), _summary("hks [noise:2]", 3)]
    example = _correspondence()
    out = tmp_path / "report"
    write_report(out, summaries, _records("rmvm", 0) + _records("hks", 1),
                 title="FAUST <evaluation> & co", settings={"dataset": "x.csv", "folds": 3},
                 density=_density(), correspondence=example, correspondence_curves=curves,
                 explanation=explained[0],
                 extra_tables={"Timing": "| step | s |\n|---|---|\n| fit | 1.5 |\n"},
                 max_confusions=4)
    results = json.loads((out / "results.json").read_text())
    return out, results, Page((out / "index.html").read_text(encoding="utf-8")), example


def _mesh_data(page: Page) -> dict:
    (text,) = [t for a, t in page.scripts if a.get("id") == "rmvm-meshes"]
    return json.loads(text)


# ---------------------------------------------------------------- the page


def test_index_html_parses_and_is_self_contained(tmp_path, explained):
    out, _, page, _ = _report(tmp_path, explained)
    text = (out / "index.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not page.problems, page.problems
    assert page.urls and all(u.startswith(("data:image/png;base64,", "#")) for u in page.urls)
    assert "FAUST &lt;evaluation&gt; &amp; co" in text  # escaped
    assert [a.get("type", "") for a, _ in page.scripts] == ["application/json", ""]
    targets = {u[1:] for u in page.urls if u.startswith("#")}
    for section in ("settings", "results", "per-test-set", "per-class", "confusion",
                    "correspondence", "explain", "viewer", "figures"):
        assert section in targets and f'<section id="{section}">' in text
    assert "<pre>| step | s |" in text
    assert "<dt>dataset</dt><dd>x.csv</dd><dt>folds</dt><dd>3</dd>" in text


def test_every_figure_is_embedded_and_decodes_to_its_file(tmp_path, explained):
    out, results, page, _ = _report(tmp_path, explained)
    embedded = {img["data-file"]: img["src"] for img in page.images}
    assert len(embedded) == len(page.images)  # each once
    assert set(embedded) == set(results["figures"])
    assert {"pr_curves.png", "per_class_ap.png", "densities.png", "correspondence.png",
            "correspondence_curves.png", "confusion_rmvm.png", "explain.png"} <= set(embedded)
    # explain.png in the explain section, every other figure among the figures
    assert {img["data-file"]: img["section"] for img in page.images} == {
        name: "explain" if name == "explain.png" else "figures" for name in embedded}
    for name, src in embedded.items():
        data = base64.b64decode(src.removeprefix("data:image/png;base64,"), validate=True)
        assert data[:8] == PNG_SIGNATURE
        assert data == (out / name).read_bytes()


def test_tables_hold_the_numbers_of_results_json(tmp_path, explained):
    _, results, page, _ = _report(tmp_path, explained)
    methods = results["methods"]

    def pm(mean, std):
        return f"{mean:.1f} ± {std:.1f}"

    rows = page.body("results")
    assert [r[0] for r in rows] == [d["method"] for d in methods]
    for row, d in zip(rows, methods, strict=True):
        assert row[1:3] == [pm(d["map"], d["map_std"]), pm(d["accuracy"], d["accuracy_std"])]
        r = d["retrieval"]
        if r is None:
            assert row[3:] == [""] * 6
        else:
            assert row[3:] == ["3.2", "97.5", "88.2", "95.0", "96.1", "90.5"]
    # per test set: rows clean and noise:2, per method mAP and accuracy
    by_name = {d["method"]: d for d in methods}
    head = page.tables["per-test-set"][0]
    assert head == ["test set", "rmvm mAP", "rmvm accuracy", "hks mAP", "hks accuracy"]
    for row in page.body("per-test-set"):
        suffix = "" if row[0] == "clean" else f" [{row[0]}]"
        for j, m in enumerate(("rmvm", "hks")):
            d = by_name[m + suffix]
            assert row[1 + 2 * j: 3 + 2 * j] == [pm(d["map"], d["map_std"]),
                                                 pm(d["accuracy"], d["accuracy_std"])]
    assert [r[0] for r in page.body("per-test-set")] == ["clean", "noise:2"]
    # per class: AP ± std and the confusion matrix's diagonal share
    rows = page.body("per-class")
    assert [r[0] for r in rows] == CLASSES
    for i, (row, c) in enumerate(zip(rows, CLASSES, strict=True)):
        for j, d in enumerate(methods):
            conf = np.asarray(d["confusion"])
            assert row[1 + 2 * j] == pm(d["ap_per_class"][c], d["ap_per_class_std"][c])
            assert row[2 + 2 * j] == f"{100 * conf[i, i] / conf[i].sum():.1f}"
    # confusion matrices: the counts
    for j, d in enumerate(methods):
        table = page.tables[f"confusion-{j}"]
        assert table[0][1:] == d["classes"]
        assert [[int(x) for x in r[1:]] for r in table[1:]] == d["confusion"]
    (quality,) = page.body("correspondence-quality")
    assert quality[0] == "sampled"
    assert quality[-2:] == [f"{results['correspondence_curves']['sampled']['auc']:.3f}",
                            f"{results['correspondence_curves']['sampled']['auc_symmetric']:.3f}"]


def test_embedded_meshes_round_trip(tmp_path, explained):
    _, _, page, example = _report(tmp_path, explained)
    data = _mesh_data(page)
    assert data == viewer_meshes(example, explanation=explained[0])  # the arrays written
    assert "</script>" in data["legends"]["function"]["text"]  # escaped in the page
    assert list(data["legends"]) == ["function", "matched position", "explain"]
    assert len(data["meshes"]) == 3  # A, B and the explained mesh (not A)
    for mesh in data["meshes"]:
        pos = np.asarray(mesh["positions"]).reshape(-1, 3)
        faces = np.asarray(mesh["faces"]).reshape(-1, 3)
        assert 0 < len(faces) <= 3000 * 1.02
        assert faces.min() >= 0 and faces.max() < len(pos)
        assert np.linalg.norm(pos, axis=1).max() == pytest.approx(1.0, abs=1e-3)
        for colours in mesh["colourings"].values():
            c = np.asarray(colours)
            assert c.shape == (3 * len(pos),) and c.min() >= 0 and c.max() <= 255


def test_viewer_meshes_colours_without_decimation():
    """Small meshes are kept whole: positions centred at unit radius, the function in the
    colours of ``correspondence.png``, NaN grey, B's position colours through the map."""
    import matplotlib

    example = _correspondence(subdivisions=2)
    data = viewer_meshes(example, max_faces=10_000)
    a, b = data["meshes"]
    v = np.asarray(example.vertices_a)
    centred = v - (v.min(axis=0) + v.max(axis=0)) / 2
    np.testing.assert_array_equal(np.asarray(a["positions"]).reshape(-1, 3),
                                  np.round(centred / np.linalg.norm(centred, axis=1).max(), 4))
    assert a["faces"] == np.asarray(example.faces_a).ravel().tolist()
    legend = data["legends"]["function"]
    lo, hi = legend["lo"], legend["hi"]
    assert lo == -hi  # values of both signs: symmetric, coolwarm
    t = np.clip((example.values_a - lo) / (hi - lo), 0, 1)
    expected = np.round(255 * matplotlib.colormaps["coolwarm"](t)[:, :3]).astype(int)
    np.testing.assert_array_equal(np.reshape(a["colourings"]["function"], (-1, 3)), expected)
    fb = np.reshape(b["colourings"]["function"], (-1, 3))
    np.testing.assert_array_equal(fb[:7], 191)
    pa = np.reshape(a["colourings"]["matched position"], (-1, 3))
    pb = np.reshape(b["colourings"]["matched position"], (-1, 3))
    np.testing.assert_array_equal(pb, pa[example.matches_b])


def test_viewer_meshes_decimate_and_carry_values():
    v, f = _sphere(5)  # 20480 faces
    same = CorrespondenceExample(v, f, v[:, 1], v, f, v[:, 1], "t",
                                 matches_b=np.arange(len(v)))
    data = viewer_meshes(same, max_faces=2000)
    a, b = data["meshes"]
    assert len(a["faces"]) // 3 <= 2100 and a["faces"] == b["faces"]
    assert a["colourings"] == b["colourings"]  # the identity map: same colours
    # a decimated vertex takes the value of the input vertex nearest to it
    import matplotlib
    from scipy.spatial import cKDTree

    centred = v - (v.min(axis=0) + v.max(axis=0)) / 2
    unit = centred / np.linalg.norm(centred, axis=1).max()
    nearest = cKDTree(unit).query(np.reshape(a["positions"], (-1, 3)))[1]
    lo, hi = data["legends"]["function"]["lo"], data["legends"]["function"]["hi"]
    t = np.clip((v[nearest, 1] - lo) / (hi - lo), 0, 1)
    expected = np.round(255 * matplotlib.colormaps["coolwarm"](t)[:, :3]).astype(int)
    got = np.reshape(a["colourings"]["function"], (-1, 3))
    # a vertex halfway between two input vertices (rounded to 4 decimals) may take either
    assert np.mean(np.any(got != expected, axis=1)) < 0.01
    np.testing.assert_allclose(got, expected, atol=5)


def test_write_html_without_examples_and_with_a_bad_one(tmp_path, caplog):
    s = _summary("a<b>&c", 0)
    bad = CorrespondenceExample(*_sphere(1), np.zeros(3), *_sphere(1), np.zeros(3), "bad")
    with caplog.at_level(logging.WARNING, logger="rmvm.evaluation.report.html"):
        path = write_html(tmp_path, title="t", settings={}, summaries=[s], figures=[],
                          errors={"x.png": "ValueError: no"}, correspondence_curves=[],
                          correspondence=bad)
    assert "viewer left out" in caplog.text
    page = Page(path.read_text(encoding="utf-8"))
    assert not page.problems and not page.scripts and not page.images
    assert page.body("results")[0][0] == "a<b>&c"
    assert "per-test-set" not in page.tables
    assert "x.png" in path.read_text(encoding="utf-8")


# ---------------------------------------------------------------- the explain view


def test_explain_section_shows_the_explanation(tmp_path, explained):
    """The explain section: the context, the scores and the top eigenvalue contributions of
    the :class:`~rmvm.explanation.Explanation` (read from it, not from the summary), and
    the same numbers under ``explanation`` in ``results.json``."""
    example, _ = explained
    e = example.explanation
    out, results, page, _ = _report(tmp_path, explained)
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "Shape 0 &lt;tested&gt; &amp; explained." in text  # the context, escaped
    assert results["explanation"] == json.loads(json.dumps(example.to_dict()))
    assert results["explanation"]["mesh"] == "shape-0.off"
    summary = dict(page.body("explain-summary"))
    assert summary["class explained"] == e.label
    assert summary["predicted class"].startswith(f"{e.predicted} (")
    assert summary["posterior of the class explained"] == f"{e.probability:.3f}"
    assert summary["d² (aligned eigenvectors to the centroid)"] == f"{e.d2:.4g}"
    j = list(e.classes).index(e.label)
    assert summary["score log p(M | c)"] == f"{e.scores[j]:.4g}"
    t = e.eigen
    top = np.argsort(-np.abs(t.contribution))[:10]  # p = 10: every index, by |contribution|
    assert len(top) == 10
    assert page.body("explain-eigenvalues") == [
        [f"λ{k + 1}", f"{t.eigenvalues[k]:.4g}", f"{t.expected[k]:.4g}",
         f"{100 * (t.eigenvalues[k] / t.expected[k] - 1):+.1f} %", f"{t.z[k]:+.2f}",
         f"{t.contribution[k]:.3g}"] for k in top]
    assert f"they sum to {t.contribution.sum():.4g}" in text


def test_explain_residual_round_trips_to_what_explain_gives(tmp_path, explained):
    """The explained mesh's ``values["explain"]`` are :func:`rmvm.explain`'s residual (a
    second call), vertex for vertex (no decimation below 3000 faces); its colours run
    from pale yellow to dark red with the residual, dark red from the 99th percentile."""
    from rmvm import explain

    example, clf = explained
    e = example.explanation
    _, _, page, _ = _report(tmp_path, explained)
    data = _mesh_data(page)
    coloured = [m for m in data["meshes"] if "explain" in m["colourings"]]
    assert [m["name"] for m in coloured] == ["explained: shape-0.off"]
    assert all("explain" not in m["values"] for m in data["meshes"] if m not in coloured)
    (mesh,) = coloured
    again = explain(e.mesh, clf, e.label)
    n = len(again.residual)
    assert mesh["source"] == list(range(n)) and len(mesh["faces"]) == 3 * len(e.mesh.faces)
    np.testing.assert_array_equal(mesh["values"]["explain"], again.residual)
    legend = data["legends"]["explain"]
    assert legend["lo"] == 0.0 and legend["hi"] == pytest.approx(
        np.percentile(again.residual, 99), rel=1e-12)
    rgb = np.reshape(mesh["colourings"]["explain"], (-1, 3))
    order = np.argsort(again.residual, kind="stable")
    assert np.all(np.diff(rgb[order, 0]) <= 0) and np.all(np.diff(rgb[order, 1]) <= 0)
    hot = again.residual >= legend["hi"]
    assert hot.sum() >= n // 100
    np.testing.assert_array_equal(rgb[hot], [[128, 0, 38]] * int(hot.sum()))
    assert legend["stops"][0] == [255, 255, 204] and legend["stops"][-1] == [128, 0, 38]


def test_viewer_colours_mesh_a_when_it_is_the_explained_mesh(explained):
    """The explained mesh shown as A of the correspondence example gets the ``explain``
    colouring there, B none; decimated, each vertex shows its ``source`` vertex's residual."""
    example, _ = explained
    e = example.explanation
    v, f = _sphere(2)
    pair = CorrespondenceExample(e.mesh.vertices, e.mesh.faces, e.mesh.vertices[:, 0], v, f,
                                 v[:, 0], "t")
    data = viewer_meshes(pair, explanation=example, max_faces=10_000)
    a, b = data["meshes"]
    assert list(a["colourings"]) == ["function", "explain"] and list(b["colourings"]) == [
        "function"]
    np.testing.assert_array_equal(a["values"]["explain"], e.residual)
    assert "(mesh A)" in data["legends"]["explain"]["text"]
    small = viewer_meshes(pair, explanation=example, max_faces=300)
    a = small["meshes"][0]
    source = np.asarray(a["source"])
    assert len(a["faces"]) // 3 <= 330 and len(source) == len(a["positions"]) // 3
    assert source.min() >= 0 and source.max() < len(e.residual)
    np.testing.assert_array_equal(a["values"]["explain"], e.residual[source])


def test_write_html_with_an_explanation_alone(tmp_path, explained):
    """No correspondence example: the viewer shows the explained mesh alone."""
    path = write_html(tmp_path, title="t", settings={}, summaries=[_summary("rmvm", 0)],
                      figures=[], errors={}, correspondence_curves=[],
                      explanation=explained[0])
    page = Page(path.read_text(encoding="utf-8"))
    assert not page.problems and not page.images
    data = _mesh_data(page)
    assert list(data["legends"]) == ["explain"] and len(data["meshes"]) == 1
    assert "; the other meshes are grey" not in data["legends"]["explain"]["text"]
    assert page.body("explain-summary")[0] == ["mesh", "shape-0.off"]


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_viewer_script_draws_every_face_under_node(tmp_path, explained):
    """The inline script on a stub DOM: one filled triangle per face per drawing, for the
    first drawing and after a drag, a zoom, a change of colouring (to ``explain``: only
    the explained mesh in colour, the others grey) and a reset."""
    _, _, page, _ = _report(tmp_path, explained)
    (json_text,) = [t for a, t in page.scripts if a.get("id") == "rmvm-meshes"]
    (script,) = [t for a, t in page.scripts if not a]
    (tmp_path / "meshes.json").write_text(json_text)
    (tmp_path / "viewer.js").write_text(script)
    (tmp_path / "harness.js").write_text(_HARNESS)
    done = subprocess.run(["node", "harness.js", "meshes.json", "viewer.js"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60, check=True)
    got = json.loads(done.stdout)
    n_faces = sum(len(m["faces"]) // 3 for m in json.loads(json_text)["meshes"])
    assert got["first"] == n_faces and got["total"] == 4 * n_faces
    assert got["options"] == ["function", "matched position", "explain"]
    assert got["canvases"] == 3
    assert got["legend"].startswith("residual of shape-0.off against class")
    assert got["colours"] > 100  # shaded and coloured, not one flat colour
    # in the explain colouring: A and B grey (shaded), the explained mesh in colour
    a, b, shown = got["explain"]
    assert a["grey"] == a["styles"] > 10 and b["grey"] == b["styles"] > 10
    assert shown["styles"] > 100 and shown["grey"] < shown["styles"] / 10


_HARNESS = r"""
const fs = require("fs");
const json = fs.readFileSync(process.argv[2], "utf8");
const script = fs.readFileSync(process.argv[3], "utf8");
const calls = {fill: 0, styles: new Set()};
function ctx2d() {
  const own = new Set();
  return {
    own,
    set fillStyle(v) { calls.styles.add(v); if (v.startsWith("rgb(")) own.add(v); },
    get fillStyle() { return ""; },
    strokeStyle: "", fillRect() {}, beginPath() {}, lineTo() {}, closePath() {}, stroke() {},
    moveTo(x, y) { if (!isFinite(x) || !isFinite(y)) throw new Error("not finite"); },
    fill() { calls.fill++; },
  };
}
function el(tag) {
  return {tag, children: [], style: {}, listeners: {}, textContent: "", value: "",
    clientWidth: 480, clientHeight: 520, width: 0, height: 0,
    appendChild(c) {
      this.children.push(c);
      if (this.tag === "select" && !this.value) this.value = c.value;
      return c;
    },
    addEventListener(t, f) { this.listeners[t] = f; }, setPointerCapture() {},
    getContext() { return this._ctx || (this._ctx = ctx2d()); }};
}
const elements = {};
for (const [id, tag] of [["rmvm-meshes", "script"], ["rmvm-viewer", "div"],
                         ["rmvm-colouring", "select"], ["rmvm-reset", "button"],
                         ["rmvm-legend", "div"], ["rmvm-legend-text", "p"]])
  elements[id] = el(tag);
elements["rmvm-meshes"].textContent = json;
const frames = [];
global.window = {devicePixelRatio: 1, requestAnimationFrame(f) { frames.push(f); }};
global.document = {getElementById: (id) => elements[id], createElement: (t) => el(t)};
eval(script);
function flush() { while (frames.length) frames.shift()(); }
flush();
const first = calls.fill;
const canvases = elements["rmvm-viewer"].children.map((f) => f.children[0]);
const c = canvases[0];
c.listeners.pointerdown({clientX: 10, clientY: 10, pointerId: 1});
c.listeners.pointermove({clientX: 60, clientY: 30});
c.listeners.pointerup({});
c.listeners.wheel({deltaY: -100, preventDefault() {}});
flush();
const sel = elements["rmvm-colouring"];
sel.value = sel.children[sel.children.length - 1].value;
canvases.forEach((cv) => cv.getContext().own.clear());
sel.listeners.change();
flush();
const grey = (s) => { const m = s.match(/rgb\((\d+),(\d+),(\d+)\)/);
                      return m && m[1] === m[2] && m[2] === m[3]; };
const last = canvases.map((cv) => { const own = Array.from(cv.getContext().own);
  return {styles: own.length, grey: own.filter(grey).length}; });
elements["rmvm-reset"].listeners.click();
flush();
console.log(JSON.stringify({first, total: calls.fill, canvases: canvases.length,
  options: sel.children.map((o) => o.value), colours: calls.styles.size,
  legend: elements["rmvm-legend-text"].textContent, explain: last}));
"""
