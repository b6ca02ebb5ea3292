"""The cascade for many classes: matchings per mesh, time and agreement with exhaustive scoring.

Builds a large collection from the real meshes of ``../shared/data``: every one of
``--classes`` distinct meshes (a subject or animal in one pose; drawn, seeded, from
faust_5k, tosca_5k and sumner_deformation_transfer, 207 meshes) is one class, and its copies
are made from it, each with its own random generator (seeded by class and copy):

1. quadric decimation (``rmvm.mesh.working_mesh``, fast-simplification) to 1150-1399
   vertices (drawn): a new triangulation per copy;
2. ``rmvm.transforms.sampling`` at strength 1 (edge collapses to 80 % of the vertices, with
   jittered edge lengths, vertex order shuffled): about 920-1120 vertices;
3. ``rmvm.transforms.noise`` at strength 1 or 2 (drawn): Gaussian offsets along the normals
   of 0.1 or 0.2 mean edge lengths.

Per class, ``--train`` copies fit the classifier (its defaults, with the damage profile of
the class's source mesh given for its first training copy) and ``--copies`` further copies
are scored: ``--classes * --copies`` meshes against ``--classes`` classes. Spectra
(cotangent, 20 eigenpairs) are cached under ``--cache`` (one ``.npz`` per copy, with the
seconds it took to make and solve), damage profiles in the library's cache there; their
times are reported apart from scoring.

Scoring: every scored mesh with the cascade (``RMVMClassifier(cascade=...)``, the default
tolerance), in chunks of 2,000 meshes on one pool of ``--jobs`` processes; exhaustive
scoring (``cascade=None``) on a seeded subsample of ``--exhaustive`` of them, on the same
pool, and the cascade at other tolerances on that subsample. Agreement (top-1, posteriors,
the pruned posterior mass against its bound) is measured on the subsample, where both
exist; the top-1 agreement on every mesh follows from the bound (the cascade's top class is
the exhaustive one by construction) and is not measured there.

    python benchmarks/cascade.py --classes 100 --copies 100 --jobs 2 \\
        --exhaustive 100 --cache /tmp/rmvm-cascade --out benchmarks/results/cascade.md
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _record import header

import rmvm
from rmvm.cache import SpectrumCache
from rmvm.classifier import DEFAULT_CASCADE, RMVMClassifier, posteriors
from rmvm.damage import damage_profiles
from rmvm.mesh import working_mesh
from rmvm.mesh_io import load_mesh
from rmvm.parallel import ProcessBackend, SerialBackend
from rmvm.spectrum import Spectrum, SpectrumSettings, compute_spectrum
from rmvm.transforms import noise, sampling

HERE = Path(__file__).resolve().parent
COLLECTIONS = ("faust_5k", "tosca_5k", "sumner_deformation_transfer")
#: Version of the copy recipe (module docstring): part of the cache folder's name.
RECIPE = 1
#: Meshes per call of ``cascade_scores`` (bounds the memory of the tasks in flight).
CHUNK = 2000


def source_meshes(data: Path) -> list[tuple[str, Path]]:
    """``(class name, path)`` of every mesh of :data:`COLLECTIONS`, in manifest order."""
    out = []
    for name in COLLECTIONS:
        with open(data / name / "labels.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                out.append((f"{name}:{Path(row['path']).stem}", data / name / row["path"]))
    return out


def pick_classes(sources: list[tuple[str, Path]], n_classes: int, seed: int
                 ) -> tuple[np.ndarray, list[tuple[str, Path]]]:
    """The ``n_classes`` source meshes of the collection (seeded), in source order: their
    indices into ``sources`` and their ``(class name, path)``."""
    pick = np.sort(np.random.default_rng(seed).choice(len(sources), n_classes, replace=False))
    return pick, [sources[i] for i in pick]


def copies_folder(cache: Path, seed: int, name: str) -> Path:
    """Where one class's copies of this recipe, seed and rmvm version are cached."""
    return cache / f"copies-r{RECIPE}-s{seed}-rmvm{rmvm.__version__}" / name.replace(":", "_")


def read_copies(cache: Path, seed: int, classes: list[tuple[str, Path]], per_class: int
                ) -> list[list[Spectrum]]:
    """The cached spectra of each class's ``per_class`` copies (made by :func:`copies_task`)."""
    return [[Spectrum.from_npz(copies_folder(cache, seed, name) / f"{i:03d}.npz")
             for i in range(per_class)] for name, _ in classes]


def training_damage(profiles: list[np.ndarray | None], n_train: int
                    ) -> list[np.ndarray | None]:
    """The ``damage`` of a fit on ``n_train`` copies a class: each source mesh's profile
    once, with its class's first training copy."""
    return [profile if i == 0 else None for profile in profiles for i in range(n_train)]


def make_copy(base: rmvm.Mesh, rng: np.random.Generator) -> rmvm.Mesh:
    """One copy of ``base`` by the recipe of the module docstring."""
    mesh = working_mesh(base, int(rng.integers(1150, 1400)))
    mesh = sampling(mesh, 1, rng)
    return noise(mesh, int(rng.integers(1, 3)), rng)


def copies_task(index: int, name: str, path: str, n_copies: int, seed: int,
                folder: str) -> list[float]:
    """Make and solve the missing copies of one class; the seconds of each copy (its own
    record if it was cached)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    times_file = out / "seconds.json"
    seconds = json.loads(times_file.read_text()) if times_file.is_file() else {}
    base = None
    for i in range(n_copies):
        target = out / f"{i:03d}.npz"
        if target.is_file() and str(i) in seconds:
            continue
        if base is None:
            base = load_mesh(path)
        t0 = time.perf_counter()
        copy = make_copy(base, np.random.default_rng([seed, index, i]))
        spectrum = compute_spectrum(copy, SpectrumSettings())
        seconds[str(i)] = time.perf_counter() - t0
        spectrum.to_npz(target)
        times_file.write_text(json.dumps(seconds))  # after each copy: a stopped run resumes
    times_file.write_text(json.dumps(seconds))
    return [float(seconds[str(i)]) for i in range(n_copies)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--classes", type=int, default=100)
    ap.add_argument("--copies", type=int, default=100, help="scored copies per class")
    ap.add_argument("--train", type=int, default=3, help="training copies per class")
    ap.add_argument("--exhaustive", type=int, default=200,
                    help="scored meshes (a seeded subsample) also scored exhaustively")
    ap.add_argument("--tols", default="1,1e-3,1e-6",
                    help="cascade tolerances compared on the subsample")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "rmvm-cascade")
    ap.add_argument("--out", type=Path, default=None, help="write the record here")
    args = ap.parse_args()

    def say(msg: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    head = header("cascade for many classes")  # the commit and load at the start
    sources = source_meshes(args.data)
    if not 2 <= args.classes <= len(sources):
        ap.error(f"--classes must be in [2, {len(sources)}]")
    pick, classes = pick_classes(sources, args.classes, args.seed)
    per_class = args.train + args.copies
    backend = SerialBackend() if args.jobs == 1 else ProcessBackend(args.jobs)

    # 1. spectra of the copies (cached)
    t0 = time.perf_counter()
    times = backend.map(copies_task, [(int(k), name, str(path), per_class, args.seed,
                                       str(copies_folder(args.cache, args.seed, name)))
                                      for k, (name, path) in zip(pick, classes, strict=True)],
                        desc="copies", unit="class")
    t_copies = time.perf_counter() - t0
    solve_seconds = np.array(times)  # (classes, per_class): make + solve, when computed
    say(f"copies: {t_copies:.0f} s in this run, {solve_seconds.sum():.0f} s recorded")
    t0 = time.perf_counter()
    spectra = read_copies(args.cache, args.seed, classes, per_class)
    t_load = time.perf_counter() - t0
    n_vertices = np.array([s.n_vertices for row in spectra for s in row])

    # 2. damage profiles of the source meshes (library cache), fit
    clf = RMVMClassifier(backend=backend)
    t0 = time.perf_counter()
    profiles = damage_profiles([p for _, p in classes], clf.spectrum_settings(),
                               clf.damage_settings(), cache=SpectrumCache(args.cache / "library"),
                               backend=backend)
    t_damage = time.perf_counter() - t0
    say(f"damage profiles: {t_damage:.0f} s")
    train = [s for row in spectra for s in row[:args.train]]
    train_y = [name for name, _ in classes for _ in range(args.train)]
    damage = training_damage(profiles, args.train)
    t0 = time.perf_counter()
    clf.fit(train, train_y, damage=damage)
    t_fit = time.perf_counter() - t0
    say(f"fit: {t_fit:.0f} s")

    # 3. cascade on every scored mesh
    test = [s for row in spectra for s in row[args.train:]]
    truth = np.array([name for name, _ in classes for _ in range(args.copies)])
    n = len(test)
    clf.set_params(cascade=DEFAULT_CASCADE)
    parts = []
    t0 = time.perf_counter()
    for start in range(0, n, CHUNK):
        parts.append(clf.cascade_scores(test[start:start + CHUNK]))
        say(f"cascade: {min(n, start + CHUNK)}/{n} meshes, {time.perf_counter() - t0:.0f} s")
    t_cascade = time.perf_counter() - t0
    scores = np.concatenate([p.scores for p in parts])
    matched = np.concatenate([p.matched for p in parts])
    mass = np.concatenate([p.pruned_mass for p in parts])
    n_matched = matched.sum(axis=1)
    top = np.argmax(scores + clf.log_prior_, axis=1)
    accuracy = float(np.mean(clf.classes_[top] == truth))

    # 4. exhaustive (and other tolerances) on a seeded subsample
    sub = np.sort(np.random.default_rng(args.seed + 1).choice(n, min(args.exhaustive, n),
                                                              replace=False))
    clf.set_params(cascade=None)
    t0 = time.perf_counter()
    exhaustive = clf.decision_function([test[i] for i in sub])
    t_exh = time.perf_counter() - t0
    say(f"exhaustive: {len(sub)} meshes, {t_exh:.0f} s")
    p_exh = posteriors(exhaustive, clf.log_prior_)
    sweep = []
    for tol in [float(v) for v in args.tols.split(",")]:
        clf.set_params(cascade=tol)
        t0 = time.perf_counter()
        r = clf.cascade_scores([test[i] for i in sub])
        sec = time.perf_counter() - t0
        p = posteriors(r.scores, clf.log_prior_)
        true_mass = np.where(r.matched, 0.0, p_exh).sum(axis=1)
        sweep.append({
            "tol": tol, "seconds": sec, "matched": r.n_matched.astype(float),
            "top1": float(np.mean(np.argmax(r.scores + clf.log_prior_, 1)
                                  == np.argmax(exhaustive + clf.log_prior_, 1))),
            "same_scores": bool(np.array_equal(r.scores[r.matched], exhaustive[r.matched])),
            "bounds_hold": bool(np.all(r.scores[~r.matched] >= exhaustive[~r.matched])),
            "true_mass": float(true_mass.max()), "bound_mass": float(r.pruned_mass.max()),
            "dp": float(np.abs(p - p_exh).max())})
        say(f"tol {tol:g}: {sweep[-1]['matched'].mean():.2f} matchings/mesh, {sec:.0f} s")
    backend.close()
    main_row = next((s for s in sweep if s["tol"] == DEFAULT_CASCADE), None)
    sub_top1 = float(np.mean(top[sub] == np.argmax(exhaustive + clf.log_prior_, 1)))

    per_exh = t_exh / len(sub)
    cache_state = "hits" if t_copies < 0.2 * solve_seconds.sum() else "filled"
    c = len(classes)
    lines = [head,
             f"Collection: {c} classes (distinct meshes of {', '.join(COLLECTIONS)}; "
             f"{sum(1 for nm, _ in classes if nm.startswith('faust'))} FAUST, "
             f"{sum(1 for nm, _ in classes if nm.startswith('tosca'))} TOSCA, "
             f"{sum(1 for nm, _ in classes if nm.startswith('sumner'))} Sumner), "
             f"{args.train} training + {args.copies} scored copies per class "
             f"(decimated, edge-collapsed, noisy: the recipe of `benchmarks/cascade.py`), "
             f"{n_vertices.min()}-{n_vertices.max()} vertices (median "
             f"{int(np.median(n_vertices))}). Classifier: the defaults (damage eigenvalue "
             f"model, pooled Gamma, vector weight {clf.vector_weight_:g}"
             f"{' (chosen)' if clf.vector_weight == 'auto' else ''}, refined matching), "
             f"backend "
             f"{backend.name} with {args.jobs} workers. Cascade tolerance "
             f"{DEFAULT_CASCADE:g} (the default).\n\n",
             "## Time\n\n| stage | meshes | wall s | ms/mesh |\n|---|---|---|---|\n",
             f"| copies: make + spectrum (recorded when computed, one core each) | "
             f"{solve_seconds.size} | {solve_seconds.sum():.0f} (core-s) | "
             f"{1000 * solve_seconds.mean():.0f} |\n",
             f"| copies: this run (cache {cache_state}) + loading | {solve_seconds.size} | "
             f"{t_copies + t_load:.0f} | "
             f"{1000 * (t_copies + t_load) / solve_seconds.size:.1f} |\n",
             f"| damage profiles (this run) | {c} | {t_damage:.0f} | "
             f"{1000 * t_damage / c:.0f} |\n",
             f"| fit | {len(train)} | {t_fit:.0f} | {1000 * t_fit / len(train):.0f} |\n",
             f"| **cascade**, every scored mesh | {n} | **{t_cascade:.0f}** | "
             f"{1000 * t_cascade / n:.1f} |\n",
             f"| exhaustive, subsample | {len(sub)} | {t_exh:.0f} | {1000 * per_exh:.1f} |\n",
             f"| exhaustive, every scored mesh (projected: subsample ms/mesh x {n}) | {n} | "
             f"{per_exh * n:.0f} | {1000 * per_exh:.1f} |\n\n",
             f"Cascade against exhaustive, same run and pool: {per_exh * n / t_cascade:.1f}x "
             f"faster per mesh; {n} meshes x {c} classes in {t_cascade / 60:.1f} min.\n\n",
             "## Matchings per mesh (cascade, every scored mesh)\n\n"
             "| mean | median | 90th pct | max | meshes with 1 | largest pruned-mass bound |\n"
             "|---|---|---|---|---|---|\n",
             f"| {n_matched.mean():.2f} | {np.median(n_matched):.0f} | "
             f"{np.percentile(n_matched, 90):.0f} | {n_matched.max()} | "
             f"{100 * np.mean(n_matched == 1):.1f} % | {mass.max():.2g} |\n\n",
             f"Exhaustive scoring matches {c} per mesh. Top-1 accuracy against the true class "
             f"(cascade, {n} meshes): {100 * accuracy:.1f} %.\n\n",
             f"## Agreement with exhaustive scoring (subsample of {len(sub)} meshes, seed "
             f"{args.seed + 1})\n\n"
             f"Top-1 of the full cascade run on the subsample: {100 * sub_top1:.1f} % "
             "identical to exhaustive.\n\n"
             "| tolerance | matchings/mesh (mean) | max | top-1 identical | matched scores "
             "bit-identical | bounds >= scores | largest pruned mass, exhaustive | its bound "
             "| largest posterior difference | s |\n"
             "|---|---|---|---|---|---|---|---|---|---|\n"]
    for s in sweep:
        lines.append(f"| {s['tol']:g} | {s['matched'].mean():.2f} | {s['matched'].max():.0f} "
                     f"| {100 * s['top1']:.1f} % | {'yes' if s['same_scores'] else 'NO'} | "
                     f"{'yes' if s['bounds_hold'] else 'NO'} | {s['true_mass']:.2g} | "
                     f"{s['bound_mass']:.2g} | {s['dp']:.2g} | {s['seconds']:.0f} |\n")
    lines.append(
        "\nlargest pruned mass, exhaustive: the largest (over meshes) exhaustive posterior "
        "mass of the classes the cascade left unmatched; its bound: the largest "
        "`CascadeScores.pruned_mass` (at most the tolerance); largest posterior difference: "
        "the largest |p_cascade - p_exhaustive| over meshes and classes (at most the "
        "tolerance by construction). Tolerance 1 guarantees the top class only.\n")
    if main_row is None:
        lines.append(f"\n(The default tolerance {DEFAULT_CASCADE:g} was not in --tols.)\n")
    text = "".join(lines)
    sys.stdout.write(text)
    if args.out is not None:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
