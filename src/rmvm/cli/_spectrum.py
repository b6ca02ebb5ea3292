"""``rmvm spectrum``: compute (and cache) the spectra of meshes."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TypedDict

import numpy as np

from rmvm._npzio import write_npz_atomic
from rmvm.cli._common import (
    check_output,
    exit_code_for,
    failure_rows,
    load_spectra,
    out,
    out_json,
    output_args,
    resolve_inputs,
    settings_from_args,
    spectrum_args,
)


class _SpectrumRow(TypedDict):
    """One computed spectrum as ``rmvm spectrum`` reports it."""

    path: str
    n_vertices: int
    eigenvalues: list[float]
    solver: object


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand of this module."""
    p = sub.add_parser("spectrum", help="compute (and cache) spectra of meshes")
    p.add_argument("inputs", nargs="+", help="mesh files, a labels.csv manifest or a class folder")
    spectrum_args(p)
    p.add_argument("--out", type=Path, help="write the eigenvalues to this .npz file")
    output_args(p)
    p.set_defaults(func=cmd_spectrum, validate=_validate)


def _validate(args: argparse.Namespace) -> None:
    check_output("--out", args.out, folder=False)


def cmd_spectrum(args: argparse.Namespace) -> int:
    paths, _ = resolve_inputs(args.inputs)
    batch = load_spectra(args, paths, settings_from_args(args))
    rows: list[_SpectrumRow] = []
    for i, spec in enumerate(batch.spectra):
        if spec is not None:
            rows.append({"path": str(paths[i]), "n_vertices": spec.n_vertices,
                         "eigenvalues": [float(v) for v in spec.eigenvalues],
                         "solver": spec.info.get("solver")})
    if args.out is not None:
        write_npz_atomic(args.out, {"eigenvalues": np.array([r["eigenvalues"] for r in rows])},
                         {"paths": [r["path"] for r in rows],
                          "settings": settings_from_args(args).as_dict()})
    if args.json:
        out_json({"spectra": rows, "failures": failure_rows(batch, paths),
                     "n_cached": batch.n_cached})
    else:
        for r in rows:
            lam = " ".join(f"{v:.4g}" for v in r["eigenvalues"][:6])
            out(f"{r['path']}  n={r['n_vertices']}  lambda[1..6]= {lam} ...\n")
        out(f"{len(rows)} spectra ({batch.n_cached} from cache), "
               f"{len(batch.failures)} failed\n")
    return exit_code_for(batch)
