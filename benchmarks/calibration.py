"""Calibration of the default preset's posteriors on every collection -> results/calibration.md.

For each collection of ``../shared/data`` (or ``$RMVM_DATA``), the default ``rmvm`` in the
10-fold protocol and in the few-shot protocols (3 training meshes per class, and one: then
the spread within a class cannot be measured at all), and on
``--damaged`` collections also the damaged test sets of ``--transforms`` (trained on clean
meshes): accuracy, the expected calibration error (ECE, 10 equal-width bins of the
top-class posterior; :mod:`rmvm.evaluation.metrics`), the mean top-class posterior, the
wrong predictions made with a posterior of at least 0.99, and the reliability diagram as
text (each non-empty bin: mean confidence -> accuracy, with its count).

With ``--before PYTHON`` (an earlier release, e.g. ``ed993a0``, installed in a second
virtual environment), the same protocols run under that interpreter's ``rmvm evaluate``
with its own default, and its out-of-fold class scores are put through the same
calibration code, so the two columns compare like with like. Posteriors are the softmax of
the out-of-fold class scores (log-densities plus log priors, uniform priors in both)::

    python benchmarks/calibration.py --before OLDVENV/bin/python \
        --out benchmarks/results/calibration.md
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _record import header

from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier, posteriors
from rmvm.datasets import load_dataset
from rmvm.evaluation import run_evaluation
from rmvm.evaluation.metrics import Reliability, reliability_diagram
from rmvm.parallel import make_backend
from rmvm.presets import preset_params

HERE = Path(__file__).resolve().parent
COLLECTIONS = ["faust_5k", "faust_registrations", "tosca_5k", "tosca_hires",
               "sumner_deformation_transfer"]
CLEAN = "clean"
#: Training meshes per class of the few-shot protocols.
FEW_SHOT = (3, 1)
#: Every protocol's label, as ``--protocols`` and the record name them.
PROTOCOLS = ("10-fold", *(f"{k} per class" for k in FEW_SHOT))

#: Run inside the earlier release's interpreter: its ``rmvm evaluate`` with the given
#: options, capturing the out-of-fold scores of every test set (``argv``: output JSON path,
#: then the command line after ``rmvm``). ``compare_test_sets`` is looked up where the
#: release's evaluate command calls it (ed993a0: the CLI module; later: the evaluation run).
_BEFORE = r"""
import contextlib, importlib, io, json, sys
import numpy as np
from rmvm.cli import main
for name in ("rmvm.cli._evaluate", "rmvm.evaluation.run"):  # where each release calls it
    ev = importlib.import_module(name)
    if hasattr(ev, "compare_test_sets"):
        break
else:
    raise SystemExit("this rmvm has no compare_test_sets to capture")
captured = {}
original = ev.compare_test_sets
def capture(spectra, labels, methods, test_sets, **kw):
    out = original(spectra, labels, methods, test_sets, **kw)
    for t, by_method in out.items():
        res = next(iter(by_method.values()))
        captured[t] = {"classes": [str(c) for c in res.classes],
                       "labels": [str(v) for v in labels],
                       "oof": np.where(np.isnan(res.oof_scores), None,
                                       res.oof_scores).tolist()}
    return out
ev.compare_test_sets = capture
with contextlib.redirect_stdout(io.StringIO()):
    rc = main(sys.argv[2:])
json.dump({"rc": rc, "sets": captured}, open(sys.argv[1], "w"))
"""


def top_posteriors(oof: np.ndarray, classes: list[str], labels: list[str]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Top-class posterior and correctness of every out-of-fold prediction.

    Parameters
    ----------
    oof : numpy.ndarray, shape (n_repeats, n_meshes, n_classes)
        Out-of-fold class scores (log-posteriors up to a per-row constant); NaN rows
        (meshes not tested in a repeat) are left out.
    classes : list of str, length n_classes
        The columns' classes.
    labels : list of str, length n_meshes

    Returns
    -------
    top : numpy.ndarray, shape (n_predictions,)
    right : numpy.ndarray of bool, shape (n_predictions,)
    """
    truth = np.asarray(labels)
    top, right = [], []
    for scores in oof:
        tested = np.isfinite(scores).all(axis=1)
        p = posteriors(scores[tested], np.zeros(len(classes)))
        top.append(p.max(axis=1))
        right.append(np.asarray(classes)[p.argmax(axis=1)] == truth[tested])
    return np.concatenate(top), np.concatenate(right)


def summary(rel: Reliability, top: np.ndarray, right: np.ndarray) -> dict:
    """Figures of one row: tested count, accuracy, ECE, mean confidence (percent), and the
    wrong predictions made with a top-class posterior of at least 0.99."""
    n = int(rel.counts.sum())
    conf = float(np.nansum(rel.confidence * rel.counts) / n)
    acc = float(np.nansum(rel.accuracy * rel.counts) / n)
    return {"n": n, "accuracy": 100 * acc, "ece": 100 * rel.ece, "confidence": 100 * conf,
            "wrong_at_99": int(np.sum(~right & (top >= 0.99)))}


def diagram(rel: Reliability) -> str:
    """The reliability diagram as text: ``confidence -> accuracy (count)`` per bin."""
    cells = [f"{c:.2f}→{a:.2f} ({int(n)})" for c, a, n in
             zip(rel.confidence, rel.accuracy, rel.counts, strict=True) if n > 0]
    return ", ".join(reversed(cells))


def protocols(name: str, labels: list[str], damaged: set[str], transforms: list[str],
              few_repeats: int, chosen: set[str]) -> list[tuple[str, dict | str]]:
    """(label, options) of each run on one collection whose label is in ``chosen``
    (``10-fold``, ``3 per class``, ``1 per class``); in place of the options, the reason
    why a few-shot protocol cannot run (a class with no mesh left to test)."""
    runs: list[tuple[str, dict | str]] = [
        ("10-fold", {"transforms": transforms if name in damaged else []})]
    sizes = Counter(labels)
    for k in FEW_SHOT:
        small = sorted(c for c, n in sizes.items() if n <= k)
        runs.append((f"{k} per class",
                     {"train_per_class": k, "repeats": few_repeats} if not small else
                     f"not possible: class {small[0]!r} has {sizes[small[0]]} meshes, none "
                     f"left to test after {k} training meshes"))
    return [(label, options) for label, options in runs if label in chosen]


def now_sets(manifest: Path, cache: str, backend, options: dict) -> dict[str, tuple]:
    """This checkout's default ``rmvm``: (oof, classes, labels, the ECE ``rmvm evaluate``
    reports) per test set."""
    params = {**preset_params("default"), "backend": backend}
    run = run_evaluation(manifest, methods=["rmvm"], params=params,
                         settings=RMVMClassifier(**params).spectrum_settings(),
                         cache=SpectrumCache(cache), backend=backend,
                         transforms=options.get("transforms", []),
                         train_per_class=options.get("train_per_class"),
                         repeats=options.get("repeats", 1))
    return {t: (res.oof_scores, list(res.classes), list(run.labels),
                None if res.reliability is None else res.reliability.ece)
            for t, res in ((t, by_method["rmvm"]) for t, by_method in run.results.items())}


def before_sets(python: str, manifest: Path, cache: str, jobs: int, options: dict
                ) -> dict[str, tuple]:
    """The earlier release's default under ``python``: (oof, classes, labels, ``None``: it
    reports no ECE) per test set."""
    argv = ["evaluate", str(manifest), "--json", "--cache", cache, "--jobs", str(jobs)]
    if options.get("transforms"):
        argv += ["--transform", ",".join(options["transforms"])]
    if options.get("train_per_class"):
        argv += ["--train-per-class", str(options["train_per_class"]),
                 "--repeats", str(options.get("repeats", 1))]
    with tempfile.TemporaryDirectory(prefix="rmvm-calib-") as tmp:
        path = Path(tmp) / "out.json"
        subprocess.run([python, "-c", _BEFORE, str(path), *argv], check=True,
                       stdout=subprocess.DEVNULL)
        data = json.loads(path.read_text())
    if data["rc"] not in (0, None):
        raise RuntimeError(f"{python} rmvm {' '.join(argv)} exited {data['rc']}")
    return {t: (np.array(v["oof"], dtype=np.float64), v["classes"], v["labels"], None)
            for t, v in data["sets"].items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--collections", default=",".join(COLLECTIONS))
    ap.add_argument("--damaged", default="faust_5k,tosca_5k",
                    help="collections that also get the damaged test sets")
    ap.add_argument("--transforms", default="partiality:4,holes:4,noise:5,topology:3")
    ap.add_argument("--few-shot-repeats", type=int, default=3)
    ap.add_argument("--protocols", default=",".join(PROTOCOLS),
        help="comma-separated: 10-fold, 3 per class, 1 per class (default: all)")
    ap.add_argument("--before", default=None, metavar="PYTHON",
                    help="an earlier release's interpreter, run on faust_5k and tosca_5k")
    ap.add_argument("--before-collections", default="faust_5k,tosca_5k")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "calibration.md")
    args = ap.parse_args()
    cache = args.cache or tempfile.mkdtemp(prefix="rmvm-calib-cache-")
    damaged = set(filter(None, args.damaged.split(",")))
    transforms = [t for t in args.transforms.split(",") if t]
    chosen = {p.strip() for p in args.protocols.split(",") if p.strip()}
    if not chosen or chosen - set(PROTOCOLS):
        ap.error(f"--protocols: unknown {sorted(chosen - set(PROTOCOLS)) or 'empty'}; "
                 f"choose from {list(PROTOCOLS)}")
    before_on = set(filter(None, args.before_collections.split(","))) if args.before else set()
    lines: list[str] = []
    args.out.parent.mkdir(parents=True, exist_ok=True)

    def emit(text: str) -> None:
        """Print, and rewrite the record so far (a run that dies leaves its rows; only a
        finished one ends with the total wall time)."""
        lines.append(text)
        sys.stdout.write(text)
        sys.stdout.flush()
        args.out.write_text("".join(lines), encoding="utf-8")

    start = time.perf_counter()
    emit(header("rmvm calibration: ECE and reliability of the default's posteriors"))
    emit("Model-as-query classification, seed 0, the default preset with no option; "
         "posteriors are the softmax of the out-of-fold class scores (uniform priors). "
         "ECE: 10 equal-width bins of the top-class posterior (Guo et al. 2017; "
         "`rmvm.evaluation.metrics`). *wrong ≥ 0.99*: wrong predictions made with a "
         "top-class posterior of at least 0.99. Reliability: each non-empty bin as mean "
         "confidence → accuracy (count), most confident first. Damaged test sets are "
         "trained on clean meshes. "
         + (f"`before` is `{args.before}`'s rmvm with its own default, through the same "
            "calibration code. " if args.before else "")
         + f"{args.jobs} worker process(es); wall times are upper bounds.\n\n")
    emit("| collection | protocol | test set | version | meshes | accuracy | ECE | mean "
         "confidence | wrong ≥ 0.99 | reliability |\n|---|---|---|---|---|---|---|---|---|---|\n")
    backend = make_backend(args.jobs)
    try:
        for name in filter(None, args.collections.split(",")):
            manifest = args.data / name / "labels.csv"
            labels = list(load_dataset(manifest).labels)
            for label, options in protocols(name, labels, damaged, transforms,
                                            args.few_shot_repeats, chosen):
                if isinstance(options, str):
                    emit(f"| {name} | {label} | *({options})* | | | | | | | |\n")
                    continue
                versions = (["before"] if name in before_on else []) + ["now"]
                for version in versions:
                    t0 = time.perf_counter()
                    sets = (before_sets(args.before, manifest, cache + "-before", args.jobs,
                                        options) if version == "before"
                            else now_sets(manifest, cache, backend, options))
                    for t, (oof, classes, labels, reported) in sets.items():
                        top, right = top_posteriors(oof, classes, labels)
                        rel = reliability_diagram(top, right)
                        if reported is not None:  # the ECE ``rmvm evaluate`` prints
                            assert abs(rel.ece - reported) < 1e-9, (t, rel.ece, reported)
                        s = summary(rel, top, right)
                        emit(f"| {name} | {label} | {t or CLEAN} | {version} | {s['n']} | "
                             f"{s['accuracy']:.1f} | {s['ece']:.1f} | {s['confidence']:.1f} | "
                             f"{s['wrong_at_99']} | {diagram(rel)} |\n")
                    emit(f"| {name} | {label} | *(wall time {time.perf_counter() - t0:.0f} s,"
                         f" {version})* | | | | | | | |\n")
    finally:
        backend.close()
    emit(f"\nWall time: {time.perf_counter() - start:.0f} s.\n")


if __name__ == "__main__":
    main()
