"""Matching strategies against the exact dense assignment, on pairs of real meshes.

For seeded random pairs of meshes of a collection (half of the same class, half of
different classes), every strategy of ``rmvm.matching.MATCHERS`` aligns the first mesh's
eigenvectors to the second's, as scoring does (``matcher.match(view(query), view(target))``).
Printed per strategy, medians over pairs:

- ``time``: seconds per matching, and ``speed-up``: the exact strategy's time on the same
  pair divided by this one's (ratios are taken per pair, in the same process);
- ``d2``: the squared distance the strategy reports (what the Gamma term scores);
- ``J(R)``: the *full-resolution* assignment objective at the strategy's rotation,
  ``J(R) = max_P Tr(R^T X_*^T P X_0) / sum sqrt(w_* w_0)`` over all vertices, solved by a
  dense exact assignment — the same objective for every strategy, so ``gap = 1 -
  J(R) / J(R_exact)`` says how much worse the rotation is on the exact problem (``J <= p``);
- ``AUC``: how well ``d2`` separates same-class from different-class pairs.

    python benchmarks/matching.py --dataset ../shared/data/faust_5k/labels.csv --pairs 8

The exact strategy costs seconds to minutes per pair at 5k vertices (``O(n^3)`` assignment,
dense ``n x n`` affinities), so keep ``--pairs`` small.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from threadpoolctl import threadpool_limits

import rmvm
from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.matching import MATCHERS, Embedding, affinity, make_matcher
from rmvm.model import embedding_of


def full_objective(query: Embedding, target: Embedding, rot: np.ndarray) -> float:
    """``max_P Tr(R^T X_*^T P X_0) / sum sqrt(w w')`` over all vertices (dense, exact)."""
    fq = query.values @ rot
    rows, cols = linear_sum_assignment(affinity(fq, target.values), maximize=True)
    xq, xt = query.stiefel(), target.stiefel()
    trace = float(np.einsum("ij,ij->", xq[rows] @ rot, xt[cols]))
    return trace / float(np.sqrt(query.mass[rows] * target.mass[cols]).sum())


def strategy(spec: str):
    """``NAME`` or ``NAME:KEY=VALUE[:KEY=VALUE...]`` -> a matcher (integer values)."""
    name, *items = spec.split(":")
    return make_matcher(name, **{k: int(v) for k, v in (i.split("=") for i in items)})


def auc(same: list[float], different: list[float]) -> float:
    """Probability that a same-class pair has a smaller ``d2`` than a different-class one."""
    if not same or not different:
        return float("nan")
    wins = sum((s < d) + 0.5 * (s == d) for s in same for d in different)
    return wins / (len(same) * len(different))


def pick_pairs(labels: list[str], n_pairs: int, seed: int) -> list[tuple[int, int, bool]]:
    """``n_pairs // 2`` same-class and the rest different-class pairs, seeded."""
    rng = np.random.default_rng(seed)
    labels_arr = np.asarray(labels)
    out: list[tuple[int, int, bool]] = []
    n_same = n_pairs // 2
    while len(out) < n_pairs:
        i = int(rng.integers(len(labels)))
        want_same = len(out) < n_same
        pool = np.flatnonzero((labels_arr == labels_arr[i]) == want_same)
        pool = pool[pool != i]
        if pool.size == 0:
            continue
        out.append((i, int(rng.choice(pool)), want_same))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--strategies", default=",".join(MATCHERS),
                        help="space- or comma-separated strategies, each NAME or "
                        "NAME:KEY=VALUE[:KEY=VALUE] (e.g. sampled:n_samples=1000); the "
                        "exact one is always run")
    parser.add_argument("--n-eigs", type=int, default=20)
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--no-objective", action="store_true",
                        help="skip J(R) (one more dense assignment per pair and strategy)")
    parser.add_argument("--exact-cache", type=Path, default=None,
                        help="JSON file of the exact strategy's time, d2 and J per pair "
                        "(read if present, written after each new pair): the exact "
                        "matching is deterministic and takes minutes per 5k pair, so a "
                        "rerun comparing new strategies can reuse it")
    args = parser.parse_args()

    dataset = load_dataset(args.dataset)
    pairs = pick_pairs(list(dataset.labels), args.pairs, args.seed)
    needed = sorted({i for p in pairs for i in p[:2]})
    cache_dir = args.cache or Path(tempfile.mkdtemp(prefix="rmvm-bench-"))
    batch = compute_spectra([dataset.paths[i] for i in needed], n_eigs=args.n_eigs,
                            cache=SpectrumCache(cache_dir), n_jobs=2)
    spectra = dict(zip(needed, batch.spectra, strict=True))
    names = ["exact"] + [n for n in args.strategies.replace(",", " ").split()
                         if n and n != "exact"]
    print(f"# {args.dataset} — {len(pairs)} pairs, p = {args.n_eigs}, rmvm {rmvm.__version__}, "
          f"{platform.processor() or platform.machine()}, python {sys.version.split()[0]}")
    print(f"# command: python {' '.join(sys.argv)}")
    rows: dict[str, dict[str, list]] = {n: {"t": [], "d2": [], "J": [], "same": [], "diff": []}
                                        for n in names}
    known = (json.loads(args.exact_cache.read_text())
             if args.exact_cache is not None and args.exact_cache.is_file() else {})
    with threadpool_limits(limits=1, user_api="blas"):
        for k, (i, j, same) in enumerate(pairs):
            full_q, full_t = embedding_of(spectra[i]), embedding_of(spectra[j])
            line = [f"pair {k} ({'same' if same else 'diff'}, {full_q.n_points}x{full_t.n_points})"]
            key = f"{dataset.paths[i].name}|{dataset.paths[j].name}|p={args.n_eigs}"
            for name in names:
                r = rows[name]
                matcher = strategy(name)
                # Full-resolution (dense) results take minutes per pair: cached by pair.
                dense = matcher.full_resolution
                if dense and key in known and (args.no_objective or "J" in known[key]):
                    seconds, d2 = known[key]["t"], known[key]["d2"]
                    objective = known[key].get("J")
                else:
                    q, t = matcher.view(full_q), matcher.view(full_t)
                    start = time.perf_counter()
                    result = matcher.match(q, t)
                    seconds, d2 = time.perf_counter() - start, result.d2
                    objective = (None if args.no_objective
                                 else full_objective(full_q, full_t, result.rotation))
                    if dense and args.exact_cache is not None:
                        known[key] = {"t": seconds, "d2": d2, "J": objective}
                        args.exact_cache.write_text(json.dumps(known, indent=1))
                r["t"].append(seconds)
                r["d2"].append(d2)
                r["same" if same else "diff"].append(d2)
                if objective is not None:
                    r["J"].append(objective)
                line.append(f"{name} {seconds:.3f}s d2 {d2:.3f}"
                            + (f" J {r['J'][-1]:.4f}" if r["J"] else ""))
            print("  " + " | ".join(line), flush=True)

    print()
    print("| strategy | time per matching (median) | speed-up vs exact (median of per-pair "
          "ratios) | d2 (median) | J(R) full-resolution (median) | gap to exact J (median, "
          "max) | AUC same vs different |")
    print("|---|---|---|---|---|---|---|")
    exact = rows["exact"]
    for name in names:
        r = rows[name]
        ratio = statistics.median(e / s for e, s in zip(exact["t"], r["t"], strict=True))
        if r["J"]:
            gaps = [1.0 - a / b for a, b in zip(r["J"], exact["J"], strict=True)]
            j_text = f"{statistics.median(r['J']):.4f}"
            gap_text = f"{100 * statistics.median(gaps):+.2f}%, {100 * max(gaps):+.2f}%"
        else:
            j_text = gap_text = "—"
        print(f"| {name} | {statistics.median(r['t']):.3f} s | {ratio:.0f}x | "
              f"{statistics.median(r['d2']):.3f} | {j_text} | {gap_text} | "
              f"{auc(r['same'], r['diff']):.2f} |")


if __name__ == "__main__":
    main()
