"""Classify your own meshes: learn one model per class from a labelled collection, then
classify held-out meshes and say which answers not to trust.

    python examples/classify_your_meshes.py [DATASET]

DATASET is a ``labels.csv`` manifest (columns ``path,label``) or a folder with one
subfolder per class. Without it, a small synthetic collection is generated (3 classes x 4
poses), so the script runs offline in seconds.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

import rmvm
from rmvm.synthetic import write_collection


def main(dataset: str | None = None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        if dataset is None:
            dataset = str(write_collection(Path(tmp) / "meshes", n_classes=3, n_poses=4,
                                           n_vertices=(300, 400)))
        ds = rmvm.load_dataset(dataset)
        # Small settings for a quick run; rmvm.RMVMClassifier() alone is the measured
        # default (p = 20, refined matching, damage-aware eigenvalue model).
        clf = rmvm.RMVMClassifier(n_eigs=8, matching="sampled", n_samples=80,
                                  eigen_model="pooled")
        batch = rmvm.compute_spectra(ds.paths, clf.spectrum_settings(),
                                     cache=rmvm.SpectrumCache(Path(tmp) / "cache"))
        for i, reason in batch.failures.items():
            print(f"skipped {ds.paths[i]}: {reason}")
        spectra = [batch.spectra[i] for i in batch.ok]
        labels = [ds.labels[i] for i in batch.ok]

        # hold out the last mesh of every class
        last = {label: i for i, label in enumerate(labels)}
        test = sorted(last.values())
        train = [i for i in range(len(labels)) if i not in test]
        clf.fit([spectra[i] for i in train], [labels[i] for i in train])

        predicted = clf.predict([spectra[i] for i in test])
        confidence = clf.confidence([spectra[i] for i in test])
        for k, i in enumerate(test):
            flag = "  (low confidence)" if confidence["low_confidence"][k] else ""
            print(f"{Path(spectra[i].source or '?').name}: true {labels[i]}, predicted "
                  f"{predicted[k]}, posterior {confidence['probability'][k]:.3f}{flag}")
        accuracy = np.mean(predicted == np.asarray([labels[i] for i in test]))
        print(f"accuracy on held-out meshes: {accuracy:.2f}")

        # meshes you already hold in memory are accepted as they are
        mesh = trimesh.load(ds.paths[test[0]], process=False)
        print("a trimesh.Trimesh is classified as", clf.predict([mesh])[0])
        print("a (vertices, faces) pair is classified as",
              clf.predict([(mesh.vertices, mesh.faces)])[0])

        rmvm.save_model(clf, Path(tmp) / "model.rmvm")  # rmvm predict model.rmvm MESH...


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
