"""``rmvm explain``: where a mesh departs from its class (:func:`rmvm.explain`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rmvm._npzio import write_atomic
from rmvm.cli._common import (
    CommandError,
    check_output,
    out,
    out_json,
    output_args,
    positive_float,
    positive_int,
)

#: Eigenvalues listed by default (``--top``).
DEFAULT_TOP = 5


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand of this module."""
    p = sub.add_parser(
        "explain", help="show where a mesh departs from its class",
        description="Explain the score of MESH under a class of MODEL (the predicted class "
                    "unless --label): the per-vertex residual of its eigenvectors aligned "
                    "to the class centroid (as the score aligns them), as a coloured PLY "
                    "and a PNG, and the eigenvalues that weigh most in the eigenvalue "
                    "term. Colours: YlOrRd (pale yellow to dark red) from 0 to --vmax.")
    p.add_argument("mesh", type=Path, help="mesh file to explain")
    p.add_argument("model", type=Path, help="model file (rmvm fit)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="DIR",
                   help="write DIR/explain.ply, DIR/explain.png and DIR/residual.txt "
                        "(default: explain-MESH, MESH's name without suffix)")
    p.add_argument("--label", default=None,
                   help="the class to explain against (default: the predicted one)")
    p.add_argument("--top", type=positive_int, default=DEFAULT_TOP, metavar="K",
                   help=f"eigenvalues listed, those of largest contribution (default "
                        f"{DEFAULT_TOP}, at least 1)")
    p.add_argument("--vmax", type=positive_float, default=None, metavar="R",
                   help="residual shown darkest red (default: the 99th percentile of the "
                        "mesh's residuals; give one value to compare meshes)")
    p.add_argument("--no-png", action="store_true",
                   help="do not draw the PNG (which needs matplotlib: pip install "
                        "'rmvm[report]')")
    output_args(p)
    p.set_defaults(func=cmd_explain, validate=_validate)


def _validate(args: argparse.Namespace) -> None:
    check_output("-o/--output", args.output, folder=True)


def cmd_explain(args: argparse.Namespace) -> int:
    from rmvm.explanation import explain, plot_explanation, write_ply
    from rmvm.mesh_io import load_mesh
    from rmvm.persistence import load_model

    if not args.no_png:
        from rmvm._imports import import_optional

        try:  # before any work: a missing extra is not found after the spectrum
            import_optional("matplotlib", "report")
        except ImportError as exc:
            raise CommandError(f"{str(exc).split(' (import failed')[0]}, or pass "
                               "--no-png") from None
    clf = load_model(args.model)
    known = list(map(str, clf.classes_))
    if args.label is not None and str(args.label) not in known:
        raise CommandError(f"unknown class {args.label!r}; the model has {', '.join(known)}")
    if clf.terms == "eigenvalues":
        raise CommandError(f"{args.model}: fitted with --terms eigenvalues, it has no "
                           "eigenvector centroid to explain against")
    mesh = load_mesh(args.mesh)
    try:
        result = explain(mesh, clf, args.label)
    except ValueError as exc:  # a spectrum the model cannot score, said in one line
        raise CommandError(f"{args.mesh}: {exc}") from None
    folder = args.output if args.output is not None else Path(f"explain-{args.mesh.stem}")
    vmax = result.vmax() if args.vmax is None else float(args.vmax)
    written = [write_ply(result, folder / "explain.ply", vmax=vmax)]
    if not args.no_png:
        written.append(plot_explanation(result, folder / "explain.png", top=args.top,
                                        vmax=vmax))
    written.append(_write_residual(folder / "residual.txt", result.residual))
    summary = {"mesh": str(args.mesh), "model": str(args.model), **result.summary(args.top),
               "colour_map": {"name": "YlOrRd", "vmin": 0.0, "vmax": vmax},
               "outputs": [str(p) for p in written]}
    if args.json:
        out_json(summary)
    else:
        out(_text(summary))
    return 0


def _write_residual(path: Path, residual: np.ndarray) -> Path:
    """One residual per vertex, one per line (atomically)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda fh: np.savetxt(fh, np.asarray(residual), fmt="%.6g"))
    return path


def _text(s: dict) -> str:
    r = s["residual"]
    weight = s["vector_weight"]
    lines = [
        f"{s['mesh']} against class {s['label']} (predicted {s['predicted']}, posterior "
        f"{s['probability']:.3f})",
        f"  score {s['scores'][s['label']]:.2f} = eigenvalues {s['eigenvalue_term']:.2f} + "
        f"{weight:g} x eigenvectors {s['eigenvector_term']:.2f} (d2 {s['d2']:.4g}, "
        f"{s['alignment']})" if s["terms"] == "both" else
        f"  score {s['scores'][s['label']]:.2f} (terms: {s['terms']}; d2 {s['d2']:.4g})",
        f"  residual per vertex: median {r['median']:.3g}, 95th percentile {r['p95']:.3g}, "
        f"max {r['max']:.3g} (hottest vertices {', '.join(map(str, s['hot_vertices'][:5]))})",
        f"  eigenvalues that weigh most ({s['eigen_component']['name']} component, "
        f"responsibility {s['eigen_component']['responsibility']:.2f}; total "
        f"{s['contribution_total']:.2f}):",
    ]
    for e in s["top_eigenvalues"]:
        lines.append(f"    lambda_{e['k']:<3d} {e['eigenvalue']:10.4g} vs {e['expected']:10.4g}"
                     f" ({e['relative']:+.1%}, z {e['z']:+.2f})  contribution "
                     f"{e['contribution']:.2f}")
    cmap = s["colour_map"]
    for path in s["outputs"]:
        extra = (f" (YlOrRd, 0 to {cmap['vmax']:.3g})" if path.endswith(".ply") else "")
        lines.append(f"  wrote {path}{extra}")
    lines.append(f"  {s['seconds']:.1f} s")
    return "\n".join(lines) + "\n"
