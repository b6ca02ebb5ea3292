"""Where `rmvm.correspond` goes wrong: the candidate search, or the choice among candidates?

For pairs of ``test_pairs.txt`` (every ``--every``-th line), this runs the candidate
alignments of :func:`rmvm.correspond` under several sign searches and reports, per pair,
the geodesic error (issue 15's definition, as in ``benchmarks/dense_maps.py``) of

- ``chosen``: the map the search's candidates give under ``correspond``'s own rule
  (``rmvm.correspondence._choose``: among the orientation-preserving ZoomOut maps, the
  one of least ``_badness``, fit times the root of the samples' median descriptor
  residual; of their mean residual before 2026-12-25, of least fit before 2026-12-22);
- ``best``: the best candidate by ground truth (what a perfect choice would give);
- ``oracle``: ZoomOut started from the ground-truth map (its rotation on the first 20
  eigenvectors), to see whether ``correspond``'s criteria would prefer the right map if
  the search offered it: ``yes`` when that map is orientation-preserving and scores at
  most what every search's chosen map scores (where a search already chose the right
  basin, the two scores are nearly equal and either answer can come out).

Searches (``--searches``): ``S/N`` tries every sign pattern of the ``N`` least certain of
the first ``S`` eigenvectors (``rmvm.matching.sign_candidates``; ``correspond`` used 6/4
before it took ``6/4:8:3+8/6:8:3``, ``rmvm.correspondence.SEARCHES``); ``A+B`` is
the union of two searches' candidates. ``S/N:T:Z`` is a *screened* search:
the patterns in order of their coarse objective, each grown to ``ALIGN_EIGS`` columns,
dropped when the grown map already reverses orientation (score below 0 on the
samples), until ``T`` distinct ones are kept; those are refined, dropped again when
reversing, and only the ``Z`` of lowest fit on the first ``ALIGN_EIGS`` eigenvectors go
on to ZoomOut (the costly step, 0.1-0.2 s a candidate). ``fmap`` is the descriptor
starts of ``correspond`` (``rmvm.correspondence.DESCRIPTOR_STARTS``: maps of
``rmvm.fmaps.descriptor_map`` without and with the orientation operators);
``fmap:K:OW:LW`` is one descriptor map of size ``K`` with orientation weight ``OW`` and
Laplacian weight ``LW`` (``correspond``'s were ``fmap:20:0:0.01+fmap:20:1:0.01`` until
the three of weight 10 on 20, 30 and 40 eigenvectors joined them);
``back`` is ``correspond``'s whole candidate search from the target onto the source, each
rotation transposed.

``--distortion K`` and ``--curvature K,...`` add two scores to the dump that the choice
does not use (geodesic distortion, heat-smoothed mean curvature: ``experiments/RESULTS.md``,
"Correspondence: geodesic distortion and mean curvature in the choice"). The dump's
``apart`` is, for every two candidates, the mean distance between the images of each
source vertex under their maps (x100, on the unit-area target): how far apart two maps
are, without the ground truth.

    python experiments/correspondence_search.py --dataset faust_5k --every 10 --searches 6/4,6/4+8/6
    python experiments/correspondence_search.py --dataset faust_5k --every 20 --searches 6/4,8/6:8:3
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from rmvm.correspondence import (
    ALIGN_EIGS,
    MIN_ORIENTATION,
    ZOOMOUT_SAMPLES,
    DescriptorStart,
    Search,
    _badness,
    _candidates,
    _choose,
    _descriptor_starts,
    _is_new,
    _sample_votes,
    _score,
    _screen,
    _Side,
    _starts,
    _unit_geometry,
    sample_embedding,
)
from rmvm.evaluation.correspondence import geodesic_graph, load_ground_truth
from rmvm.fmaps import pair_descriptors
from rmvm.laplacian import cotangent_laplacian
from rmvm.matching import point_map
from rmvm.matching.linalg import procrustes
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import compute_spectrum

HERE = Path(__file__).resolve().parent


def rotations(search: str, side_a: _Side, side_b: _Side) -> list[np.ndarray]:
    """Distinct candidate rotations of a search (``S/N``, ``S/N:T:Z``, ``fmap``, ``back``
    or ``A+B``)."""
    p = ALIGN_EIGS
    sa, sb = side_a.spectrum, side_b.spectrum
    out: list[np.ndarray] = []
    for part in search.split("+"):
        if part == "fmap":
            found = _descriptor_starts(side_a, side_b, p, 1.0)
        elif part.startswith("fmap:"):  # fmap:K:OW:LW, one descriptor map of size K
            size, weight, lap = part.split(":")[1:]
            found = _descriptor_starts(side_a, side_b, p, 1.0, (
                DescriptorStart(int(size), float(weight), float(lap)),))
        elif part == "back":  # correspond's candidates from the target, turned around
            found = [rot.T for rot in _starts(side_b, side_a, p, 1.0)]
        else:
            sign_part, *counts = part.split(":")
            n_eigs, n_search = (int(x) for x in sign_part.split("/"))
            found = _candidates(sa, sb, p, _screen(side_a, side_b, p) if counts else None,
                                searches=(Search(n_eigs, n_search,
                                                 *(int(x) for x in counts)),))
        for rot in found:
            if _is_new(rot, [other for other in out if other.shape == rot.shape]):
                out.append(rot)
    return out


def _extra(big: np.ndarray, za, zb, dz) -> dict[str, float]:
    """Scores of a candidate's map ``big`` that the choice does not use: the share of
    target samples it reaches, the median per-sample fit residual, the quantiles of the
    per-sample descriptor residual, the descriptor residual of its transpose's map back, and
    the cycle error (the mass-weighted mean squared distance, in ``za``'s embedding, from
    each sample to its image's nearest sample under the transposed map)."""
    fwd = point_map(za.values @ big, zb.values)
    back = point_map(zb.values @ big.T, za.values)
    moved = dz[1] - dz[0][back]
    cycle = za.values - za.values[back[fwd]]
    ahead = dz[0] - dz[1][fwd]
    per = np.einsum("ij,ij->i", ahead, ahead)
    q50, q90, q99 = np.quantile(per, [0.5, 0.9, 0.99])
    k = big.shape[0]
    off = za.values[:, :k] @ big - zb.values[fwd, :k]
    return {"fit_q50": float(np.median(np.einsum("ij,ij->i", off, off))),
            "descriptors_q50": float(q50), "descriptors_q90": float(q90),
            "descriptors_q99": float(q99), "descriptors_max": float(per.max()),
            "coverage": len(np.unique(fwd)) / zb.n_points,
            "back_descriptors": float(zb.mass @ np.einsum("ij,ij->i", moved, moved)),
            "cycle": float(za.mass @ np.einsum("ij,ij->i", cycle, cycle))}


def smoothed_curvature(spectrum, vertices: np.ndarray, normals: np.ndarray,
                       faces: np.ndarray, ranks: tuple[int, ...] = (10, 20, 40)
                       ) -> np.ndarray:
    """Mean curvature of a mesh, heat-smoothed at ``t = 1 / lambda_k`` for each ``k`` in
    ``ranks``: ``(n_vertices, len(ranks))``, each column standardised (mass-weighted).

    ``H = <A^-1 S x, n> / 2`` (cotangent operator of the unit-area vertices, outward
    normals: positive where the surface is convex), then ``h_t = mean + Phi exp(-lambda t)
    Phi^T M (H - mean)`` in the spectrum's eigenpairs. Extrinsic, but local: a part that
    moves rigidly keeps it, so it survives a change of pose where the parts stay rigid."""
    op = cotangent_laplacian(vertices, faces)
    curv = 0.5 * np.einsum("ij,ij->i", (op.stiffness @ vertices) / op.mass[:, None], normals)
    lo, hi = np.quantile(curv, [0.01, 0.99])
    curv = np.clip(curv, lo, hi)
    m, phi, lam = spectrum.mass, spectrum.eigenvectors, spectrum.eigenvalues
    mean = float(m @ curv / m.sum())
    coef = phi.T @ (m * (curv - mean))
    cols = []
    for k in ranks:
        h = mean + phi @ (np.exp(-lam / lam[k - 1]) * coef)
        h = h - m @ h / m.sum()
        cols.append(h / np.sqrt(m @ h**2 / m.sum()))
    return np.stack(cols, axis=1)


def curvature_residual(big: np.ndarray, za, zb, ca: np.ndarray, cb: np.ndarray) -> float:
    """Mass-weighted mean squared difference of the smoothed curvatures ``ca`` (of
    ``za``'s samples) and ``cb`` (of ``zb``'s) across the candidate's sample map."""
    fwd = point_map(za.values @ big, zb.values)
    gap = ca - cb[fwd]
    return float(za.mass @ np.einsum("ij,ij->i", gap, gap))


def rigid_residual(mapping: np.ndarray, va: np.ndarray, vb: np.ndarray,
                   mass: np.ndarray) -> float:
    """Mass-weighted mean squared distance between the unit-area source vertices and their
    images on the unit-area target after the best proper rigid motion (Kabsch, no
    reflection): how far the map is from a rigid motion of the whole mesh."""
    w = mass / mass.sum()
    x = va - w @ va
    y = vb[mapping] - w @ vb[mapping]
    u, _, vt = np.linalg.svd(x.T @ (w[:, None] * y))
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, 1.0, d]) @ vt
    gap = x @ rot - y
    return float(w @ np.einsum("ij,ij->i", gap, gap))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--dataset", default="faust_5k")
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--offset", type=int, default=0, help="start at this line")
    ap.add_argument("--searches", default="6/4,6/4+8/6")
    ap.add_argument("--exponents", default="",
                    help="also choose by fit * descriptors**g for these g (e.g. 0,0.5,1)")
    ap.add_argument("--samples", type=int, default=ZOOMOUT_SAMPLES,
                    help="farthest-point samples of ZoomOut")
    ap.add_argument("--zoomout-step", type=int, default=1, help="ZoomOut columns per step")
    ap.add_argument("--precision", choices=("single", "double"), default="single",
                    help="of ZoomOut's nearest-neighbour searches (correspond: single)")
    ap.add_argument("--by-target", action="store_true", help="pairs in order of their "
                    "target, each target's all-pairs geodesic distances computed once")
    ap.add_argument("--resume", action="store_true",
                    help="skip the pairs already in --dump and append the others")
    ap.add_argument("--curvature", default="", metavar="K,K,...",
                    help="with --dump, also each candidate's residual of the mean "
                         "curvature heat-smoothed at t = 1/lambda_K for each K "
                         "(smoothed_curvature; e.g. 10,20,40)")
    ap.add_argument("--distortion", type=int, default=0, metavar="K",
                    help="with --dump, also each candidate's geodesic distortion on K "
                         "farthest-point samples of the source (0: none)")
    ap.add_argument("--rigid", action="store_true",
                    help="with --dump, also each candidate's rigid residual "
                         "(rigid_residual)")
    ap.add_argument("--dump", type=Path, help="write every candidate's scores and error "
                    "here, one JSON line a pair and search (for trying other choice rules)")
    args = ap.parse_args()
    done: set[str] = set()
    if args.resume and args.dump and args.dump.exists():
        done = {json.loads(line)["pair"] for line in args.dump.read_text().splitlines()}
    dump = args.dump.open("a" if args.resume else "w") if args.dump else None
    folder = args.data / args.dataset
    pairs = [ln.split() for ln in (folder / "test_pairs.txt").read_text().splitlines()
             if ln.strip()][args.offset::args.every]
    searches = args.searches.split(",")
    dtype = np.float32 if args.precision == "single" else np.float64
    cache: dict[str, tuple] = {}

    def get(stem: str) -> tuple:
        if stem not in cache:
            path = folder / "vtx_5k" / f"{stem}.off"
            mesh = load_mesh(path)
            cache[stem] = (mesh, compute_spectrum(mesh, n_eigs=60),
                           load_ground_truth(path, mesh), geodesic_graph(mesh, refine=False))
        return cache[stem]

    rows: dict[str, list[tuple[float, float, float]]] = {s: [] for s in searches}
    exponents = [float(g) for g in args.exponents.split(",") if g]
    by_rule: dict[tuple[str, float], list[float]] = {
        (s, g): [] for s in searches for g in exponents}
    oracle: list[tuple[float, bool]] = []
    print("pair | " + " | ".join(f"{s} chosen / best (s)" for s in searches)
          + " | oracle error, preferred by correspond's rule")
    last_target: list = [None, None]
    if args.by_target:
        pairs.sort(key=lambda pair: pair[1])
    pairs = [pair for pair in pairs if f"{pair[0]}->{pair[1]}" not in done]
    for a, b in pairs:
        ma, sa, ga, graph_a = get(a)
        mb, sb, gb, graph = get(b)
        va, na = _unit_geometry(ma)
        vb, nb = _unit_geometry(mb)
        za, zb = sample_embedding(sa, args.samples), sample_embedding(sb, args.samples)
        geo_a, geo_b = (va[za.vertices], na[za.vertices]), (vb[zb.vertices], nb[zb.vertices])
        wa, wb = pair_descriptors(sa, sb)
        dz = (wa[za.vertices], wb[zb.vertices])
        side_a = _Side(sa, va, np.asarray(ma.faces, dtype=np.int64), za, geo_a, wa,
                       _sample_votes(za, geo_a))
        side_b = _Side(sb, vb, np.asarray(mb.faces, dtype=np.int64), zb, geo_b, wb,
                       _sample_votes(zb, geo_b))
        keep = (ga.rows >= 0) & (gb.rows >= 0)
        ranks = tuple(int(k) for k in args.curvature.split(",") if k)
        curv = (smoothed_curvature(sa, va, na, side_a.faces, ranks)[za.vertices],
                smoothed_curvature(sb, vb, nb, side_b.faces, ranks)[zb.vertices]
                ) if ranks else None

        # geodesic distances from every ground-truth target vertex: once per pair, or all
        # pairs of vertices once per target with --by-target
        rows_a, rows_b = ga.rows[keep], gb.rows[keep]
        if args.by_target:
            if last_target[0] != b:
                last_target[:] = [b, dijkstra(graph, directed=False).astype(np.float32)]
            inv, dist = rows_b, last_target[1]
        else:
            uniq, inv = np.unique(rows_b, return_inverse=True)
            dist = dijkstra(graph, directed=False, indices=uniq)

        def full_map(candidate, sa=sa, sb=sb) -> np.ndarray:
            return point_map(sa.eigenvectors @ candidate.map, sb.eigenvectors)

        def error(candidate, mapping=None, rows_a=rows_a, inv=inv, dist=dist) -> float:
            mapping = full_map(candidate) if mapping is None else mapping
            return 100 * float(dist[inv, mapping[rows_a]].astype(np.float64).mean())

        # geodesic distortion (--distortion K): the first K farthest-point samples of A,
        # their unit-area graph distances against those of their images on B
        sources = za.vertices[:args.distortion]
        geo_src = (dijkstra(graph_a, directed=False, indices=sources)[:, sources]
                   if args.distortion else None)

        def distortion(candidate, sa=sa, sb=sb, graph=graph, sources=sources,
                       geo_src=geo_src) -> dict[str, float]:
            if geo_src is None:
                return {}
            mapping = point_map(sa.eigenvectors[sources] @ candidate.map, sb.eigenvectors)
            images, where = np.unique(mapping, return_inverse=True)
            geo = dijkstra(graph, directed=False, indices=images)[:, images][where][:, where]
            gap = np.abs(geo - geo_src)[np.triu_indices(len(sources), 1)]
            return {"distortion": float(gap.mean()),
                    "distortion_q90": float(np.quantile(gap, 0.9))}

        cells = []
        with threadpool_limits(limits=1, user_api="blas"):
            chosen_scores = []
            for search in searches:
                t0 = time.perf_counter()
                scored = [_score(r, side_a, side_b, args.zoomout_step, dtype)
                          for r in rotations(search, side_a, side_b)]
                chosen = _choose(scored, 1.0, MIN_ORIENTATION)  # correspond's own rule
                seconds = time.perf_counter() - t0
                maps = [full_map(c) for c in scored]
                errors = [error(c, m) for c, m in zip(scored, maps, strict=True)]
                kept = [i for i, c in enumerate(scored) if c.orientation >= MIN_ORIENTATION]
                for g in exponents:
                    i = (min(kept, key=lambda i: scored[i].fit * scored[i].descriptors ** g)
                         if kept else max(range(len(scored)),
                                          key=lambda i: scored[i].orientation))
                    by_rule[search, g].append(errors[i])
                if dump is not None:
                    dump.write(json.dumps({"pair": f"{a}->{b}", "search": search, "candidates": [
                        {"orientation": c.orientation, "fit": c.fit,
                         "descriptors": c.descriptors, "descriptors_median": c.median}
                        | _extra(c.map, za, zb, dz)
                        | distortion(c)
                        | ({"rigid": rigid_residual(m, va, vb, sa.mass)} if args.rigid
                           else {})
                        | ({"curvature": curvature_residual(c.map, za, zb, *curv)}
                           if curv is not None else {})
                        | {"error": e}
                        for c, e, m in zip(scored, errors, maps, strict=True)],
                        # mean distance (x100, unit-area target) between the images of
                        # every source vertex under two candidates' maps
                        "apart": [[round(100 * float(np.linalg.norm(vb[m] - vb[n],
                                                                     axis=1).mean()), 3)
                                   for n in maps] for m in maps]}) + "\n")
                    dump.flush()
                rows[search].append((error(chosen), min(errors), seconds))
                chosen_scores.append(_badness(chosen))
                cells.append(f"{rows[search][-1][0]:.1f} / {min(errors):.1f} ({seconds:.1f})")
            # ZoomOut from the ground truth: each A sample's true partner's nearest B sample
            _, near = cKDTree(va[rows_a]).query(va[za.vertices])
            _, truth = cKDTree(vb[zb.vertices]).query(vb[rows_b[near]])
            p = ALIGN_EIGS
            start = procrustes(za.values[:, :p].T @ (za.mass[:, None] * zb.values[truth, :p]))
            best = _score(start, side_a, side_b, dtype=dtype)
            preferred = (best.orientation >= MIN_ORIENTATION
                         and _badness(best) <= min(chosen_scores))
            oracle.append((error(best), preferred))
        print(f"{a}->{b} | " + " | ".join(cells)
              + f" | {oracle[-1][0]:.1f}, {'yes' if preferred else 'no'}", flush=True)
    print(f"\n{args.dataset}, {len(pairs)} pairs (every {args.every}th):")
    for search, values in rows.items():
        v = np.array(values)
        print(f"  {search}: mean error chosen {v[:, 0].mean():.1f}, best candidate "
              f"{v[:, 1].mean():.1f}; pairs above 20: {int((v[:, 0] > 20).sum())}; "
              f"median {np.median(v[:, 2]):.1f} s")
    for (search, g), values in by_rule.items():
        v = np.array(values)
        print(f"  {search}, choice by fit * descriptors^{g:g}: mean error {v.mean():.2f}, "
              f"pairs above 10: {int((v > 10).sum())}")
    o = np.array(oracle)
    print(f"  oracle (ZoomOut from the ground truth): mean error {o[:, 0].mean():.1f}; "
          f"preferred over every search's choice by correspond's rule on "
          f"{int(o[:, 1].sum())} of {len(o)} pairs")


if __name__ == "__main__":
    main()
