"""``index.html``: the report as one self-contained page (no network needed to open it).

:func:`write_html` writes the page from the records of ``summary.md`` (the method summaries,
the figures drawn, the correspondence curves), the correspondence example and the explain
example:

- the settings and the table of ``summary.md`` (one row per method and test set);
- per test set: mAP and accuracy of each method on the clean and on each transformed test
  set (the ``"method [transform]"`` rows of :func:`rmvm.evaluation.run_report.write_run_report`);
- per class: each method's AP (± std over repeats) and accuracy (the confusion matrix's
  diagonal share);
- the confusion matrices as tables (counts, shaded by the share of the true class);
- the correspondence quality table;
- the explain view of one mesh (:class:`~rmvm.evaluation.report.records.ExplainExample`):
  which model explains it, its scores and residual statistics, the eigenvalues of largest
  contribution as a table, and ``explain.png``;
- a small 3D viewer (hand-written canvas renderer, inline JavaScript) of the example
  meshes, decimated to at most ``max_faces`` faces and coloured per vertex, chosen in a
  menu: by the function and its transfer (``function``, the colours of
  ``correspondence.png``); when the example carries the vertex map, by position
  (``matched position``: mesh A's coordinates as RGB, carried to mesh B through the
  recovered map: same colour = matched); and by the explained mesh's residual
  (``explain``, the colours of ``explain.png``; the other meshes grey). Drag to turn every
  mesh, the wheel to zoom;
- every other figure, embedded as a base64 PNG data URI (``explain.png`` is in the explain
  view).

The viewer's data sit in a ``<script type="application/json" id="rmvm-meshes">`` element:
``{"meshes": [{"name", "positions", "faces", "source", "colourings", "values"}],
"legends": {...}}`` with flat lists (``positions``: x, y, z per vertex, centred, unit
radius, y up, 4 decimals; ``faces``: three vertex indices per face; ``source``: the input
mesh's vertex whose values each vertex shows; ``colourings``: name to r, g, b bytes per
vertex; ``values``: name to the number per vertex a colouring shows, for ``explain`` the
residual exactly as :func:`rmvm.explain` gives it), as :func:`viewer_meshes` returns them.
Only the standard library writes the page (:mod:`html`, :mod:`json`, :mod:`base64`); the
colours use matplotlib's colormaps, which the figures already need, and
:func:`rmvm.explanation.residual_colours`.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rmvm._imports import import_optional
from rmvm._json import jsonable
from rmvm.evaluation.report._plotting import _EXTRA
from rmvm.evaluation.report.mesh_views import _colour_limits
from rmvm.evaluation.report.records import (
    CorrespondenceExample,
    ExplainExample,
    MethodSummary,
)
from rmvm.evaluation.report.summary import (
    _RETRIEVAL_COLUMNS,
    _fmt,
    _pm,
    _version,
    best_summary,
    correspondence_table,
)

if TYPE_CHECKING:
    from rmvm.mesh import Mesh

__all__ = ["MAX_VIEWER_FACES", "html_page", "viewer_meshes", "write_html"]

logger = logging.getLogger(__name__)

#: Faces of each mesh of the 3D viewer at most (quadric decimation above that).
MAX_VIEWER_FACES = 3000

#: Colour of vertices without a value (NaN), as in ``correspondence.png``.
_GREY = (191, 191, 191)

#: ``"method [test set]"``: the name :func:`rmvm.evaluation.run_report.write_run_report`
#: gives a method's summary on a transformed test set.
_TEST_SET = re.compile(r"^(?P<method>.*) \[(?P<test>[^\]]+)\]$")
_CLEAN = "clean"

#: The figure shown in the explain section rather than among the other figures.
_EXPLAIN_FIGURE = "explain.png"


# ---------------------------------------------------------------- the viewer's meshes


def _decimated(vertices: np.ndarray, faces: np.ndarray,
               max_faces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vertices, faces, source)`` with at most about ``max_faces`` faces.

    ``source[i]`` is the input vertex nearest to output vertex ``i``, through which the
    decimated mesh takes the input's per-vertex values.
    """
    if len(faces) <= max_faces:
        return vertices, faces, np.arange(len(vertices))
    import fast_simplification
    from scipy.spatial import cKDTree

    v, f = fast_simplification.simplify(
        np.ascontiguousarray(vertices, dtype=np.float32),
        np.ascontiguousarray(faces, dtype=np.int32),
        target_reduction=1.0 - max_faces / len(faces))[:2]
    v = np.asarray(v, dtype=np.float64)
    return v, np.asarray(f, dtype=np.int64), cKDTree(vertices).query(v)[1]


def _y_up(vertices: np.ndarray, up: str) -> np.ndarray:
    """Rotate so that the mesh's ``up`` axis becomes y (a proper rotation)."""
    v = np.asarray(vertices, dtype=np.float64)
    if up == "y":
        return v
    if up == "z":  # -90 degrees about x
        return np.column_stack([v[:, 0], v[:, 2], -v[:, 1]])
    if up == "x":
        return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])
    raise ValueError(f"up must be 'x', 'y' or 'z', got {up!r}")


def _unit(vertices: np.ndarray) -> np.ndarray:
    """Centred on the bounding box, largest distance from the centre 1."""
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    p = vertices - centre
    return p / max(float(np.linalg.norm(p, axis=1).max(initial=0.0)), 1e-300)


def _bytes(rgb: np.ndarray) -> list[int]:
    return np.clip(np.round(255 * np.asarray(rgb, float)), 0, 255).astype(int).ravel().tolist()


@dataclass
class _Shown:
    """A mesh of the viewer before decimation: per-vertex colourings (RGB in [0, 1],
    shape (n_vertices, 3)) and the values behind them (shape (n_vertices,))."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    colourings: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, np.ndarray] = field(default_factory=dict)


def viewer_meshes(example: CorrespondenceExample | None = None, *,
                  explanation: ExplainExample | None = None,
                  max_faces: int = MAX_VIEWER_FACES, up: str = "y") -> dict[str, Any]:
    """The 3D viewer's data: the meshes of ``example`` and ``explanation``, decimated and
    coloured.

    Parameters
    ----------
    example : CorrespondenceExample, optional
        Meshes A and B, coloured by ``function`` and (with ``matches_b``) ``matched
        position``.
    explanation : ExplainExample, optional
        The explained mesh, coloured by ``explain`` (its residual,
        :func:`rmvm.explanation.residual_colours` up to
        :meth:`~rmvm.explanation.Explanation.vmax`). It is mesh A when it has A's
        vertices and faces, otherwise a mesh of its own after A and B.
    max_faces : int
        Faces of each mesh at most (quadric decimation; a decimated vertex takes the values
        of the nearest input vertex).
    up : {"y", "z", "x"}
        The meshes' up axis (as in :func:`rmvm.evaluation.report.plot_correspondence`).

    Returns
    -------
    dict
        JSON-plain: ``meshes``, a list of ``{"name", "positions", "faces", "source",
        "colourings", "values"}`` (flat lists, see the module docstring), and ``legends``,
        colouring name to ``{"text", "lo", "hi", "stops"}`` (``stops``: 11 colours from
        ``lo`` to ``hi``, ``lo``/``hi`` ``None`` for a colouring without a scale). A mesh
        lacks the colourings that are not about it (drawn grey).

    Raises
    ------
    ValueError
        With neither ``example`` nor ``explanation``, values that do not fit their mesh,
        or an explanation of a spectrum alone.
    """
    shown: list[_Shown] = []
    legends: dict[str, Any] = {}
    if example is not None:
        shown, legends = _correspondence_views(example, up)
    if explanation is not None:
        legends["explain"] = _explain_view(explanation, shown)
    if not shown:
        raise ValueError("nothing to show: give a correspondence example or an explanation")
    meshes = []
    for m in shown:
        v, f, source = _decimated(_unit(_y_up(m.vertices, up)),
                                  np.asarray(m.faces, np.int64), max_faces)
        meshes.append({
            "name": str(m.name),
            "positions": np.round(v, 4).ravel().tolist(),
            "faces": f.ravel().tolist(),
            "source": np.asarray(source, dtype=np.int64).tolist(),
            "colourings": {k: _bytes(c[source]) for k, c in m.colourings.items()
                           if k in legends},
            "values": {k: np.asarray(x, dtype=np.float64)[source].tolist()
                       for k, x in m.values.items()},
        })
    return {"meshes": meshes, "legends": jsonable(legends)}


def _correspondence_views(example: CorrespondenceExample,
                          up: str) -> tuple[list[_Shown], dict[str, Any]]:
    """Meshes A and B coloured by the function (and by matched position), with legends."""
    cmaps = import_optional("matplotlib", _EXTRA).colormaps
    va, vb = (np.asarray(x, dtype=np.float64) for x in (example.values_a, example.values_b))
    for verts, vals, label in ((example.vertices_a, va, example.label_a),
                               (example.vertices_b, vb, example.label_b)):
        if len(vals) != len(verts):
            raise ValueError(f"{label}: {len(vals)} values for {len(verts)} vertices")
    lo, hi, signed = _colour_limits(va, vb)
    cmap = cmaps["coolwarm" if signed else "viridis"]

    def by_value(values: np.ndarray) -> np.ndarray:
        rgb = cmap(np.clip((np.nan_to_num(values) - lo) / (hi - lo), 0.0, 1.0))[:, :3]
        rgb[~np.isfinite(values)] = np.array(_GREY) / 255
        return rgb

    pos_a = _unit(_y_up(example.vertices_a, up))
    span = np.maximum(pos_a.max(axis=0) - pos_a.min(axis=0), 1e-300)
    xyz_a = (pos_a - pos_a.min(axis=0)) / span  # A's position as RGB
    matches = None if example.matches_b is None else np.asarray(example.matches_b, np.int64)
    if matches is not None and len(matches) != len(example.vertices_b):
        raise ValueError(f"{len(matches)} matches for {len(example.vertices_b)} vertices of B")
    legends: dict[str, Any] = {"function": {
        "text": example.title, "lo": lo, "hi": hi,
        "stops": [_bytes(c) for c in cmap(np.linspace(0, 1, 11))[:, :3]]}}
    a = _Shown(example.label_a, example.vertices_a, example.faces_a,
               {"function": by_value(va)})
    b = _Shown(example.label_b, example.vertices_b, example.faces_b,
               {"function": by_value(vb)})
    if matches is not None:
        legends["matched position"] = {
            "text": "A coloured by its position (x, y, z as red, green, blue), B by the "
                    "position of the vertex of A it is matched to: same colour = matched",
            "lo": None, "hi": None, "stops": []}
        a.colourings["matched position"] = xyz_a
        b.colourings["matched position"] = xyz_a[matches]
    return [a, b], legends


def _explain_view(example: ExplainExample, shown: list[_Shown]) -> dict[str, Any]:
    """Colour the explained mesh by its residual, in ``shown`` (mesh A when it is A,
    otherwise appended); returns the legend."""
    from rmvm.explanation import residual_colours  # the classifier: only when explaining

    e = example.explanation
    if e.mesh is None:
        raise ValueError("the explanation is of a spectrum alone: no mesh to show")
    residual = np.asarray(e.residual, dtype=np.float64)
    if len(residual) != len(e.mesh.vertices):
        raise ValueError(f"{example.name}: {len(residual)} residuals for "
                         f"{len(e.mesh.vertices)} vertices")
    target = next((m for m in shown[:1] if _same_mesh(m, e.mesh)), None)
    if target is None:
        target = _Shown(f"explained: {example.name}", e.mesh.vertices, e.mesh.faces)
        shown.append(target)
    top = e.vmax()
    target.colourings["explain"] = residual_colours(residual, top)[:, :3] / 255.0
    target.values["explain"] = residual
    where = " (mesh A)" if target is shown[0] and len(shown) > 1 else ""
    others = "; the other meshes are grey" if len(shown) > 1 else ""
    return {"text": f"residual of {example.name}{where} against class {e.label}: YlOrRd "
                    f"from 0 to the 99th percentile (pale yellow: like the class, dark red: "
                    f"departs), as explain.png{others}",
            "lo": 0.0, "hi": top,
            "stops": [[int(x) for x in c]
                      for c in residual_colours(np.linspace(0.0, top, 11), top)[:, :3]]}


def _same_mesh(shown: _Shown, mesh: Mesh) -> bool:
    """Whether ``shown`` is ``mesh`` (the same vertices and faces)."""
    return (np.array_equal(shown.vertices, mesh.vertices)
            and np.array_equal(shown.faces, mesh.faces))  # False for other shapes


# ---------------------------------------------------------------- HTML pieces


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]], *, table_id: str,
           numeric_from: int = 1) -> str:
    """A ``<table>``: header cells, then rows whose cells from ``numeric_from`` on are
    right-aligned; a cell given as ``(text, style)`` gets that inline style."""
    out = [f'<div class="scroll"><table id="{_e(table_id)}"><thead><tr>']
    out += [f"<th>{_e(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append("<tr>")
        for j, cell in enumerate(row):
            text, style = cell if isinstance(cell, tuple) else (cell, "")
            cls = ' class="num"' if j >= numeric_from else ""
            sty = f' style="{_e(style)}"' if style else ""
            out.append(f"<td{cls}{sty}>{_e(text)}</td>")
        out.append("</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _settings_html(settings: Mapping[str, Any]) -> str:
    if not settings:
        return "<p><em>none recorded</em></p>"
    items = []
    for k, v in jsonable(dict(settings)).items():
        shown = json.dumps(v, separators=(", ", ": ")) if isinstance(v, dict | list) else v
        items.append(f"<dt>{_e(k)}</dt><dd>{_e(shown)}</dd>")
    return '<dl class="settings">' + "".join(items) + "</dl>"


def _results_rows(summaries: Sequence[MethodSummary]) -> list[list[str]]:
    """The rows of ``summary.md``'s table, cell for cell."""
    rows = []
    for s in summaries:
        r = s.retrieval or {}
        rows.append([s.method, _pm(s.map, s.map_std), _pm(s.accuracy, s.accuracy_std),
                     "" if s.ece is None else f"{s.ece:.1f}"]
                    + [_fmt(r.get(key)) for key, _ in _RETRIEVAL_COLUMNS])
    return rows


def _split(name: str) -> tuple[str, str]:
    """``(method, test set)`` of a summary's name (``"clean"`` without a bracket)."""
    m = _TEST_SET.match(name)
    return (m["method"], m["test"]) if m else (name, _CLEAN)


def _test_set_table(summaries: Sequence[MethodSummary]) -> str | None:
    """mAP and accuracy per test set (rows) and method (columns); ``None`` with one set."""
    cells = {_split(s.method): s for s in summaries}
    methods = list(dict.fromkeys(m for m, _ in cells))
    tests = list(dict.fromkeys(t for _, t in cells))
    if len(tests) < 2:
        return None
    head = ["test set"] + [f"{m} {what}" for m in methods for what in ("mAP", "accuracy")]
    rows = []
    for t in tests:
        row = [t]
        for m in methods:
            s = cells.get((m, t))
            row += ["", ""] if s is None else [_pm(s.map, s.map_std),
                                               _pm(s.accuracy, s.accuracy_std)]
        rows.append(row)
    return _table(head, rows, table_id="per-test-set")


def _class_accuracy(s: MethodSummary) -> np.ndarray:
    """Percent of each true class predicted right (NaN for a class never tested)."""
    c = np.asarray(s.confusion, dtype=np.float64)
    total = c.sum(axis=1)
    return np.divide(100 * np.diag(c), total, out=np.full(len(c), np.nan), where=total > 0)


def _per_class_table(summaries: Sequence[MethodSummary]) -> str:
    classes = list(dict.fromkeys(c for s in summaries for c in s.classes))
    head = ["class"] + [f"{s.method} {what}" for s in summaries for what in ("AP", "accuracy")]
    per = []
    for s in summaries:
        acc = _class_accuracy(s)
        per.append({c: (_pm(s.ap_per_class[i], s.ap_per_class_std[i]),
                        "" if not math.isfinite(acc[i]) else f"{acc[i]:.1f}")
                    for i, c in enumerate(s.classes)})
    rows = [[c] + [x for d in per for x in d.get(c, ("", ""))] for c in classes]
    return _table(head, rows, table_id="per-class")


def _confusion_table(s: MethodSummary, index: int) -> str:
    c = np.asarray(s.confusion, dtype=np.int64)
    total = c.sum(axis=1)
    rows = []
    for i, label in enumerate(s.classes):
        row: list[Any] = [label]
        for j in range(len(s.classes)):
            share = c[i, j] / total[i] if total[i] else 0.0
            ink = "#fff" if share > 0.6 else "#000"
            row.append((str(c[i, j]), f"background: rgba(31, 119, 180, {share:.3f}); "
                                      f"color: {ink}"))
        rows.append(row)
    return _table(["true \\ predicted"] + list(s.classes), rows,
                  table_id=f"confusion-{index}")


def _figure_html(directory: Path, name: str, alt: str, caption: str) -> str:
    data = base64.b64encode((directory / name).read_bytes()).decode("ascii")
    return (f'<figure id="figure-{_e(name)}"><img alt="{_e(alt)}" data-file="{_e(name)}" '
            f'src="data:image/png;base64,{data}"><figcaption>{_e(caption)} '
            f"<code>{_e(name)}</code></figcaption></figure>")


def _correspondence_rows(curves: Sequence[Any]) -> tuple[list[str], list[list[str]]]:
    """The header and rows of :func:`correspondence_table`, parsed back from its text."""
    lines = correspondence_table(curves).splitlines()

    def cells(line: str) -> list[str]:
        return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line)[1:-1]]

    return cells(lines[0]), [cells(line) for line in lines[2:]]


def _explain_html(example: ExplainExample, directory: Path,
                  figures: Sequence[tuple[str, str, str]]) -> str:
    """The explain section: what is explained by which model, the scores, the top
    eigenvalue contributions and ``explain.png`` (when drawn)."""
    e = example.explanation
    d = example.to_dict()
    r = d["residual"]
    verdict = "right" if e.predicted == e.label else "wrong"
    rows = [
        ["mesh", example.name], ["class explained", e.label],
        ["predicted class", f"{e.predicted} ({verdict})"],
        ["posterior of the class explained", f"{e.probability:.3f}"],
        ["score log p(M | c)", f"{d['scores'][e.label]:.4g}"],
        ["eigenvalue term log p(λ | c)", f"{e.eigenvalue_term:.4g}"],
        ["eigenvector term log Γ(d²)", f"{e.eigenvector_term:.4g}"],
        ["weight of the eigenvector term", f"{e.vector_weight:.4g}"],
        ["d² (aligned eigenvectors to the centroid)", f"{e.d2:.4g}"],
        ["alignment", e.alignment],
        ["residual: median, 95th percentile, max",
         f"{r['median']:.3g}, {r['p95']:.3g}, {r['max']:.3g}"],
        ["colour scale top (99th percentile)", f"{e.vmax():.3g}"],
    ]
    comp = d["eigen_component"]
    eig_rows = [[f"λ{t['k']}", f"{t['eigenvalue']:.4g}", f"{t['expected']:.4g}",
                 f"{100 * t['relative']:+.1f} %", f"{t['z']:+.2f}", f"{t['contribution']:.3g}"]
                for t in d["top_eigenvalues"]]
    shown = [fig for fig in figures if fig[0] == _EXPLAIN_FIGURE]
    return (f"<p>{_e(example.context)} The residual of a vertex is the distance of its "
            "eigenvector values, aligned to the class centroid as the score aligns them, to "
            "the centroid (<code>rmvm.explain</code>; the <em>explain</em> colouring of the "
            "3D viewer).</p>"
            + _table(["quantity", "value"], rows, table_id="explain-summary")
            + f"<p>The {len(eig_rows)} eigenvalues of largest |contribution| to "
            f"log p(λ | c), against the {_e(comp['name'])} component of the class's "
            f"eigenvalue model (responsibility {comp['responsibility']:.2f}): contribution "
            "= −½ d<sub>k</sub> (C⁻¹d)<sub>k</sub>, d = log λ − m; z &gt; 0 when the mesh's "
            "λ<sub>k</sub> is above the class's. Over all "
            f"{e.eigen.contribution.size} eigenvalues they sum to "
            f"{d['contribution_total']:.4g}.</p>"
            + _table(["eigenvalue", "mesh", "class (expected)", "deviation", "z",
                      "contribution"], eig_rows, table_id="explain-eigenvalues")
            + "".join(_figure_html(directory, *fig) for fig in shown))


def _viewer_html(payload: Mapping[str, Any]) -> str:
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return ('<div class="viewer-controls"><label>colour by <select id="rmvm-colouring">'
            '</select></label> <button type="button" id="rmvm-reset">reset view</button> '
            "<span class=\"hint\">drag to turn the meshes, wheel to zoom</span></div>"
            '<p id="rmvm-legend-text" class="hint"></p><div id="rmvm-legend"></div>'
            '<div id="rmvm-viewer"></div>'
            f'<script type="application/json" id="rmvm-meshes">{data}</script>'
            f"<script>{_VIEWER_JS}</script>")


# ---------------------------------------------------------------- the page


def html_page(
    *,
    title: str,
    settings: Mapping[str, Any],
    summaries: Sequence[MethodSummary],
    figures: Sequence[tuple[str, str, str]],
    errors: Mapping[str, str],
    correspondence_curves: Sequence[Any],
    extra_tables: Mapping[str, str] | None,
    directory: str | Path,
    meshes: Mapping[str, Any] | None = None,
    explanation: ExplainExample | None = None,
) -> str:
    """The text of ``index.html``.

    Parameters
    ----------
    title, settings, summaries, figures, errors, correspondence_curves, extra_tables
        As for :func:`rmvm.evaluation.report.summary.summary_markdown`.
    directory : str or Path
        Where the figure files are (they are embedded).
    meshes : mapping, optional
        The viewer's data (:func:`viewer_meshes`); no viewer without.
    explanation : ExplainExample, optional
        The explain section (with ``explain.png`` when ``figures`` lists it); none without.

    Returns
    -------
    str
    """
    directory = Path(directory)
    summaries = list(summaries)
    sections: list[tuple[str, str, str]] = []  # (id, heading, body)
    sections.append(("settings", "Settings", _settings_html(settings)))
    head = ["method", "mAP ± std", "accuracy ± std", "ECE"] + [t for _, t in _RETRIEVAL_COLUMNS]
    top = best_summary(summaries) if summaries else None
    best = f"<p>Best mAP: <strong>{_e(top.method)}</strong>.</p>" if top else ""
    sections.append(("results", "Results", (
        "<p>mAP and accuracy (percent): class model as query, mean ± std over repeats. ECE "
        "(percent): expected calibration error of the top-class posterior, 10 equal-width "
        "bins (blank: no posteriors). NN, FT, ST, DCG and mesh-as-query mAP: each mesh as "
        "query (blank where not measured).</p>"
        + _table(head, _results_rows(summaries), table_id="results") + best)))
    per_test = _test_set_table(summaries)
    if per_test is not None:
        sections.append(("per-test-set", "Per test set", (
            "<p>Models trained on the clean meshes; each row a test set (clean, or "
            "transformed as <code>NAME:K</code>).</p>" + per_test)))
    if summaries:
        sections.append(("per-class", "Per class", (
            "<p>AP (percent, ± std over repeats) of each class model as query; accuracy: "
            "percent of the class's test meshes predicted right, over all repeats.</p>"
            + _per_class_table(summaries))))
        sections.append(("confusion", "Confusion matrices", (
            "<p>Counts summed over repeats; rows are true classes, columns predicted; shade "
            "is the share of the true class.</p>" + "".join(
                f"<details{' open' if s is top else ''}><summary>"
                f"{_e(s.method)}</summary>{_confusion_table(s, i)}</details>"
                for i, s in enumerate(summaries)))))
    if correspondence_curves:
        c_head, c_rows = _correspondence_rows(correspondence_curves)
        sections.append(("correspondence", "Correspondence", (
            "<h3>Correspondence quality</h3><p>Fraction of evaluated query vertices within "
            "geodesic radius r (unit-area target) of a true partner, mean over pairs; AUC "
            "over the radii.</p>"
            + _table(c_head, c_rows, table_id="correspondence-quality"))))
    if explanation is not None:
        sections.append(("explain", "Explain",
                         _explain_html(explanation, directory, figures)))
    if meshes is not None:
        modes = ", ".join(f"<em>{_e(k)}</em>" for k in meshes["legends"])
        sections.append(("viewer", "3D viewer", (
            "<p>The report's example meshes, decimated for the page; colour them by "
            f"{modes} (the legend under the menu says what a colouring shows; a mesh "
            "without it is grey).</p>" + _viewer_html(meshes))))
    others = [fig for fig in figures
              if not (explanation is not None and fig[0] == _EXPLAIN_FIGURE)]
    if others or errors:
        body = "".join(_figure_html(directory, *fig) for fig in others)
        if errors:
            body += ("<p>Figures not drawn: " + ", ".join(
                f"<code>{_e(n)}</code> ({_e(e)})" for n, e in errors.items()) + "</p>")
        sections.append(("figures", "Figures", body))
    for k, (heading, text) in enumerate((extra_tables or {}).items()):
        sections.append((f"extra-{k}", heading, f"<pre>{_e(text.rstrip())}</pre>"))
    nav = " · ".join(f'<a href="#{i}">{_e(h)}</a>' for i, h, _ in sections)
    body = "".join(f'<section id="{i}"><h2>{_e(h)}</h2>{b}</section>' for i, h, b in sections)
    return ("<!DOCTYPE html>\n"
            f'<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<style>{_CSS}</style></head><body><header><h1>{_e(title)}</h1>"
            f"<p>rmvm {_e(_version())} · the same numbers as <code>results.json</code> and "
            f"<code>summary.md</code> beside this page</p><nav>{nav}</nav></header>"
            f"<main>{body}</main></body></html>\n")


def write_html(
    directory: str | Path,
    *,
    title: str,
    settings: Mapping[str, Any],
    summaries: Sequence[MethodSummary],
    figures: Sequence[tuple[str, str, str]],
    errors: Mapping[str, str],
    correspondence_curves: Sequence[Any],
    extra_tables: Mapping[str, str] | None = None,
    correspondence: CorrespondenceExample | None = None,
    explanation: ExplainExample | None = None,
    max_faces: int = MAX_VIEWER_FACES,
) -> Path:
    """Write ``directory / "index.html"`` (see the module docstring).

    Parameters
    ----------
    directory : str or Path
        The report's folder, holding the figures listed in ``figures``.
    title, settings, summaries, figures, errors, correspondence_curves, extra_tables
        As for :func:`rmvm.evaluation.report.summary.summary_markdown`.
    correspondence : CorrespondenceExample, optional
        Meshes A and B of the 3D viewer.
    explanation : ExplainExample, optional
        The explain section, and the mesh coloured by ``explain`` in the viewer. When the
        viewer's meshes cannot be shown (values that do not fit the meshes) the page has no
        viewer and a warning is logged.
    max_faces : int
        Faces of each viewer mesh at most.

    Returns
    -------
    Path
    """
    out = Path(directory)
    meshes = None
    if correspondence is not None or explanation is not None:
        try:
            meshes = viewer_meshes(correspondence, explanation=explanation,
                                   max_faces=max_faces)
        except (ValueError, IndexError) as err:
            logger.warning("report viewer left out: %s", err)
    path = out / "index.html"
    path.write_text(html_page(title=title, settings=settings, summaries=summaries,
                              figures=figures, errors=errors,
                              correspondence_curves=correspondence_curves,
                              extra_tables=extra_tables, directory=out, meshes=meshes,
                              explanation=explanation),
                    encoding="utf-8")
    return path


_CSS = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 0; color: #222; background: #fafafa; }
header, main { max-width: 1100px; margin: 0 auto; padding: 0 1.2em; }
header { padding-top: 1em; } nav a { margin: 0 0.2em; }
section { background: #fff; border: 1px solid #ddd; border-radius: 6px; padding: 0.3em 1em 1em;
          margin: 1em 0; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: 0.5em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; }
th { background: #f0f0f0; } td.num { text-align: right; }
dl.settings { display: grid; grid-template-columns: max-content auto; gap: 0.1em 1em; }
dl.settings dt { font-weight: 600; } dl.settings dd { margin: 0; word-break: break-all; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; }
details { margin: 0.4em 0; } summary { cursor: pointer; font-weight: 600; }
.hint { color: #666; font-size: 0.9em; }
#rmvm-viewer { display: flex; flex-wrap: wrap; gap: 1em; }
#rmvm-viewer figure { margin: 0; text-align: center; }
#rmvm-viewer canvas { width: 480px; height: 520px; max-width: 90vw; border: 1px solid #ddd;
                      background: #fff; cursor: grab; touch-action: none; }
#rmvm-legend div { height: 12px; width: 300px; border: 1px solid #ccc; }
#rmvm-legend span { font-size: 0.85em; }
"""

# The viewer: orthographic projection, painter's algorithm (faces sorted far to near),
# two-sided Lambertian shading from the camera, face colour the mean of its vertices'.
_VIEWER_JS = r"""
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("rmvm-meshes").textContent);
  var box = document.getElementById("rmvm-viewer");
  var select = document.getElementById("rmvm-colouring");
  var view = {yaw: 0, pitch: 0.17, zoom: 1};
  var names = Object.keys(data.legends);
  names.forEach(function (n) {
    var o = document.createElement("option"); o.value = n; o.textContent = n;
    select.appendChild(o);
  });
  var views = data.meshes.map(function (m) {
    var fig = document.createElement("figure");
    var canvas = document.createElement("canvas");
    var cap = document.createElement("figcaption");
    cap.textContent = m.name + " (" + m.positions.length / 3 + " vertices, " +
      m.faces.length / 3 + " faces)";
    fig.appendChild(canvas); fig.appendChild(cap); box.appendChild(fig);
    return {mesh: m, canvas: canvas, order: null};
  });
  function draw(v) {
    var m = v.mesh, c = v.canvas, P = m.positions, F = m.faces;
    var dpr = window.devicePixelRatio || 1;
    var w = Math.round((c.clientWidth || 480) * dpr), h = Math.round((c.clientHeight || 520) * dpr);
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    var ctx = c.getContext("2d");
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
    var col = m.colourings[select.value];
    var n = P.length / 3, nf = F.length / 3;
    var X = new Float32Array(n), Y = new Float32Array(n), Z = new Float32Array(n);
    var cy = Math.cos(view.yaw), sy = Math.sin(view.yaw);
    var cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    var s = 0.47 * Math.min(w, h) * view.zoom;
    for (var i = 0; i < n; i++) {
      var x = P[3 * i], y = P[3 * i + 1], z = P[3 * i + 2];
      var x1 = cy * x + sy * z, z1 = -sy * x + cy * z;
      X[i] = x1; Y[i] = cp * y - sp * z1; Z[i] = sp * y + cp * z1;
    }
    var depth = new Float32Array(nf), order = new Uint32Array(nf);
    for (var f = 0; f < nf; f++) {
      order[f] = f; depth[f] = Z[F[3 * f]] + Z[F[3 * f + 1]] + Z[F[3 * f + 2]];
    }
    order.sort(function (a, b) { return depth[a] - depth[b]; });
    var lx = 0, ly = 0.33, lz = 0.94;  // light: from the camera, a little from above
    for (var k = 0; k < nf; k++) {
      var g = order[k], a = F[3 * g], b = F[3 * g + 1], d = F[3 * g + 2];
      var ux = X[b] - X[a], uy = Y[b] - Y[a], uz = Z[b] - Z[a];
      var vx = X[d] - X[a], vy = Y[d] - Y[a], vz = Z[d] - Z[a];
      var nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
      var len = Math.sqrt(nx * nx + ny * ny + nz * nz) || 1;
      var shade = 0.45 + 0.55 * Math.abs((nx * lx + ny * ly + nz * lz) / len);
      var rgb = [0, 1, 2].map(function (j) {
        var t = col ? (col[3 * a + j] + col[3 * b + j] + col[3 * d + j]) / 3 : 191;
        return Math.round(t * shade);
      });
      ctx.fillStyle = ctx.strokeStyle = "rgb(" + rgb.join(",") + ")";
      ctx.beginPath();
      ctx.moveTo(w / 2 + s * X[a], h / 2 - s * Y[a]);
      ctx.lineTo(w / 2 + s * X[b], h / 2 - s * Y[b]);
      ctx.lineTo(w / 2 + s * X[d], h / 2 - s * Y[d]);
      ctx.closePath(); ctx.fill(); ctx.stroke();
    }
  }
  var pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    window.requestAnimationFrame(function () { pending = false; views.forEach(draw); });
  }
  function legend() {
    var L = data.legends[select.value] || {};
    document.getElementById("rmvm-legend-text").textContent = L.text || "";
    var el = document.getElementById("rmvm-legend");
    el.textContent = "";
    if (L.stops && L.stops.length) {
      var bar = document.createElement("div");
      bar.style.background = "linear-gradient(to right, " + L.stops.map(function (c) {
        return "rgb(" + c.join(",") + ")"; }).join(", ") + ")";
      var lab = document.createElement("span");
      lab.textContent = L.lo.toPrecision(3) + " … " + L.hi.toPrecision(3);
      el.appendChild(bar); el.appendChild(lab);
    }
  }
  var drag = null;
  views.forEach(function (v) {
    v.canvas.addEventListener("pointerdown", function (e) {
      drag = {x: e.clientX, y: e.clientY}; v.canvas.setPointerCapture(e.pointerId);
    });
    v.canvas.addEventListener("pointermove", function (e) {
      if (!drag) return;
      view.yaw += 0.01 * (e.clientX - drag.x);
      view.pitch = Math.max(-1.57, Math.min(1.57, view.pitch + 0.01 * (e.clientY - drag.y)));
      drag = {x: e.clientX, y: e.clientY}; redraw();
    });
    v.canvas.addEventListener("pointerup", function () { drag = null; });
    v.canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      view.zoom = Math.max(0.3, Math.min(8, view.zoom * Math.exp(-0.001 * e.deltaY)));
      redraw();
    }, {passive: false});
  });
  select.addEventListener("change", function () { legend(); redraw(); });
  document.getElementById("rmvm-reset").addEventListener("click", function () {
    view.yaw = 0; view.pitch = 0.17; view.zoom = 1; redraw();
  });
  legend(); redraw();
})();
"""
