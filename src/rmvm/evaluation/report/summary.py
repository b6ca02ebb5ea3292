"""The text of a report: Markdown tables, ``summary.md`` and ``results.json``."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from rmvm._json import jsonable
from rmvm.evaluation.report.records import ExplainExample, MethodSummary

__all__ = [
    "best_summary",
    "correspondence_table",
    "explain_caption",
    "results_json",
    "results_table",
    "summary_markdown",
]


def correspondence_table(results: Sequence[Any],
                         radii: Sequence[float] = (0.02, 0.05, 0.1, 0.25)) -> str:
    """Markdown table of correspondence quality: fraction within ``r`` and AUC per strategy.

    Parameters
    ----------
    results : sequence of rmvm.evaluation.correspondence.CorrespondenceResult
    radii : sequence of float
        Radii shown (the mean curve interpolated there).
    """
    head = ("| strategy | pairs | vertices/pair | " + " | ".join(f"r = {r:g}" for r in radii)
            + " | AUC | AUC, mirror partner counted |")
    lines = [head, "|" + "---|" * (5 + len(radii))]
    for res in results:
        cells = " | ".join(f"{res.at(r):.3f}" for r in radii)
        nv = np.mean([p.n_evaluated for p in res.pairs]) if res.pairs else float("nan")
        lines.append(f"| {_md_escape(res.strategy)} | {len(res.pairs)} | {nv:.0f} | {cells} | "
                     f"{res.auc():.3f} | {_fmt(res.auc('symmetric'))} |")
    return "\n".join(lines) + "\n"


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")
    return s or "method"


def _fmt(x: Any) -> str:
    """A table cell: '' for missing, 1 decimal for percentages, 3 for fractions."""
    if x is None:
        return ""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return ""
    return f"{v:.1f}" if abs(v) > 1.0 else f"{v:.3f}"


def _pm(mean: float, std: float) -> str:
    if mean is None or not math.isfinite(float(mean)):
        return ""
    if std is None or not math.isfinite(float(std)):
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {std:.1f}"


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


#: Keys of :func:`rmvm.evaluation.retrieval.retrieval_measures` and their column titles.
_RETRIEVAL_COLUMNS = (("nn", "NN"), ("ft", "FT"), ("st", "ST"), ("dcg", "DCG"),
                      ("map", "mesh-as-query mAP"))


def results_table(summaries: Sequence[MethodSummary]) -> str:
    """The Markdown table of :func:`write_report` (one row per method).

    Parameters
    ----------
    summaries : sequence of MethodSummary

    Returns
    -------
    str
        Header, separator and rows, newline-terminated.
    """
    head = ["method", "mAP ± std", "accuracy ± std", "ECE"] + [t for _, t in _RETRIEVAL_COLUMNS]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    for s in summaries:
        r = s.retrieval or {}
        cells = [_md_escape(s.method), _pm(s.map, s.map_std), _pm(s.accuracy, s.accuracy_std),
                 "" if s.ece is None else f"{s.ece:.1f}"]
        cells += [_fmt(r.get(key)) for key, _ in _RETRIEVAL_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _settings_md(settings: Mapping[str, Any]) -> str:
    if not settings:
        return "_none recorded_\n"
    out = []
    for k, v in settings.items():
        if isinstance(v, Mapping | list | tuple):
            v = json.dumps(jsonable(v), separators=(", ", ": "))
        out.append(f"- **{_md_escape(k)}**: {_md_escape(v)}")
    return "\n".join(out) + "\n"


def _version() -> str:
    try:
        from rmvm._version import __version__
    except ImportError:  # pragma: no cover
        return "unknown"
    return str(__version__)


def explain_caption(example: ExplainExample) -> str:
    """The caption of ``explain.png``: which mesh against which class, and the colour scale."""
    e = example.explanation
    return (f"{example.name} against class {e.label}: the residual of its aligned "
            f"eigenvectors per vertex (YlOrRd from 0 to the 99th percentile, "
            f"{e.vmax():.3g}; pale yellow: like the class, dark red: departs) from three "
            f"views, and the {min(example.top, e.eigen.contribution.size)} eigenvalues "
            "that weigh most in log p(λ | c) (red: above the class, blue: below).")


def best_summary(summaries: Sequence[MethodSummary]) -> MethodSummary:
    """The summary with the highest finite mAP (the first of equals); NaN ranks last."""
    return max(summaries, key=lambda s: s.map if math.isfinite(s.map) else -math.inf)


def results_json(
    *,
    title: str,
    settings: Mapping[str, Any],
    summaries: Sequence[MethodSummary],
    curves: Mapping[str, Any],
    figures: Sequence[tuple[str, str, str]],
    seconds: Mapping[str, float],
    errors: Mapping[str, str],
    density: Any | None,
    correspondence_curves: Sequence[Any],
    explanation: ExplainExample | None = None,
) -> dict[str, Any]:
    """The content of ``results.json`` (see :func:`rmvm.evaluation.report.write_report`).

    Parameters
    ----------
    title : str
    settings : mapping
    summaries : sequence of MethodSummary
    curves : mapping of str to PrecisionRecallCurve
    figures : sequence of (file, alt text, caption)
        The figures drawn, in order.
    seconds : mapping of str to float
        Drawing time of each figure.
    errors : mapping of str to str
        Figures not drawn and why.
    density : DensityExample or None
    correspondence_curves : sequence of CorrespondenceResult
    explanation : ExplainExample, optional

    Returns
    -------
    dict
        Not yet JSON-plain (arrays inside): pass it through :func:`rmvm._json.jsonable`.
    """
    results: dict[str, Any] = {
        "title": title,
        "rmvm_version": _version(),
        "settings": settings,
        "methods": [s.to_dict() for s in summaries],
        "best_method": best_summary(summaries).method if summaries else None,
        "precision_recall": {m: c.to_dict() for m, c in curves.items()},
        "figures": {name: caption for name, _, caption in figures},
        "figure_seconds": seconds,
    }
    if density is not None:
        results["density"] = {
            "label": density.label, "gamma_shape": density.gamma_shape,
            "gamma_scale": density.gamma_scale, "train_distances": density.train_distances,
            "mu": density.mu, "sigma": density.sigma,
        }
    if correspondence_curves:
        results["correspondence_curves"] = {
            r.strategy: {"params": r.params, "pairs": len(r.pairs), "auc": r.auc(),
                         "auc_symmetric": r.auc("symmetric"), "radii": r.radii,
                         "mean_curve": r.mean_curve()} for r in correspondence_curves}
    if explanation is not None:
        results["explanation"] = explanation.to_dict()
    if errors:
        results["figure_errors"] = errors
    return results


def summary_markdown(
    *,
    title: str,
    settings: Mapping[str, Any],
    summaries: Sequence[MethodSummary],
    figures: Sequence[tuple[str, str, str]],
    errors: Mapping[str, str],
    correspondence_curves: Sequence[Any],
    extra_tables: Mapping[str, str] | None,
) -> str:
    """The text of ``summary.md`` (see :func:`rmvm.evaluation.report.write_report`).

    Parameters
    ----------
    title : str
    settings : mapping
    summaries : sequence of MethodSummary
    figures : sequence of (file, alt text, caption)
    errors : mapping of str to str
    correspondence_curves : sequence of CorrespondenceResult
    extra_tables : mapping of str to str or None
        Section title to Markdown body, appended verbatim.

    Returns
    -------
    str
    """
    md = [f"# {title}", "", "## Settings", "", _settings_md(settings), "## Results", "",
          "mAP and accuracy (percent): class model as query, mean ± std over repeats. "
          "ECE (percent): expected calibration error of the top-class posterior, 10 "
          "equal-width bins, every test mesh of every repeat (blank: no posteriors). "
          "NN, FT, ST, DCG and mesh-as-query mAP: each mesh as query"
          " (blank where not measured).", "", results_table(summaries)]
    if summaries:
        md += [f"Best mAP: **{_md_escape(best_summary(summaries).method)}**.", ""]
    if figures:
        md += ["## Figures", ""]
        for name, alt, caption in figures:
            md += [f"![{alt}]({name})", "", f"*{caption}*", ""]
    if errors:
        md += ["Figures not drawn: " + ", ".join(f"`{n}` ({e})" for n, e in errors.items()),
               ""]
    if correspondence_curves:
        md += ["## Correspondence quality", "",
               "Fraction of evaluated query vertices within geodesic radius r (unit-area "
               "target) of a true partner, mean over pairs; AUC over the radii.", "",
               correspondence_table(correspondence_curves).rstrip("\n"), ""]
    for heading, body in (extra_tables or {}).items():
        md += [f"## {heading}", "", body.rstrip("\n"), ""]
    return "\n".join(md)
