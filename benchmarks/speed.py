"""Speed benchmark: time every stage of rmvm on real and resampled meshes -> SPEED.md.

Stages (``--stages``, comma-separated):

- ``real``: load, the three operators, eigensolve, class fit and scoring on one mesh (and
  one class of 3 meshes) of each collection in ../shared/data;
- ``scaling``: the same on resampled copies of one FAUST registration at ``--sizes``
  vertices, with the fitted exponent of ``time ~ n^b`` per stage and the previous
  operator implementations (kept below as ``legacy_*``) as the baseline of the operators;
- ``solvers``: eigensolver choices on the cotangent (and belkin) matrices of the same
  resampled meshes, each against plain ``scipy.sparse.linalg.eigsh(S, M=M, sigma=...,
  which="LM")`` timed in the same process, with the eigenvalue differences;
- ``matching``: ``make_matcher(name).match`` for every name in ``rmvm.matching.MATCHERS``
  against the exact dense ``linear_sum_assignment`` matcher on the same embeddings (dense
  exact skipped above ``--exact-max`` vertices), under ``threadpool_limits(1)``;
- ``evaluate``: the whole ``rmvm evaluate ../shared/data/faust_5k/labels.csv`` (10 folds,
  default preset) as a user runs it, in a subprocess: cold cache then warm cache, with
  ``--jobs 1``, ``--jobs 2`` and ``--dask-local 2`` (when ``distributed`` is installed);
  the results must agree exactly across backends (printed). Not in the default stages
  (about 10 minutes); run it on a machine with nothing else running.

Resampling: up = ``trimesh.remesh.subdivide`` (midpoint, x4 faces); down = vertex
clustering on a regular grid (cell-mean positions, faces re-indexed, then the repairs of
``rmvm.mesh.mesh_from_arrays``: degenerate and duplicate faces dropped, largest component
kept), the cell size found by bisection to hit the target within 5%. Each target is made
from the coarsest subdivision level with at least the target's vertices.

    python benchmarks/speed.py [--quick] [--sizes 2000,5000,...] [--repeats 3]
                               [--stages real,scaling,solvers,matching] [--out SPEED.md]

Every time is a median over ``--repeats`` runs (1 at 100k and above); every speed-up is a
ratio ``baseline / new`` of medians taken in the same process, so a loaded machine slows
both alike.
"""

# ruff: noqa: T201, B023, E731  -- a script: prints, and lambdas called at once
from __future__ import annotations

import argparse
import datetime as dt
import gc
import importlib
import math
import os
import platform
import shlex
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import trimesh
from _record import commit, cpu_model
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_info, threadpool_limits

import rmvm.spectrum as rs
from rmvm.geometry import edge_graph, vertex_areas
from rmvm.laplacian import compute_laplacian
from rmvm.laplacian.belkin import _resolve_scales
from rmvm.matching import MATCHERS, make_matcher
from rmvm.mesh import Mesh, mesh_from_arrays
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of, fit_class_model

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data"
if not DATA.is_dir():
    DATA = Path("/work/shared/data")
DEFAULT_SIZES = (2000, 5000, 10000, 25000, 50000, 100000)
QUICK_SIZES = (2000, 5000)
OPERATORS = ("cotangent", "belkin", "belkin-geodesic")
N_EIGS = 20


# -- timing ------------------------------------------------------------------------------
def timed(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` calls, and the last result."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        gc.collect()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def reps_for(n: int, repeats: int) -> int:
    """Fewer repeats for big meshes: 1 at 100k vertices and above, 2 from 25k."""
    if n >= 90_000:
        return 1
    if n >= 25_000:
        return min(repeats, 2)
    return repeats


def exponent(ns: list[int], ts: list[float]) -> float:
    """Least-squares slope of ``log t`` against ``log n`` (nan with fewer than 2 points)."""
    pts = [(n, t) for n, t in zip(ns, ts, strict=True) if t is not None and t > 0]
    if len(pts) < 2:
        return float("nan")
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def fmt_t(t: float | None) -> str:
    if t is None or (isinstance(t, float) and math.isnan(t)):
        return "-"
    if t < 1e-2:
        return f"{t * 1e3:.2f} ms"
    if t < 1.0:
        return f"{t * 1e3:.0f} ms"
    return f"{t:.2f} s"


def fmt_r(r: float | None) -> str:
    return "-" if r is None or math.isnan(r) else f"{r:.2f}x"


# -- resampling --------------------------------------------------------------------------
def cluster(mesh: Mesh, cell: float) -> Mesh:
    """Vertex clustering on a grid of spacing ``cell`` (cell-mean positions), repaired."""
    v = np.asarray(mesh.vertices)
    keys = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, label = np.unique(keys, axis=0, return_inverse=True)
    label = label.ravel()
    k = int(label.max()) + 1
    counts = np.bincount(label, minlength=k)[:, None]
    pos = np.stack([np.bincount(label, weights=v[:, d], minlength=k) for d in range(3)], 1)
    faces = label[np.asarray(mesh.faces)]
    import logging
    logging.getLogger("rmvm.mesh").setLevel(logging.ERROR)  # the repairs are expected here
    return mesh_from_arrays(pos / counts, faces, source=f"clustered-{k}")


def resample(base: Mesh, target: int) -> Mesh:
    """A copy of ``base`` with about ``target`` vertices (see the module docstring)."""
    mesh = base
    while mesh.n_vertices < target * 0.95:
        v, f = trimesh.remesh.subdivide(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        mesh = mesh_from_arrays(v, f, source="subdivided")
    if mesh.n_vertices <= target * 1.05:
        return mesh
    edge = mesh.mean_edge_length()
    lo, hi = edge * 0.2, edge * 20.0
    best = mesh
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        cand = cluster(mesh, mid)
        best = cand if abs(cand.n_vertices - target) < abs(best.n_vertices - target) else best
        if abs(cand.n_vertices - target) <= 0.05 * target:
            return cand
        if cand.n_vertices > target:
            lo = mid
        else:
            hi = mid
    return best


# -- previous operator implementations (the baseline) ------------------------------------
def legacy_laplacian_from_weights(rows, cols, w, n):
    diag = np.bincount(rows, weights=w, minlength=n) + np.bincount(cols, weights=w, minlength=n)
    ar = np.arange(n, dtype=np.int64)
    L = sp.coo_matrix((np.concatenate([-w, -w, diag]),
                       (np.concatenate([rows, cols, ar]), np.concatenate([cols, rows, ar]))),
                      shape=(n, n)).tocsr()
    L.sum_duplicates()
    L.sort_indices()
    return L


def legacy_kernel_stiffness(rows, cols, sq, mass, t):
    w = mass[rows] * mass[cols] * np.exp(-sq / (4.0 * t))
    w /= 4.0 * math.pi * t * t
    return legacy_laplacian_from_weights(rows, cols, w, len(mass))


def legacy_belkin(vertices, faces, t=None, rho=3.0):
    """``belkin_laplacian`` before this change (einsum distances, COO assembly + sort)."""
    t, _, radius = _resolve_scales(vertices, faces, t, rho)
    mass = vertex_areas(vertices, faces)
    pairs = cKDTree(vertices).query_pairs(radius, output_type="ndarray")
    pairs = pairs.reshape(-1, 2).astype(np.int64)
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    sq = np.einsum("ij,ij->i", vertices[i] - vertices[j], vertices[i] - vertices[j])
    return legacy_kernel_stiffness(i, j, sq, mass, t), mass


def legacy_geodesic_pairs(vertices, faces, limit, chunk_bytes=64 * 2**20):
    """``_geodesic_pairs`` before this change: Dijkstra blocks of (chunk, n) on the whole graph."""
    n = len(vertices)
    graph = edge_graph(vertices, faces)
    chunk = max(1, min(n, chunk_bytes // (8 * max(n, 1))))
    out_r, out_c, out_d = [], [], []
    for start in range(0, n, chunk):
        src = np.arange(start, min(start + chunk, n))
        block = dijkstra(graph, directed=False, indices=src, limit=limit)
        r, c = np.nonzero(np.isfinite(block))
        keep = c > src[r]
        r, c = r[keep], c[keep]
        d = block[r, c]
        del block
        out_d.append(d)
        out_r.append(src[r])
        out_c.append(c.astype(np.int64))
    return np.concatenate(out_r), np.concatenate(out_c), np.concatenate(out_d)


def legacy_geodesic(vertices, faces, t=None, rho=3.0):
    """``belkin_geodesic_laplacian(distance="graph")`` before this change."""
    t, _, radius = _resolve_scales(vertices, faces, t, rho)
    mass = vertex_areas(vertices, faces)
    rows, cols, dist = legacy_geodesic_pairs(vertices, faces, radius)
    sq = dist**2
    diff = vertices[rows] - vertices[cols]
    chord2 = np.einsum("ij,ij->i", diff, diff)
    k = np.exp(-sq / (4.0 * t)) * chord2
    n = len(vertices)
    moment = np.bincount(rows, mass[cols] * k, n) + np.bincount(cols, mass[rows] * k, n)
    mean = float(mass @ moment / mass.sum())
    kappa = 16.0 * math.pi * t * t / mean if mean > 0 else 1.0
    S = legacy_kernel_stiffness(rows, cols, sq, mass, t)
    return (S * kappa).tocsr(), mass


def legacy_cotangent(vertices, faces):
    """Naive reference: a Python loop over faces accumulating cotangents in a dict."""
    n = len(vertices)
    acc: dict[tuple[int, int], float] = {}
    for f in faces.tolist():
        for k in range(3):
            o, a, b = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
            u, w = vertices[a] - vertices[o], vertices[b] - vertices[o]
            cr = np.linalg.norm(np.cross(u, w))
            c = 0.0 if cr == 0 else float(u @ w) / cr
            key = (min(a, b), max(a, b))
            acc[key] = acc.get(key, 0.0) + 0.5 * c
    keys = np.array(list(acc), dtype=np.int64).reshape(-1, 2)
    return legacy_laplacian_from_weights(keys[:, 0], keys[:, 1], np.array(list(acc.values())), n)


LEGACY = {"cotangent": legacy_cotangent, "belkin": legacy_belkin,
          "belkin-geodesic": legacy_geodesic}
#: The naive cotangent loop is only run up to this size (it is ~1000x slower).
LEGACY_COT_MAX = 10_000


def rel_diff(a: sp.spmatrix, b: sp.spmatrix) -> float:
    return float(abs(a - b).max() / abs(a).max())


# -- eigensolvers compared -----------------------------------------------------------------
def _problem(mesh: Mesh, kind: str):
    v = rs.normalized_vertices(mesh)
    op = compute_laplacian(kind, v, mesh.faces)
    S = sp.csc_matrix(op.stiffness)
    M = sp.diags(op.mass).tocsc()
    scale = float(abs(S.diagonal()).max() / op.mass.max())
    return v, S, M, op.mass, -1e-6 * scale


def solver_plain(S, M, mass, k, sigma, v0):
    return spla.eigsh(S, k=k, M=M, sigma=sigma, which="LM", v0=v0)


def solver_rmvm(S, M, mass, k, sigma, v0):
    evals, evecs, info = rs._solve(S, mass, k, "bench")
    return evals, evecs


def solver_dense(S, M, mass, k, sigma, v0):
    return scipy.linalg.eigh(S.toarray(), np.diag(mass), subset_by_index=(0, k - 1))


def solver_lobpcg_jacobi(S, M, mass, k, sigma, v0):
    return rs._lobpcg(S, M, k)


def solver_lobpcg_amg(S, M, mass, k, sigma, v0):
    pyamg = importlib.import_module("pyamg")
    A = sp.csr_matrix(S - sigma * M)
    prec = pyamg.smoothed_aggregation_solver(A, max_coarse=500).aspreconditioner(cycle="V")
    X = np.random.default_rng(0).standard_normal((S.shape[0], k))
    return spla.lobpcg(S, X, B=M, M=prec, largest=False, tol=1e-9, maxiter=500)


def solver_cholmod(S, M, mass, k, sigma, v0):
    cholespy = importlib.import_module("cholespy")
    A = sp.csr_matrix(S - sigma * M)
    A.sort_indices()
    fac = cholespy.CholeskySolverD(A.shape[0], A.indptr.astype(np.int32),
                                   A.indices.astype(np.int32), np.ascontiguousarray(A.data),
                                   cholespy.MatrixType.CSR)

    def solve(b):
        b = np.ascontiguousarray(b, dtype=np.float64).ravel()
        x = np.zeros_like(b)
        fac.solve(b, x)
        return x

    op = spla.LinearOperator(S.shape, matvec=solve, dtype=np.float64)
    return spla.eigsh(S, k=k, M=M, sigma=sigma, which="LM", v0=v0, OPinv=op)


def lapy_eigs(mesh: Mesh, k: int):
    lapy = importlib.import_module("lapy")
    v = rs.normalized_vertices(mesh)
    solver = lapy.Solver(lapy.TriaMesh(v, np.asarray(mesh.faces)), lump=True)
    return solver.eigs(k=k)


def _have(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


SOLVERS: dict[str, tuple[Callable, int]] = {
    # name -> (function, largest n it is run at)
    "eigsh default (baseline)": (solver_plain, 10**9),
    "rmvm _solve (SuperLU symmetric)": (solver_rmvm, 10**9),
    "dense eigh": (solver_dense, 3000),
    "LOBPCG + Jacobi": (solver_lobpcg_jacobi, 5500),
}
if _have("pyamg"):
    SOLVERS["LOBPCG + AMG (pyamg)"] = (solver_lobpcg_amg, 5500)
if _have("cholespy"):
    SOLVERS["eigsh + CHOLMOD (cholespy)"] = (solver_cholmod, 10**9)


# -- machine -------------------------------------------------------------------------------
def machine() -> dict[str, str]:
    cpu = cpu_model()
    blas = "; ".join(f"{i.get('internal_api')} {i.get('version')} "
                     f"({i.get('num_threads')} threads)" for i in threadpool_info())
    try:
        load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        load = "?"
    return {"cpu": cpu, "cores": str(os.cpu_count()), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "trimesh": trimesh.__version__,
            "blas": blas, "load": load}


# -- stages --------------------------------------------------------------------------------
def real_meshes() -> list[tuple[str, list[Path]]]:
    """(collection, up to 9 paths of one class) for each collection with a manifest."""
    out = []
    for coll, pick in (("faust_5k", None), ("faust_registrations", None),
                       ("tosca_5k", None), ("tosca_hires", "cat")):
        manifest = DATA / coll / "labels.csv"
        if not manifest.is_file():
            continue
        rows = [line.split(",") for line in manifest.read_text().splitlines()[1:] if line]
        label = pick or rows[0][1]
        paths = [manifest.parent / r[0] for r in rows if r[1] == label][:9]
        out.append((coll, paths))
    return out


def stage_real(args, report: list[str]) -> None:
    print("== real meshes", flush=True)
    report += ["## Per-stage medians on real meshes", "",
               f"One mesh per collection (operator and eigensolve), {args.repeats} repeats; "
               "fit = `fit_class_model` on the first 9 meshes of one class (fewer where the "
               "class is smaller; the count is in column `fit n`) with each "
               f"matcher of `--model-matchers` ({', '.join(args.model_matchers)}; the "
               "first is the default), without using vertex correspondence "
               "(`correspondence=False`, so FAUST registrations are matched too); "
               "score = `ClassModel.score` of the first mesh against that model, "
               "matched (`correspondence=False`). Eigensolve = `compute_spectrum` "
               "(operator + solve + sample order), "
               f"p = {N_EIGS}.", "",
               "| collection | n | load | cotangent | belkin | belkin-geodesic | "
               "eigensolve (cotangent) | eigensolve (belkin) | fit n | "
               + " | ".join(f"fit ({m}) | score ({m})" for m in args.model_matchers) + " |",
               "|---|---|---|---|---|---|---|---|---|" + "---|---|" * len(args.model_matchers)]
    for coll, paths in real_meshes():
        r = args.repeats
        t_load, mesh = timed(lambda p=paths[0]: load_mesh(p), r)
        v = rs.normalized_vertices(mesh)
        ops = {k: timed(lambda k=k: compute_laplacian(k, v, mesh.faces), r)[0] for k in OPERATORS}
        rr = 1 if mesh.n_vertices > 10_000 else r
        t_eig, spec = timed(lambda: rs.compute_spectrum(mesh, n_eigs=N_EIGS), rr)
        t_eig_b, _ = timed(lambda: rs.compute_spectrum(mesh, laplacian="belkin",
                                                        n_eigs=N_EIGS), 1)
        spectra = [spec] + [rs.compute_spectrum(load_mesh(p), n_eigs=N_EIGS) for p in paths[1:]]
        models = []
        for name in args.model_matchers:
            matcher = make_matcher(name)
            with threadpool_limits(1):
                t_fit, model = timed(lambda m=matcher: fit_class_model(
                    spectra, "c", m, correspondence=False), r)
                t_score, _ = timed(lambda m=matcher, c=model: c.score(
                    spectra[0], m, correspondence=False), r)
            models.append(f"{fmt_t(t_fit)} | {fmt_t(t_score)}")
        row = (f"| {coll} | {mesh.n_vertices} | {fmt_t(t_load)} | "
               + " | ".join(fmt_t(ops[k]) for k in OPERATORS)
               + f" | {fmt_t(t_eig)} | {fmt_t(t_eig_b)} | {len(spectra)} | "
               + " | ".join(models) + " |")
        print(row, flush=True)
        report.append(row)
    report.append("")


def make_sized(args) -> dict[int, list[Mesh]]:
    """Three poses of FAUST subject 00, each resampled to every size (made once)."""
    base = [load_mesh(DATA / "faust_registrations" / "registrations" / f"tr_reg_00{i}.ply")
            for i in range(3)]
    out = {}
    for n in args.sizes:
        t0 = time.perf_counter()
        out[n] = [resample(b, n) for b in base]
        print(f"resampled to {n}: {[m.n_vertices for m in out[n]]} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return out


def stage_scaling(args, sized, report: list[str]) -> None:
    print("== scaling", flush=True)
    series = {}
    tmp = Path(tempfile.mkdtemp(prefix="rmvm-speed-"))
    for n, meshes in sized.items():
        mesh = meshes[0]
        r = reps_for(mesh.n_vertices, args.repeats)
        path = tmp / f"m{n}.ply"
        trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                        process=False).export(path)
        rec: dict[str, float | None] = {"n": mesh.n_vertices}
        rec["load"] = timed(lambda p=path: load_mesh(p), r)[0]
        v = rs.normalized_vertices(mesh)
        for k in OPERATORS:
            rec[k], new = timed(lambda k=k: compute_laplacian(k, v, mesh.faces), r)
            legacy_ok = (k != "cotangent" or mesh.n_vertices <= LEGACY_COT_MAX) and \
                (k != "belkin-geodesic" or mesh.n_vertices <= args.legacy_geodesic_max)
            if legacy_ok:
                rec[k + " old"], old = timed(lambda k=k: LEGACY[k](v, mesh.faces), r)
                old_s = old[0] if isinstance(old, tuple) else old
                rec[k + " diff"] = rel_diff(old_s, new.stiffness)
            else:
                rec[k + " old"] = rec[k + " diff"] = None
        rec["eigensolve"], spec = timed(lambda: rs.compute_spectrum(mesh, n_eigs=N_EIGS), r)
        rec["solver"] = spec.info["solver"]
        if mesh.n_vertices <= args.belkin_eig_max:
            rec["eigensolve belkin"] = timed(lambda: rs.compute_spectrum(
                mesh, laplacian="belkin", n_eigs=N_EIGS), 1)[0]
        else:
            rec["eigensolve belkin"] = None
        spectra = [spec] + [rs.compute_spectrum(m, n_eigs=N_EIGS) for m in meshes[1:]]
        matcher = make_matcher("sampled")
        with threadpool_limits(1):
            rec["fit"], model = timed(lambda: fit_class_model(spectra, "c", matcher), r)
            rec["score"] = timed(lambda: model.score(spectra[0], matcher), r)[0]
        series[n] = rec
        line = " ".join(f"{k}={fmt_t(x) if isinstance(x, float) and 'diff' not in k else x}"
                        for k, x in rec.items())
        print(line, flush=True)
    cols = ["load"] + [c for k in OPERATORS for c in (k, k + " old")] + \
        ["eigensolve", "eigensolve belkin", "fit", "score"]
    ns = [rec["n"] for rec in series.values()]
    report += ["## Scaling with mesh size", "",
               "Resampled copies of FAUST `tr_reg_000` (see the module docstring for how). "
               "`X old` = the previous implementation (belkin, belkin-geodesic: the code "
               "before this change; cotangent: a naive per-face Python loop, up to "
               f"{LEGACY_COT_MAX} vertices), `ratio` = old / new. Eigensolve = "
               "`compute_spectrum` (cotangent unless stated); fit = 3 poses, sampled "
               "matcher; score = one `ClassModel.score`. Medians of "
               f"{args.repeats} repeats (2 from 25k, 1 at 100k). Last row: fitted "
               "exponent b of time ~ n^b (least squares on log-log).", "",
               "| n | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for rec in series.values():
        report.append(f"| {rec['n']} | " + " | ".join(fmt_t(rec.get(c)) for c in cols) + " |")
    report.append("| **b** | " + " | ".join(
        f"{exponent(ns, [rec.get(c) for rec in series.values()]):.2f}" for c in cols) + " |")
    report += ["", "Operator speed-up (old / new) and largest relative difference "
               "`max|S_old - S_new| / max|S_old|`:", "",
               "| n | " + " | ".join(f"{k} ratio | {k} diff" for k in OPERATORS) + " |",
               "|---" * (2 * len(OPERATORS) + 1) + "|"]
    for rec in series.values():
        cells = []
        for k in OPERATORS:
            old, new, diff = rec.get(k + " old"), rec.get(k), rec.get(k + " diff")
            cells.append(fmt_r(old / new if old else None))
            cells.append("-" if diff is None else f"{diff:.1e}")
        report.append(f"| {rec['n']} | " + " | ".join(cells) + " |")
    report += ["", "Solver chosen by `compute_spectrum`: " + ", ".join(
        f"{rec['n']}: `{rec['solver']}`" for rec in series.values()), ""]


def stage_solvers(args, sized, report: list[str]) -> None:
    print("== solvers", flush=True)
    k = N_EIGS + 1
    report += ["## Eigensolver comparison", "",
               f"k = {k} smallest eigenpairs of `S x = lambda A x` (p = {N_EIGS} plus the "
               "null pair), resampled FAUST meshes; each time is the whole solve "
               "(factorisation included) and each ratio is `baseline / solver` with the "
               "baseline plain `eigsh(S, k, M=M, sigma, which='LM', v0)` timed in the same "
               "process. `dlam` = max relative eigenvalue difference to the baseline over "
               "lambda_1..lambda_p. Single BLAS thread.", ""]
    names = list(SOLVERS) + (["LaPy Solver (lump=True)"] if _have("lapy") else [])
    sizes = list(args.solver_sizes)
    meshes = {n: sized[n][0] if n in sized else None for n in sizes}
    base = load_mesh(DATA / "faust_registrations" / "registrations" / "tr_reg_000.ply")
    for kind, max_n in (("cotangent", 10**9), ("belkin", args.belkin_eig_max)):
        report += [f"### {kind}", "", "| n | " + " | ".join(names) + " |",
                   "|---" * (len(names) + 1) + "|"]
        for n in sizes:
            if n > max_n:
                continue
            mesh = meshes[n] if meshes[n] is not None else resample(base, n)
            nv = mesh.n_vertices
            r = reps_for(nv, args.repeats)
            _, S, M, mass, sigma = _problem(mesh, kind)
            v0 = np.random.default_rng(0).standard_normal(nv)
            cells, ref = [], None
            with threadpool_limits(1):
                for name in names:
                    if name.startswith("LaPy"):
                        if kind != "cotangent":
                            cells.append("n/a")
                            continue
                        fn, lim = (lambda: lapy_eigs(mesh, k)), 10**9
                    else:
                        f, lim = SOLVERS[name]
                        fn = (lambda f=f: f(S, M, mass, k, sigma, v0))
                    if nv > lim:
                        cells.append("skip")
                        continue
                    try:
                        t, (ev, _) = timed(fn, r)
                    except Exception as exc:  # noqa: BLE001 -- report and go on
                        cells.append(f"failed ({type(exc).__name__})")
                        continue
                    ev = np.sort(np.asarray(ev))
                    if ref is None:
                        ref = (t, ev)
                        cells.append(fmt_t(t))
                        continue
                    dlam = float(np.max(np.abs(ev[1:] - ref[1][1:]) / ref[1][1:]))
                    cells.append(f"{fmt_t(t)} ({fmt_r(ref[0] / t)}, dlam {dlam:.0e})")
            row = f"| {nv} | " + " | ".join(cells) + " |"
            print(kind, row, flush=True)
            report.append(row)
        report.append("")


def stage_matching(args, sized, report: list[str]) -> None:
    print("== matching", flush=True)
    names = sorted(MATCHERS)
    others = [x for x in names if x != "exact"]
    report += ["## Matching", "",
               "`make_matcher(name).match(view(query), view(target))` between two poses of "
               "the resampled FAUST subject (different triangulations), against the exact "
               "dense `linear_sum_assignment` matcher (`exact`) on the same embeddings, "
               f"skipped above {args.exact_max} vertices; ratio = exact / name. Registered "
               f"strategies found: {', '.join(f'`{x}`' for x in names)}. "
               "`threadpool_limits(1)`.", ""]
    report += ["The fast strategies work on fixed farthest-point samples, so their cost "
               "does not grow with n: `sampled` solves an exact assignment on 300 vertices "
               "per mesh; `refined` (the default) starts from it and refines the rotation "
               "by closest points on 1000 vertices. Their accuracy against `exact` at full "
               "resolution (assignment objective, same-vs-different separation) is "
               "measured by `benchmarks/matching.py` (section below).", ""]
    report += ["| n | exact | " + " | ".join(f"{x} | {x} ratio | {x} d2 (exact d2)"
                                             for x in others) + " |",
               "|---" * (2 + 3 * len(others)) + "|"]
    ns, series = [], {x: [] for x in names}
    for n, meshes in sized.items():
        spectra = [rs.compute_spectrum(m, n_eigs=N_EIGS) for m in meshes[:2]]
        nv = spectra[0].n_vertices
        r = reps_for(nv, args.repeats)
        res = {}
        with threadpool_limits(1):
            for name in names:
                m = make_matcher(name)
                if m.full_resolution and nv > args.exact_max:  # dense: O(n^3)
                    res[name] = (None, None)
                    continue
                q, t = m.view(embedding_of(spectra[0])), m.view(embedding_of(spectra[1]))
                rr = 1 if m.full_resolution and nv > 5000 else r
                try:
                    tt, out = timed(lambda m=m, q=q, t=t: m.match(q, t), rr)
                    res[name] = (tt, out.d2)
                except MemoryError:
                    res[name] = (None, None)
        ns.append(nv)
        for name in names:
            series[name].append(res[name][0])
        te, de = res.get("exact", (None, None))
        cells = [fmt_t(te)]
        for x in others:
            tx, dx = res[x]
            cells += [fmt_t(tx), fmt_r(te / tx if te and tx else None),
                      "-" if dx is None else f"{dx:.3g} ({'-' if de is None else f'{de:.3g}'})"]
        row = f"| {nv} | " + " | ".join(cells) + " |"
        print(row, flush=True)
        report.append(row)
    report.append("| **b** | " + " | ".join(
        [f"{exponent(ns, series['exact']):.2f}"]
        + [c for x in others for c in (f"{exponent(ns, series[x]):.2f}", "", "")]) + " |")
    report.append("")


def stage_evaluate(args, report: list[str]) -> None:
    """Wall times of the whole evaluation, cold and warm cache, per backend; with
    ``--before PYTHON``, the same commands under that interpreter's rmvm (an earlier release
    installed in a second virtual environment), interleaved, with the ratio now / before."""
    import json
    import subprocess

    print("== evaluate", flush=True)
    manifest = DATA / "faust_5k" / "labels.csv"
    runs = args.evaluate_runs or ["--jobs 1", "--jobs 2"] + (
        ["--dask-local 2"] if _have("distributed") else [])
    # "default": no backend option, as a user types the command (each version's own
    # default --jobs: 1 before 0.2, the cores available since)
    backends = [(run, [] if run == "default" else run.split()) for run in runs]
    versions = [("now", sys.executable)]
    if args.before:
        versions = [("before", args.before), *versions]
    report += ["## Whole evaluation", "",
               f"`rmvm evaluate {manifest} --cache DIR BACKEND --json` (10 folds, default "
               "preset unless the row says otherwise), run in a subprocess with a fresh "
               "cache folder per backend and version: cold "
               "(every spectrum computed) then warm (the same command again). `fit`/`score` "
               "are the protocol's own timers (summed over folds)."
               + (f" `before` is `{args.before} -m rmvm` ({_version_of(args.before)}), run "
                  "just before `now` for each backend and cache state; the ratio is now / "
                  "before." if args.before else ""), "",
               "| backend | cache | version | wall | ratio | fit | score | spectra from cache "
               "| mAP | accuracy |",
               "|---|---|---|---|---|---|---|---|---|---|"]
    seen: dict[tuple, set] = {}
    with tempfile.TemporaryDirectory(prefix="rmvm-speed-") as tmp:
        for label, flags in backends:
            for state in ("cold", "warm"):
                walls: dict[str, float] = {}
                for version, python in versions:
                    cache = Path(tmp) / (version + label.replace(" ", "").replace("-", ""))
                    cmd = [python, "-m", "rmvm", "evaluate", str(manifest), "--cache",
                           str(cache), *flags, "--json", "--no-progress"]
                    start = time.perf_counter()
                    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
                    wall = walls[version] = time.perf_counter() - start
                    if done.returncode != 0:
                        raise SystemExit(f"{' '.join(cmd)} failed: "
                                         f"{done.stderr.strip()[-500:]}")
                    res = json.loads(done.stdout)
                    row = res["results"][0]
                    model = " ".join(f for f in flags if not f.isdigit()
                                     and f not in ("--jobs", "--dask-local"))
                    seen.setdefault((version, model), set()).add(
                        (round(row["map"], 10), round(row["accuracy"], 10)))
                    ratio = (f"{wall / walls['before']:.2f}x"
                             if version == "now" and "before" in walls else "")
                    line = (f"| {label} | {state} | {version} | {wall:.1f} s | {ratio} | "
                            f"{row['fit_seconds']:.1f} s | {row['score_seconds']:.1f} s | "
                            f"{res['n_cached']} of {res['n_meshes']} | {row['map']:.2f} | "
                            f"{row['accuracy']:.1f} |")
                    print(line, flush=True)
                    report.append(line)
    same = all(len(v) == 1 for v in seen.values())
    report += ["", "Results identical across backends and cache states (for each version "
               "and model setting): " + ("yes" if same else f"NO ({seen})") + ".", ""]


def _version_of(python: str) -> str:
    """``rmvm --version`` of another interpreter's install (for the record)."""
    import subprocess

    done = subprocess.run([python, "-m", "rmvm", "--version"], capture_output=True,
                          text=True, check=False)
    return (done.stdout or done.stderr).strip() or "unknown version"


def _sections(text: str) -> tuple[str, dict[str, str]]:
    parts = text.split("\n## ")
    return parts[0], {p.split("\n", 1)[0]: "## " + p for p in parts[1:]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default=None, help="comma-separated vertex counts")
    ap.add_argument("--solver-sizes", default=None,
                    help="sizes of the solver comparison (default: 300,1000 and --sizes to 50k)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stages", default="real,scaling,solvers,matching")
    ap.add_argument("--quick", action="store_true", help="a smoke run of under 2 minutes")
    ap.add_argument("--exact-max", type=int, default=10_000)
    ap.add_argument("--evaluate-runs", default=None,
                    help="';'-separated option sets of the evaluate stage, 'default' for "
                    "none (default: "
                    "'--jobs 1;--jobs 2;--dask-local 2')")
    ap.add_argument("--before", default=None, metavar="PYTHON",
                    help="evaluate stage: also time this interpreter's rmvm (an earlier "
                    "release in a second virtual environment), interleaved, with ratios")
    ap.add_argument("--model-matchers", default="refined,sampled",
                    help="matching strategies timed for class fit and score on real meshes")
    ap.add_argument("--belkin-eig-max", type=int, default=10_000,
                    help="largest n at which belkin spectra are solved")
    ap.add_argument("--legacy-geodesic-max", type=int, default=50_000,
                    help="largest n at which the old (quadratic) geodesic code is run")
    ap.add_argument("--out", default=None, help="write the markdown report here")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes = args.sizes or ",".join(map(str, QUICK_SIZES))
        args.repeats = 1
        args.solver_sizes = args.solver_sizes or "1000,2000"
        args.stages = "scaling,solvers,matching" if args.stages == ap.get_default("stages") \
            else args.stages
        args.exact_max = min(args.exact_max, 2000)
        args.belkin_eig_max = min(args.belkin_eig_max, 2000)
    args.model_matchers = [m for m in args.model_matchers.split(",") if m]
    args.evaluate_runs = ([r.strip() for r in args.evaluate_runs.split(";") if r.strip()]
                          if args.evaluate_runs else None)
    args.sizes = [int(x) for x in (args.sizes or ",".join(map(str, DEFAULT_SIZES))).split(",")]
    args.solver_sizes = [int(x) for x in (args.solver_sizes or ",".join(
        map(str, [300, 1000] + [s for s in args.sizes if s <= 50_000]))).split(",")]
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    t_start = time.perf_counter()
    info = machine()
    report = ["# rmvm speed benchmark", "",
              "Command: `python " + shlex.join([f"benchmarks/{Path(sys.argv[0]).name}"]
                                              + (argv or sys.argv[1:])) + "`  ",
              f"Commit: {commit()}  ", f"Date: {dt.datetime.now().isoformat(timespec='seconds')}  ",
              f"Machine: {info['cpu']}, {info['cores']} cores (shared with other jobs; "
              f"load average at start {info['load']}), Python {info['python']}, "
              f"numpy {info['numpy']}, scipy {info['scipy']}, trimesh {info['trimesh']}  ",
              f"BLAS: {info['blas']}  ",
              "Optional packages found: " + (", ".join(
                  x for x in ("pyamg", "cholespy", "lapy", "sksparse") if _have(x)) or "none"),
              ""]
    print("\n".join(report), flush=True)
    sized = make_sized(args) if set(stages) - {"real", "evaluate"} else {}
    for stage in stages:
        {"real": lambda: stage_real(args, report),
         "scaling": lambda: stage_scaling(args, sized, report),
         "solvers": lambda: stage_solvers(args, sized, report),
         "matching": lambda: stage_matching(args, sized, report),
         "evaluate": lambda: stage_evaluate(args, report)}[stage]()
    report.append(f"Total benchmark time: {time.perf_counter() - t_start:.0f} s.")
    if args.out:
        out = Path(args.out)
        # Written whole: a record holds one run of one commit, never a merge of reruns.
        out.write_text("\n".join(report) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
