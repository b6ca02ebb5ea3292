"""Accuracy benchmark: every method on every collection of ../shared/data -> results/*.md.

Runs what ``rmvm evaluate`` runs, through its library entry point
(:func:`rmvm.evaluation.run_evaluation`, :func:`rmvm.evaluation.run_cross_collection`: the
numbers ``rmvm evaluate --json`` prints for the same options), and writes each section
whole to ``benchmarks/results/SECTION.md``, headed by the command, commit, date and machine
(:mod:`_record`). Sections:

- ``core``: the RMVM operators and ablations on faust_5k (the core issue's table);
- ``collections``: every method on every collection, mean ± std over ``--repeats``;
- ``cross``: train on one FAUST triangulation, test on the other (SHREC'10 "triangulation");
- ``transforms``: faust_5k test meshes transformed at strengths 1..5 (Tables 1-2 style);
- ``presets``: the default and paper presets and the core implementation's statistics on
  every collection, and the few-shot protocol (3 training meshes per class) on faust_5k;
- ``categories``: classes of different objects (``benchmarks/categories.py``), every method
  and the paper's per-class log-normals, 10-fold and 3 training meshes per class.

    python benchmarks/accuracy.py [--repeats 3] [--sections core,collections,cross,...]

Spectra are cached in ``--cache`` (default: a fresh temporary folder). Each section's
rows are printed as they finish, so a long run shows progress.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _record import header

from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.evaluation import run_cross_collection, run_evaluation
from rmvm.parallel import make_backend
from rmvm.presets import preset_params

HERE = Path(__file__).resolve().parent
COLLECTIONS = ["faust_5k", "faust_registrations", "tosca_5k", "tosca_hires",
               "sumner_deformation_transfer"]
ALL_METHODS = "rmvm,rmvm-eigenvalues,rmvm-eigenvectors,shapedna,hks,wks"
TRANSFORMS = ["isometry", "noise", "sampling", "scale", "holes", "partiality", "topology"]


def run(args: argparse.Namespace, cache: str, manifest: str | Path | None = None, *,
        methods: str, train: str | None = None, test: str | None = None,
        preset_name: str = "default", laplacian_params: dict | None = None,
        repeats: int = 1, transforms: tuple[str, ...] = (),
        train_per_class: int | None = None, scores: str | None = None,
        **options: object) -> tuple[dict, float]:
    """``rmvm evaluate MANIFEST --methods METHODS --preset PRESET_NAME ... --json``, through
    the library: its ``results`` rows and ``protocol``, and the wall time.

    ``options`` are the classifier options that override the preset (``laplacian``,
    ``eigen_model``...), ``laplacian_params`` the operator's (``--kernel-distance``);
    ``train``/``test`` make it a cross-collection run.
    """
    params = {**preset_params(preset_name, **options, laplacian_params=laplacian_params),
              "backend": args.backend}
    common = {"methods": methods.split(","), "params": params,
              "settings": RMVMClassifier(**params).spectrum_settings(),
              "cache": SpectrumCache(cache), "backend": args.backend}
    start = time.perf_counter()
    if train is not None:
        result = run_cross_collection(train, test, **common)
    else:
        result = run_evaluation(manifest, transforms=transforms, repeats=repeats,
                                train_per_class=train_per_class, scores=scores, **common)
    seconds = time.perf_counter() - start
    rows = result.rows()
    return {"results": rows, "protocol": {"n_repeats": rows[0]["n_repeats"]}}, seconds


def pm(mean: float, std: float) -> str:
    """``mean ± std`` with one decimal."""
    return f"{mean:.1f} ± {std:.1f}"


def section_core(args: argparse.Namespace, cache: str, emit) -> None:
    emit("## RMVM on faust_5k: operators and ablations\n\n"
         "10-fold model-as-query mAP and accuracy (%), mean ± std over repeats.\n\n"
         "| laplacian | method | mAP | accuracy |\n|---|---|---|---|\n")
    manifest = str(args.data / "faust_5k" / "labels.csv")
    variants = [("cotangent", None), ("belkin", None), ("belkin-geodesic", None),
                ("belkin-geodesic", {"distance": "chord"})]
    for lap, extra in variants:
        res, sec = run(args, cache, manifest, laplacian=lap, laplacian_params=extra,
                       methods="rmvm,rmvm-eigenvalues,rmvm-eigenvectors",
                       repeats=args.core_repeats)
        shown = lap + (" (chord distance)" if extra else "")
        for row in res["results"]:
            emit(f"| {shown} | {row['method']} | {pm(row['map'], row['map_std'])} | "
                 f"{pm(row['accuracy'], row['accuracy_std'])} |\n")
        emit(f"| {shown} | *(wall time {sec:.0f} s for the three)* | | |\n")
    emit("\n")


def section_collections(args: argparse.Namespace, cache: str, emit) -> None:
    emit("## Every method on every collection\n\n"
         "Model-as-query mAP and accuracy (10-fold, mean ± std over repeats) and mesh-as-query"
         " measures (each mesh queries the rest; RMVM by out-of-fold posteriors, the "
         "descriptor baselines by descriptor distance).\n\n"
         "| collection | method | mAP | accuracy | NN | FT | ST | DCG | mesh mAP |\n"
         "|---|---|---|---|---|---|---|---|---|\n")
    for name in COLLECTIONS:
        manifest = args.data / name / "labels.csv"
        res, sec = run(args, cache, manifest, methods=ALL_METHODS, repeats=args.repeats)
        for row in res["results"]:
            q = row["retrieval"]
            emit(f"| {name} | {row['method']} | {pm(row['map'], row['map_std'])} | "
                 f"{pm(row['accuracy'], row['accuracy_std'])} | "
                 + " | ".join(f"{q.get(k, float('nan')):.1f}" for k in
                              ("nn", "ft", "st", "dcg", "map")) + " |\n")
        emit(f"| {name} | *(wall time {sec:.0f} s)* | | | | | | | |\n")
    emit("\n")


def section_cross(args: argparse.Namespace, cache: str, emit) -> None:
    emit("## Cross-triangulation (train on one collection, test on the other)\n\n"
         "| train | test | method | mAP | accuracy | mesh mAP |\n|---|---|---|---|---|---|\n")
    a, b = (str(args.data / n / "labels.csv") for n in ("faust_registrations", "faust_5k"))
    for train, test in ((a, b), (b, a)):
        res, _ = run(args, cache, train=train, test=test, methods=ALL_METHODS)
        for row in res["results"]:
            emit(f"| {Path(train).parent.name} | {Path(test).parent.name} | {row['method']} | "
                 f"{row['map']:.1f} | {row['accuracy']:.1f} | "
                 f"{row['retrieval'].get('map', float('nan')):.1f} |\n")
    emit("\n")


#: Combined damage test sets (one copy with every part) next to the single ones.
COMBINED = ["noise:2+holes:2", "partiality:2+noise:2", "holes:2+topology:2", "scan:1-5"]


def section_transforms(args: argparse.Namespace, cache: str, emit) -> None:
    methods = args.transform_methods
    specs = ["isometry:1"] + [f"{t}:1-5" for t in TRANSFORMS[1:]] + COMBINED
    manifest = args.data / "faust_5k" / "labels.csv"
    transforms = (",".join(specs),)
    # the paper preset (Belkin operator, per-class log-normals and Gamma, plain sum), full model
    paper, paper_sec = run(args, cache, manifest, methods="rmvm", preset_name="paper",
                           transforms=transforms)
    res, sec = run(args, cache, manifest, methods=methods, transforms=transforms)
    # the previous default (pooled eigenvalue model, ranked by density, holes kept open),
    # eigenvalue term
    prev, prev_sec = run(args, cache, manifest, methods="rmvm-eigenvalues",
                         transforms=transforms, eigen_model="pooled", scores="density",
                         fill_holes=False)
    rows = list(res["results"])
    names = methods.split(",")
    by = {(r["test_set"], r["method"]): r for r in rows}
    by.update({(r["test_set"], "paper preset"): r for r in paper["results"]})
    by.update({(r["test_set"], "previous"): r for r in prev["results"]})
    cols = [*names, "paper preset", "previous"]
    sets = list(dict.fromkeys(r["test_set"] for r in rows))
    emit("## faust_5k under SHREC'10 transformations (model-as-query mAP / accuracy)\n\n"
         "Models trained on clean meshes, tested on transformed copies (10-fold, "
         f"{res['protocol']['n_repeats']} repeat, seed 0). `rmvm` is the default preset "
         "with no option (both terms; holes filled before the eigensolve, eigenvalue model "
         "`damage` with 32 damaged copies per training mesh at the resolution of the "
         "spectra, ranked by posterior); `rmvm-eigenvalues` its eigenvalue term alone; the "
         "descriptor baselines use the same spectra (holes filled); `paper preset`: "
         "`--methods rmvm --preset paper` (Belkin operator on the meshes as given, holes "
         "open; per-class log-normals and Gamma, plain sum, sampled matching); the paper "
         "reports 76.7 mAP at SHREC'10 partiality strength 4 with transformed meshes in "
         "its training folds, where these models see clean meshes only; `previous`: the "
         "previous default's eigenvalue term (`--methods rmvm-eigenvalues --eigen-model "
         "pooled --scores density --keep-holes`). Wall time "
         f"{sec:.0f} s, {paper_sec:.0f} s and {prev_sec:.0f} s.\n\n"
         "| test set | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols) + "\n")
    for spec in sets:
        emit(f"| {spec} | " + " | ".join(
            f"{by[spec, m]['map']:.1f} / {by[spec, m]['accuracy']:.0f}" for m in cols) + " |\n")
    emit("\n| transformation (mean mAP over strengths 1-5) | " + " | ".join(cols)
         + " |\n|---|" + "---|" * len(cols) + "\n")
    for t in [*TRANSFORMS, "scan"]:
        mine = [s for s in sets if s.split(":")[0] == t and "+" not in s]
        emit(f"| {t} | " + " | ".join(
            f"{np.mean([by[s, m]['map'] for s in mine]):.1f}" for m in cols) + " |\n")
    emit("\n")


#: The configurations compared by the presets section: the two presets, and the core
#: implementation's choices (cotangent, per-class log-normals and Gamma, plain sum).
CONFIGS: list[tuple[str, dict]] = [
    ("default preset", {"preset_name": "default"}),
    ("paper preset", {"preset_name": "paper"}),
    ("core implementation", {"preset_name": "default", "eigen_model": "lognormal",
                             "gamma_model": "class", "vector_weight": 1.0})]


def section_presets(args: argparse.Namespace, cache: str, emit) -> None:
    emit("## Presets side by side\n\n"
         "`rmvm evaluate COLLECTION --methods rmvm --preset P`, 10-fold model-as-query, "
         f"{args.repeats} repeat(s); the core implementation is the default preset with the "
         "paper's statistics (per-class log-normals and Gamma, plain sum). Few-shot: "
         "`--train-per-class 3 --repeats 10` on faust_5k.\n\n"
         "| collection | protocol | " + " | ".join(c for c, _ in CONFIGS) + " |\n|---|---|"
         + "---|" * len(CONFIGS) + "\n")
    runs = [(name, "10-fold", {"repeats": args.repeats}) for name in COLLECTIONS]
    runs.append(("faust_5k", "3 per class", {"train_per_class": 3, "repeats": 10}))
    for name, protocol, extra in runs:
        cells = []
        for _, options in CONFIGS:
            res, sec = run(args, cache, args.data / name / "labels.csv", methods="rmvm",
                           **options, **extra)
            row = res["results"][0]
            cells.append(f"{pm(row['map'], row['map_std'])} / "
                         f"{pm(row['accuracy'], row['accuracy_std'])} ({sec:.0f} s)")
        emit(f"| {name} | {protocol} | " + " | ".join(cells) + " |\n")
    emit("\nCells: mAP / accuracy (%), mean ± std over repeats (wall time).\n\n")


def section_categories(args: argparse.Namespace, cache: str, emit) -> None:
    from categories import category_rows, write_manifest  # beside this script

    rows = category_rows(args.data)
    manifest = write_manifest(rows, Path(cache) / "categories" / "labels.csv")
    counts = sorted(Counter(label for _, label, _ in rows).items())
    emit("## Categories: classes of different objects\n\n"
         "The manifest of `benchmarks/categories.py` (paths into the data folder, nothing "
         "copied): " + ", ".join(f"{c} {n}" for c, n in counts)
         + " meshes; each category is several objects (e.g. `people`: the ten FAUST "
         "subjects and TOSCA's david, michael, victoria), at most 6 poses each (2 per FAUST "
         "subject). In 10 folds every test mesh has other poses of its own object in the "
         "training set; with 3 training meshes per class (10 seeded repeats) most test "
         "meshes are objects the class model never saw, which is the category task.\n\n"
         "| protocol | method | mAP | accuracy | NN | FT | mesh mAP |\n"
         "|---|---|---|---|---|---|---|\n")
    for protocol, extra in (("10-fold", {"repeats": args.repeats}),
                            ("3 per class", {"train_per_class": 3, "repeats": 10})):
        for label, methods, options in (
                ("", "rmvm,rmvm-eigenvalues,shapedna,hks,wks", {}),
                (" `--eigen-model lognormal`", "rmvm,rmvm-eigenvalues",
                 {"eigen_model": "lognormal"})):
            res, sec = run(args, cache, manifest, methods=methods, **options, **extra)
            for row in res["results"]:
                q = row.get("retrieval") or {}
                emit(f"| {protocol} | {row['method']}{label} | "
                     f"{pm(row['map'], row['map_std'])} | "
                     f"{pm(row['accuracy'], row['accuracy_std'])} | "
                     + " | ".join(f"{q[k]:.1f}" if k in q else "–"
                                  for k in ("nn", "ft", "map")) + " |\n")
            emit(f"| {protocol} | *(wall time {sec:.0f} s)* | | | | | |\n")
    emit("\nmAP and accuracy: model-as-query, mean ± std over repeats; NN, FT, mesh mAP: "
         "mesh-as-query (10-fold only: few-shot tests no training mesh).\n\n")


SECTIONS = {"core": section_core, "collections": section_collections, "cross": section_cross,
            "transforms": section_transforms, "presets": section_presets,
            "categories": section_categories}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--transform-methods", default="rmvm,rmvm-eigenvalues,shapedna,hks,wks",
                        help="methods of the transforms section, beside the paper preset and the "
                        "previous default's eigenvalue term (the full rmvm costs about 1.5 "
                        "minutes per transformed set on 2 cores)")
    parser.add_argument("--core-repeats", type=int, default=1,
                        help="repeats of the operator/ablation section (4 operators x 3)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sections", default=",".join(SECTIONS))
    parser.add_argument("--out-dir", type=Path, default=HERE / "results",
                        help="each section is written whole to OUT_DIR/SECTION.md")
    args = parser.parse_args()
    cache = str(args.cache or tempfile.mkdtemp(prefix="rmvm-bench-"))
    chosen = [s for s in args.sections.split(",") if s]
    unknown = sorted(set(chosen) - set(SECTIONS))
    if unknown:
        parser.error(f"unknown sections {unknown}; choose from {sorted(SECTIONS)}")
    args.backend = make_backend(args.jobs)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    try:
        for name in chosen:
            lines: list[str] = []

            def emit(text: str, lines: list[str] = lines) -> None:
                lines.append(text)
                sys.stdout.write(text)
                sys.stdout.flush()

            start = time.perf_counter()
            emit(header(f"rmvm accuracy benchmark: {name}"))
            emit(f"Seed 0, 10 folds unless a table says otherwise; {args.jobs} worker "
                 "process(es), which change no figure. Wall times are upper bounds on a "
                 "shared machine.\n\n")
            SECTIONS[name](args, cache, emit)
            emit(f"Wall time of this section: {time.perf_counter() - start:.0f} s.\n")
            (args.out_dir / f"{name}.md").write_text("".join(lines), encoding="utf-8")
    finally:
        args.backend.close()


if __name__ == "__main__":
    main()
