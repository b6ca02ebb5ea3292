"""``rmvm correspond``: a dense vertex map between two meshes (:func:`rmvm.correspond`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rmvm._npzio import write_atomic
from rmvm.cli._common import (
    UsageError,
    check_output,
    int_at_least,
    non_negative_int,
    out,
    out_json,
    output_args,
)

if TYPE_CHECKING:
    from rmvm.mesh import Mesh

#: Orientation choices of ``--orientation`` (:func:`rmvm.correspond`'s ``orientation``).
ORIENTATIONS = ("preserve", "reverse", "ignore")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand of this module."""
    p = sub.add_parser(
        "correspond", help="map every vertex of one mesh to a vertex of another",
        description="Dense correspondence from SOURCE to TARGET, with no landmarks: "
                    "spectral alignment candidates, ZoomOut, and the choice of an "
                    "orientation-preserving map (a body is not matched to its mirror "
                    "image). Writes one 0-based TARGET vertex index per SOURCE vertex, one "
                    "per line.")
    p.add_argument("source", type=Path, help="mesh file whose vertices are mapped")
    p.add_argument("target", type=Path, help="mesh file they are mapped onto")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="write the map here (one TARGET vertex index per SOURCE vertex); "
                        "default: not written (use with --json or --ply)")
    p.add_argument("--n-eigs", type=int_at_least(20), default=60,
                   help="eigenpairs of the spectra and of the final map (default: 60; at "
                        "least 20, the eigenvectors of the alignment)")
    p.add_argument("--orientation", choices=ORIENTATIONS, default="preserve",
                   help="preserve (default): no mirror maps; reverse: map onto the mirror "
                        "image (left onto right); ignore: the best intrinsic fit")
    p.add_argument("--jobs", type=non_negative_int, default=None, metavar="N",
                   help="threads of the candidate search and ZoomOut (default: one per core "
                        "available; 0: the same); the map does not depend on it")
    p.add_argument("--ply", type=Path, default=None, metavar="DIR",
                   help="write DIR/source.ply and DIR/target.ply coloured so that "
                        "corresponding vertices share a colour")
    output_args(p)
    p.set_defaults(func=cmd_correspond, validate=_validate)


def _validate(args: argparse.Namespace) -> None:
    if args.output is None and args.ply is None and not args.json:
        raise UsageError("nothing to write: give -o MAP.txt, --ply DIR or --json")
    check_output("-o/--output", args.output, folder=False)
    check_output("--ply", args.ply, folder=True)


def cmd_correspond(args: argparse.Namespace) -> int:
    from rmvm.correspondence import correspond
    from rmvm.mesh_io import load_mesh

    source, target = load_mesh(args.source), load_mesh(args.target)
    result = correspond(source, target, n_eigs=args.n_eigs, orientation=args.orientation,
                        workers=args.jobs or None)
    if args.output is not None:
        write_map(args.output, result.map)
    ply = write_ply_pair(args.ply, source, target, result.map) if args.ply else []
    summary = {
        "source": str(args.source), "target": str(args.target),
        "n_source": int(source.n_vertices), "n_target": int(target.n_vertices),
        "output": str(args.output) if args.output is not None else None,
        "ply": [str(p) for p in ply], "orientation": result.orientation, "fit": result.fit,
        "candidates": len(result.info["candidates"]),
        "target_coverage": float(np.unique(result.map).size / target.n_vertices),
        "seconds": result.seconds,
    }
    if args.json:
        out_json(summary)
    else:
        where = f" -> {args.output}" if args.output is not None else ""
        out(f"{args.source} -> {args.target}: {source.n_vertices} vertices mapped{where}; "
            f"orientation {result.orientation:+.2f} (+1: preserved), "
            f"{summary['target_coverage']:.0%} of the target covered, "
            f"{result.seconds:.1f} s\n")
        for path in ply:
            out(f"wrote {path}\n")
    return 0


def write_map(path: Path, mapping: np.ndarray) -> None:
    """One integer per line, written atomically (:func:`rmvm._npzio.write_atomic`)."""
    write_atomic(path, lambda fh: np.savetxt(fh, np.asarray(mapping, dtype=np.int64),
                                             fmt="%d"))


def write_ply_pair(folder: Path, source: Mesh, target: Mesh,
                   mapping: np.ndarray) -> list[Path]:
    """``folder/target.ply`` coloured by position, ``folder/source.ply`` by the map.

    A target vertex's colour is its position in the bounding box (x, y, z as red, green,
    blue); a source vertex takes the colour of the target vertex it is mapped to.
    """
    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tv = np.asarray(target.vertices)
    lo, hi = tv.min(axis=0), tv.max(axis=0)
    colours = np.empty((tv.shape[0], 4), dtype=np.uint8)
    colours[:, :3] = np.round(255 * (tv - lo) / np.maximum(hi - lo, 1e-300)).astype(np.uint8)
    colours[:, 3] = 255
    paths = [folder / "source.ply", folder / "target.ply"]
    for mesh, rgba, path in ((source, colours[mapping], paths[0]),
                             (target, colours, paths[1])):
        trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                        vertex_colors=rgba, process=False).export(path)
    return paths
