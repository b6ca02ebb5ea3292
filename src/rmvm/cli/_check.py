"""``rmvm check``: diagnose mesh files (defects, what loading repairs, spectrum computable).

One line per mesh on standard output — path, vertex count, the problems found (or ``ok``),
``spectrum ok`` / ``spectrum failed: reason`` — then a summary: how many meshes are usable
and how many show each kind of problem. ``--json`` prints ``meshes`` (one
:meth:`rmvm.diagnosis.MeshReport.to_dict` per mesh, with its ``label`` for a dataset),
``summary`` and ``failures`` (``path`` and ``reason`` of each unusable mesh).

With ``--model MODEL``, each usable mesh is also compared with the model's classes (its
spectrum computed with the model's settings): the nearest class and its posterior, the
Mahalanobis distance of its eigenvalues to the nearest class mean and its p-value (far
from every class?), and the share of its likelihood in the damaged part of the class model
(missing parts, holes, noise or glued parts *against its class*: what the file alone
cannot show), with the same low-confidence flags as ``rmvm predict``. In ``--json`` each
mesh gets a ``model`` entry with these fields.

Nothing is repaired on disk: the ``repairs`` of a report are what :func:`rmvm.mesh_io.load_mesh`
does when the mesh is used (degenerate and duplicate faces, unreferenced vertices removed,
all connected components but the largest dropped, each logged).

Exit codes
----------
0  every mesh is usable: it loads (with at least ``p + 2`` vertices) and its spectrum of
   ``p`` eigenpairs is computed (``--no-spectrum``: it loads).
1  error: the dataset itself cannot be read (one line on standard error).
2  usage error.
3  finished, but some meshes are not usable (each named on standard error and under
   ``failures`` in ``--json``).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from rmvm._progress import progress_bar
from rmvm.cli._common import (
    EXIT_OK,
    EXIT_PARTIAL,
    UsageError,
    out,
    out_json,
    output_args,
    resolve_inputs,
    show_progress,
)
from rmvm.diagnosis import MeshReport, diagnose
from rmvm.spectrum import SpectrumSettings

if TYPE_CHECKING:
    from rmvm.classifier import RMVMClassifier

# summary keys: report attribute whose non-zero value marks the problem
_PROBLEM_KINDS = (
    ("unreadable", None),
    ("nonfinite_coordinates", "n_nonfinite"),
    ("invalid_face_indices", "n_invalid_faces"),
    ("nonmanifold_edges", "n_nonmanifold_edges"),
    ("nonmanifold_vertices", "n_nonmanifold_vertices"),
    ("boundary", "n_boundary_edges"),
    ("several_components", None),
    ("degenerate_faces", "n_degenerate_faces"),
    ("duplicate_faces", "n_duplicate_faces"),
    ("unreferenced_vertices", "n_unreferenced_vertices"),
    ("duplicate_vertices", "n_duplicate_vertices"),
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand of this module."""
    p = sub.add_parser(
        "check", help="diagnose meshes: defects, repairs on load, spectrum computable",
        description="Report per mesh: non-manifold edges and vertices, boundary loops, "
                    "components, degenerate and duplicate faces, unreferenced and duplicate "
                    "vertices, non-finite coordinates, area and scale, and whether the "
                    "spectrum can be computed. Exit code 3 when some mesh is not usable.",
    )
    p.add_argument("inputs", nargs="+", help="mesh files, a labels.csv manifest or a class folder")
    p.add_argument("-p", "--n-eigs", type=int, default=SpectrumSettings.n_eigs,
                   help="eigenpairs of the spectrum that is tried, at least 1 (default "
                   f"{SpectrumSettings.n_eigs})")
    p.add_argument("--no-spectrum", action="store_true",
                   help="do not try the eigensolve (only reading and loading)")
    p.add_argument("--model", type=Path, default=None, metavar="MODEL",
                   help="also compare each usable mesh with the classes of this model "
                   "(rmvm fit): nearest class, distance to it, damage against it")
    output_args(p)
    p.set_defaults(func=cmd_check, validate=_validate)


def _validate(args: argparse.Namespace) -> None:
    if args.model is not None and args.no_spectrum:
        raise UsageError("--model needs the spectrum: drop --no-spectrum")


def problem_kinds(report: MeshReport) -> list[str]:
    """The summary keys of the problems of ``report`` (``_PROBLEM_KINDS``)."""
    if not report.readable:
        return ["unreadable"]
    kinds = [k for k, attr in _PROBLEM_KINDS if attr and getattr(report, attr)]
    if report.n_components > 1:
        kinds.append("several_components")
    if report.genus:
        kinds.append("handles")
    return kinds


def summarize(reports: list[MeshReport]) -> dict:
    """Counts over ``reports``: meshes, usable ones, meshes per problem kind, repairs.

    Returns
    -------
    dict
        ``n_meshes``, ``n_usable``, ``n_spectrum_ok``, ``n_with_problems`` (ints),
        ``problems`` (kind -> number of meshes with it, every kind present) and
        ``repairs`` (kind -> number of meshes loading would repair that way).
    """
    kinds: Counter[str] = Counter()
    repairs: Counter[str] = Counter()
    for r in reports:
        kinds.update(problem_kinds(r))
        repairs.update(r.repairs().keys())
    return {
        "n_meshes": len(reports),
        "n_usable": sum(r.usable for r in reports),
        "n_spectrum_ok": sum(r.spectrum_ok is True for r in reports),
        "n_with_problems": sum(bool(r.problems()) for r in reports),
        "problems": {k: kinds.get(k, 0) for k, _ in _PROBLEM_KINDS},
        "repairs": dict(sorted(repairs.items())),
    }


def _reason(report: MeshReport) -> str:
    if not report.readable:
        return report.read_error or "unreadable"
    return report.spectrum_error or report.load_error or "not usable"


def _strip_source(message: str | None, path: Path) -> str:
    prefix = f"{path}: "
    message = message or ""
    return message[len(prefix):] if message.startswith(prefix) else message


def _line(report: MeshReport, path: Path) -> str:
    problems = "; ".join(report.problems()) or "ok"
    if not report.readable:
        status = "spectrum failed"
    elif not report.spectrum_checked:
        status = "loads" if report.loadable else \
            f"does not load: {_strip_source(report.load_error, path)}"
    elif report.spectrum_ok:
        status = "spectrum ok"
    else:
        status = f"spectrum failed: {_strip_source(report.spectrum_error, path)}"
    n = report.n_vertices if report.readable else "-"
    return f"{path}  n={n}  {problems}  {status}\n"


def _model_verdicts(clf: RMVMClassifier, paths: list[Path], reports: list[MeshReport],
                    progress: bool) -> dict[int, dict]:
    """:func:`rmvm.cli._models.model_verdicts` of every usable mesh, by index."""
    from rmvm.batch import compute_spectra
    from rmvm.cli._models import model_verdicts

    usable = [i for i, r in enumerate(reports) if r.usable]
    batch = compute_spectra([paths[i] for i in usable],
                            SpectrumSettings.from_dict(clf.spectrum_settings_),
                            progress=progress)
    verdicts = model_verdicts(clf, [batch.spectra[k] for k in batch.ok])
    return {usable[k]: v for k, v in zip(batch.ok, verdicts, strict=True)}


def cmd_check(args: argparse.Namespace) -> int:
    clf = None
    if args.model is not None:  # first: a bad model file fails before the meshes are read
        from rmvm.persistence import load_model

        clf = load_model(args.model)
    paths, labels = resolve_inputs(args.inputs)
    reports = []
    with progress_bar(total=len(paths), desc="check", unit="mesh",
                      enabled=show_progress(args)) as bar:
        for path in paths:
            report = diagnose(path, n_eigs=args.n_eigs, spectrum=not args.no_spectrum)
            reports.append(report)
            if not args.json and args.model is None:
                out(_line(report, path))
            bar.update()
    verdicts = {} if clf is None else _model_verdicts(clf, paths, reports, show_progress(args))
    if clf is not None and not args.json:
        from rmvm.cli._models import doubts

        for i, (path, report) in enumerate(zip(paths, reports, strict=True)):
            out(_line(report, path))
            if i in verdicts:
                v = verdicts[i]
                out(f"  model: nearest class {v['predicted']} (p={v['probability']:.3f}), "
                    f"eigenvalue distance {v['distance']:.1f} (p-value {v['p_value']:.2g}), "
                    f"damaged part {100 * v['damaged']:.0f} %{doubts(v)}\n")
    failures = [{"path": str(p), "reason": _reason(r)}
                for p, r in zip(paths, reports, strict=True) if not r.usable]
    for f in failures:
        msg = f["reason"] if f["reason"].startswith(f["path"]) else f"{f['path']}: {f['reason']}"
        sys.stderr.write(f"rmvm: failed: {msg}\n")
    summary = summarize(reports)
    if args.json:
        rows = []
        for i, r in enumerate(reports):
            row = r.to_dict()
            row["path"] = str(paths[i])
            if labels is not None:
                row["label"] = labels[i]
            if args.model is not None:
                row["model"] = verdicts.get(i)
            rows.append(row)
        out_json({"meshes": rows, "summary": summary, "failures": failures})
    else:
        found = ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in summary["problems"].items()
                          if n)
        out(f"{summary['n_meshes']} meshes: {summary['n_usable']} usable, "
            f"{summary['n_meshes'] - summary['n_usable']} not usable; "
            + (f"meshes per problem: {found}" if found else "no problems found") + "\n")
    return EXIT_PARTIAL if failures else EXIT_OK
