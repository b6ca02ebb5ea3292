"""Retrieval: rank a collection for a class (the class model is the query), and measure
it with the paper's protocol (model-as-query mAP over k folds).

    python examples/retrieval.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import rmvm
from rmvm.evaluation import average_precision
from rmvm.synthetic import write_collection


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ds = rmvm.load_dataset(write_collection(Path(tmp), n_classes=3, n_poses=4,
                                                n_vertices=(300, 400)))
        clf = rmvm.RMVMClassifier(n_eigs=8, matching="sampled", n_samples=80,
                                  eigen_model="pooled")
        batch = rmvm.compute_spectra(ds.paths, clf.spectrum_settings())
        spectra = [batch.spectra[i] for i in batch.ok]
        labels = [ds.labels[i] for i in batch.ok]

        # one class model ranks every mesh of the collection, best first
        clf.fit(spectra, labels)
        query = labels[0]
        order, scores = clf.rank(spectra, query)
        print(f"ranking for class {query}:")
        for rank, i in enumerate(order[:6], start=1):
            print(f"  {rank}. {Path(spectra[i].source or '?').name}  log p = {scores[i]:.1f}")
        relevant = [label == query for label in labels]
        ap = 100 * average_precision(relevant, scores)
        print(f"average precision on the training meshes (optimistic): {ap:.1f}")

        # the honest figure: every mesh ranked by models that never saw it (k folds)
        result = rmvm.evaluate(spectra, labels, classifier=clf, n_folds=2)
        print(f"model-as-query over 2 folds: mAP {result.map:.1f}, "
              f"accuracy {result.accuracy:.1f}%")  # both in percent


if __name__ == "__main__":
    main()
