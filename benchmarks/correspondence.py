"""Correspondence benchmark: how good are the point maps the matching strategies find?

For seeded random same-class pairs of a collection with ground truth (``faust_5k``,
``tosca_5k``), each strategy matches the query mesh to the target's embedding as in
classification, and the geodesic error of every evaluated query vertex is measured on the
target (unit-area mesh, :mod:`rmvm.evaluation.correspondence`). Prints, per strategy, the
fraction of vertices within ``r`` (Kim et al. 2011) at a few radii and the normalised AUC
over ``0 <= r <= 0.25``, with reference rows (ground-truth map, random map, the assignment
at the identity rotation, and the best map into the strategy's view):

    python benchmarks/correspondence.py --dataset ../shared/data/faust_5k/labels.csv \\
        --pairs 20 --matchers sampled,exact --max-pairs exact=3 --out /tmp/corr

``--matchers all`` (the default) runs every strategy of :data:`rmvm.matching.MATCHERS`.
``NAME+dense`` measures instead the full-resolution map at that strategy's rotation (every
query vertex to its nearest target vertex in the aligned embedding,
:func:`rmvm.matching.point_map`), e.g. ``--matchers sampled,sampled+dense,refined+dense``;
``NAME+zoomoutK`` refines that map with ``K`` eigenvectors (spectra of ``K`` eigenpairs,
the matching on the first ``--n-eigs``; :func:`rmvm.matching.upsample_map`). Dense maps
are evaluated on the first 300 farthest-point vertices of each query (the vertices of the
sampled strategy's own pairs).
A strategy listed in ``--max-pairs`` uses the first ``k`` of the seeded pairs (the dense
``exact`` assignment of 5k x 5k takes about a minute per pair). With ``--out`` the table
(``correspondence.md``), the curves (``correspondence.json``) and, with matplotlib, a plot
(``correspondence.png``) are written there.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from rmvm.cache import SpectrumCache, default_cache_dir
from rmvm.datasets import load_dataset
from rmvm.evaluation.correspondence import (
    DEFAULT_RADII,
    CorrespondenceResult,
    evaluate_correspondence,
    same_class_pairs,
)
from rmvm.matching import MATCHERS, make_matcher

SHOWN_RADII = (0.02, 0.05, 0.1, 0.25)
REFERENCES = {"ground_truth": "ground-truth map", "random": "random map",
              "identity_start": "assignment at R = I", "view_oracle": "best map into view"}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="../shared/data/faust_5k/labels.csv")
    ap.add_argument("--pairs", type=int, default=20, help="same-class pairs (seeded)")
    ap.add_argument("--matchers", default="all",
                    help="comma-separated strategies, or 'all' (every registered one)")
    ap.add_argument("--max-pairs", default="exact=3",
                    help="per-strategy caps, e.g. 'exact=3,fast=10' ('' for none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-eigs", type=int, default=20)
    ap.add_argument("--laplacian", default="cotangent")
    ap.add_argument("--cache", default=None, help="spectrum cache folder (default: user cache)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None, help="folder for the table, curves and plot")
    ap.add_argument("--no-identity", action="store_true",
                    help="skip the identity-start reference (one more assignment per pair)")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap.parse_args(argv)


def table(results: list[CorrespondenceResult]) -> str:
    """Markdown table: one row per strategy, then its reference rows."""
    head = ("| strategy | map | pairs | vertices/pair | "
            + " | ".join(f"r={r:g}" for r in SHOWN_RADII)
            + " | AUC | AUC (sym.-aware) | flip frac. | s/pair |\n")
    lines = [head, "|" + "---|" * (9 + len(SHOWN_RADII) - 1) + "\n"]
    gt_done = False
    for res in results:
        n = len(res.pairs)
        nv = np.mean([p.n_evaluated for p in res.pairs])
        flips = np.array([p.flip_fraction for p in res.pairs])
        secs = np.mean([p.seconds for p in res.pairs])
        cells = " | ".join(f"{res.at(r):.3f}" for r in SHOWN_RADII)
        lines.append(f"| {res.strategy} | **matching** | {n} | {nv:.0f} | {cells} | "
                     f"**{res.auc():.3f}** | {res.auc('symmetric'):.3f} | "
                     f"{np.nanmean(flips):.3f} | {secs:.2f} |\n")
        for key, label in REFERENCES.items():
            if key == "ground_truth" and gt_done:
                continue
            if not any(key in p.references for p in res.pairs):
                continue
            cells = " | ".join(f"{res.at(r, key):.3f}" for r in SHOWN_RADII)
            lines.append(f"| {res.strategy} | {label} | {n} | | {cells} | "
                         f"{res.auc(key):.3f} | | | |\n")
        gt_done = True
    return "".join(lines)


def per_pair(results: list[CorrespondenceResult], names: list[str]) -> str:
    """One line per pair and strategy: AUC, flip fraction, mean error."""
    lines = ["| strategy | query -> target | AUC | AUC sym. | flip frac. | mean error |\n",
             "|---|---|---|---|---|---|\n"]
    for res in results:
        for p in res.pairs:
            auc = np.trapezoid(p.curve, res.radii) / (res.radii[-1] - res.radii[0])
            sym = (np.trapezoid(p.symmetric_curve, res.radii) / (res.radii[-1] - res.radii[0])
                   if p.symmetric_curve is not None else float("nan"))
            lines.append(f"| {res.strategy} | {names[p.query]} -> {names[p.target]} | "
                         f"{auc:.3f} | {sym:.3f} | {p.flip_fraction:.3f} | "
                         f"{p.mean_error:.3f} |\n")
    return "".join(lines)


def plot(results: list[CorrespondenceResult], path: Path) -> bool:
    """The report's curve figure (:func:`rmvm.evaluation.report.plot_correspondence_curves`)."""
    try:
        from rmvm.evaluation.report import plot_correspondence_curves
        plot_correspondence_curves(path, results)
    except ImportError:
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("rmvm.mesh").setLevel(logging.ERROR)
    ds = load_dataset(args.dataset)
    names = [item.path.stem for item in ds]
    strategies = (sorted(MATCHERS) if args.matchers == "all"
                  else [s.strip() for s in args.matchers.split(",") if s.strip()])
    caps = {}
    for item in filter(None, (c.strip() for c in args.max_pairs.split(","))):
        key, _, value = item.partition("=")
        caps[key.strip()] = int(value)
    pairs = same_class_pairs(ds.labels, args.pairs, args.seed)
    cache = SpectrumCache(args.cache if args.cache else default_cache_dir())
    refs = ["ground_truth", "random", "view_oracle"]
    if not args.no_identity:
        refs.append("identity_start")
    results = []
    for name in strategies:
        base, plus, mode = name.partition("+")
        upsample = int(mode[len("zoomout"):]) if mode.startswith("zoomout") else None
        if plus and mode != "dense" and upsample is None:
            raise SystemExit(f"unknown map mode {mode!r} in {name!r} "
                             "(NAME+dense or NAME+zoomoutK)")
        matcher = make_matcher(base)
        use = pairs[: caps.get(name, caps.get(base, len(pairs)))]
        start = time.perf_counter()
        res = evaluate_correspondence(ds, matcher, pairs=use, seed=args.seed, cache=cache,
                                      laplacian=args.laplacian, n_eigs=args.n_eigs,
                                      radii=DEFAULT_RADII, references=refs, jobs=args.jobs,
                                      dense=bool(plus), upsample=upsample)
        sys.stderr.write(f"{name}: {len(use)} pairs in {time.perf_counter() - start:.0f} s\n")
        results.append(res)
    text = table(results)
    command = "python benchmarks/correspondence.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    sys.stdout.write(f"{args.dataset}, {args.laplacian}, p = {args.n_eigs}, seed {args.seed}\n"
                     f"{command}\n\n{text}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "correspondence.md").write_text(
            f"`{command}`\n\n{text}\n\nPer pair:\n\n{per_pair(results, names)}")
        record = {
            "dataset": str(args.dataset), "laplacian": args.laplacian, "n_eigs": args.n_eigs,
            "seed": args.seed, "radii": DEFAULT_RADII.tolist(),
            "strategies": {
                r.strategy: {
                    "params": r.params, "auc": r.auc(),
                    "mean_curve": r.mean_curve().tolist(),
                    "pairs": [{"query": names[p.query], "target": names[p.target],
                               "curve": p.curve.tolist(), "flip_fraction": p.flip_fraction,
                               "mean_error": p.mean_error, "d2": p.d2,
                               "n_evaluated": p.n_evaluated} for p in r.pairs],
                    "references": {k: r.mean_curve(k).tolist() for k in REFERENCES
                                   if any(k in p.references for p in r.pairs)},
                } for r in results},
        }
        (out / "correspondence.json").write_text(json.dumps(record, indent=1))
        if plot(results, out / "correspondence.png"):
            sys.stderr.write(f"plot: {out / 'correspondence.png'}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
