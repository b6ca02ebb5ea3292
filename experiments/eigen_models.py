"""Eigenvalue models alone: per-class log-normals against the pooled covariance, by p.

No matching is involved (eigenvalue term only), so every protocol is cheap: for each p,
both models (``rmvm.stats.fit_lognormal`` per class, ``rmvm.stats.fit_pooled_lognormal``
across classes), the 10-fold protocol and the few-shot protocol with 3 and 2 training
meshes per class, seeded repeats as ``rmvm evaluate`` uses them. Prints mAP (class model
as query) ± std over repeats and accuracy.

    python experiments/eigen_models.py --dataset ../shared/data/faust_5k/labels.csv

Decision it supports: the default preset's ``eigen_model="pooled"`` (class means with one
pooled, shrunk covariance, :func:`rmvm.stats.fit_pooled_lognormal`) over the paper's
per-class log-normals, at ``p = 20`` (:data:`rmvm.presets.PRESETS`): pooled is ahead at
every p and protocol, most with few training meshes. Figures: ``experiments/RESULTS.md``,
section "Eigenvalue models alone, by p". Rerun, from the repository root, with the command
above.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.datasets import load_dataset
from rmvm.evaluation.metrics import average_precision
from rmvm.evaluation.protocol import few_shot_split, kfold_splits
from rmvm.stats import fit_lognormal, fit_pooled_lognormal


def run(lam: np.ndarray, y: np.ndarray, p: int, model: str, shots: int | None,
        repeats: int) -> str:
    """``mAP ± std / accuracy`` of one eigenvalue model under one protocol."""
    classes = np.unique(y)
    maps, accs = [], []
    for r in range(repeats):
        rng = np.random.default_rng(r)
        splits = kfold_splits(y, 10, rng) if shots is None else [few_shot_split(y, shots, rng)]
        aps, correct, tested = [], 0, 0
        for train, test in splits:
            groups = [lam[train][y[train] == c][:, :p] for c in classes]
            fits = (fit_pooled_lognormal(groups) if model == "pooled"
                    else [fit_lognormal(g) for g in groups])
            scores = np.stack([f.logpdf(lam[test][:, :p]) for f in fits], axis=1)
            correct += int(np.sum(classes[scores.argmax(axis=1)] == y[test]))
            tested += test.size
            aps += [average_precision(y[test] == c, scores[:, i])
                    for i, c in enumerate(classes) if np.any(y[test] == c)]
        maps.append(100.0 * float(np.mean(aps)))
        accs.append(100.0 * correct / tested)
    return f"{np.mean(maps):.2f} ± {np.std(maps):.2f} / {np.mean(accs):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--ps", default="20,30,50")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--cache", type=Path, default=None)
    args = parser.parse_args()
    ps = [int(v) for v in args.ps.split(",")]
    dataset = load_dataset(args.dataset)
    cache = SpectrumCache(args.cache or Path(tempfile.mkdtemp(prefix="rmvm-eig-")))
    batch = compute_spectra(dataset.paths, n_eigs=max(ps), cache=cache, n_jobs=2)
    lam = np.stack([batch.spectra[i].eigenvalues for i in batch.ok])
    y = np.asarray([dataset.labels[i] for i in batch.ok])
    print(f"# python {' '.join(sys.argv)}")
    print("| p | eigenvalue model | 10-fold | 3 per class | 2 per class |")
    print("|---|---|---|---|---|")
    for p in ps:
        for model in ("lognormal", "pooled"):
            cells = [run(lam, y, p, model, shots, args.repeats) for shots in (None, 3, 2)]
            print(f"| {p} | {model} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
