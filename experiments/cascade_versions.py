"""Time the cascade of two rmvm versions on the same copies, one core, one after the other.

``benchmarks/cascade.py`` times the cascade once, on whatever machine it runs; its record
cannot say whether a slower run is the code or the machine. This script fits the 100
classes of that benchmark (its cached copies: run it first) with a fixed weight of the
eigenvector term, so that both versions do the same work, and times
``cascade_scores`` on 200 of the scored copies (two a class), serially, plus the eigenvalue
term alone. Run it under each version's interpreter in turn, e.g. old, new, new:

    python benchmarks/cascade.py --classes 100 --copies 100 --cache /tmp/rmvm-cascade ...
    python experiments/cascade_versions.py --cache /tmp/rmvm-cascade      # writes profiles
    OLDVENV/bin/python experiments/cascade_versions.py --cache /tmp/rmvm-cascade
    python experiments/cascade_versions.py --cache /tmp/rmvm-cascade

The damage profiles of the source meshes are computed once by the first run (this
version's :func:`rmvm.damage_profiles`) and saved beside the cache (``profiles.npz``), so
that an older version whose profile cache keys differ uses the same arrays.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import rmvm
from rmvm import RMVMClassifier

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "benchmarks"))
import cascade  # noqa: E402  -- the benchmark's recipe and source list


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=HERE.parents[1] / "shared" / "data")
    ap.add_argument("--cache", type=Path, required=True,
                    help="the --cache of benchmarks/cascade.py (its copies must be there)")
    ap.add_argument("--weight", type=float, default=1.0,
                    help="fixed weight of the eigenvector term (the chosen one on that "
                         "collection at 5cfc8a6)")
    args = ap.parse_args()
    _, classes = cascade.pick_classes(cascade.source_meshes(args.data), 100, 0)
    spectra = cascade.read_copies(args.cache, 0, classes, 103)
    saved = args.cache / "profiles.npz"
    if not saved.is_file():
        from rmvm.cache import SpectrumCache
        from rmvm.damage import damage_profiles

        clf = RMVMClassifier()
        profiles = damage_profiles([p for _, p in classes], clf.spectrum_settings(),
                                   clf.damage_settings(),
                                   cache=SpectrumCache(args.cache / "library"))
        np.savez(saved, *profiles)
    with np.load(saved) as z:
        profiles = [z[f"arr_{i}"] for i in range(len(classes))]
    clf = RMVMClassifier(n_jobs=1, vector_weight=args.weight)
    train = [s for row in spectra for s in row[:3]]
    labels = [name for name, _ in classes for _ in range(3)]
    damage = cascade.training_damage(profiles, 3)
    t = time.perf_counter()
    clf.fit(train, labels, damage=damage)
    fit_s = time.perf_counter() - t
    test = ([row[3 + k % 100] for k, row in enumerate(spectra)]
            + [row[50] for row in spectra])
    t = time.perf_counter()
    result = clf.cascade_scores(test)
    cascade_s = time.perf_counter() - t
    p = clf.models_[0].n_eigs
    t = time.perf_counter()
    for s in test[:50]:
        for m in clf.models_:
            m.eigen.logpdf(s.eigenvalues[:p])
    eig_s = time.perf_counter() - t
    print(f"rmvm {rmvm.__version__} ({sys.executable}): fit {fit_s:.1f} s; cascade of "
          f"{len(test)} meshes {cascade_s:.1f} s, {result.n_matched.mean():.2f} matchings a "
          f"mesh; eigenvalue term of 50 meshes x {len(clf.models_)} classes {eig_s:.2f} s")


if __name__ == "__main__":
    main()
