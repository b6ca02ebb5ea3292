"""Rounds of each class's centroid fit, and the objective's relative gain in each round.

Fits every class of a collection on its first 9 meshes (the default matcher, no vertex
correspondence) and prints the rounds, whether the fit converged, its time and the
relative gain ``(o_r - o_{r-1}) / o_r`` of the objective ``o_r = ||A||_*`` of each round
after the first (:func:`rmvm.matching.fit_centroid_by_matching`):

    python benchmarks/categories.py --spread -o /tmp/spread/labels.csv
    python experiments/centroid_rounds.py /tmp/spread/labels.csv --cache DIR
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

import rmvm.matching.base as base
from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.datasets import load_dataset
from rmvm.model import fit_class_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--cache", default=None)
    args = ap.parse_args()
    objectives: list[float] = []
    polar = base.polar_with_norm

    def recording(acc: np.ndarray) -> tuple[np.ndarray, float]:
        new, objective = polar(acc)
        objectives.append(objective)
        return new, objective

    base.polar_with_norm = recording  # the fit looks it up in its module at each round
    ds = load_dataset(args.dataset)
    clf = RMVMClassifier()
    batch = compute_spectra(ds.paths, clf.spectrum_settings(),
                            cache=SpectrumCache(args.cache) if args.cache else None)
    by_class = collections.defaultdict(list)
    for i in batch.ok:
        by_class[ds.labels[i]].append(batch.spectra[i])
    for label, spectra in by_class.items():
        objectives.clear()
        t = time.perf_counter()
        model = fit_class_model(spectra[:9], label, clf.matcher(), correspondence=False)
        seconds = time.perf_counter() - t
        o = np.array(objectives)
        gains = " ".join(f"{g:.1e}" for g in np.diff(o) / o[1:])
        print(f"{label:16s} n={len(spectra[:9])} rounds={model.n_iter:2d} "
              f"converged={model.converged} {seconds:5.2f} s  gains {gains}", flush=True)


if __name__ == "__main__":
    main()
