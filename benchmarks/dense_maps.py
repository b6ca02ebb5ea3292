"""Dense maps against ground truth: ``rmvm.correspond`` and the previous full-resolution map.

For the pairs of ``test_pairs.txt`` of faust_5k and tosca_5k (every ``--every``-th line),
each method maps every vertex of the first mesh onto the second, and each of the 5,000
ground-truth rows (``vtx_5k/corres/*.vts``) is scored by the geodesic error of issue 15:
the edge-graph shortest path on the target between the mapped vertex and the true partner,
on the unit-area target (so divided by ``sqrt(area)``), times 100. Reported per collection
and method: the mean and median error, the share of rows within 0.05, the *mirror share*
(rows whose mapped vertex is closer to the left/right mirror partner of ``*.sym.vts`` than
to the true one) and the median seconds per pair. Methods:

- ``previous``: the default ``refined`` matching on 20 eigenvectors, then ZoomOut to 60
  (``rmvm.evaluation.correspondence.match_vertices(..., dense=True, upsample=True)``), the
  map issue 15 measured;
- ``correspond``: ``rmvm.correspond`` with its defaults (60 eigenpairs, orientation
  preserved, threads on every core);
- ``correspond, held out``: the same maps, on the pairs whose line number (from 0) does
  not end in 0 or 5: the descriptor starts of ``correspond`` and the exponent of its
  choice rule were chosen on the other pairs (``experiments/correspondence_search.py
  --every 10`` with ``--offset 0`` and ``--offset 5``). The median in the rule (in place
  of the mean descriptor residual) was chosen on the pairs of the first 39 faust_5k and
  26 tosca_5k targets in name order, which overlap these; on the other pairs it was
  checked as well (``experiments/RESULTS.md``, "Correspondence: the median descriptor
  residual in the choice").

Seconds per pair include both spectra for ``correspond`` (each mesh's 60-eigenpair
spectrum is timed once and counted twice per pair, as a user running
``rmvm correspond A B`` pays them); ``previous`` is timed from the same spectra.

    python benchmarks/dense_maps.py --every 1 --out benchmarks/results/dense_maps.md
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from _record import header
from scipy.sparse.csgraph import dijkstra

from rmvm.correspondence import correspond
from rmvm.evaluation.correspondence import geodesic_graph, load_ground_truth, match_vertices
from rmvm.matching import make_matcher
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import compute_spectrum

HERE = Path(__file__).resolve().parent
COLLECTIONS = ("faust_5k", "tosca_5k")
N_EIGS = 60


def target_distances(graph) -> np.ndarray:
    """Edge-graph geodesic distances between all vertices of a target (float32, ``n x n``):
    computed once per target mesh and shared by every pair, method and mirror test."""
    return dijkstra(graph, directed=False).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--every", type=int, default=10, help="use every k-th pair of test_pairs.txt")
    ap.add_argument("--out", type=Path, default=None, help="write the record here")
    args = ap.parse_args()
    lines = [header("dense maps"),
             f"Pairs: {'every' if args.every == 1 else f'every {args.every}th'} line of "
             "each collection's `test_pairs.txt`; "
             "errors x100 in units of sqrt(target area), over the 5,000 ground-truth rows "
             "of each pair.\n\n",
             "| collection | method | pairs | mean error | median error | within 0.05 | "
             "mirror share | s/pair |\n|---|---|---|---|---|---|---|---|\n"]
    sys.stdout.write("".join(lines))
    matcher = make_matcher("refined")
    for name in COLLECTIONS:
        folder = args.data / name
        lines_of = [ln.split() for ln in (folder / "test_pairs.txt").read_text().splitlines()
                    if ln.strip()]
        pairs = [(i, *pair) for i, pair in enumerate(lines_of)][::args.every]
        meshes: dict[str, tuple] = {}

        def get(stem: str, folder: Path = folder, meshes: dict = meshes) -> tuple:
            if stem not in meshes:
                path = folder / "vtx_5k" / f"{stem}.off"
                mesh = load_mesh(path)
                t0 = time.perf_counter()
                spec = compute_spectrum(mesh, n_eigs=N_EIGS)
                meshes[stem] = (mesh, spec, time.perf_counter() - t0,
                                load_ground_truth(path, mesh),
                                geodesic_graph(mesh, refine=False))
            return meshes[stem]

        stats: dict[str, list[tuple[float, float, float, float, float]]] = {
            "previous": [], "correspond": [], "correspond, held out": []}
        dist_of: tuple[str, np.ndarray] | None = None
        # Pairs by target, so that each target's distance matrix is computed once.
        for number, a, b in sorted(pairs, key=lambda pair: pair[2]):
            ma, sa, ta, ga, _ = get(a)
            mb, sb, tb, gb, graph = get(b)
            if dist_of is None or dist_of[0] != b:
                dist_of = (b, target_distances(graph))
            dist = dist_of[1]
            t0 = time.perf_counter()
            ids, mapped, _ = match_vertices(matcher, sa, sb, dense=True, upsample=True,
                                            n_eigs=20)
            prev_map = np.empty(ma.n_vertices, dtype=np.int64)
            prev_map[ids] = mapped
            t_prev = time.perf_counter() - t0
            result = correspond(ma, mb, spectra=(sa, sb))
            runs = [("previous", prev_map, t_prev),
                    ("correspond", result.map, result.seconds + ta + tb)]
            if number % 10 not in (0, 5):
                runs.append(("correspond, held out", result.map, result.seconds + ta + tb))
            for method, mapping, sec in runs:
                sym = gb.sym_rows
                keep = (ga.rows >= 0) & (gb.rows >= 0)
                if sym is not None:
                    keep &= sym >= 0
                pred = mapping[ga.rows[keep]]
                err = dist[gb.rows[keep], pred].astype(np.float64)
                mirror = (float(np.mean(dist[sym[keep], pred] < err)) if sym is not None
                          else float("nan"))
                stats[method].append((100 * err.mean(), 100 * np.median(err),
                                      float(np.mean(err <= 0.05)), mirror, sec))
            print(f"  {name} {a}->{b}: previous {stats['previous'][-1][0]:.1f}, "
                  f"correspond {stats['correspond'][-1][0]:.1f} "
                  f"(orientation {result.orientation:+.2f})", file=sys.stderr, flush=True)
        for method, rows in stats.items():
            if not rows:  # no held-out pair (--every 10 or 5)
                continue
            v = np.array(rows)
            line = (f"| {name} | {method} | {len(rows)} | {v[:, 0].mean():.1f} | "
                    f"{np.median(v[:, 1]):.1f} | {100 * v[:, 2].mean():.0f} % | "
                    f"{100 * np.nanmean(v[:, 3]):.0f} % | {np.median(v[:, 4]):.2f} |\n")
            lines.append(line)
            sys.stdout.write(line)
            sys.stdout.flush()
    lines.append("\nmean error: the mean over pairs of each pair's mean row error; median "
                 "error: the median over pairs of each pair's median; within 0.05 and "
                 "mirror share: means over pairs. Spectra: cotangent, 60 eigenpairs.\n")
    if args.out is not None:
        args.out.write_text("".join(lines))


if __name__ == "__main__":
    main()
